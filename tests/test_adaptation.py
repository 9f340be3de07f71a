"""Plants that change during a flight, and the MPC's online adaptation (issue 21)."""
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from recorded import assert_matches_recorded

from rampnet.control.adapt import Adapter
from rampnet.control.adapt.base import Method
from rampnet.control.adapt.window import UPDATED
from rampnet.control.settings import AdaptSettings, MpcSettings
from rampnet.errors import ConfigError
from rampnet.models.ideal import IdealModel
from rampnet.models.knode import KnodeModel, zero_weights
from rampnet.models.nominal import NominalModel
from rampnet.quadrotor.dynamics import hover_input, hover_state, nominal_ode
from rampnet.quadrotor.params import hummingbird
from rampnet.sim import Disturbances, Plant, plant_airframe, plant_ode, plant_ode_theta

AF = hummingbird()
FIXTURE = Path(__file__).parent / "fixtures" / "frozen_mpc.npz"


def _state(rng):
    x = hover_state()
    x[3:7] = rng.normal(size=4)
    x[3:7] /= np.linalg.norm(x[3:7])
    x[7:13] = rng.normal(size=6)
    return x


# ------------------------------------------------------------------ changing plants
@pytest.mark.parametrize("event, field", [
    ({"time": -1.0, "mass_scale": 1.2}, "events[0].time"),
    ({"time": 1.0, "ramp": -1, "mass_scale": 1.2}, "events[0].ramp"),
    ({"time": 1.0, "mas_scale": 1.2}, "events[0].values.mas_scale"),
    ({"time": 1.0, "mass_scale": 0.0}, "events[0].mass_scale"),
    ({"time": 1.0, "motor_efficiency": [1, 1, 1]}, "events[0].motor_efficiency"),
    ({"time": 1.0}, "events[0].values"),
    ({"ramp": 1.0, "mass_scale": 1.2}, "events[0].Change"),
])
def test_a_bad_change_names_its_field(event, field):
    with pytest.raises(ConfigError) as err:
        Disturbances(events=[event])
    assert err.value.field == f"Disturbances.{field}"


def test_changes_must_come_in_time_order():
    with pytest.raises(ConfigError, match=r"events\[1\]\.time"):
        Disturbances(events=[{"time": 5.0, "ramp": 2.0, "mass_scale": 1.2},
                             {"time": 6.0, "mass_scale": 1.3}])


def test_events_round_trip_and_a_plant_without_them_keeps_its_dict():
    d = Disturbances.preset("paper-payload")
    assert Disturbances.from_dict(d.to_dict()) == d
    assert "events" not in Disturbances.preset("paper").to_dict()  # old task keys unchanged
    assert d.at(0.0) == Disturbances.preset("paper")
    assert d.at(8.0).mass_scale == pytest.approx(1.25)


def test_a_ramp_is_linear_between_its_ends():
    d = Disturbances(wind_mean=(1.0, 0.0, 0.0),
                     events=[{"time": 2.0, "ramp": 4.0, "wind_mean": (3.0, -2.0, 0.0)}])
    w = d.theta_at([0.0, 2.0, 3.0, 5.0, 6.0, 9.0])[:, 12:14]
    expect = [[1, 0], [1, 0], [1.5, -0.5], [2.5, -1.5], [3, -2], [3, -2]]
    np.testing.assert_allclose(w, expect, atol=1e-12)


def test_the_parametric_plant_ode_is_plant_ode():
    rng = np.random.default_rng(1)
    d = Disturbances(drag_linear=(0.3, 0.2, 0.5), drag_quadratic=(0.05, 0.0, 0.02),
                     motor_efficiency=(0.8, 1.0, 0.95, 1.1), wind_mean=(2.0, -1.0, 0.5),
                     mass_scale=1.25, inertia_scale=1.4)
    for _ in range(5):
        x, u = _state(rng), hover_input(AF) + rng.normal(0, 0.5, 4)
        np.testing.assert_allclose(plant_ode_theta(x, u, AF, d.theta()),
                                   plant_ode(x, u, AF, d), rtol=1e-12, atol=1e-12)


def test_a_plant_changes_at_the_time_of_its_event():
    """Before the change the plant flies as the unchanged one; after it as a plant built with
    the new values from the start (a second implementation: the scaled airframe)."""
    base = Disturbances.preset("paper-deterministic")
    new = {"mass_scale": 1.25, "inertia_scale": 1.25, "wind_mean": (3.0, 0.0, 0.0),
           "motor_efficiency": (0.83, 1.0, 0.96, 0.97)}
    changing = replace(base, events=({"time": 0.5, **new},))
    x0, u = hover_state(), hover_input(AF) + np.array([0.05, -0.05, 0.1, 0.0])
    a, b = Plant(AF, base), Plant(AF, changing)
    a.reset(x0)
    b.reset(x0)
    for _ in range(50):
        xa, xb = a.step(u, 0.01), b.step(u, 0.01)
    np.testing.assert_allclose(xb, xa, atol=1e-12)
    after = Plant(AF, replace(base, **new))
    after.reset(xb, t0=0.5)
    for _ in range(50):
        xb, xc = b.step(u, 0.01), after.step(u, 0.01)
    for _ in range(50):
        xa = a.step(u, 0.01)
    np.testing.assert_allclose(xb, xc, atol=1e-10)
    assert np.abs(xb - xa).max() > 1e-2  # the change is felt


