"""The nominal ODE (paper Eq. 8) and the nominal model, against independent numbers."""
import shutil

import casadi as ca
import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from rampnet.errors import ConfigError, ShapeError
from rampnet.models import NominalModel
from rampnet.quadrotor import Airframe, hover_input, hover_state, hummingbird, nominal_ode
from rampnet.quadrotor.quaternion import quat_rotate

AF = hummingbird()


def random_states(n, rng):
    x = rng.normal(size=(n, 13))
    x[:, 3:7] /= np.linalg.norm(x[:, 3:7], axis=1, keepdims=True)
    u = rng.uniform(0, AF.max_thrust, size=(n, 4))
    return x, u


def test_table_i_constants():
    assert AF.mass == pytest.approx(0.716)
    assert AF.max_thrust == pytest.approx(8.54858e-06 * 838**2)
    assert 5.9 < AF.max_thrust < 6.1


def test_hover_is_equilibrium():
    x = hover_state((1.0, -2.0, 1.0))
    np.testing.assert_allclose(nominal_ode(x, hover_input(AF), AF), 0.0, atol=1e-15)


def test_quaternion_rotation_matches_scipy():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    v = rng.normal(size=(50, 3))
    ours = np.stack(quat_rotate(q.T, v.T), axis=-1)
    ref = Rotation.from_quat(q[:, [1, 2, 3, 0]]).apply(v)  # scipy: [x, y, z, w]
    np.testing.assert_allclose(ours, ref, atol=1e-12)


def test_numpy_casadi_torch_agree():
    rng = np.random.default_rng(2)
    x, u = random_states(20, rng)
    ref = nominal_ode(x, u, AF)
    xs, us = ca.SX.sym("x", 13), ca.SX.sym("u", 4)
    f = ca.Function("f", [xs, us], [nominal_ode(xs, us, AF)])
    for i in range(len(x)):
        np.testing.assert_allclose(np.asarray(f(x[i], u[i])).ravel(), ref[i], rtol=0, atol=1e-10)
    out = nominal_ode(torch.tensor(x), torch.tensor(u), AF).numpy()
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-10)


def test_casadi_jacobian_matches_finite_differences():
    rng = np.random.default_rng(3)
    xs, us = ca.SX.sym("x", 13), ca.SX.sym("u", 4)
    expr = nominal_ode(xs, us, AF)
    jac = ca.Function("J", [xs, us], [ca.jacobian(expr, xs), ca.jacobian(expr, us)])
    x, u = random_states(5, rng)
    h = 1e-6
    for xi, ui in zip(x, u):
        A, B = (np.asarray(m) for m in jac(xi, ui))
        A_fd = np.column_stack([(nominal_ode(xi + h * e, ui, AF) - nominal_ode(xi - h * e, ui, AF))
                                / (2 * h) for e in np.eye(13)])
        B_fd = np.column_stack([(nominal_ode(xi, ui + h * e, AF) - nominal_ode(xi, ui - h * e, AF))
                                / (2 * h) for e in np.eye(4)])
        np.testing.assert_allclose(A, A_fd, atol=1e-6)
        np.testing.assert_allclose(B, B_fd, atol=1e-6)


def test_torch_jacobian_matches_casadi():
    rng = np.random.default_rng(4)
    x, u = random_states(1, rng)
    xs, us = ca.SX.sym("x", 13), ca.SX.sym("u", 4)
    A_ca = np.asarray(ca.Function("J", [xs, us], [ca.jacobian(nominal_ode(xs, us, AF), xs)])(x[0], u[0]))
    A_t = torch.func.jacrev(lambda a: nominal_ode(a, torch.tensor(u[0]), AF))(torch.tensor(x[0]))
    np.testing.assert_allclose(A_t.numpy(), A_ca, atol=1e-12)


