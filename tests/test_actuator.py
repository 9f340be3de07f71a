"""The rotor lag as a state (issue 30): the exact discretisation, the actuated model's values,
Jacobians and symbolic forms, the MPC's actuator state, the data a lagged vehicle gives and
the lag identified from it."""
from dataclasses import replace

import numpy as np
import pytest

from rampnet.errors import ConfigError
from rampnet.learning.dataset import TransitionDataset
from rampnet.models.actuator import (ActuatedModel, lag_factors, lag_states, mean_thrusts,
                                     timing_term)
from rampnet.models.knode import KnodeModel, zero_weights
from rampnet.models.nominal import NominalModel
from rampnet.quadrotor.dynamics import hover_input, hover_state
from rampnet.quadrotor.params import hummingbird
from rampnet.sim import Disturbances, Plant

AF = hummingbird()
T, TAU = 0.05, 0.03


def test_the_lag_factors_are_the_exact_solution():
    """e and g against the lag integrated by hand: a(t) = c + (a0 - c) exp(-t/tau), its mean
    by a fine trapezoid rule."""
    e, g = lag_factors(TAU, T)
    t = np.linspace(0.0, T, 200001)
    a = 1.0 + (3.0 - 1.0) * np.exp(-t / TAU)
    assert e == pytest.approx(np.exp(-T / TAU), rel=1e-15)
    assert 1.0 + g * 2.0 == pytest.approx(np.trapezoid(a, t) / T, rel=1e-9)
    assert lag_factors(0.0, T) == (0.0, 0.0)
    with pytest.raises(ConfigError, match="motor_time_constant"):
        lag_factors(-0.01, T)


def _plant_flight(tau, n=120, seed=0, base="none", std=0.05):
    """A lagged plant (no noise) flown with random commands held for T: (x (n+1, 13), c)."""
    d = replace(Disturbances.preset(base), motor_time_constant=tau)
    plant = Plant(AF, d, seed=seed)
    plant.reset(hover_state())
    rng = np.random.default_rng(seed)
    c = np.clip(hover_input(AF) + rng.normal(0, std, (n, 4)), 0.0, 5.0)
    xs = [plant.x.copy()] + [plant.step(ci, T).copy() for ci in c]
    return np.array(xs), c


def _rms(e):
    return float(np.sqrt(np.mean(np.square(e))))


def test_the_actuated_nominal_model_predicts_the_lagged_plant():
    """One step of the nominal model behind the lag, from the plant's lag states (the same
    filter over the commands the plant was sent), against the plant's own integration
    (500 Hz, the lag exact per sim step). Measured RMSE: 4.7e-6, 1.0e-4 for the mean thrust
    alone (no timing term), 2.7e-2 for the map of the commands (and 7.8e-8 for the nominal
    model on the plant without lag: RK4's own error is not what is left)."""
    xs, c = _plant_flight(TAU)
    a = lag_states(c, TAU, T)
    model = ActuatedModel(NominalModel(AF, T), TAU, timing=True)
    z = np.hstack([xs[:-1], a])
    err = _rms(model.step(z, c)[:, :13] - xs[1:])
    without = ActuatedModel(NominalModel(AF, T), TAU).step(z, c)[:, :13]
    commands = _rms(NominalModel(AF, T).step(xs[:-1], c) - xs[1:])
    mean_only = _rms(NominalModel(AF, T).step(xs[:-1], mean_thrusts(c, TAU, T)) - xs[1:])
    assert err < 0.1 * mean_only < 0.001 * commands
    assert _rms(without - xs[1:]) == pytest.approx(mean_only, rel=1e-12)
    # the thrusts' own update is the lag's
    np.testing.assert_allclose(model.step(z, c)[:-1, 13:], a[1:], rtol=0, atol=1e-12)


@pytest.mark.parametrize("timing", [False, True], ids=["mean", "timed"])
@pytest.mark.parametrize("make", [lambda: NominalModel(AF, T),
                                  lambda: KnodeModel(AF, T, zero_weights(16, seed=1))],
                         ids=["nominal", "knode"])
