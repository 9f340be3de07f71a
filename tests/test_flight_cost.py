"""Issue 32, item 1: the cheaper per-step paths of a flight equal the paths they replaced.

Each replaced path is kept here as it was (the second implementation): the plant's step in
NumPy with per-step draws and the virtual machine per sim step, the MPC's reference lookup,
shifted plan and copies in and out of acados through acados' own setters, the crash check
in NumPy. Flights on the old paths and on the new ones must agree to 1e-12 (in practice to
the bit)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from rampnet.control import MpcController, MpcSettings
from rampnet.control.acados import acados_available
from rampnet.control.reference import ReferenceTable
from rampnet.control.rti import RtiSolution
from rampnet.flight import CrashLimits, crash_event, fly
from rampnet.models import NominalModel
from rampnet.quadrotor import hover_input, hover_state, hummingbird
from rampnet.sim import Disturbances, Plant, PlantDivergedError
from rampnet.sim.noise import NoiseStream, ou_recursion
from rampnet.trajectories import circle, ellipse, lemniscate, random_trajectory

AF = hummingbird()
needs_acados = pytest.mark.skipif(not acados_available()[0], reason="acados does not load here")
TOL = 1e-12


# -- the old paths, as they were -----------------------------------------------------------
class OldPlant(Plant):
    """The plant's step before issue 32: per-step draws, an OU loop of NumPy calls, the
    virtual machine once per sim step (a plain CasADi call, not even the buffer)."""

    def reset(self, x0, t0=0.0, seed=None):
        super().reset(x0, t0, seed)
        self._old_volt, self._old_gust = self._volt.copy(), self._gust.copy()

    def _old_ou(self, rng, state, a, std, n):
        out = rng.standard_normal((n, state.shape[0]))
        out *= std * math.sqrt(1.0 - a * a)
        y = state
        for k in range(n):
            y = out[k] + a * y
            out[k] = y
        return out

    def step(self, u_cmd, duration):
        u = np.asarray(u_cmd, dtype=np.float64)
        n = int(round(duration * self.sim_rate))
        d = self.disturbances
        theta = self._theta_steps(n) if self._changes else None
        c = np.clip(u, 0.0, self._t_max)
        if self._a_lag > 0.0:
            lag0 = c if self._lag is None else self._lag
            decay = self._a_lag ** np.arange(n)[:, None]
            dev = (lag0 - c) * decay
            base = c + dev * self._g_lag
            self._lag = c + (lag0 - c) * self._a_lag ** n
        else:
            base = np.broadcast_to(c, (n, 4))
        if d.voltage_noise_std > 0:
            volt = self._old_ou(self._rng_volt, self._old_volt, self._a_volt,
                                d.voltage_noise_std, n)
            self._old_volt = volt[-1]
            thrust = base * ((self._eff if theta is None else theta[:, 8:12]) * (1.0 + volt))
        else:
            thrust = base * (self._eff if theta is None else theta[:, 8:12])
        if d.thrust_noise_std > 0:
            noise = d.thrust_noise_std * self._rng_thrust.standard_normal((n, 4))
            if d.thrust_noise_reading == "rotor-speed":
                k = self.airframe.rotor_constant
                omega = np.sqrt(np.maximum(thrust, 0.0) / k) + noise
                thrust = k * np.square(np.maximum(omega, 0.0))
            else:
                thrust = thrust + noise
        thrust = np.clip(thrust, 0.0, self._t_max)
        mean = self._wind_mean if theta is None else theta[:, 12:15]
        if d.wind_gust_std > 0:
            gust = self._old_ou(self._rng_gust, self._old_gust, self._a_gust,
                                d.wind_gust_std, n)
            self._old_gust = gust[-1]
            wind = mean + gust
        else:
            wind = np.broadcast_to(mean, (n, 3))
        x = self.x
        scaled = None
        if self._changes:
            scaled = theta[:, :8]
        for k in range(n):
            args = [x, thrust[k], wind[k]] + ([scaled[k]] if scaled is not None else [])
            x = np.asarray(self._step_fn(*args)).ravel()
        if not np.isfinite(x).all():
            raise PlantDivergedError("non-finite")
        self.x = x
        self.thrust, self.wind = np.array(thrust[-1]), np.array(wind[-1])
        self.steps += n
        self.t = self.t0 + self.steps * self.h
        return self.x.copy()


def old_crash_event(x, p_ref, limits):
    if not np.isfinite(x).all():
        return "non-finite state"
    if x[2] < limits.ground_height:
        return "ground contact"
    qw, qx, qy, qz = x[3:7] / np.linalg.norm(x[3:7])
    cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy)
    if cos_tilt < math.cos(math.radians(limits.max_tilt_deg)):
        return f"attitude beyond {limits.max_tilt_deg:g} deg"
    if np.linalg.norm(x[:3] - p_ref) > limits.max_position_error:
        return f"position error beyond {limits.max_position_error:g} m"
    return ""


class OldPathMpc(MpcController):
    """The MPC's step before issue 32: the reference copied from an eager table and flipped
    row by row, the shifted plan by fancy indexing, the finite checks and clipping in NumPy,
    and every copy in and out of acados through acados' own ``set`` / ``get``."""

    def _reference(self, t, x):
        n, dt = self.problem.N, self.problem.dt
        if self._table is None:
            t_end = getattr(self.trajectory, "duration", t) + (n + 1) * dt
            self._table = ReferenceTable(self.trajectory, self.airframe, dt / 50,
                                         max(t_end, t + (n + 1) * dt))
        Yx, Yu = self._table.at(t + dt * np.arange(n + 1))
        Yx = Yx.copy()
        flip = Yx[:, 3:7] @ x[3:7] < 0
        Yx[flip, 3:7] *= -1
        return Yx, Yu[:n]

    def _shifted(self, t):
        plan = self._plan
        n, dt = self.problem.N, self.problem.dt
        if plan is None or not 0 <= t - plan.t0 < n * dt:
            return None
        s = (t - plan.t0) / dt
        i = int(np.floor(s + 1e-9))
        frac = max(s - i, 0.0)
        idx = np.minimum(np.arange(i, i + n + 1), n)
        nxt = np.minimum(idx + 1, n)
        return (1 - frac) * plan.X[idx] + frac * plan.X[nxt], plan.U[np.minimum(idx[:n], n - 1)]