def test_model_step_matches_scipy_and_rk4_order():
    rng = np.random.default_rng(5)
    x, u = random_states(1, rng)
    x = x[0]
    u = hover_input(AF) + rng.normal(scale=0.2, size=4)  # flight-like, unequal thrusts
    dt = 0.05
    exact = solve_ivp(lambda t, s: nominal_ode(s, u, AF), (0, dt), x, rtol=1e-12, atol=1e-12,
                      method="DOP853").y[:, -1]
    errors = [np.abs(NominalModel(AF, dt, substeps=s).step(x, u) - exact).max() for s in (1, 2, 4)]
    assert errors[0] < 1e-5
    for coarse, fine in zip(errors, errors[1:]):
        assert 12 < coarse / fine < 20  # fourth order: halving the step cuts the error ~16x


def test_linearize_matches_finite_differences_of_step():
    rng = np.random.default_rng(6)
    x, u = random_states(3, rng)
    model = NominalModel(AF, 0.05)
    lin = model.linearize(x, u)
    np.testing.assert_allclose(lin.F, model.step(x, u), atol=1e-12)
    h = 1e-6
    for i in range(3):
        A_fd = np.column_stack([(model.step(x[i] + h * e, u[i]) - model.step(x[i] - h * e, u[i]))
                                / (2 * h) for e in np.eye(13)])
        B_fd = np.column_stack([(model.step(x[i], u[i] + h * e) - model.step(x[i], u[i] - h * e))
                                / (2 * h) for e in np.eye(4)])
        np.testing.assert_allclose(lin.A[i], A_fd, atol=1e-6)
        np.testing.assert_allclose(lin.B[i], B_fd, atol=1e-6)


def test_bad_input_is_named():
    with pytest.raises(ConfigError, match="mass"):
        Airframe(mass=-1.0)
    with pytest.raises(ConfigError, match="dt"):
        NominalModel(AF, 0.0)
    with pytest.raises(ShapeError, match="x"):
        NominalModel(AF, 0.05).step(np.zeros(12), np.zeros(4))


# ----------------------------------------------------------------------------- StageMap
def test_stage_map_equals_casadi_per_stage_calls_with_and_without_jit(monkeypatch):
    """The buffered map (and its JIT-compiled form) against plain per-stage CasADi calls; a
    JIT that cannot compile falls back to the virtual machine with the same numbers."""
    import casadi as ca

    from rampnet.models import stage_map

    af = hummingbird()
    x, u = ca.SX.sym("x", 13), ca.SX.sym("u", 4)
    f = nominal_ode(x, u, af)
    fn = ca.Function("fj", [x, u], [f, ca.densify(ca.jacobian(f, ca.vertcat(x, u)))])
    rng = np.random.default_rng(0)
    X, U = rng.normal(size=(7, 13)), rng.normal(size=(7, 4))
    want_f = np.stack([np.asarray(fn(X[i], U[i])[0]).ravel() for i in range(7)])
    want_j = np.stack([np.asarray(fn(X[i], U[i])[1]) for i in range(7)])
    for compile_ in (False, True):
        got_f, got_j = stage_map.StageMap(fn, compile=compile_)(X, U)
        assert got_f.shape == (7, 13) and got_j.shape == (7, 13, 17)
        np.testing.assert_allclose(got_f, want_f, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got_j, want_j, rtol=0, atol=1e-12)
    monkeypatch.setattr(stage_map, "_compiled", {})
    monkeypatch.setattr(stage_map, "_jit_failed", {})
    monkeypatch.setenv("CC", "/nonexistent/cc")
    fallback = stage_map.StageMap(fn, compile=True)
    assert fallback.fn is fn and "/nonexistent/cc" in stage_map._jit_failed
    np.testing.assert_allclose(fallback(X, U)[1], want_j, rtol=0, atol=1e-12)
    # the failure is the compiler's, not the process's: a working one compiles after it
    monkeypatch.delenv("CC")
    if shutil.which("gcc"):
        assert stage_map.StageMap(fn, compile=True).fn is not fn
    with pytest.raises(ValueError, match="sparse"):
        stage_map.StageMap(ca.Function("s", [x, u], [ca.jacobian(f, x)]))
