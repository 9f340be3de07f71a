"""Issue 19 item 4 (real logs import) and issue 22 item 1 (physical consistency of datasets).

A small true plant (the nominal ODE plus linear drag, RK4 at 1 ms) hovers under a PD
controller with excitation (rates of ~0.3 rad/s), its command changing every tick; a logger
samples it on its own clock.
"""
from __future__ import annotations

import functools
import logging
import re
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from rampnet.cli import main
from rampnet.errors import ConfigError
from rampnet.integrators import rk4_step
from rampnet.learning.dataset import TransitionDataset, synthetic_dataset
from rampnet.learning.log_import import fit_thrust_map, import_log, read_flight_csv
from rampnet.learning.validate import DataRules, validate_dataset
from rampnet.quadrotor.dynamics import nominal_ode
from rampnet.quadrotor.params import hummingbird

AF = hummingbird()
T = 0.05
DRAG = 0.3  # 1/s, linear drag of the test plant


def _plant(x, u):
    """The test plant's derivative on CasADi symbols (x (13,), u (4,))."""
    d = nominal_ode(x, u, AF)
    return ca.vertcat(d[0:7], d[7:10] - DRAG * x[7:10], d[10:13])


def _rk4_step_fn() -> ca.Function:
    """(x, u, h) -> one RK4 step of the plant over h: the same rk4_step on the same ODE as
    NumPy, ~100x faster for one state (a log is ~10^4 single-state steps)."""
    x, u, h = ca.SX.sym("x", 13), ca.SX.sym("u", 4), ca.SX.sym("h")
    return ca.Function("rk4", [x, u, h], [rk4_step(_plant, x, u, h)])


_RK4 = _rk4_step_fn()


@functools.lru_cache(maxsize=None)
def _rk4_fn(substeps: int) -> ca.Function:
    """(x, u, h) -> ``substeps`` RK4 steps over h: one call of ``substeps`` calls of _RK4."""
    x, u, h = ca.MX.sym("x", 13), ca.MX.sym("u", 4), ca.MX.sym("h")
    xs = x
    for _ in range(substeps):
        xs = _RK4(xs, u, h / substeps)
    return ca.Function(f"rk4_{substeps}", [x, u, h], [xs])


def _step(x, u, h, substeps):
    """``substeps`` RK4 steps of the plant over h from x under u."""
    return np.asarray(_rk4_fn(substeps)(x, u, h)).ravel()


def _controller(x, k, tick, rng):
    """A PD hover controller (altitude, roll/pitch level) plus excitation: sinusoidal roll /
    pitch torques (rates of ~0.3 rad/s) and Gaussian thrust noise of 0.05 N per command."""
    from rampnet.learning.validate import _rotvec

    q, w = x[3:7], x[10:13]
    r33 = 1 - 2 * (q[1] ** 2 + q[2] ** 2)
    force = AF.mass * (AF.gravity + 2.0 * (1.0 - x[2]) - 2.0 * x[9]) / r33
    rv = _rotvec(q[None])[0]
    t = k * tick
    exc = 0.01 * np.array([np.sin(2 * np.pi * t / 1.7), np.sin(2 * np.pi * t / 2.3)])
    tau = np.array(AF.inertia[:2]) * (-20.0 * rv[:2] - 6.0 * w[:2]) + exc
    u = np.linalg.solve(AF.mixer, np.array([force, tau[0], tau[1], 0.0]))
    return np.clip(u + 0.05 * rng.normal(size=4), 0.0, AF.max_thrusts)


def _simulate(times: np.ndarray, tick: float, seed: int = 0, cmds=None):
    """(states at ``times`` (s, true time, increasing), commands (ticks, 4)): the plant under
    the controller, its command held over [k tick, (k+1) tick); ``cmds`` replays commands."""
    rng = np.random.default_rng(seed)
    n_ticks = int(np.ceil(times[-1] / tick + 1e-9)) + 2
    new = cmds is None
    cmds = np.empty((n_ticks, 4)) if new else cmds
    x = np.zeros(13)
    x[2], x[3] = 1.0, 1.0
    out = np.empty((len(times), 13))
    k = 0
    if new:
        cmds[0] = _controller(x, 0, tick, rng)
    for i, s in enumerate(times):
        while (k + 1) * tick <= s + 1e-12:
            x = _step(x, cmds[k], tick, max(1, int(round(tick / 1e-3))))
            k += 1
            if new:
                cmds[k] = _controller(x, k, tick, rng)
        rem = s - k * tick
        out[i] = _step(x, cmds[k], rem, max(1, int(np.ceil(rem / 1e-3)))) \
            if rem > 1e-15 else x
    return out, cmds