def old_acados_solve(backend):
    """The backend's solve of a compiled model through acados' own per-stage setters."""
    def solve(x0, X_guess, U_guess, Yx, Yu, lin, offset=None):
        solver, n = backend.solver, backend.problem.N
        solver.set(0, "lbx", x0)
        solver.set(0, "ubx", x0)
        Y = np.hstack([Yx[:n], Yu])
        for k in range(n):
            solver.set(k, "yref", Y[k])
        solver.set(n, "yref", Yx[n])
        assert not backend.needs_linearization and offset is None
        for k in range(n + 1):
            solver.set(k, "x", X_guess[k])
        for k in range(n):
            solver.set(k, "u", U_guess[k])
        status = int(solver.solve())
        X = np.array([solver.get(k, "x") for k in range(n + 1)])
        U = np.array([solver.get(k, "u") for k in range(n)])
        return RtiSolution(X=X, U=U, status=status)
    return solve


# -- the plant ------------------------------------------------------------------------------
PLANTS = {
    "paper": Disturbances.preset("paper"),
    "paper-lag": Disturbances.preset("paper-lag"),
    "none": Disturbances.preset("none"),
    "paper-payload": Disturbances.preset("paper-payload"),
    "rotor-speed": Disturbances(**{**Disturbances.preset("paper").to_dict(),
                                   "thrust_noise_reading": "rotor-speed",
                                   "thrust_noise_std": 20.0}),
}


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_plant_step_equals_the_numpy_step_before_and_after_compiling(name):
    """60 control steps of 10 ms: the first 20 on the virtual machine, then compiled
    (COMPILE_AFTER); the payload plant changes at 0.3 s here (its event moved)."""
    dist = PLANTS[name]
    if name == "paper-payload":
        dist = Disturbances(**{**dist.to_dict(), "events": [
            {**dist.events[0].to_dict(), "time": 0.3}]})
    new, old = Plant(AF, dist, seed=3), OldPlant(AF, dist, seed=3)
    x0 = hover_state()
    x0[7:10] = [0.4, -0.2, 0.1]
    new.reset(x0)
    old.reset(x0)
    rng = np.random.default_rng(1)
    worst = 0.0
    for _k in range(60):
        u = hover_input(AF) + rng.normal(0.0, 0.3, 4)
        a, b = new.step(u, 0.01), old.step(u, 0.01)
        worst = max(worst, float(np.abs(a - b).max()),
                    float(np.abs(new.thrust - old.thrust).max()),
                    float(np.abs(new.wind - old.wind).max()))
    assert np.linalg.norm(new.x - x0) > 0.01  # it moved
    assert worst <= TOL, worst
    assert isinstance(new._fast_commands.get(5), dict), "the compiled steps never ran"