def test_the_actuated_jacobians_are_finite_differences(make, timing):
    model = ActuatedModel(make(), TAU, timing=timing)
    rng = np.random.default_rng(2)
    z = np.hstack([hover_state() + np.r_[rng.normal(0, 0.1, 3), 0, 0, 0, 0,
                                         rng.normal(0, 0.3, 6)], hover_input(AF) + 0.2])
    z[3:7] /= np.linalg.norm(z[3:7])
    c = hover_input(AF) + rng.normal(0, 0.3, 4)
    lin = model.linearize(z[None], c[None])
    np.testing.assert_allclose(lin.F[0], model.step(z, c), rtol=0, atol=1e-12)
    h = 1e-6
    for j in range(17):
        dz = np.zeros(17)
        dz[j] = h
        fd = (model.step(z + dz, c) - model.step(z - dz, c)) / (2 * h)
        np.testing.assert_allclose(lin.A[0, :, j], fd, rtol=1e-5, atol=1e-6)
    for j in range(4):
        du = np.zeros(4)
        du[j] = h
        fd = (model.step(z, c + du) - model.step(z, c - du)) / (2 * h)
        np.testing.assert_allclose(lin.B[0, :, j], fd, rtol=1e-5, atol=1e-6)
    sym = model.casadi_step()
    np.testing.assert_allclose(np.asarray(sym(z, c)).ravel(), model.step(z, c), atol=1e-12)


def test_the_form_keeps_the_inner_models_and_adds_four_states():
    form = ActuatedModel(NominalModel(AF, T), TAU).form()
    assert (form.solver, form.nx, form.motor_time_constant) == ("compiled", 17, TAU)
    knode = ActuatedModel(KnodeModel(AF, T, zero_weights(16)), TAU).form()
    assert (knode.solver, knode.nx) == ("affine", 17)
    with pytest.raises(ConfigError):
        ActuatedModel(NominalModel(AF, T), 0.0)


def test_the_hybrid_pinn_correction_lifts_by_the_chain_rule():
    """RAMP-Net's hybrid form behind the lag: base(z, c) + correction(z, c) is the actuated
    step, and the reduced correction Jacobian is finite differences of the correction."""
    import torch

    from rampnet.models.pinn import PinnModel
    from rampnet.models.pinn_net import PinnNet

    torch.manual_seed(0)
    net = PinnNet(T, (16, 16), False, airframe=AF)
    with torch.no_grad():
        net.out_scale.fill_(0.5)
    model = ActuatedModel(PinnModel(net, AF, T, jacobian_dtype="float64"), TAU)
    form = model.form()
    assert form.solver == "hybrid" and form.x_cols[-4:] == (13, 14, 15, 16)
    z = np.hstack([hover_state(), hover_input(AF) + 0.3])
    c = hover_input(AF) - 0.2
    base = np.asarray(form.base(z, c)).ravel()
    np.testing.assert_allclose(base + model.correction_value(z[None], c[None])[0],
                               model.step(z, c), atol=1e-6)
    lin = model.linearize_correction(z[None], c[None])
    h = 1e-5
    for j, col in enumerate(lin.x_cols):
        dz = np.zeros(17)
        dz[col] = h
        fd = (model.correction_value((z + dz)[None], c[None])
              - model.correction_value((z - dz)[None], c[None]))[0] / (2 * h)
        np.testing.assert_allclose(lin.J[0, :, j], fd, rtol=1e-4, atol=1e-6)


def test_tau_zero_is_todays_mpc_bit_for_bit():
    """MpcSettings(motor_time_constant=0) builds no actuator state: the same controls as the
    settings without the field, in this process (bit for bit), and the same settings dict
    (so every sweep key stays)."""
    from rampnet.control.mpc import MpcController
    from rampnet.control.settings import MpcSettings
    from rampnet.trajectories import circle

    a = MpcController(NominalModel(AF, T), circle(radius=2.0, speed=1.0))
    b = MpcController(NominalModel(AF, T), circle(radius=2.0, speed=1.0),
                      MpcSettings(motor_time_constant=0.0))
    assert MpcSettings(motor_time_constant=0.0).to_dict() == MpcSettings().to_dict()
    x = hover_state((2.0, 0.0, 1.0))
    for k in range(5):
        assert np.array_equal(a(0.01 * k, x), b(0.01 * k, x))
    assert b.form.nx == 13


def test_the_mpc_tracks_its_actuator_state_from_its_own_commands():
    """The controller's thrust estimate is the lag run over the commands it sent (exact for
    held commands), checked against lag_states of the flown commands."""
    from rampnet.control.mpc import MpcController
    from rampnet.control.settings import MpcSettings
    from rampnet.trajectories import circle

    ctrl = MpcController(NominalModel(AF, T), circle(radius=2.0, speed=1.0),
                         MpcSettings(motor_time_constant=TAU))
    x = hover_state((2.0, 0.0, 1.0))
    sent, est = [], []
    for k in range(6):
        u = ctrl(0.01 * k, x)
        est.append(ctrl.actuator_state.copy())
        sent.append(u)
    a = lag_states(np.array(sent), TAU, 0.01, a0=est[0])
    np.testing.assert_allclose(np.array(est), a, rtol=0, atol=1e-12)