def test_the_ideal_model_follows_the_change_stage_by_stage():
    d = Disturbances.preset("clean-payload")
    model = IdealModel(AF, 0.05, d)
    before, after = IdealModel(AF, 0.05, d.at(0.0)), IdealModel(AF, 0.05, d.at(9.0))
    rng = np.random.default_rng(2)
    X = np.stack([_state(rng) for _ in range(20)])
    U = hover_input(AF) + rng.normal(0, 0.3, (20, 4))
    model.set_time(7.5)  # stages 0-9 before t = 8 s, 10-19 after
    lin, l0, l1 = model.linearize(X, U), before.linearize(X, U), after.linearize(X, U)
    np.testing.assert_allclose(lin.F[:10], l0.F[:10], atol=1e-12)
    np.testing.assert_allclose(lin.F[10:], l1.F[10:], atol=1e-12)
    np.testing.assert_allclose(lin.B[10:], l1.B[10:], atol=1e-12)
    assert not np.allclose(l0.F[10:], l1.F[10:], atol=1e-4)


# ------------------------------------------------------------------ settings
def test_adaptation_settings_validate_and_refuse_what_does_not_apply():
    with pytest.raises(ConfigError, match="adapt.method"):
        MpcSettings(adapt="observe")
    with pytest.raises(ConfigError, match="adapt.forgetting"):
        AdaptSettings(method="params", forgetting=1.5)
    with pytest.raises(ConfigError, match="adapt.gaet"):
        MpcSettings(adapt={"method": "params", "gaet": 3})
    with pytest.raises(ConfigError, match="last hidden layer"):
        Adapter(AdaptSettings(method="last-layer"), NominalModel(AF, 0.05))
    assert "adapt" not in MpcSettings().to_dict()
    assert MpcSettings(adapt="observer").to_dict()["adapt"]["method"] == "observer"


def test_the_methods_table_is_what_settings_and_the_cli_accept():
    """ADAPTERS (one row per method) is what AdaptSettings validates against and what
    ``rampnet fly --adapt`` offers, with "off"."""
    from rampnet.cli import build_parser
    from rampnet.control.adapt import ADAPTERS
    from rampnet.control.settings import ADAPT_METHODS

    assert ADAPT_METHODS == ("off", *ADAPTERS) and len(ADAPTERS) == 3
    assert all(issubclass(m, Method) for m in ADAPTERS.values())
    for name in ADAPT_METHODS:
        assert AdaptSettings(method=name).on == (name != "off")
    fly = build_parser()._subparsers._group_actions[0].choices["fly"]
    adapt = next(a for a in fly._actions if a.dest == "adapt")
    assert tuple(adapt.choices) == ADAPT_METHODS


class _RidgeMean(Method):
    """A fourth adaptation method, written here as a new one would be (one class, one row of
    ADAPTERS): a constant residual, the mean of the accepted measurements shrunk to 0 by a
    N(0, p0^2) prior, ``sum(y) / (n + r^2 / p0^2)`` (r = measurement_std, p0 =
    max_acceleration): the posterior mean that the observer's Kalman filter with no process
    noise computes recursively. Linear only (``angular=False``)."""

    names = ("a_x", "a_y", "a_z")

    def reset(self):
        self.sum, self.n = np.zeros(3), 0

    def update(self, point, x):
        y = self.residual(x, self.model.step(*point))
        code = self.rejected(y)
        if code is not None:
            return code
        self.sum += y
        self.n += 1
        return UPDATED

    def _mean(self):
        s = self.settings
        return self.sum / (self.n + (s.measurement_std / s.max_acceleration) ** 2)

    def acceleration(self, X, U, h=None):
        a = np.zeros((X.shape[0], 6))
        a[:, :3] = self._mean()
        return a

    def estimate(self, a0):
        return self._mean()


