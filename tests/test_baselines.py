"""The paper's baselines (KNODE-MPC, GP-MPC, Ideal MPC, PID) against independent numbers."""
import json

import casadi as ca
import numpy as np
import pytest
import torch

from rampnet.control.pid import PidController, PidGains
from rampnet.errors import ConfigError, ModelFileError
from rampnet.flightspec import FlightSpec, run_flight
from rampnet.flight import fly
from rampnet.learning.dataset import synthetic_dataset
from rampnet.learning.gp_fit import GpConfig, fit_gp, fit_sklearn_gp
from rampnet.learning.knode_train import (
    KnodeNet,
    KnodeTrainConfig,
    hybrid_step,
    train_knode,
)
from rampnet.models.gp import Gp1d, GpModel
from rampnet.models.ideal import IdealModel
from rampnet.models.knode import KnodeModel, zero_weights
from rampnet.control.acados import acados_available
from rampnet.errors import ShapeError
from rampnet.models.nominal import NominalModel, OdeModel
from rampnet.quadrotor.dynamics import NU, NX
from rampnet.quadrotor import hover_input, hummingbird
from rampnet.sim import Disturbances, Plant
from rampnet.trajectories import ReferenceSample

AF = hummingbird()
DT = 0.05
needs_acados = pytest.mark.skipif(not acados_available()[0], reason="acados does not load here")