def test_one_sim_step_per_control_step_compiles_too_and_stops_no_other_length():
    """sim_rate = control rate: one sim step per call (CasADi's mapaccum of length 1 gives
    the step back under its own name, which once failed to load and then switched the
    compiled steps off for the whole process). Both lengths compile and equal NumPy's."""
    for sim_rate, dt in ((100.0, 0.01), (500.0, 0.01)):
        n = round(sim_rate * dt)
        dist = PLANTS["paper"]
        new = Plant(AF, dist, sim_rate=sim_rate, seed=2)
        old = OldPlant(AF, dist, sim_rate=sim_rate, seed=2)
        for p in (new, old):
            p.reset(hover_state())
        worst = 0.0
        for _ in range(40):
            a, b = new.step(hover_input(AF), dt), old.step(hover_input(AF), dt)
            worst = max(worst, float(np.abs(a - b).max()))
        assert worst <= TOL, (sim_rate, worst)
        assert isinstance(new._fast_commands.get(n), dict), f"{n} sim step(s): never compiled"


def test_plant_without_a_compiler_keeps_the_numpy_step(monkeypatch):
    """Where the steps cannot be compiled, the NumPy step and the virtual machine go on."""
    import rampnet.sim.plant as plant_module

    monkeypatch.setattr(plant_module, "compiled_steps", lambda fn, n: None)
    new, old = Plant(AF, PLANTS["paper-lag"], seed=1), OldPlant(AF, PLANTS["paper-lag"], seed=1)
    for p in (new, old):
        p.reset(hover_state())
    for _ in range(30):
        np.testing.assert_array_equal(new.step(hover_input(AF), 0.01),
                                      old.step(hover_input(AF), 0.01))
    assert new._fast_commands.get(5) is None


def test_deterministic_step_compiled_equals_the_virtual_machine():
    """The oracle's step (compiled after COMPILE_AFTER calls) against the plain CasADi call
    per sim step."""
    plant = Plant(AF, PLANTS["paper"], seed=0)
    x = hover_state()
    x[7:13] = [0.5, -0.3, 0.2, 0.4, -0.2, 0.3]
    rng = np.random.default_rng(0)
    for _ in range(30):
        u = hover_input(AF) + rng.normal(0.0, 0.3, 4)
        got = plant.deterministic_step(x, u, 0.01)
        want = x.copy()
        thrust = np.clip(u, 0.0, plant._t_max) * plant._eff
        for _k in range(5):
            want = np.asarray(plant._step_fn(want, thrust, plant._wind_mean)).ravel()
        assert np.abs(got - want).max() <= TOL
        x = got
    assert plant._fast_steps.get(5) is not None


def test_noise_stream_is_the_per_step_draws():
    """Blocks change nothing: white and OU rows equal per-call draws, across refills."""
    seq = np.random.SeedSequence(4)
    white = NoiseStream(np.random.default_rng(seq), 3, 0.7, block=16)
    ou = NoiseStream(np.random.default_rng(seq), 2, 0.3, a=0.9, y0=np.array([0.1, -0.2]),
                     block=16)
    ref_rng, ref_ou_rng = np.random.default_rng(seq), np.random.default_rng(seq)
    y = np.array([0.1, -0.2])
    for n in (1, 5, 7, 16, 3, 40, 2):
        np.testing.assert_array_equal(white.take(n), 0.7 * ref_rng.standard_normal((n, 3)))
        z = ref_ou_rng.standard_normal((n, 2)) * (0.3 * math.sqrt(1 - 0.81))
        rows = np.empty_like(z)
        for k in range(n):
            y = z[k] + 0.9 * y
            rows[k] = y
        np.testing.assert_array_equal(ou.take(n), rows)


def test_compiled_ou_loop_equals_the_python_loop(monkeypatch):
    from rampnet.sim import noise

    z = np.random.default_rng(2).standard_normal((300, 4))
    got, y_got = z.copy(), np.array([0.5, -0.1, 0.0, 2.0])
    ou_recursion(got, 0.97, y_got)
    monkeypatch.setattr(noise, "_ou_lib", lambda: None)  # the fallback
    want, y_want = z.copy(), np.array([0.5, -0.1, 0.0, 2.0])
    ou_recursion(want, 0.97, y_want)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(y_got, y_want)
    np.testing.assert_array_equal(y_got, want[-1])


# -- the reference table ---------------------------------------------------------------------
@pytest.mark.parametrize("traj", [circle(), lemniscate(), random_trajectory(seed=3), ellipse()],
                         ids=["circle", "lemniscate", "random", "ellipse"])