def test_a_new_method_is_one_class_and_one_row_of_the_table(monkeypatch):
    """The fourth method above (a subclass of Method, Python only) flies in an MPC from one
    row of ADAPTERS, named in the settings like the others; its flight equals the
    observer's with no process noise (its second implementation: a Kalman filter, compiled)
    to 1e-9, with the same counts, and differs from the frozen one."""
    from rampnet.control import MpcController
    from rampnet.control.adapt import ADAPTERS
    from rampnet.flight import fly
    from rampnet.trajectories import circle

    monkeypatch.setitem(ADAPTERS, "ridge-mean", _RidgeMean)
    traj = circle(radius=3.0, speed=2.5)
    runs = {}
    for name, adapt in (("new", {"method": "ridge-mean", "angular": False}),
                        ("observer", {"method": "observer", "angular": False,
                                      "process_std": 0.0}),
                        ("off", "off")):
        ctrl = MpcController(NominalModel(AF, 0.05), traj, MpcSettings(adapt=adapt))
        log = fly(ctrl, Plant(AF, Disturbances.preset("clean-wind-step")), traj, duration=2.0)
        runs[name] = (log, ctrl.describe().get("adaptation"))
    (new, d_new), (obs, d_obs), (off, _) = runs["new"], runs["observer"], runs["off"]
    assert d_new["method"] == "ridge-mean" and d_new["names"] == ["a_x", "a_y", "a_z"]
    assert d_new["counts"] == d_obs["counts"] and d_new["counts"]["updates"] > 150
    np.testing.assert_allclose(new.series["adapt"], obs.series["adapt"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(new.x, obs.x, atol=1e-9)
    assert np.abs(new.series["adapt"][-1]).max() > 0.05       # it estimated something
    assert np.abs(new.x - off.x).max() > 1e-4                 # and the flight felt it


# ------------------------------------------------------------------ estimators, open loop
def _feed(adapter, true_step, seconds=6.0, seed=0, noise=0.0, v_std=1.5):
    """Drive ``adapter`` with measured transitions of ``true_step(x, u, h)``: one model step
    (5 control periods of 0.01 s) from a random state (tilt up to ~0.3 rad, velocity ~1.5
    m/s, rates ~0.3 rad/s) under random thrusts; ``noise`` (m/s, rad/s) on the measured
    v, w. No controller: the excitation is chosen. Returns the last measured state."""
    rng = np.random.default_rng(seed)
    t = 0.0
    for _ in range(int(round(seconds / 0.05))):
        x = hover_state()
        x[3:7] = np.concatenate([[1.0], rng.normal(0, 0.12, 3)])
        x[3:7] /= np.linalg.norm(x[3:7])
        x[7:10] = rng.normal(0, v_std, 3)
        x[10:13] = rng.normal(0, 0.3, 3)
        for _ in range(5):
            u = hover_input(AF) * (1.0 + rng.normal(0, 0.15, 4))
            adapter.record(t, x, u)
            x = true_step(x, u, 0.01)
            t += 0.01
        x = x.copy()
        x[7:13] += noise * rng.normal(size=6)
        adapter.observe(t, x)
    return x


def _rk4(ode, x, u, h, n=5):
    from rampnet.integrators import rk4_step

    for _ in range(n):
        x = rk4_step(ode, x, u, h / n)
    return x


def test_the_observer_sees_a_wind_step_as_k1_wind_over_m():
    """Nominal model, a plant with linear drag only: after the wind steps from 0 to 3 m/s
    the observed residual acceleration changes by k1 * wind / m on that axis (drag is linear
    in the air-relative velocity), 0.9 m/s^2 here; the estimate follows to 5 % (the
    residual varies with the random velocities, 0.3 m/s std: k1 * 0.3 / m = 0.1 m/s^2 per
    window, averaged over the filter's ~25 windows; 120 windows after the step)."""
    k1 = (0.216, 0.216, 0.42)
    calm, windy = Disturbances(drag_linear=k1), Disturbances(drag_linear=k1,
                                                             wind_mean=(3.0, 0.0, 0.0))
    ad = Adapter(AdaptSettings(method="observer", process_std=0.02), NominalModel(AF, 0.05))

    def diff(dist):  # the residual at hover attitude and zero velocity
        x = hover_state()
        return (plant_ode(x, hover_input(AF), AF, dist) - nominal_ode(x, hover_input(AF), AF))

    est = []
    for dist in (calm, windy):
        _feed(ad, lambda x, u, h, d=dist: _rk4(lambda xx, uu: plant_ode(xx, uu, AF, d),
                                                 x, u, h), seconds=6.0, v_std=0.3)
        est.append(ad.estimate()[:3].copy())
    step = est[1] - est[0]
    expect = (diff(windy) - diff(calm))[7:10]
    assert expect[0] == pytest.approx(k1[0] * 3.0 / AF.mass)
    np.testing.assert_allclose(step, expect, atol=0.05 * abs(expect[0]))
    assert ad.counts["updates"] == 240 and ad.counts["resets"] == 0


def test_rls_finds_the_plants_drag_wind_force_and_thrust_scale():
    """A plant with linear drag, a mean wind and weaker motors, the nominal model: the RLS
    parameters converge to the plant's (drag k1 on x and y to 5 %, the wind's force
    k1 * wind to 5 %, the thrust scale error to 0.01)."""
    k1 = (0.25, 0.2, 0.3)
    wind = (2.0, -1.0, 0.0)
    eff = 0.9
    dist = Disturbances(drag_linear=k1, wind_mean=wind, motor_efficiency=(eff,) * 4)
    ad = Adapter(AdaptSettings(method="params", forgetting=0.999, angular=False),
                 NominalModel(AF, 0.05))
    _feed(ad, lambda x, u, h: _rk4(lambda xx, uu: plant_ode(xx, uu, AF, dist), x, u, h),
          seconds=20.0)
    s, kx, ky, _, fx, fy = ad.estimate()
    assert s == pytest.approx(eff - 1.0, abs=0.01)
    assert kx == pytest.approx(k1[0], rel=0.05) and ky == pytest.approx(k1[1], rel=0.05)
    # f = R diag(k) R^T w: the attitude wanders by ~0.3 rad: compare at a few percent
    assert fx == pytest.approx(k1[0] * wind[0], rel=0.08)
    assert fy == pytest.approx(k1[1] * wind[1], rel=0.08)


@pytest.mark.parametrize("path", ["compiled", "numpy", "numpy-fortran"])
def test_the_shared_rls_is_the_textbook_update(path):
    """SharedRls (one C call, or NumPy's in-place BLAS rank-1 update of P) against the
    update written out (Neural-Fly's law with forgetting, the diagonal bound, the
    projection), 1e-12 relative over 200 updates, with the bound and the projection both
    taken; also on a P that is not C-contiguous (NumPy's in-place path cannot be taken
    there). A non-finite measurement reports a non-finite step."""
    from rampnet.control.adapt import last_layer
    from rampnet.control.adapt.last_layer import SharedRls

    rng = np.random.default_rng(7)
    n, lam, r2, prior2, bound = 33, 0.98, 0.25, 4.0, 3.0
    rls = SharedRls(n, 3, 2.0, 0.5, lam, bound, compiled=path == "compiled")
    if path == "compiled":
        assert last_layer.rls_step() is not None
    if path == "numpy-fortran":
        rls.P = np.asfortranarray(rls.P)
    Theta, P = np.zeros((n, 3)), np.eye(n) * prior2
    bounded = projected = 0
    for _ in range(200):
        phi = np.append(np.tanh(rng.normal(size=n - 1)), 1.0)
        y = rng.normal(size=3)
        assert rls.update(phi, y)
        Pphi = P @ phi
        K = Pphi / (lam * r2 + phi @ Pphi)
        Theta = Theta + np.outer(K, y - phi @ Theta)
        projected += np.linalg.norm(Theta) > bound
        Theta *= min(1.0, bound / np.linalg.norm(Theta))
        P = (P - np.outer(K, Pphi)) / lam
        s = np.sqrt(np.maximum(np.diag(P) / prior2, 1.0))
        bounded += s.max() > 1.0
        P = P / np.outer(s, s)
    np.testing.assert_allclose(rls.P, P, rtol=1e-12, atol=1e-12 * prior2)
    np.testing.assert_allclose(rls.Theta, Theta, rtol=1e-10, atol=1e-12)
    assert np.diag(P).max() <= prior2 * (1 + 1e-12)
    assert bounded > 5 and projected > 5  # both branches were taken
    assert not rls.update(np.full(n, np.nan), np.zeros(3))


def test_last_layer_learns_a_constant_residual_on_a_knode():
    """A KNODE whose residual net is zero (the nominal model), a plant with a constant world
    force: the last layer's correction converges to that force over m (its bias feature
    carries it), 0.02 m/s^2."""
    force = np.array([0.5, -0.3, 0.2])
    model = KnodeModel(AF, 0.05, zero_weights(16, seed=1))

    def ode(x, u):
        d = nominal_ode(x, u, AF)
        d[7:10] += force / AF.mass
        return d

    ad = Adapter(AdaptSettings(method="last-layer", forgetting=0.995), model)
    x = _feed(ad, lambda x, u, h: _rk4(ode, x, u, h), seconds=10.0)
    a = ad.acceleration(x[None], hover_input(AF)[None])[0]
    np.testing.assert_allclose(a[:3], force / AF.mass, atol=0.02)


def test_estimates_stay_bounded_under_noise_and_garbage_is_rejected_and_counted():
    dist = Disturbances.preset("paper-deterministic")
    for method in ("observer", "params"):
        ad = Adapter(AdaptSettings(method=method), NominalModel(AF, 0.05))
        _feed(ad, lambda x, u, h: _rk4(lambda xx, uu: plant_ode(xx, uu, AF, dist), x, u, h),
              seconds=3.0, noise=0.02)
        assert np.isfinite(ad.estimate()).all()
        corr = ad.correction(np.tile(hover_state(), (20, 1)), np.tile(hover_input(AF), (20, 1)))
        assert np.abs(corr[:, 7:10]).max() <= 0.05 * ad.settings.max_acceleration + 1e-12
        n = ad.counts["updates"]
        x = hover_state()
        ad.record(99.95, x, hover_input(AF))
        bad = x.copy()
        bad[7] = np.nan
        ad.observe(100.0, bad)                   # a NaN measurement
        assert ad.counts["rejected_nonfinite"] == 1
        ad.record(100.45, x, hover_input(AF))
        far = x.copy()
        far[8] = 1e3                             # a garbage velocity: a 2e4 m/s^2 residual
        ad.observe(100.5, far)
        assert ad.counts["rejected_gate"] == 1
        assert ad.counts["updates"] == n and np.isfinite(ad.estimate()).all()


class _Stay(NominalModel):
    """A model that predicts no motion (finite whatever the command)."""

    def casadi_step(self):
        return None

    def step(self, x, u):
        return np.array(x, dtype=float)


def test_a_diverged_estimator_is_reset_and_counted():
    """A garbage command (1e300 N) overflows the RLS update (inf / NaN): the estimator is
    reset, counted; so is one whose covariance has become NaN, on its next update."""
    ad = Adapter(AdaptSettings(method="params"), _Stay(AF, 0.05))
    x = hover_state()
    x1 = x.copy()
    x1[7] = 0.1
    ad.record(0.0, x, np.full(4, 1e300))
    with np.errstate(all="ignore"):
        ad.observe(0.05, x1)
    assert ad.counts["resets"] == 1 and np.all(ad.estimate() == 0.0)
    ad.method.P[:] = np.nan                      # a diverged covariance
    ad.record(0.05, x, hover_input(AF))
    ad.observe(0.10, x1)
    assert ad.counts["resets"] == 2
    assert np.all(ad.estimate() == 0.0) and np.isfinite(ad.method.P).all()


class _NumpyRls:
    """A second implementation of the params RLS (NumPy, with its regressor from rotation
    matrices) to check the compiled one against."""

    def __init__(self, prior, r, lam, lo, hi):
        self.prior2, self.r2, self.lam = np.asarray(prior) ** 2, r * r, lam
        self.lo, self.hi = np.asarray(lo), np.asarray(hi)
        self.theta, self.P = np.zeros(len(prior)), np.diag(self.prior2)

    @staticmethod
    def regressor(x, u, m):
        from scipy.spatial.transform import Rotation

        q = x[3:7] / np.linalg.norm(x[3:7])
        R = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()   # xyzw at the boundary
        vb = R.T @ x[7:10]
        Phi = np.zeros((3, 6))
        Phi[:, 0] = R[:, 2] * u.sum() / m
        Phi[:, 1:4] = -R * vb / m
        Phi[0, 4] = Phi[1, 5] = 1.0 / m
        return Phi

    def update(self, x, u, y, m):
        Phi = self.regressor(x, u, m)
        PPt = self.P @ Phi.T
        K = np.linalg.solve(Phi @ PPt + self.lam * self.r2 * np.eye(3), PPt.T).T
        self.theta = np.clip(self.theta + K @ (y - Phi @ self.theta), self.lo, self.hi)
        P = (self.P - K @ PPt.T) / self.lam
        P = 0.5 * (P + P.T)
        sc = np.sqrt(np.maximum(np.diag(P) / self.prior2, 1.0))
        self.P = P / np.outer(sc, sc)


def _params_core(prior, r, lam, lo, hi):
    """The params method with no model step (the prediction is 0: the measured v is y dt)."""
    from rampnet.control.adapt.base import Prediction
    from rampnet.control.adapt.params import Params

    settings = AdaptSettings(method="params", measurement_std=r, forgetting=lam, angular=False)
    return Params(settings, NominalModel(AF, 0.05), Prediction(), box=(prior, lo, hi))


def test_the_compiled_params_update_is_the_numpy_rls():
    """The compiled params update and regressor (with no model step: the prediction is 0)
    against the NumPy RLS, 1e-12."""
    rng = np.random.default_rng(4)
    prior, lo, hi = np.array([0.3, 0.5, 0.5, 0.2, 3.0, 3.0]), -np.ones(6), 2 * np.ones(6)
    core, ref = _params_core(prior, 0.5, 0.98, lo, hi), _NumpyRls(prior, 0.5, 0.98, lo, hi)
    s = core.s
    np.testing.assert_array_equal(s[6:42].reshape(6, 6, order="F"), ref.P)
    X = np.stack([_state(rng) for _ in range(7)])
    U = hover_input(AF) + rng.normal(0, 0.5, (7, 4))
    for x, u in zip(X, U):
        y = rng.normal(0, 1.0, 3)
        measured = np.zeros(13)
        measured[7:10] = 0.05 * y  # predicted 0 (no model step): y = measured / dt
        assert core.update((x, u), measured) == 1
        ref.update(x, u, y, AF.mass)
        np.testing.assert_allclose(s[:6], ref.theta, atol=1e-12)
        np.testing.assert_allclose(s[6:42].reshape(6, 6, order="F"), ref.P, atol=1e-12)
    np.testing.assert_allclose(core.acceleration(X, U)[:, :3],
                               [ref.regressor(x, u, AF.mass) @ s[:6] for x, u in zip(X, U)],
                               atol=1e-12)


def test_the_compiled_observer_is_the_numpy_kalman_filter():
    """The compiled observer (its update from a model step, its offsets) against the NumPy
    random-walk KF on the residuals of the same model step."""
    from rampnet.control.adapt.base import Prediction
    from rampnet.control.adapt.kalman import RandomWalkKf
    from rampnet.control.adapt.observer import Observer

    model = NominalModel(AF, 0.05)
    st = AdaptSettings(method="observer")
    core = Observer(st, model, Prediction(model.casadi_step()))
    lin = RandomWalkKf(3, st.process_std, st.measurement_std, st.max_acceleration)
    ang = RandomWalkKf(3, st.angular_process_std, st.angular_measurement_std, st.max_angular)
    s, rng = core.s, np.random.default_rng(5)
    for _ in range(6):
        xo, u = _state(rng), hover_input(AF) + rng.normal(0, 0.3, 4)
        x = model.step(xo, u) + np.concatenate([np.zeros(7), rng.normal(0, 0.05, 6)])
        assert core.update((xo, u), x) == 1
        y = (x - model.step(xo, u))[7:13] / 0.05
        lin.update(y[:3])
        ang.update(y[3:])
        np.testing.assert_allclose(s, np.concatenate([lin.x, lin.P, ang.x, ang.P]),
                                   rtol=1e-12, atol=1e-12)
    D, clipped, a0 = core.offsets(np.zeros((4, 13)), np.zeros((4, 4)))
    assert not clipped and D.shape == (4, 13)
    np.testing.assert_allclose(D[:, 7:10], np.tile(0.05 * lin.x, (4, 1)), atol=1e-15)
    np.testing.assert_allclose(D[:, 0:3], np.tile(0.5 * 0.05 ** 2 * lin.x, (4, 1)), atol=1e-15)
    np.testing.assert_allclose(D[:, 10:13], np.tile(0.05 * ang.x, (4, 1)), atol=1e-15)
    np.testing.assert_allclose(a0, np.concatenate([lin.x, ang.x]), atol=1e-15)
    assert np.all(D[:, 3:7] == 0.0)


def test_the_compiled_update_rejects_resets_and_clips_by_code():
    """Codes of the compiled update: a non-finite or gated residual keeps the state, a
    non-finite update resets it to the prior; a correction past its bound is clipped."""
    from rampnet.control.adapt.base import Prediction
    from rampnet.control.adapt.observer import Observer
    from rampnet.control.adapt.window import REJECTED_GATE, REJECTED_NONFINITE, RESET

    st = AdaptSettings(method="observer", angular=False)
    core = Observer(st, NominalModel(AF, 0.05), Prediction())
    s = core.s
    x = hover_state()
    s[0:3] = [1.0, 2.0, 3.0]
    kept = s.copy()
    bad = x.copy()
    bad[7] = np.nan
    assert core.update((x, hover_input(AF)), bad) == REJECTED_NONFINITE
    far = x.copy()
    far[8] = 1e3                                 # 2e4 m/s^2 past the 50 gate
    assert core.update((x, hover_input(AF)), far) == REJECTED_GATE
    np.testing.assert_array_equal(s, kept)
    s[3] = np.inf                                # a diverged covariance
    assert core.update((x, hover_input(AF)), x) == RESET
    np.testing.assert_array_equal(s, core.s0)
    s[0] = 2.0 * st.max_acceleration
    D, clipped, a0 = core.offsets(np.zeros((3, 13)), np.zeros((3, 4)))
    assert clipped and a0[0] == st.max_acceleration
    assert D[0, 7] == pytest.approx(0.05 * st.max_acceleration)
    assert core.acceleration(np.zeros((3, 13)), np.zeros((3, 4)))[0, 0] == s[0]


def test_the_params_regressor_is_the_plants_physics_at_level_attitude():
    """At identity attitude the plant's residual over the nominal ODE (linear drag k1, wind
    w, efficiency e) is exactly Phi [e - 1, k1, k1_x w_x, k1_y w_y]."""
    k1, w, e = (0.25, 0.2, 0.3), (2.0, -1.0, 0.0), 0.9
    dist = Disturbances(drag_linear=k1, wind_mean=w, motor_efficiency=(e,) * 4)
    x = hover_state()
    x[7:10] = [1.5, -0.5, 0.3]
    u = hover_input(AF) * 1.1
    truth = (plant_ode(x, u, AF, dist) - nominal_ode(x, u, AF))[7:10]
    core = _params_core(np.ones(6), 0.5, 0.99, -np.ones(6), np.ones(6))
    core.s[:6] = [e - 1.0, *k1, k1[0] * w[0], k1[1] * w[1]]
    np.testing.assert_allclose(core.acceleration(x[None], u[None])[0, :3], truth,
                               atol=1e-12)


# ------------------------------------------------------------------ closed loop
def test_adaptation_off_flies_todays_controller_to_the_last_rounding():
    """The spec and the commands of the frozen MPC at commit 20152e6 (fixtures/README.md),
    recorded on an Intel CPU: on another (an AMD EPYC) 1903 of the 2400 commands differ, by at
    most 4 ulp of max|u| (1.8e-15 N), so the rule is a tolerance (tests/recorded.py); two
    flights in one process are compared bit for bit in tests/test_mpc.py."""
    from rampnet.control.acados import acados_available
    from rampnet.flightspec import FlightSpec, run_flight

    if not acados_available()[0]:
        pytest.skip("acados unavailable")
    spec = FlightSpec(controller="nominal-mpc", trajectory="circle", speed=2.5, duration=6.0,
                      disturbances="paper", backend="acados", seed=3,
                      mpc={"adapt": "off"})
    assert spec.key() == "78fcaac256ee"
    log = run_flight(spec, plot=False).log
    with np.load(FIXTURE) as data:
        assert_matches_recorded(
            log.u, data["u"], ulps=4096,
            why="600 closed-loop steps, each an SQP-RTI iteration whose QP (condition ~1e3) "
                "turns a one-ulp difference of libm/BLAS between CPUs into ~1e3 ulp; the "
                "tracking loop contracts, so it does not accumulate (4 ulp measured on an AMD "
                "EPYC); 4096 ulp of max|u| = 2.3 N is 2e-12 N, where any change of the "
                "controller moves u by > 1e-6 N")
    assert log.series == {}


@pytest.fixture(scope="module")
def wind_flights():
    """Nominal MPC on the noise-free plant whose wind steps to 3 m/s at 8 s, frozen and with
    each adaptation."""
    from rampnet.flightspec import FlightSpec, run_flight

    out = {}
    for method in ("off", "observer", "params"):
        spec = FlightSpec(controller="nominal-mpc", trajectory="circle", speed=2.5,
                          duration=13.0, disturbances="clean-wind-step",
                          mpc={"adapt": method})
        out[method] = run_flight(spec, plot=False)
    return out


def _rmse(log, lo, hi):
    e = np.linalg.norm(log.x[:, :3] - log.x_ref[:, :3], axis=1)
    sel = (log.t >= lo) & (log.t < hi)
    return float(np.sqrt(np.mean(e[sel] ** 2)))


def test_adaptive_nominal_mpc_tracks_better_after_the_wind_step(wind_flights):
    frozen = _rmse(wind_flights["off"].log, 10.0, 13.0)
    for method in ("observer", "params"):
        r = wind_flights[method]
        assert r.summary["status"] == "ok"
        assert _rmse(r.log, 10.0, 13.0) < 0.5 * frozen
        assert r.summary["adapt_resets"] == 0 and r.summary["adapt_updates"] > 1000


def test_the_observed_residual_follows_the_true_one_in_closed_loop(wind_flights):
    """The observer's world residual against the truth at the flown states (plant_ode of the
    values in force minus nominal_ode), averaged over the last 3 s: within 0.1 m/s^2 (the
    measurement lags the truth by half a model step plus the filter's memory, on a
    residual that turns with the circle)."""
    log = wind_flights["observer"].log
    dist = Disturbances.preset("clean-wind-step")
    est = log.series["adapt"][:, :3]
    truth = np.array([(plant_ode(x, u, AF, dist.at(t)) - nominal_ode(x, u, AF))[7:10]
                      for t, x, u in zip(log.t, log.x, log.u)])
    late = log.t >= 10.0
    assert np.abs(est[late] - truth[late]).mean() < 0.1
    assert np.abs(truth[late]).mean() > 0.5   # the test can fail: the residual is large
    assert plant_airframe(AF, dist.at(9.0)).mass == AF.mass


def test_last_layer_on_the_pinn_takes_the_features_from_the_mpcs_linearisation(monkeypatch):
    """RAMP-Net (hybrid) with last-layer: the MPC hands the adapter the last features at
    the stages from its batched linearisation of the network, and the adapter takes the
    correction's value and the features at its measurement point from one forward pass
    (``correction_and_features``). A flight so flown equals, to 1e-9, the one where the
    adapter computes the stages' features with the model's own ``last_features`` (a second
    path), and no feature pass of its own runs at the stages or at the point."""
    from rampnet.control import MpcController
    from rampnet.flight import fly
    from rampnet.trajectories import circle

    model = _small_pinn()
    traj = circle(radius=3.0, speed=2.5)
    calls = Counter()
    feats = model.last_features

    def counted(x, u):
        calls[x.shape[0]] += 1
        return feats(x, u)

    monkeypatch.setattr(model, "last_features", counted)
    logs = {}
    for joined in (True, False):
        ctrl = MpcController(model, traj, MpcSettings(adapt="last-layer"))
        if not joined:  # the stages' features from the model
            monkeypatch.setattr(model, "linearize_correction",
                                _without_features(model.linearize_correction))
        calls.clear()
        logs[joined] = (fly(ctrl, Plant(AF, Disturbances.preset("paper-payload")), traj,
                            duration=3.0), dict(ctrl.adapter.counts), dict(calls))
    (a, ca_, na), (b, cb, nb) = logs[True], logs[False]
    np.testing.assert_allclose(a.x, b.x, atol=1e-9)
    np.testing.assert_allclose(a.series["adapt"], b.series["adapt"], atol=1e-9)
    assert ca_ == cb and ca_["updates"] > 250
    assert na.get(20, 0) <= 1 and na.get(1, 0) == 0 and nb[20] > 250


def test_the_pinns_correction_and_features_are_its_two_numpy_passes():
    """PinnModel.correction_and_features (one compiled forward pass) against
    correction_value and last_features computed separately in NumPy, 1e-12."""
    from rampnet.models.pinn import PinnModel

    model = _small_pinn()
    numpy_model = PinnModel(model.net, model.airframe, model.dt, network_pass="numpy")
    rng = np.random.default_rng(3)
    for n in (1, 5):
        x = np.tile(hover_state(), (n, 1)) + rng.normal(0, 0.3, (n, 13))
        u = np.tile(hover_input(AF), (n, 1)) + rng.normal(0, 0.3, (n, 4))
        c, h = model.correction_and_features(x, u)
        np.testing.assert_allclose(c, numpy_model.correction_value(x, u), atol=1e-12)
        np.testing.assert_allclose(h, numpy_model.last_features(x, u), atol=1e-12)


def _without_features(linearize):
    def lin(x, u):
        out = linearize(x, u)
        out.features = None
        return out
    return lin


def _drive(ad, rng, steps=160, N=6):
    """A control loop's calls on ``ad``: observe_correction, record, at 100 Hz, with a NaN
    state, a gated one, time going back once; returns the offsets and estimates."""
    out, t, x = [], 0.0, hover_state()
    X, U = np.tile(hover_state(), (N, 1)), np.tile(hover_input(AF), (N, 1))
    for k in range(steps):
        x = x.copy()
        x[7:13] += rng.normal(0, 0.3, 6)
        meas = x.copy()
        if k == 40:
            meas[8] = np.nan
        if k == 60:
            meas[7] = 1e3
        if k == 90:
            t -= 0.5                              # the clock went back: a new window
        X[:, 7:10] = rng.normal(0, 1.0, (N, 3))
        D = ad.observe_correction(t, meas, X, U)
        u = hover_input(AF) * (1 + rng.normal(0, 0.1, 4))
        if k == 70:
            u[2] = np.inf                         # not recorded
        ad.record(t, meas, u)
        out.append((D.copy(), ad.estimate().copy()))
        t += 0.01
    return out


def _small_pinn(seed=3):
    import torch

    from rampnet.learning.pinn_train import TrainConfig
    from rampnet.models.pinn import PinnModel
    from rampnet.models.pinn_net import PinnNet

    torch.manual_seed(seed)
    cfg = TrainConfig()
    net = PinnNet(0.05, cfg.hidden, cfg.position_input, ansatz=cfg.ansatz, airframe=AF)
    with torch.no_grad():  # a small network output: the flight stays near the circle
        net.linears[-1].weight.mul_(0.01)
    return PinnModel(net, AF, 0.05)


@pytest.mark.parametrize("method", ["observer", "params"])
@pytest.mark.parametrize("kind", ["nominal", "pinn"])
def test_the_compiled_step_is_the_python_path(method, kind, monkeypatch):
    """The adapter's C step (window, checks, update, offsets, record; on the hybrid PINN
    with the network's value at the window's start from its compiled forward pass, called
    inside the same C call) against its Python
    path on the same calls: offsets and estimates to 1e-12, the same counts; with a window
    of 8 rows, so that the rows are moved to the front (both paths share that code's
    arrays)."""
    from rampnet.control.adapt import base, window

    monkeypatch.setattr(base, "Ring", lambda: window.Ring(8))
    settings = AdaptSettings(method=method, max_acceleration=0.5)   # clipping happens too
    model = NominalModel(AF, 0.05) if kind == "nominal" else _small_pinn()
    c = _compiled_against_python(settings, model, kind == "pinn", monkeypatch)
    assert c["rejected_nonfinite"] >= 1 and c["rejected_gate"] >= 1 and c["clipped"] > 0
    assert c["updates"] > 100


def _compiled_against_python(settings, model, entry: bool, monkeypatch):
    """Drive an adapter on its C step, then one whose method has no C step (its Python
    path): offsets and estimates equal to 1e-12, the same counts (returned). ``entry``: the
    C step calls the model's compiled forward pass."""
    from rampnet.control.adapt import ADAPTERS

    native = Adapter(settings, model)
    a = _drive(native, np.random.default_rng(8))
    assert native._native and all(v is not None for v in native._native.values())
    # on the PINN one C call, with the network's compiled forward pass inside it
    assert all((v._entry_limit is not None) == entry for v in native._native.values())
    monkeypatch.setattr(ADAPTERS[settings.method], "native_step", lambda *args: None)
    python = Adapter(settings, model)
    b = _drive(python, np.random.default_rng(8))
    assert python._native == {6: None}
    for (Da, ea), (Db, eb) in zip(a, b):
        np.testing.assert_allclose(Da, Db, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(ea, eb, rtol=1e-12, atol=1e-15)
    assert native.counts == python.counts
    return native.counts


class _NumericOnly(KnodeModel):
    """A network model without a symbolic step (its prediction is NumPy's alone)."""

    def casadi_step(self):
        return None

    def casadi_step_parametric(self):
        return None


@pytest.mark.parametrize("kind,angular", [("pinn", True), ("knode", True), ("numeric", True),
                                          ("pinn", False)])
def test_the_compiled_last_layer_step_is_the_python_path(kind, angular, monkeypatch):
    """Last-layer's C step (window, prediction, checks, angular filter, RLS, offsets,
    record; on the PINN its forward pass inside the call, else the features and the numeric
    part at the window's start between two calls) against its Python path on the same
    calls: offsets and estimates to 1e-12, the same counts, on the hybrid PINN (also
    without the angular estimate), on a model with a symbolic step (KNODE) and on one with
    none; with a window of 8 rows (rows moved), a NaN state, a gated one, an infinite
    command, time going back, clipping and a diverged covariance (reset)."""
    from rampnet.control.adapt import base, window

    monkeypatch.setattr(base, "Ring", lambda: window.Ring(8))
    settings = AdaptSettings(method="last-layer", max_acceleration=0.5, angular=angular)
    model = (_small_pinn() if kind == "pinn" else
             (KnodeModel if kind == "knode" else _NumericOnly)(AF, 0.05, zero_weights(16)))
    orig, calls = Adapter.observe_correction, Counter()

    def diverging(self, t, x, X, U, h_stages=None):
        calls[id(self)] += 1
        if calls[id(self)] == 120:
            self.method.rls.P[:] = np.nan          # in place: the C step's arrays
        return orig(self, t, x, X, U, h_stages)

    monkeypatch.setattr(Adapter, "observe_correction", diverging)
    c = _compiled_against_python(settings, model, kind == "pinn", monkeypatch)
    assert c["rejected_nonfinite"] >= 1 and c["rejected_gate"] >= 1 and c["clipped"] > 0
    assert c["resets"] >= 1 and c["updates"] > 100


def test_without_a_compiler_the_adapter_runs_its_python_path(monkeypatch, tmp_path, caplog):
    import logging


    monkeypatch.setenv("RAMPNET_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    ad = Adapter(AdaptSettings(method="observer"), NominalModel(AF, 0.05))
    with caplog.at_level(logging.INFO, logger="rampnet.control.adapt.symbolic"):
        out = _drive(ad, np.random.default_rng(9), steps=30)
    assert ad._native == {6: None} and "Python path" in caplog.text
    assert ad.counts["updates"] > 20 and np.isfinite(out[-1][1]).all()


def test_without_a_compiler_last_layer_runs_its_numpy_rls(monkeypatch, tmp_path, caplog):
    """No C compiler: the shared RLS says so once and runs its NumPy update, whose steps
    equal the compiled one's (1e-12) where it builds."""
    import logging

    from rampnet.control.adapt.last_layer import SharedRls

    compiled = SharedRls(9, 3, 1.0, 0.5, 0.99, 2.0)
    monkeypatch.setenv("RAMPNET_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with caplog.at_level(logging.INFO, logger="rampnet.control.adapt.last_layer"):
        fallback = SharedRls(9, 3, 1.0, 0.5, 0.99, 2.0)
    assert fallback._c is None and "NumPy update runs" in caplog.text
    rng = np.random.default_rng(4)
    for _ in range(50):
        phi, y = np.append(np.tanh(rng.normal(size=8)), 1.0), rng.normal(size=3)
        assert compiled.update(phi, y) and fallback.update(phi, y)
    if compiled._c is not None:
        np.testing.assert_allclose(fallback.P, compiled.P, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(fallback.Theta, compiled.Theta, rtol=1e-10, atol=1e-13)


def test_without_a_compiler_last_layer_runs_its_python_step(monkeypatch, tmp_path, caplog):
    import logging


    monkeypatch.setenv("RAMPNET_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    ad = Adapter(AdaptSettings(method="last-layer"), KnodeModel(AF, 0.05, zero_weights(16)))
    with caplog.at_level(logging.INFO, logger="rampnet.control.adapt.last_layer"):
        out = _drive(ad, np.random.default_rng(9), steps=30)
    assert ad._native == {6: None} and "Python path" in caplog.text
    assert ad.counts["updates"] > 20 and np.isfinite(out[-1][1]).all()


@pytest.mark.parametrize("method", ["observer", "last-layer"])
def test_a_model_without_a_symbolic_step_adapts_as_the_same_model_with_one(method):
    """The prediction of a model with no symbolic step is its NumPy step alone: its adapter
    gives the offsets and estimates of the same model offering its CasADi step (1e-9; the
    Python last-layer path once added the window's start state to it)."""
    w = zero_weights(16, seed=2)
    w["W2"] = np.random.default_rng(5).normal(0, 0.1, w["W2"].shape)  # a non-zero residual
    settings = AdaptSettings(method=method)
    a = _drive(Adapter(settings, KnodeModel(AF, 0.05, w)), np.random.default_rng(3))
    b = _drive(Adapter(settings, _NumericOnly(AF, 0.05, w)), np.random.default_rng(3))
    for (Da, ea), (Db, eb) in zip(a, b):
        np.testing.assert_allclose(Da, Db, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ea, eb, rtol=1e-9, atol=1e-12)
    assert np.abs(a[-1][1]).max() > 1e-3  # the estimates moved