def _log_rows(duration=8.0, rate=100.0, drift=0.0, jitter=0.0, seed=0, tick=T):
    """(t_logged, x, u): samples at i/rate true time (+- uniform jitter s); the logged clock
    runs (1 + drift) fast; u = the command in force at each sample (the commands of the
    last call are kept in ``_log_rows.cmds``)."""
    n = int(round(duration * rate)) + 1
    true_t = np.arange(n) / rate
    jit = np.random.default_rng(seed + 1).uniform(-jitter, jitter, n) if jitter else 0.0
    sample_t = np.maximum(true_t + jit, 0.0)
    sample_t[0] = 0.0
    x, cmds = _simulate(sample_t, tick, seed)
    u = cmds[np.floor(sample_t / tick + 1e-9).astype(int)]
    _log_rows.cmds = cmds
    return sample_t * (1.0 + drift), x, u


def _write_csv(path, header, columns, comments=()):
    data = np.column_stack(columns)
    lines = [f"# {c}" for c in comments] + [",".join(header)]
    lines += [",".join(repr(float(v)) for v in row) for row in data]
    path.write_text("\n".join(lines) + "\n")
    return path


HEADER = ["t", "px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz"]


def _csv(path, t, x, u, header=HEADER, inputs=("T0", "T1", "T2", "T3"), comments=()):
    return _write_csv(path, list(header) + list(inputs), [t, x, u], comments)


@pytest.fixture(scope="module")
def clean_log():
    return _log_rows()


# ------------------------------------------------------------------ Task A: clocks
def test_a_drifting_jittered_clock_imports_and_matches_the_true_plant():
    """0.1 % drift (the logger's clock fast) + jitter of +-2 % of a log step; the controller
    ran at 1/T. Each transition is compared with the true plant stepped from the true state
    at the grid time under the command in force. The grid is in the log's clock, so after
    k steps the grid time is off true time by 0.1 % of k T (<= 8 ms over 8 s): what is
    compared is the plant's own state at the grid's true time. Tolerances: the states are
    interpolated between rows 10 ms apart; Hermite position error ~h^4/384 |p''''| (< 1e-6
    m), linear velocity ~h^2/8 |jerk| plus, across a command change, h/4 |delta a| (<= 2.5 ms x
    0.3 m/s^2 here): 1e-3 m/s, attitude/rates likewise 1e-3. A 0.1 % time error adds 0.1 % of
    a step's change (0.05 s x 10 m/s^2 x 1e-3 = 5e-4 m/s at most)."""
    drift, jitter = 1e-3, 2e-4
    t, x, u = _log_rows(drift=drift, jitter=jitter)
    d = TransitionDataset.from_log(t, x, u, T, AF)
    assert len(d) >= 155 and abs(d.meta["log_step_median_s"] - 0.01 * (1 + drift)) < 1e-4
    cmds = _log_rows.cmds
    grid_true = (t[0] + T * np.arange(len(d) + 1)) / (1 + drift)
    truth, _ = _simulate(grid_true, T, 0, cmds)
    np.testing.assert_allclose(d.x[:, 0:3], truth[:-1, 0:3], atol=2e-5)
    np.testing.assert_allclose(d.x[:, 7:13], truth[:-1, 7:13], atol=2e-3)
    # u_k: the command in force over most of the step (the grid slides 0.1 % per step
    # against the ticks, so by the end a sliver of the next command is inside the step)
    in_force = cmds[np.floor(grid_true[:-1] / T + 0.5).astype(int)]
    assert np.mean(np.all(d.u == in_force, axis=1) | np.all(d.u == cmds[np.floor(
        grid_true[:-1] / T).astype(int)], axis=1)) == 1.0
    # the transitions pass every physical check, the implied step is T within 0.2 %
    seen = validate_dataset(d, rules=DataRules(min_transitions=10))
    assert abs(seen["implied_step_s"] / T - 1) < 2e-3
    assert seen["residual_accel_p99"] < 2.0  # drag (0.3 x <= 1 m/s) + the command slivers