def random_states(n, rng, speed=2.0):
    x = np.zeros((n, 13))
    x[:, 0:3] = rng.uniform(-3, 3, (n, 3))
    q = rng.normal(size=(n, 4)) * [1, 0.2, 0.2, 0.2]
    q[:, 0] = np.abs(q[:, 0]) + 1.0
    x[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    x[:, 7:10] = rng.uniform(-speed, speed, (n, 3))
    x[:, 10:13] = rng.uniform(-1, 1, (n, 3))
    u = AF.hover_thrust * rng.uniform(0.7, 1.3, (n, 4))
    return x, u


@pytest.fixture(scope="module")
def data():
    return synthetic_dataset(600, DT, AF, seed=3)


# ----------------------------------------------------------------------------- GP
def test_gp_casadi_mean_equals_sklearn_predict():
    rng = np.random.default_rng(0)
    v = np.sort(rng.uniform(-2, 2, 20))
    y = 0.4 * np.sin(1.5 * v) - 0.3 * v + 0.2 + 0.05 * rng.standard_normal(20)
    reg = fit_sklearn_gp(v, y, n_restarts=1, seed=0)
    gp = Gp1d.from_sklearn(reg)
    s = ca.SX.sym("v")
    f = ca.Function("mu", [s], [gp.mean(s)])
    grid = np.linspace(-3, 3, 301)
    want = reg.predict(grid[:, None])
    got = np.array([float(f(g)) for g in grid])
    assert np.max(np.abs(got - want)) < 1e-9
    assert np.max(np.abs(gp.mean(grid) - want)) < 1e-9
    # at the support points too (the white kernel must not enter the mean)
    assert np.max(np.abs(np.array([float(f(g)) for g in v]) - reg.predict(v[:, None]))) < 1e-9


def test_gp_model_mpc_expression_equals_sklearn_and_numpy(data):
    res = fit_gp(GpConfig(n_restarts=0), data)
    model = res.model
    rng = np.random.default_rng(1)
    x, u = random_states(5, rng)
    xs = ca.SX.sym("x", 13)
    us = ca.SX.sym("u", 4)
    ode = ca.Function("f", [xs, us], [model.ode(xs, us)])
    from rampnet.quadrotor.dynamics import nominal_ode
    from rampnet.quadrotor.quaternion import quat_rotate, quat_rotate_inverse

    for i in range(5):
        q = list(x[i, 3:7])
        vb = quat_rotate_inverse(q, list(x[i, 7:10]))
        ab = [float(res.regressors[j].predict(np.array([[vb[j]]]))[0]) for j in range(3)]
        want = nominal_ode(x[i], u[i], AF)
        want[7:10] += np.array(quat_rotate(q, ab))
        got = np.array(ode(x[i], u[i])).ravel()
        assert np.max(np.abs(got - want)) < 1e-9
        assert np.max(np.abs(model.ode(x[i], u[i]) - want)) < 1e-9
    # RK4 step: compiled (casadi_step) == NumPy step == linearize's F
    F = model.casadi_step()
    step = model.step(x, u)
    lin = model.linearize(x, u)
    for i in range(5):
        assert np.max(np.abs(np.array(F(x[i], u[i])).ravel() - step[i])) < 1e-12
    assert np.max(np.abs(lin.F - step)) < 1e-12


def test_gp_learns_the_synthetic_drag(data):
    """The synthetic plant adds -0.3 v + (0.2, 0, 0) m/s^2: the GP must remove most of it."""
    res = fit_gp(GpConfig(n_restarts=0), data)
    assert all(v < 0.5 * n for v, n in zip(res.val_rmse, res.nominal_val_rmse))
    _, val = data.split(0.2, 0)
    nom = NominalModel(AF, DT).step(val.x, val.u)
    gp = res.model.step(val.x, val.u)
    err = lambda p: np.abs(p - val.x_next)[:, 7:10].mean()  # noqa: E731
    assert err(gp) < 0.3 * err(nom)


# ----------------------------------------------------------------------------- KNODE
def test_knode_with_zero_residual_is_the_nominal_model():
    rng = np.random.default_rng(2)
    x, u = random_states(50, rng)
    knode = KnodeModel(AF, DT, zero_weights(32, seed=1))
    nominal = NominalModel(AF, DT)
    assert np.max(np.abs(knode.step(x, u) - nominal.step(x, u))) <= 1e-12
    Fk, Fn = knode.casadi_step(), nominal.casadi_step()
    for i in range(5):
        assert np.max(np.abs(np.array(Fk(x[i], u[i])) - np.array(Fn(x[i], u[i])))) <= 1e-12
    lk, ln = knode.linearize(x[:10], u[:10]), nominal.linearize(x[:10], u[:10])
    assert np.max(np.abs(lk.A - ln.A)) <= 1e-12 and np.max(np.abs(lk.B - ln.B)) <= 1e-12


def test_knode_casadi_step_equals_torch_forward():
    torch.manual_seed(0)
    net = KnodeNet(64)
    with torch.no_grad():
        net.l2.weight.normal_(0, 0.5)
        net.l2.bias.normal_(0, 0.5)
        net.in_mean.normal_(0, 0.3)
        net.in_std.uniform_(0.5, 2.0)
        net.out_scale.uniform_(0.2, 3.0)
    model = KnodeModel(AF, DT, net.weights())
    rng = np.random.default_rng(3)
    x, u = random_states(20, rng)
    with torch.no_grad():
        want = hybrid_step(net, AF, torch.as_tensor(x), torch.as_tensor(u), DT).numpy()
    F = model.casadi_step()
    got = np.stack([np.array(F(x[i], u[i])).ravel() for i in range(20)])
    assert np.max(np.abs(got - want)) < 1e-10
    assert np.max(np.abs(model.step(x, u) - want)) < 1e-10
    assert np.max(np.abs(model.linearize(x, u).F - want)) < 1e-10
    # the residual is not trivially zero here
    assert np.max(np.abs(want - NominalModel(AF, DT).step(x, u))) > 1e-3


def _random_knode(substeps: int = 1) -> KnodeModel:
    torch.manual_seed(4)
    net = KnodeNet(48)
    with torch.no_grad():
        for p in (net.l1.weight, net.l1.bias, net.l2.weight, net.l2.bias):
            p.normal_(0, 0.7)
        net.in_mean.normal_(0, 0.3)
        net.in_std.uniform_(0.5, 2.0)
        net.out_scale.uniform_(0.2, 3.0)
    return KnodeModel(AF, DT, net.weights(), substeps=substeps)


@pytest.mark.parametrize("substeps", [1, 3])
def test_knode_analytic_linearization_equals_the_casadi_jacobian_of_its_rk4(substeps):
    """KnodeModel.linearize (forward sensitivities with the MLP's analytic Jacobian) against
    CasADi's AD of the same RK4 expression (OdeModel.linearize) and central differences."""
    model = _random_knode(substeps)
    x, u = random_states(30, np.random.default_rng(5))
    got, want = model.linearize(x, u), OdeModel.linearize(model, x, u)
    assert np.max(np.abs(want.A - NominalModel(AF, DT).linearize(x, u).A)) > 1e-2  # non-trivial
    for a, b in ((got.F, want.F), (got.A, want.A), (got.B, want.B)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.F, model.step(x, u), rtol=0, atol=1e-12)
    eps, i = 1e-6, 3
    for j in range(NX + NU):
        dx = np.zeros(NX + NU)
        dx[j] = eps
        fd = (model.step(x[i] + dx[:NX], u[i] + dx[NX:]) -
              model.step(x[i] - dx[:NX], u[i] - dx[NX:])) / (2 * eps)
        col = got.A[i, :, j] if j < NX else got.B[i, :, j - NX]
        np.testing.assert_allclose(col, fd, rtol=0, atol=1e-6)
    with pytest.raises(ShapeError):
        model.linearize(x[0], u[0])


@needs_acados
def test_knode_affine_solver_gives_the_controls_of_the_compiled_one():
    """KNODE as per-stage affine models (its default) against the same model compiled into
    acados: the same RTI QP, so the same controls and plans (1e-10) over 40 calls. Both start
    each call from the same warm start (this random residual makes the RTI iteration amplify
    rounding ~2x per call when each controller keeps its own plan)."""
    import copy

    from rampnet.control import FALLBACK_NONE, MpcController
    from rampnet.trajectories import circle

    affine = _random_knode()
    compiled = copy.copy(affine)
    compiled.solver_form = "compiled"
    traj = circle(radius=3.0, speed=1.0)
    ca_, cc = MpcController(affine, traj), MpcController(compiled, traj)
    assert ca_.backend.needs_linearization and not cc.backend.needs_linearization
    rng = np.random.default_rng(1)
    times = 2.0 + 0.01 * np.arange(40)
    for t, x in zip(times, traj.sample(times, AF).state()):
        x = x + np.concatenate([rng.normal(0, 0.05, 3), np.zeros(4), rng.normal(0, 0.1, 6)])
        cc._plan = copy.deepcopy(ca_._plan)
        u_a, u_c = ca_(float(t), x), cc(float(t), x)
        assert ca_.last_fallback == cc.last_fallback == FALLBACK_NONE
        np.testing.assert_allclose(u_a, u_c, rtol=0, atol=1e-10)
        np.testing.assert_allclose(ca_.last_solution.X, cc.last_solution.X, rtol=0, atol=1e-10)
    bad = copy.copy(affine)
    bad.solver_form = "generated"
    with pytest.raises(ConfigError, match="solver_form"):
        MpcController(bad, traj)


def test_knode_training_reduces_the_validation_loss(data):
    res = train_knode(KnodeTrainConfig(hidden=16, max_epochs=15, patience=15, progress=False,
                                       threads=1), data)
    assert res.epochs_run >= 1 and res.best_epoch >= 0
    assert res.history["val"][res.best_epoch] < 0.5 * res.history["val"][0]


# ----------------------------------------------------------------------------- Ideal
def test_ideal_model_equals_plant_deterministic_step():
    dist = Disturbances.preset("paper-deterministic")
    plant = Plant(AF, dist, sim_rate=500.0, seed=0)
    ideal = IdealModel(AF, DT, dist, substeps=25)
    rng = np.random.default_rng(4)
    x, u = random_states(10, rng)
    for i in range(10):
        want = plant.deterministic_step(x[i], u[i], DT)
        assert np.max(np.abs(ideal.step(x[i], u[i]) - want)) < 1e-9


# ----------------------------------------------------------------------------- PID
class Hover:
    name = "hover"
    metric_start = 0.0
    max_speed = 0.0

    def __init__(self, duration=20.0):
        self.duration = duration

    def sample(self, t, airframe):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        k = len(t)
        z = np.zeros((k, 3))
        q = np.tile([1.0, 0.0, 0.0, 0.0], (k, 1))
        return ReferenceSample(t=t, p=np.tile([0.0, 0.0, 1.0], (k, 1)), v=z, a=z, q=q, w=z,
                               u=np.tile(hover_input(airframe), (k, 1)))


def _hover_errors(gains, duration):
    """Position error norms (m) over a hover in 1 m/s of mean wind, with drag, no oracle."""
    paper = Disturbances.preset("paper")
    windy = Disturbances(drag_linear=paper.drag_linear, drag_quadratic=paper.drag_quadratic,
                         wind_mean=(1.0, 0.0, 0.0))
    ref = Hover(duration)
    ctrl = PidController(AF, ref, gains, oracle=None)  # no oracle: the integral must act
    flight = fly(ctrl, Plant(AF, windy, seed=0), ref)
    assert flight.status == "ok"
    return flight.t, np.linalg.norm(flight.x[:, :3] - [0.0, 0.0, 1.0], axis=1)


def test_pid_integral_removes_the_steady_state_wind_error():
    from dataclasses import replace

    gains = PidGains.load()
    t, err = _hover_errors(gains, 80.0)
    assert err[np.searchsorted(t, 20.0)] < 0.01
    assert err[-1] < 1e-3  # -> 0: the integral's time constant is kp/ki ~ 30 s
    # without the integral a proportional offset (drag / kp) remains
    t, err = _hover_errors(replace(gains, ki_xy=0.0, ki_z=0.0), 20.0)
    assert err[-1] > 3e-3 and np.ptp(err[-100:]) < 1e-3


def test_pid_gains_file_and_validation(tmp_path):
    g = PidGains.load()
    assert isinstance(g, PidGains)
    with pytest.raises(ConfigError, match="kp_xy"):
        PidGains(kp_xy=-1.0)
    bad = tmp_path / "g.json"
    bad.write_text(json.dumps({"gains": {"kp_xyz": 1.0}}))
    with pytest.raises(ConfigError, match="kp_xyz"):
        PidGains.load(bad)


def test_pid_mixer_inverts_eq_8c_and_respects_limits():
    from rampnet.trajectories import mixer_matrix

    ctrl = PidController(AF, Hover(), PidGains())
    tau = np.array([0.02, -0.01, 1e-5])
    u = ctrl._mix(7.0, tau)
    assert np.allclose(mixer_matrix(AF) @ u, [7.0, *tau], atol=1e-12)
    u = ctrl._mix(7.0, np.array([0.0, 0.0, 0.5]))  # yaw torque far beyond reach: scaled down
    assert np.all(u >= 0) and np.all(u <= AF.max_thrust)
    assert np.allclose((mixer_matrix(AF) @ u)[:3], [7.0, 0.0, 0.0], atol=1e-9)


# ----------------------------------------------------------------------------- files
@pytest.fixture(scope="module")
def files(tmp_path_factory, data):
    d = tmp_path_factory.mktemp("models")
    knode = train_knode(KnodeTrainConfig(hidden=16, max_epochs=3, patience=3, progress=False,
                                         threads=1), data).model
    gp = fit_gp(GpConfig(n_restarts=0), data).model
    return {"knode": (knode, knode.save(d / "knode.safetensors")),
            "gp": (gp, gp.save(d / "gp.safetensors"))}


@pytest.mark.parametrize("kind", ["knode", "gp"])
def test_model_files_round_trip_and_refuse_mismatch(files, kind, tmp_path):
    cls = {"knode": KnodeModel, "gp": GpModel}[kind]
    model, path = files[kind]
    loaded = cls.load(path, AF, DT)
    rng = np.random.default_rng(5)
    x, u = random_states(8, rng)
    assert np.array_equal(loaded.step(x, u), model.step(x, u))
    with pytest.raises(ModelFileError, match="T = 0.05"):
        cls.load(path, AF, 0.04)
    from dataclasses import replace

    with pytest.raises(ModelFileError, match="airframe"):
        cls.load(path, replace(AF, mass=1.0), DT)
    other = {"knode": GpModel, "gp": KnodeModel}[kind]
    with pytest.raises(ModelFileError, match="format"):
        other.load(path, AF, DT)
    blob = bytearray(path.read_bytes())
    blob[-3] ^= 0x10
    broken = tmp_path / "broken.safetensors"
    broken.write_bytes(bytes(blob))
    with pytest.raises(ModelFileError, match="checksum"):
        cls.load(broken, AF, DT)
    trunc = tmp_path / "trunc.safetensors"
    trunc.write_bytes(bytes(blob[:40]))
    with pytest.raises(ModelFileError):
        cls.load(trunc, AF, DT)


def test_cli_train_gp_writes_a_loadable_file(tmp_path, data):
    from rampnet.cli import main

    dpath = data.save(tmp_path / "D.npz")
    out = tmp_path / "gp.safetensors"
    assert main(["train", "gp", "--data", str(dpath), "--out", str(out), "--preset", "quick"]) == 0
    assert isinstance(GpModel.load(out, AF, DT), GpModel)
    assert main(["train", "gp", "--data", str(tmp_path / "missing.npz"), "--out",
                 str(out)]) == 2


# ----------------------------------------------------------------------------- flights
@pytest.mark.parametrize("controller", ["knode-mpc", "gp-mpc", "pid"])
def test_each_baseline_flies_the_circle(files, controller):
    model_file = {"knode-mpc": files["knode"][1], "gp-mpc": files["gp"][1], "pid": None}
    # backend "auto": acados where it loads; the fixture's models are deterministic (seeded,
    # one thread), so their compiled solvers come from the acados cache after the first run
    spec = FlightSpec(controller=controller, duration=8.0, disturbances="paper", seed=0,
                      model_file=None if model_file[controller] is None
                      else str(model_file[controller]))
    summary = run_flight(spec, plot=False).summary
    assert summary["status"] == "ok", summary["event"]
    assert summary["failures"] == 0
    assert summary["rmse"] < 0.5


def test_tune_pid_writes_a_loadable_gains_file(tmp_path):
    from rampnet.pid_tune import tune_pid

    out = tmp_path / "gains.json"
    res = tune_pid(budget=2, seed=0, flights=((3.0, 1.0),), out=out)
    assert res.score <= res.initial_score and len(res.history) == 2
    assert PidGains.load(out) == res.gains
    with pytest.raises(ConfigError, match="budget"):
        tune_pid(budget=0)


def test_parametric_step_equals_the_baked_in_step_and_shares_one_build(files):
    """Weights as solver parameters: same numbers, and a second model reuses the build."""
    from rampnet.control.acados import acados_available
    from rampnet.control.acados.backend import AcadosRtiBackend
    from rampnet.control.rti import RtiProblem
    from rampnet.control.settings import MpcSettings

    rng = np.random.default_rng(5)
    x, u = random_states(1, rng)
    x, u = x[0], u[0]
    for kind in ("knode", "gp"):
        model = files[kind][0]
        step_p, theta = model.casadi_step_parametric()
        np.testing.assert_allclose(np.asarray(step_p(x, u, theta)).ravel(),
                                   np.asarray(model.casadi_step()(x, u)).ravel(), atol=1e-12)
        np.testing.assert_allclose(np.asarray(step_p(x, u, theta)).ravel(), model.step(x, u),
                                   atol=1e-10)
    if not acados_available()[0]:
        return
    problem = RtiProblem.from_settings(MpcSettings(), AF)
    model = files["knode"][0]
    first = AcadosRtiBackend(problem, model).solver
    weights = {**model.weights, "W2": model.weights["W2"] * 0.5}  # "retrained", same width
    second = AcadosRtiBackend(problem, KnodeModel(AF, DT, weights)).solver
    assert second.rampnet_cache_dir == first.rampnet_cache_dir and second.rampnet_cache_hit
