"""Closed-loop MPC: tracking accuracy, backend agreement, determinism, safe fallbacks."""
import numpy as np
import pytest

from rampnet.control import FALLBACK_HOVER, FALLBACK_NONE, FALLBACK_SHIFTED_PLAN, MpcController, MpcSettings
from rampnet.control.acados import acados_available
from rampnet.errors import ConfigError
from rampnet.flightspec import FlightSpec, run_flight
from rampnet.flight import fly
from rampnet.metrics import flight_metrics
from rampnet.models import NominalModel
from rampnet.quadrotor import hover_input, hummingbird
from rampnet.sim import Disturbances, Plant
from rampnet.trajectories import circle

AF = hummingbird()
needs_acados = pytest.mark.skipif(not acados_available()[0], reason="acados does not load here")


@pytest.fixture(scope="module")
def undisturbed():
    return run_flight(FlightSpec(disturbances="none"), plot=False).summary


@pytest.fixture(scope="module")
def disturbed():
    return run_flight(FlightSpec(disturbances="paper"), plot=False)


def test_undisturbed_circle_is_tracked_within_2cm(undisturbed):
    assert undisturbed["status"] == "ok"
    assert undisturbed["failures"] == 0
    assert undisturbed["rmse"] < 0.02


def test_paper_disturbances_degrade_tracking(undisturbed, disturbed):
    s = disturbed.summary
    assert s["status"] == "ok"
    assert s["rmse"] > 5 * undisturbed["rmse"]
    assert s["rmse"] < 0.5  # flyable: the paper plant stays trackable by nominal MPC at 1 m/s


def test_same_seed_same_flight_other_seed_other_flight(disturbed):
    again = run_flight(FlightSpec(disturbances="paper", duration=None), plot=False).log
    np.testing.assert_array_equal(again.x, disturbed.log.x)
    np.testing.assert_array_equal(again.u, disturbed.log.u)
    other = run_flight(FlightSpec(disturbances="paper", seed=1), plot=False).log
    assert not np.array_equal(other.x, disturbed.log.x)


@needs_acados
def test_acados_and_casadi_backends_give_the_same_controls():
    traj = circle(radius=3.0, speed=1.0)
    model = NominalModel(AF, 0.05)
    ctrl = {b: MpcController(model, traj, MpcSettings(backend=b)) for b in ("acados", "casadi")}
    rng = np.random.default_rng(0)
    for t in (0.0, 3.3, 7.0):
        x = traj.sample(t, AF).state()[0].copy()
        x[:3] += rng.normal(scale=0.1, size=3)
        x[7:10] += rng.normal(scale=0.2, size=3)
        us = {b: c(t, x) for b, c in ctrl.items()}
        assert ctrl["acados"].last_fallback == ctrl["casadi"].last_fallback == FALLBACK_NONE
        np.testing.assert_allclose(us["acados"], us["casadi"], atol=1e-5)
        np.testing.assert_allclose(ctrl["acados"].last_solution.X, ctrl["casadi"].last_solution.X,
                                   atol=1e-5)


@needs_acados
@pytest.mark.parametrize("ansatz,position_input", [("nominal", False), ("taylor", True)])
def test_ramp_net_hybrid_solver_gives_the_controls_of_the_affine_one(ansatz, position_input):
    """RAMP-Net's hybrid acados model (compiled nominal base + the network's per-stage affine
    correction) against the old path (the whole step as per-stage affine models): the same
    RTI QP, so the same controls and plans (1e-9) over 40 calls with a visible correction."""
    import torch

    from rampnet.models.pinn import PinnModel
    from rampnet.models.pinn_net import PinnNet

    torch.manual_seed(0)
    net = PinnNet(0.05, (64, 64, 64, 64), position_input, ansatz=ansatz, airframe=AF)
    with torch.no_grad():
        net.out_scale.fill_(0.5)
        net.out_mean.normal_(0.0, 0.5)
    hybrid, affine = PinnModel(net, AF, 0.05), PinnModel(net, AF, 0.05)
    affine.casadi_base_step = lambda: None  # force the old path
    traj = circle(radius=3.0, speed=1.0)
    ch, ca = MpcController(hybrid, traj), MpcController(affine, traj)
    assert (ch.backend.linearization, ca.backend.linearization) == ("correction", "full")
    rng = np.random.default_rng(1)
    times = 2.0 + 0.01 * np.arange(40)
    for t, x in zip(times, traj.sample(times, AF).state()):
        x = x + np.concatenate([rng.normal(0, 0.05, 3), np.zeros(4), rng.normal(0, 0.1, 6)])
        u_h, u_a = ch(float(t), x), ca(float(t), x)
        assert ch.last_fallback == ca.last_fallback == FALLBACK_NONE
        np.testing.assert_allclose(u_h, u_a, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ch.last_solution.X, ca.last_solution.X, rtol=0, atol=1e-9)


def test_casadi_backend_tracks_too():
    traj = circle(radius=3.0, speed=1.0, duration=8.0)
    model = NominalModel(AF, 0.05)
    ctrl = MpcController(model, traj, MpcSettings(backend="casadi"))
    log = fly(ctrl, Plant(AF, Disturbances.preset("none")), traj)
    assert flight_metrics(log)["rmse"] < 0.02