def test_adaptation_with_an_actuator_state_is_refused():
    from rampnet.control.mpc import MpcController
    from rampnet.control.settings import MpcSettings
    from rampnet.trajectories import circle

    with pytest.raises(ConfigError, match="actuator"):
        MpcController(NominalModel(AF, T), circle(radius=2.0, speed=1.0),
                      MpcSettings(motor_time_constant=TAU, adapt="observer"))


def _dataset(xs, c):
    return TransitionDataset(xs[:-1], c, xs[1:], T, AF)


def test_lagged_transitions_are_what_the_actuated_model_learns():
    """After lagged_transitions, the nominal model of the mean thrust predicts the lagged
    plant's targets (x_next less the timing term) as the actuated model predicts x_next;
    a broken chain restarts the lag and is counted."""
    from rampnet.learning.actuator_data import lagged_transitions

    xs, c = _plant_flight(TAU, n=60)
    data = _dataset(xs, c)
    lagged = lagged_transitions(data, TAU, timing=True)
    nominal = NominalModel(AF, T)
    err = np.abs(nominal.step(lagged.x, lagged.u) - lagged.x_next).max()
    assert err < 1e-4
    np.testing.assert_allclose(lagged.u, mean_thrusts(c, TAU, T), rtol=0, atol=1e-12)
    assert lagged.meta["actuator"] == {"model": "first-order lag", "motor_time_constant": TAU,
                                       "timing": True, "chains": 1}
    plain = lagged_transitions(data, TAU)
    assert np.array_equal(plain.x_next, data.x_next) and np.array_equal(plain.u, lagged.u)
    two = TransitionDataset.concatenate([_dataset(xs[:31], c[:30]), _dataset(xs[30:], c[30:])])
    assert lagged_transitions(two, TAU).meta["actuator"]["chains"] == 2
    assert lagged_transitions(data, 0.0) is data
    a = lag_states(c, TAU, T)
    np.testing.assert_allclose(data.x_next - lagged.x_next, timing_term(xs[:-1], a, c, AF, T,
                                                                        TAU), atol=1e-15)


@pytest.mark.parametrize("tau", [0.01, 0.03, 0.05])
def test_the_lag_is_identified_on_a_noise_free_lagged_plant(tau):
    """Within +-20 % (the done-when's band; measured: within 3 %): with no noise the rates'
    one-step error has a sharp minimum at the true lag, and what is left (drag, wind and
    motor asymmetry of paper-deterministic) hardly moves the rates."""
    from rampnet.learning.actuator_data import identify_motor_time_constant

    xs, c = _plant_flight(tau, n=200, seed=3, base="paper-deterministic")
    found = identify_motor_time_constant(_dataset(xs, c))
    assert found["motor_time_constant"] == pytest.approx(tau, rel=0.2)
    assert found["rate_rmse"] < found["rate_rmse_no_lag"]
    none = identify_motor_time_constant(_dataset(*_plant_flight(0.0, n=200, seed=3)))
    assert none["motor_time_constant"] < 0.002


def test_a_model_trained_behind_a_lag_records_it_and_flies_with_it(tmp_path):
    """train(motor_time_constant=...) writes the lag into the model file; the MPC that flies
    the model takes it (17 states), an MPC told another lag is refused, and a model of the
    commands flies today's MPC."""
    from rampnet.registry import make_controller, motor_time_constant_of, train
    from rampnet.trajectories import circle

    from rampnet.collect import CollectConfig, collect

    lagging = {**AF.to_dict(), "motor_time_constant": TAU}
    data = collect(CollectConfig(radii=(2.0,), speeds=(1.0,), disturbances="paper-deterministic",
                                 airframe=lagging)).save(tmp_path / "D.npz")
    lagged = train("gp", data, tmp_path / "gp-lag.safetensors", preset="quick",
                   motor_time_constant="airframe", progress=False)
    plain = train("gp", data, tmp_path / "gp.safetensors", preset="quick", progress=False)
    assert motor_time_constant_of(lagged.path) == TAU
    assert motor_time_constant_of(plain.path) == 0.0
    traj = circle(radius=2.0, speed=1.0)
    af = type(AF).from_dict(lagging)
    ctrl = make_controller("gp-mpc", af, traj, model_file=lagged.path)
    assert (ctrl.form.nx, ctrl.form.motor_time_constant) == (17, TAU)
    assert make_controller("gp-mpc", af, traj, model_file=plain.path).form.nx == 13
    from rampnet.control.settings import MpcSettings

    with pytest.raises(ConfigError, match="motor_time_constant"):
        make_controller("gp-mpc", af, traj, MpcSettings(motor_time_constant=0.05),
                        model_file=lagged.path)