def test_a_uniform_log_at_0_020008_s_imports_at_t_0_04():
    t, x, u = _log_rows(duration=6.0, rate=50.0, tick=0.02)
    t = np.arange(len(t)) * 0.020008  # a logger whose period is 0.04 % long
    d = TransitionDataset.from_log(t, x, u, 0.04, AF)
    assert len(d) == int((t[-1] - t[0]) / 0.04) and d.meta["steps_per_T"] == 2
    # the old rule (a row within 0.01 T of every grid time) refused it after 1 s:
    assert abs(t[2 * 50] - 50 * 0.04) > 0.01 * 0.04


@pytest.mark.parametrize("case, match", [
    ("drift", r"rule 'clock_drift'.*drifts to 0\.0101\d* s from row 500"),
    ("gap", r"a gap of 0\.04 s after t = 3 s \(row 300\)"),
    ("nan", r"NaN/inf at row 17"),
    ("not_multiple", r"a multiple of the log's step .* T / step = 4\.4"),
])
def test_clock_refusals_name_the_rule_and_the_row(case, match, clean_log):
    t, x, u = (a.copy() for a in clean_log)
    if case == "drift":  # the step creeps from 10 ms to 10.3 ms in the second half
        dts = np.diff(t)
        dts[2 * len(dts) // 3:] *= 1.03
        t = np.concatenate([[0.0], np.cumsum(dts)])
    elif case == "gap":
        keep = np.ones(len(t), bool)
        keep[301:304] = False
        t, x, u = t[keep], x[keep], u[keep]
    elif case == "nan":
        x[17, 8] = np.nan
    with pytest.raises(ConfigError, match=match):
        TransitionDataset.from_log(t, x, u, 0.044 if case == "not_multiple" else T, AF)


# ------------------------------------------------------------------ Task A: layouts
def test_logger_layouts_xyzw_columns_and_world_rates_read_right(clean_log, tmp_path):
    t, x, u = clean_log
    ref = import_log(_csv(tmp_path / "a.csv", t, x, u), T, AF)
    # qx,qy,qz,qw named columns in a logger's order
    h = ["t", "px", "py", "pz", "qx", "qy", "qz", "qw", "vx", "vy", "vz", "wx", "wy", "wz"]
    q = x[:, [4, 5, 6, 3]]
    cols = np.column_stack([t, x[:, :3], q, x[:, 7:]])
    named = import_log(_csv(tmp_path / "b.csv", cols[:, 0], cols[:, 1:], u, header=h), T, AF)
    np.testing.assert_allclose(named.x, ref.x, atol=1e-12)
    # positional q0..q3 with --quat-order xyzw
    hp = ["t", "px", "py", "pz", "q0", "q1", "q2", "q3", "vx", "vy", "vz", "wx", "wy", "wz"]
    pos = import_log(_csv(tmp_path / "c.csv", t, cols[:, 1:], u, header=hp), T, AF,
                     quat_order="xyzw")
    np.testing.assert_allclose(pos.x, ref.x, atol=1e-12)
    # world-frame rates with --rate-frame world
    from rampnet.quadrotor.quaternion import quat_rotate

    ww = np.stack(quat_rotate(x[:, 3:7].T, x[:, 10:13].T), axis=1)
    xw = x.copy()
    xw[:, 10:13] = ww
    world = import_log(_csv(tmp_path / "d.csv", t, xw, u), T, AF, rate_frame="world")
    np.testing.assert_allclose(world.x, ref.x, atol=1e-9)
    assert world.flights[0]["rate_frame"] == "world"


@pytest.mark.parametrize("case, match", [
    ("xyzw_under_wxyz", r"rule 'attitude_kinematics'.*likely quaternion order \[x, y, z, w\]"),
    ("degrees", r"rule 'attitude_kinematics'.*likely rates in deg/s"),
    # issue 31: judged on the grid, the rate frame is named too (was: "worst row" only),
    # and the worst row by its file line and time
    ("world_rates_as_body", r"rule 'attitude_kinematics'.*at line \d+ \(t = [\d.]+ s\)"
                            r".*likely world-frame rates"),
])
def test_layout_mistakes_are_refused_by_name(case, match, tmp_path, capsys):
    t, x, u = _log_rows(duration=6.0)
    x = x.copy()
    if case == "xyzw_under_wxyz":  # a scipy/ROS quaternion written under a qw,qx,qy,qz header
        x[:, 3:7] = x[:, [4, 5, 6, 3]]
    elif case == "degrees":
        x[:, 10:13] = np.degrees(x[:, 10:13])
    else:  # world-frame rates of a yawed flight, read as body rates
        from rampnet.quadrotor.quaternion import quat_rotate, rotvec_to_quat

        yaw = rotvec_to_quat(np.array([[0.0, 0.0, 1.2]]))[0]
        from rampnet.learning.validate import _qmul

        x[:, 3:7] = _qmul(np.broadcast_to(yaw, (len(x), 4)), x[:, 3:7])
        x[:, 0:3] = np.stack(quat_rotate(yaw, x[:, 0:3].T), axis=1)
        x[:, 7:10] = np.stack(quat_rotate(yaw, x[:, 7:10].T), axis=1)
        x[:, 10:13] = np.stack(quat_rotate(x[:, 3:7].T, x[:, 10:13].T), axis=1)
    csv = _csv(tmp_path / "log.csv", t, x, u)
    assert main(["import", "--csv", str(csv), "--dt", "0.05",
                 "--out", str(tmp_path / "D.npz")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and re.search(match, err), err
    assert not (tmp_path / "D.npz").exists()


# ------------------------------------------------------------------ Task A: thrust map
def _command_log(scale=0.9, curve=1.0, duration=8.0):
    t, x, u = _log_rows(duration=duration)
    tmax = AF.max_thrusts
    # invert T = scale T_max (curve c^2 + (1 - curve) c) for c
    r = u / (scale * tmax)
    c = np.sqrt(r) if curve == 1.0 else (-(1 - curve) + np.sqrt((1 - curve) ** 2
                                                                  + 4 * curve * r)) / (2 * curve)
    return t, x, u, c


def test_motor_commands_fit_the_true_thrust_scale(tmp_path, capsys):
    """The map's scale is fitted from the vertical motion alone. The test plant's drag
    (-0.3 v) averages out over a flight that ends near its start speed; what remains is the
    hold of the command between 10 ms rows (R33 at the row start), O(1e-3). Tolerance 1 %."""
    t, x, u, c = _command_log(scale=0.9)
    pwm = 1000 + 1000 * c
    csv = _csv(tmp_path / "log.csv", t, x, pwm, inputs=("m0", "m1", "m2", "m3"))
    d = import_log(csv, T, AF, command_range=(1000, 2000))
    fit = d.flights[0]["thrust_map"]
    assert abs(fit["scale"] / 0.9 - 1) < 0.01, fit
    assert fit["residual_mps2"] < 0.5
    ref = TransitionDataset.from_log(t, x, u, T, AF)
    np.testing.assert_allclose(d.u, ref.u, rtol=0.01)
    # a linear-ish map (curve 0.5) is recovered too
    t, x, u, c = _command_log(scale=0.8, curve=0.5)
    csv = _csv(tmp_path / "lin.csv", t, x, c, inputs=("m0", "m1", "m2", "m3"))
    fit = import_log(csv, T, AF, thrust_curve=0.5).flights[0]["thrust_map"]
    assert abs(fit["scale"] / 0.8 - 1) < 0.01, fit
    # the CLI says the scale and the residual, and the dataset records them
    assert main(["import", "--csv", str(csv), "--dt", "0.05", "--thrust-curve", "0.5",
                 "--out", str(tmp_path / "D.npz")]) == 0
    out = capsys.readouterr().out
    assert re.search(r"thrust map scale 0\.8\d* .*vertical residual", out), out
    loaded = TransitionDataset.load(tmp_path / "D.npz")
    assert loaded.flights[0]["thrust_map"]["scale"] == pytest.approx(0.8, rel=0.01)


def test_a_thrust_map_that_cannot_hold_hover_is_refused(tmp_path, capsys):
    # commands logged in [0, 1] but the hover sits at c = 0.2: a quadratic map would need
    # full command = 7.3 x T_max to hold it
    t, x, u, c = _command_log(scale=0.9)
    c = c * 0.2 / c.mean()
    csv = _csv(tmp_path / "log.csv", t, x, c, inputs=("m0", "m1", "m2", "m3"))
    assert main(["import", "--csv", str(csv), "--dt", "0.05",
                 "--out", str(tmp_path / "D.npz")]) == 2
    err = capsys.readouterr().err
    assert "holds the log's hover within the rotors' max thrust" in err and "row " in err
    with pytest.raises(ConfigError, match="scale in"):
        fit_thrust_map(t, x, c, AF)


def test_commands_outside_their_range_are_refused_with_the_row(tmp_path):
    t, x, u, c = _command_log()
    c[42, 1] = 1.3
    csv = _csv(tmp_path / "log.csv", t, x, c, inputs=("m0", "m1", "m2", "m3"))
    with pytest.raises(ConfigError, match=r"at row 42.*--command-range \[0, 1\]"):
        read_flight_csv(csv)


# ------------------------------------------------------------------ Task A: flights
def test_flights_keep_their_metadata_through_concatenate_save_and_holdout(tmp_path, capsys):
    parts = []
    for i, cond in enumerate(["calm", "100wind", "calm"]):
        t, x, u = _log_rows(duration=3.0, seed=i)
        parts.append(_csv(tmp_path / f"f{i}.csv", t, x, u,
                          comments=(f"condition = {cond}", f"pilot = p{i}")))
    ds = [import_log(p, T, AF) for p in parts]
    both = TransitionDataset.concatenate(ds)
    assert [f["condition"] for f in both.flights] == ["calm", "100wind", "calm"]
    np.testing.assert_array_equal(np.unique(both.flight), [0, 1, 2])
    assert (both.flight[:len(ds[0])] == 0).all() and (both.flight[-len(ds[2]):] == 2).all()
    loaded = TransitionDataset.load(both.save(tmp_path / "all.npz"))
    np.testing.assert_array_equal(loaded.flight, both.flight)
    assert loaded.flights == both.flights
    rest, held = loaded.split_by("condition", "100wind")
    assert len(held) == len(ds[1]) and set(held.flight) == {1} and set(rest.flight) == {0, 2}
    # split() keeps the flight ids of its rows; nested concatenation renumbers
    tr, va = loaded.split(0.2, seed=0)
    assert set(tr.flight) | set(va.flight) <= {0, 1, 2} and len(tr.flights) == 3
    again = TransitionDataset.concatenate([both, ds[0]])
    assert len(again.flights) == 4 and set(again.flight) == {0, 1, 2, 3}
    with pytest.raises(ConfigError, match=r"present: \['100wind', 'calm'\]"):
        both.split_by("condition", "storm")
    # the CLI: several logs, one held out by a metadata field
    out = tmp_path / "D.npz"
    args = ["import", "--dt", "0.05", "--out", str(out), "--holdout", "condition=100wind"]
    for p in parts:
        args += ["--csv", str(p)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "from 2 flight(s)" in text and "from 1 flight(s)" in text
    h = TransitionDataset.load(tmp_path / "D.holdout.npz")
    assert [f["condition"] for f in h.flights if True][1] == "100wind" and set(h.flight) == {1}


def test_old_dataset_files_load_as_one_flight():
    from pathlib import Path

    old = TransitionDataset.load(Path(__file__).parent / "fixtures" / "dataset.npz")
    assert (old.flight == 0).all() and len(old.flights) == 1  # recorded-exact: integers
    assert old.flights[0] == old.meta  # recorded-exact: metadata strings of the same file


def test_a_damaged_flight_array_is_refused(tmp_path):
    from rampnet.errors import ModelFileError

    d = synthetic_dataset(50, T, AF)
    path = d.save(tmp_path / "d.npz")
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["flight"] = arrays["flight"] + 0
    arrays["flight"][3] = 1
    np.savez(path, **arrays)
    with pytest.raises(ModelFileError, match="flight ids checksum"):
        TransitionDataset.load(path)


# ------------------------------------------------------------------ Task B: physics
@pytest.fixture(scope="module")
def good():
    return synthetic_dataset(600, T, AF, seed=5)


def _ds(x, u, xn, dt=T):
    return TransitionDataset(x, u, xn, dt, AF)


def test_cases_that_used_to_train_are_refused_by_name(good):
    """Each passed every rule of the old validator (checked below with the old rules'
    figures: exact duplicates only, residual bounds 50 m/s^2 and 1000 rad/s^2)."""
    x, u, xn = good.x.copy(), good.u.copy(), good.x_next.copy()
    cases = []
    # 1. x_next == x on the slow rows (a logger repeating samples while the quad hovers)
    slow = np.linalg.norm(x[:, 7:10], axis=1) < 1.2
    xs = xn.copy()
    xs[slow] = x[slow]
    cases.append(("static_rows", _ds(x, u, xs)))
    # 2. one transition copied 1000 times with 1e-9 jitter
    rng = np.random.default_rng(0)
    xc = x[:1] + 1e-9 * rng.normal(size=(1000, 13))
    uc = u[:1] + 1e-9 * rng.normal(size=(1000, 4))
    xnc = xn[:1] + 1e-9 * rng.normal(size=(1000, 13))
    cases.append(("near_duplicates", _ds(xc, uc, xnc)))
    # 3. recorded at 0.05 s, labelled 0.1 s and 0.2 s
    cases.append(("time_consistency", _ds(x, u, xn, dt=0.1)))
    cases.append(("time_consistency", _ds(x, u, xn, dt=0.2)))
    # 4. xyzw quaternions under a wxyz layout
    cases.append(("attitude_kinematics", _ds(x[:, [0, 1, 2, 4, 5, 6, 3, 7, 8, 9, 10, 11, 12]],
                                             u, xn[:, [0, 1, 2, 4, 5, 6, 3, 7, 8, 9, 10, 11,
                                                       12]])))
    # 5. thrusts as commands in [0, 1] (T / T_max) instead of N
    cases.append(("thrust_units", _ds(x, u / AF.max_thrust, xn)))
    for rule, ds in cases:
        with pytest.raises(ConfigError, match=f"rule '{rule}'") as err:
            validate_dataset(ds)
        assert "row" in str(err.value) or rule in ("time_consistency", "thrust_units",
                                                  "near_duplicates", "attitude_kinematics")
        _old_rules_pass(ds)
    msg = _message(cases[2][1])
    assert "imply" in msg and "0.05" in msg
    assert "likely quaternion order [x, y, z, w]" in _message(cases[4][1])
    assert "look like commands in [0, 1], not N" in _message(cases[5][1])


def _message(ds):
    with pytest.raises(ConfigError) as err:
        validate_dataset(ds)
    return str(err.value)


def _old_rules_pass(ds):
    """The old validator's content rules (before issue 22): they let ``ds`` through."""
    from rampnet.models.nominal import NominalModel

    x, u, xn, dt = ds.x, ds.u, ds.x_next, ds.dt
    xu = np.ascontiguousarray(np.concatenate([x, u], axis=1))
    uniq = len(np.unique(xu.view(np.dtype((np.void, xu.dtype.itemsize * 17)))))
    assert (len(ds) - uniq) / len(ds) <= 0.05
    pred = NominalModel(AF, dt).step(x, u)
    assert (2 * np.linalg.norm(xn[:, :3] - pred[:, :3], axis=1) / dt**2).max() <= 50
    assert (np.linalg.norm(xn[:, 7:10] - pred[:, 7:10], axis=1) / dt).max() <= 50
    assert (np.linalg.norm(xn[:, 10:13] - pred[:, 10:13], axis=1) / dt).max() <= 1000


def test_the_imported_csv_cases_are_refused_at_import(tmp_path, capsys):
    t, x, u = _log_rows(duration=6.0)
    # thrusts in [0, 1] (T / T_max) under T0..T3
    csv = _csv(tmp_path / "unit.csv", t, x, u / AF.max_thrust)
    assert main(["import", "--csv", str(csv), "--dt", "0.05",
                 "--out", str(tmp_path / "D.npz")]) == 2
    assert "rule 'thrust_units'" in capsys.readouterr().err


def test_thrust_changing_inside_each_step_warns(tmp_path, caplog, capsys):
    """A 100 Hz log whose controller ran at 100 Hz, imported at T = 0.05 s: five different
    thrusts inside every step. Old code: recorded u_spread_within_step_N, said nothing."""
    t, x, u = _log_rows(duration=6.0, tick=0.01)
    csv = _csv(tmp_path / "log.csv", t, x, u)
    with caplog.at_level(logging.WARNING, logger="rampnet.learning.validate"):
        assert main(["import", "--csv", str(csv), "--dt", "0.05",
                     "--out", str(tmp_path / "D.npz")]) == 0
    assert any("change inside a step by up to" in r.getMessage() for r in caplog.records)
    # held over the step (controller at 1/T): no such warning
    caplog.clear()
    t, x, u = _log_rows(duration=6.0)
    csv = _csv(tmp_path / "held.csv", t, x, u)
    with caplog.at_level(logging.WARNING, logger="rampnet.learning.validate"):
        assert main(["import", "--csv", str(csv), "--dt", "0.05",
                     "--out", str(tmp_path / "D2.npz")]) == 0
    assert not any("inside a step" in r.getMessage() for r in caplog.records)


def test_warnings_carry_the_measured_figure(good, caplog):
    x, u, xn = good.x, good.u, good.x_next
    xs = xn.copy()
    slowest = np.argsort(np.linalg.norm(x[:, 7:10], axis=1))[:3]
    xs[slowest] = x[slowest]  # 3 static slow rows of 600: 0.5 %, under the refusal bound
    with caplog.at_level(logging.WARNING, logger="rampnet.learning.validate"):
        validate_dataset(_ds(x, u, xs))
    assert any("3 of 600 rows have x_next == x" in r.getMessage() for r in caplog.records)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="rampnet.learning.validate"):
        # checked against a frame 30 % heavier than the one that flew: a mass error, warned
        validate_dataset(_ds(x, u, xn), airframe=replace(AF, mass=1.3 * AF.mass))
    assert any("needs 1.3 x the recorded thrusts" in r.getMessage() for r in caplog.records), \
        caplog.text


def test_real_disturbed_data_passes_every_physical_rule():
    """The calibration data of the bounds (docs/reliability.md): a short paper-plant collect
    and the synthetic plant pass with margin."""
    from rampnet.collect import CollectConfig, collect

    rules = DataRules()
    for data in (collect(CollectConfig(radii=(3.0,), speeds=(1.75,), backend="casadi")),
                 synthetic_dataset(2000, T, AF, seed=1)):
        seen = validate_dataset(data)
        assert seen["static_fraction"] == 0 and seen["effective_distinct"] == len(data)
        assert abs(seen["implied_step_s"] / data.dt - 1) < rules.warn_step_error / 5
        assert seen["kinematic_rel"] < rules.max_kinematic_rel / 2
        assert 0.95 < seen["thrust_scale"] < 1.05
        assert seen["residual_velocity"] < rules.max_residual_accel / 5


def test_import_records_the_airframe_file(clean_log, tmp_path, caplog):
    from rampnet.quadrotor import save_airframe

    t, x, u = clean_log
    csv = _csv(tmp_path / "log.csv", t, x, u)
    heavy = replace(AF, name="heavy", mass=1.3 * AF.mass)
    frame = save_airframe(heavy, tmp_path / "heavy.json")
    with caplog.at_level(logging.WARNING, logger="rampnet.learning.validate"):
        assert main(["import", "--csv", str(csv), "--dt", "0.05", "--airframe", str(frame),
                     "--out", str(tmp_path / "D.npz")]) == 0
    d = TransitionDataset.load(tmp_path / "D.npz", airframe=heavy)
    assert d.airframe == heavy and d.flights[0]["airframe_name"] == "heavy"
    # this log flew the Hummingbird: against a frame 30 % heavier, its thrusts fall short
    assert any("needs 1.3" in r.getMessage() for r in caplog.records), caplog.text


def test_import_without_an_airframe_says_which_vehicle_it_assumed(clean_log, tmp_path,
                                                                  caplog):
    t, x, u = clean_log
    csv = _csv(tmp_path / "log.csv", t, x, u)
    with caplog.at_level(logging.WARNING, logger="rampnet"):
        assert main(["import", "--csv", str(csv), "--dt", "0.05",
                     "--out", str(tmp_path / "D.npz")]) == 0
    said = [r.getMessage() for r in caplog.records if "no --airframe" in r.getMessage()]
    assert len(said) == 1 and AF.name in said[0] and f"{AF.mass:.3g} kg" in said[0]
    caplog.clear()
    frame = tmp_path / "hb.json"
    from rampnet.quadrotor import save_airframe

    save_airframe(AF, frame)
    with caplog.at_level(logging.WARNING, logger="rampnet"):
        assert main(["import", "--csv", str(csv), "--dt", "0.05", "--airframe", str(frame),
                     "--out", str(tmp_path / "D2.npz")]) == 0
    assert not any("no --airframe" in r.getMessage() for r in caplog.records)


def test_the_airframe_is_a_required_value_of_the_library_import(tmp_path):
    """No silent Hummingbird in the library (issue 33): from_log refuses a missing vehicle by
    name, import_log has no default; the CLI's default is its own, said in a warning."""
    t = 0.01 * np.arange(21)
    x = np.tile(np.r_[0, 0, 1, 1, 0, 0, 0, np.zeros(6)], (21, 1))
    u = np.full((21, 4), AF.mass * AF.gravity / 4)
    with pytest.raises(ConfigError, match="airframe = None"):
        TransitionDataset.from_log(t, x, u, 0.05, None)
    with pytest.raises(TypeError, match="airframe"):
        import_log(_csv(tmp_path / "a.csv", t, x, u), 0.05)  # noqa - the missing argument
    assert len(TransitionDataset.from_log(t, x, u, 0.05, AF)) == 4


def test_import_notes_say_the_thrust_map_and_each_flights_counts():
    """import_notes: the vehicle's thrust map line, then one line per flight with counts
    (in COUNT_WORDS' order), none for a flight with nothing to say."""
    from types import SimpleNamespace

    from rampnet.learning.log_import import COUNT_WORDS, counts_line, import_notes

    counts = {key: i + 1 for i, (key, _) in enumerate(COUNT_WORDS)}
    assert counts_line(counts) == ", ".join(f"{i + 1} {w}" for i, (_, w) in
                                            enumerate(COUNT_WORDS))
    assert counts_line({"velocity_scale": 1.005}) == ""
    assert counts_line({"velocity_scale": 1.135, "velocity": "positions"}) == (
        "velocities 1.135 x the positions' derivative, velocities from the positions")
    data = SimpleNamespace(
        meta={"thrust_map": {"scale": 0.9, "fitted_on": [0, 1], "full_command_N": [5.0, 6.0],
                             "residual_mps2": 0.25}},
        flights=[{"csv": "a.csv", "thrust_scale_flight": 0.91,
                  "check_counts": {"idle_rows": 3}}, {"csv": "b.csv", "check_counts": {}}])
    assert import_notes(data) == [
        "thrust map scale 0.9 (one per vehicle, fitted on 2 training flight(s); full command "
        "6 N), vertical residual 0.25 m/s^2 RMS",
        "a.csv: its own thrust map scale 0.91 (diagnostic), 3 idle commands clipped to zero "
        "thrust"]