def test_injected_solver_faults_fall_back_and_recover():
    traj = circle(radius=3.0, speed=1.0, duration=12.0)
    faults = {k: kind for k, kind in zip(range(300, 310), ["status", "nan", "timeout", "model"] * 3)}
    faults.update({k: "status" for k in range(500, 700)})  # 2 s outage: plan runs out -> hover
    ctrl = MpcController(NominalModel(AF, 0.05), traj, fault_injector=faults.get)
    log = fly(ctrl, Plant(AF, Disturbances.preset("none")), traj)
    assert log.status == "ok"
    assert log.failures == len(faults)
    assert set(log.fallback[300:310]) == {FALLBACK_SHIFTED_PLAN}
    assert log.fallback[699] == FALLBACK_HOVER  # the horizon (1 s) ran out during the outage
    np.testing.assert_allclose(log.u[699], hover_input(AF))
    assert ctrl.fallback_reasons == {"solver_status": 203, "nonfinite_solution": 3,
                                     "time_budget": 2, "model_fault": 2}
    # recovered: the error the outage caused is tracked out again
    err = np.linalg.norm(log.x[:, :3] - log.x_ref[:, :3], axis=1)
    assert err[-100:].max() < 0.02


def test_model_dt_must_match_mpc_step():
    with pytest.raises(ConfigError, match="model.dt"):
        MpcController(NominalModel(AF, 0.1), circle(), MpcSettings())


@pytest.mark.parametrize("field,value", [("horizon", 0.0), ("N", 1), ("Q", (1.0,) * 12),
                                         ("R", (0.0,) * 4), ("backend", "fast")])
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        MpcSettings(**{field: value})


def test_reference_table_nodes_are_the_interpolated_lookup():
    """ReferenceTable.at_nodes (a strided view on the grid) equals ``at`` at the same times,
    and both equal the trajectory's own samples at grid times; off the grid, and past the
    table's end, at_nodes falls back to ``at`` (held last sample)."""
    from rampnet.control.reference import ReferenceTable
    from rampnet.quadrotor import hummingbird
    from rampnet.trajectories import lemniscate

    af = hummingbird()
    traj = lemniscate(radius=2.0, speed=1.5)
    table = ReferenceTable(traj, af, 0.001, 6.0)
    for t0, dt, n in [(0.0, 0.05, 21), (1.23, 0.05, 21), (2.0, 0.02, 51), (1.2345, 0.05, 21),
                      (5.5, 0.05, 21), (0.0, 0.0015, 10)]:
        times = t0 + dt * np.arange(n)
        got, ref = table.at_nodes(t0, dt, n), table.at(times)
        np.testing.assert_allclose(got[0], ref[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got[1], ref[1], rtol=0, atol=1e-12)
    times = 1.23 + 0.05 * np.arange(21)
    sample = traj.sample(times, af)
    np.testing.assert_allclose(table.at_nodes(1.23, 0.05, 21)[0], sample.state(), atol=1e-9)
    np.testing.assert_allclose(table.at_nodes(1.23, 0.05, 21)[1], sample.u, atol=1e-9)


def test_reference_table_at_time_is_at_for_one_time():
    """ReferenceTable.at_time (the PID's scalar lookup) equals ``at`` on and off the grid and
    past both ends; its accelerations are the trajectory's at grid times and linear between."""
    from rampnet.control.reference import ReferenceTable
    from rampnet.quadrotor import hummingbird
    from rampnet.trajectories import lemniscate

    af = hummingbird()
    traj = lemniscate(radius=2.0, speed=1.5)
    table = ReferenceTable(traj, af, 0.001, 6.0, accelerations=True)
    for t in (-0.5, 0.0, 0.001, 1.2345, 2.0, 5.9999, 6.0, 7.5):
        x, u, a = table.at_time(t)
        X, U = table.at(np.array([t]))
        np.testing.assert_allclose(x, X[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(u, U[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(table.at_time(1.234)[2], traj.sample(np.array([1.234]), af).a[0],
                               rtol=0, atol=1e-9)
    mid = table.at_time(1.2345)[2]
    ends = traj.sample(np.array([1.234, 1.235]), af).a
    np.testing.assert_allclose(mid, ends.mean(axis=0), rtol=0, atol=1e-9)
    assert ReferenceTable(traj, af, 0.001, 6.0).at_time(1.0)[2] is None


def test_rampnet_controllers_follow_the_controller_protocol():
    """MpcController, PidController and the excitation wrapper of collect all offer what fly
    reads of a controller (rampnet.control.ControllerProtocol); a bare callable does not need to."""
    from rampnet.control import ControllerProtocol
    from rampnet.control.pid import PidController
    from rampnet.collect import ExcitedController

    traj = circle(radius=3.0, speed=1.0)
    mpc = MpcController(NominalModel(AF, 0.05), traj, MpcSettings(backend="casadi"))
    pid = PidController(AF, traj)
    excited = ExcitedController(mpc, 0.1, AF.max_thrust, seed=0)
    for ctrl in (mpc, pid, excited):
        assert isinstance(ctrl, ControllerProtocol), type(ctrl).__name__
        assert isinstance(ctrl.describe(), dict)
    assert not isinstance(lambda t, x: x[:4], ControllerProtocol)