def test_lazy_table_equals_the_eager_table(traj):
    """The rows a lazy table samples on demand are the eager table's, on and off the grid, at
    100 Hz nodes, at other steps and at times jumping back and forth: bit for bit where the
    reference is a function of each time alone (circle, lemniscate, ellipse); the random
    reference's matrix products depend on the batch (4e-19 in a component of 3e-21)."""
    def same(a, b):
        if isinstance(traj, type(random_trajectory())):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)
        else:
            np.testing.assert_array_equal(a, b)

    eager = ReferenceTable(traj, AF, 0.001, 8.0, accelerations=True)
    lazy = ReferenceTable(traj, AF, 0.001, 8.0, accelerations=True, lazy=True)
    for t in list(np.arange(0, 3, 0.01)) + [5.0, 0.02, 7.3, 4.004, 4.0]:
        for a, b in zip(eager.at_nodes(t, 0.05, 21), lazy.at_nodes(t, 0.05, 21)):
            same(a, b)
    for t in (0.0123, 2.5, 7.9999, 9.0):
        for a, b in zip(eager.at_time(t), lazy.at_time(t)):
            same(a, b)
    times = np.array([0.0004, 1.2345, 6.0, 3.3])
    for a, b in zip(eager.at(times), lazy.at(times)):
        same(a, b)


class _Counted:
    """A reference that counts its ``sample`` calls."""

    def __init__(self, traj):
        self.traj, self.calls = traj, 0

    def sample(self, t, airframe):
        self.calls += 1
        return self.traj.sample(t, airframe)


@pytest.mark.parametrize("period", [0.01, 1 / 300], ids=["100Hz", "300Hz-off-grid"])
def test_lazy_table_samples_in_blocks(period):
    """A flight's lookups (on the nodes' grid at 100 Hz, interpolated at 300 Hz) sample the
    reference a few times, not once per step."""
    traj = _Counted(circle())
    eager = ReferenceTable(traj.traj, AF, 0.001, 12.0)
    lazy = ReferenceTable(traj, AF, 0.001, 12.0, lazy=True)
    for k in range(1000):
        for a, b in zip(eager.at_nodes(k * period, 0.05, 21), lazy.at_nodes(k * period, 0.05, 21)):
            np.testing.assert_array_equal(a, b)
    assert traj.calls <= 12, traj.calls
    if period == 0.01:  # the nodes' rows only: a tenth of the grid
        assert lazy._have.sum() < 0.2 * len(lazy._have)


# -- the crash check ---------------------------------------------------------------------------
def test_crash_event_equals_the_numpy_check():
    rng = np.random.default_rng(0)
    limits = CrashLimits(max_tilt_deg=60.0, max_position_error=2.0)
    seen = set()
    for _ in range(3000):
        x = hover_state()
        x[:3] = rng.normal(0, 1.5, 3) + [0, 0, 0.8]
        x[3:7] = rng.normal(0, 1, 4) * rng.uniform(0.5, 2.0)
        if rng.uniform() < 0.05:
            x[rng.integers(13)] = rng.choice([np.nan, np.inf, -np.inf])
        p_ref = rng.normal(0, 1, 3) + [0, 0, 1]
        want = old_crash_event(x, p_ref, limits)
        assert crash_event(x, p_ref, limits) == want
        assert crash_event(x, list(p_ref), limits) == want
        seen.add(want.split(" ")[0])
    assert seen == {"", "non-finite", "ground", "attitude", "position"}


# -- whole flights ---------------------------------------------------------------------------
def _pinn():
    from rampnet.learning.pinn_train import untrained_pinn

    return untrained_pinn(AF)


@needs_acados
@pytest.mark.parametrize("kind", ["nominal", "lagged", "ramp-net"])
def test_flight_equals_the_flight_on_the_old_paths(kind):
    """A 5 s disturbed circle: the new plant, reference, plan shift and acados copies
    against the old ones (for RAMP-Net the old reference, shift and plant; its stage
    parameters keep their path)."""
    traj = circle(duration=5.0)
    if kind == "ramp-net":
        model, settings, preset = _pinn(), MpcSettings(), "paper"
    elif kind == "lagged":
        model, settings, preset = (NominalModel(AF, 0.05), MpcSettings(motor_time_constant=0.03),
                                   "paper-lag")
    else:
        model, settings, preset = NominalModel(AF, 0.05), MpcSettings(), "paper"
    logs = []
    for old in (False, True):
        ctrl = (OldPathMpc if old else MpcController)(model, traj, settings)
        if old and kind != "ramp-net":
            ctrl.backend.solve = old_acados_solve(ctrl.backend)
        plant = (OldPlant if old else Plant)(AF, Disturbances.preset(preset), seed=0)
        logs.append(fly(ctrl, plant, traj))
    new, old = logs
    assert new.status == old.status == "ok" and len(new.t) == 500
    assert np.abs(new.x - old.x).max() <= TOL
    assert np.abs(new.u - old.u).max() <= TOL
