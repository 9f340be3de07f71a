"""Issue 31 item 3: data checks that pass real data and refuse broken data.

The flight is the test plant of test_log_import.py (nominal ODE + linear drag under a PD
hover controller with excitation, RK4 at 1 ms, logged at 100 Hz), yawed by 1.2 rad so that a
body/world rate swap shows. It is degraded the way real logs are: a quaternion quantised to
1e-4, 0.5 mm position and 0.01 rad/s rate noise, ~15 % held samples (a logger re-sending the
previous row), velocities 8 % too large (an estimator's scale), three 0.3 m position jumps
(estimator resets), motor commands as PWM with spikes to full command and to idle below the
range. It must import and train; with a layout mistake it must be refused, naming it.
"""
from __future__ import annotations

import logging
import re

import numpy as np
import pytest
from test_log_import import AF, T, _csv, _log_rows

from rampnet.cli import main
from rampnet.errors import ConfigError
from rampnet.learning.check_profiles import (PROFILES, parse_checks, rules_for,
                                             settings_of)
from rampnet.learning.dataset import TransitionDataset, synthetic_dataset
from rampnet.learning.log_clean import bridge_held, steps_over
from rampnet.learning.log_import import import_logs
from rampnet.learning.validate import DataCheckError, DataRules, _qmul, validate_dataset

RESETS = (300, 700, 1000)  # rows where the position jumps by 0.3 m (and stays)
N_IDLE = 4
MAP_SCALE = 0.9  # the true thrust map: T = 0.9 T_max c^2


def _yawed(x, angle=1.2):
    from rampnet.quadrotor.quaternion import quat_rotate, rotvec_to_quat

    x = x.copy()
    yaw = rotvec_to_quat(np.array([[0.0, 0.0, angle]]))[0]
    x[:, 3:7] = _qmul(np.broadcast_to(yaw, (len(x), 4)), x[:, 3:7])
    x[:, 0:3] = np.stack(quat_rotate(yaw, x[:, 0:3].T), axis=1)
    x[:, 7:10] = np.stack(quat_rotate(yaw, x[:, 7:10].T), axis=1)
    return x


@pytest.fixture(scope="module")
def flight():
    t, x, u = _log_rows(duration=12.0)
    return t, _yawed(x), u


def _degrade(t, x, u, mistake=None, seed=7, held_share=0.15, v_scale=1.08):
    """(x, pwm, held rows) of the degraded log; ``mistake`` adds one layout mistake."""
    from rampnet.quadrotor.quaternion import quat_rotate

    rng = np.random.default_rng(seed)
    x = x.copy()
    if mistake == "world_rates":  # world-frame rates written where body rates belong
        x[:, 10:13] = np.stack(quat_rotate(x[:, 3:7].T, x[:, 10:13].T), axis=1)
    x[:, 7:10] *= v_scale
    x[:, 0:3] += 5e-4 * rng.normal(size=(len(t), 3))
    x[:, 10:13] += 0.01 * rng.normal(size=(len(t), 3))
    for i in RESETS:
        x[i:, 0] += 0.3
    x[:, 3:7] = np.round(x[:, 3:7], 4)
    if mistake == "xyzw":
        x[:, 3:7] = x[:, [4, 5, 6, 3]]
    elif mistake == "degrees":
        x[:, 10:13] = np.degrees(x[:, 10:13])
    held = rng.random(len(t)) < held_share
    held[0] = held[-1] = False
    for i in np.flatnonzero(held):
        x[i] = x[i - 1]
    pwm = 1000 + 1000 * np.sqrt(u / (MAP_SCALE * AF.max_thrusts))
    rows = rng.choice(np.arange(1, len(t) - 1), 6 + N_IDLE, replace=False)
    for n, i in enumerate(rows):
        pwm[i, rng.integers(4)] = 2000.0 if n < 6 else 900.0
    return x, pwm, held


def _write(tmp_path, name, t, x, pwm):
    return _csv(tmp_path / name, t, x, pwm, inputs=("m0", "m1", "m2", "m3"))


def _import(csv, out, *extra):
    return main(["import", "--csv", str(csv), "--dt", "0.05", "--command-range", "1000,2000",
                 "--out", str(out), *extra])


def test_a_degraded_real_like_flight_imports_and_trains(flight, tmp_path, capsys):
    t, x, u = flight
    xd, pwm, held = _degrade(t, x, u)
    assert 0.05 <= held.mean() <= 0.25
    out = tmp_path / "D.npz"
    assert _import(_write(tmp_path, "deg.csv", t, xd, pwm), out) == 0
    text = capsys.readouterr().out
    assert f"{int(held.sum())} held samples bridged" in text, text
    assert f"{N_IDLE} idle commands clipped to zero thrust" in text
    data = TransitionDataset.load(out)
    counts = data.flights[0]["check_counts"]
    assert counts["held_rows_bridged"] == held.sum() and counts["idle_rows"] == N_IDLE
    # the velocity scale is measured (the positions' derivative against the logged one)
    assert counts["velocity_scale"] == pytest.approx(1.08, abs=0.01)
    # each 0.3 m reset breaks the one grid step across it: dropped, nothing else
    assert len(RESETS) <= counts["dropped_time_consistency"] <= 2 * len(RESETS)
    clean = import_logs([_csv(tmp_path / "clean.csv", t, x, u)], T, AF)[0]
    assert len(clean) - len(data) == counts["dropped_time_consistency"]
    # every transition kept is one of the clean flight's, up to the quantisation (5e-5),
    # the bridged held samples and the noise: its attitude within 1e-3 of one clean row's
    near = np.abs(data.x[:, None, 3:7] - clean.x[None, :, 3:7]).max(axis=2).min(axis=1)
    assert near.max() < 1e-3
    # the trainer re-runs the same checks (stored with the dataset) and trains
    assert data.meta["checks"] == {"profile": "default", "overrides": {}}
    model = tmp_path / "m.gp"
    assert main(["train", "gp", "--data", str(out), "--out", str(model),
                 "--preset", "quick"]) == 0
    said = capsys.readouterr().out
    assert model.exists() and "worse than the nominal" not in said, said


@pytest.mark.parametrize("mistake, match", [
    ("xyzw", r"rule 'attitude_kinematics'.*likely quaternion order \[x, y, z, w\]"),
    ("degrees", r"rule 'attitude_kinematics'.*likely rates in deg/s"),
    ("world_rates", r"rule 'attitude_kinematics'.*likely world-frame rates"),
])
def test_the_degraded_flight_with_a_layout_mistake_is_refused_by_name(flight, mistake, match,
                                                                      tmp_path, capsys):
    t, x, u = flight
    xd, pwm, _ = _degrade(t, x, u, mistake)
    out = tmp_path / "D.npz"
    assert _import(_write(tmp_path, f"{mistake}.csv", t, xd, pwm), out) == 2
    err = capsys.readouterr().err
    assert re.search(match, err) and f"{mistake}.csv" in err, err
    assert re.search(r"at line \d+ \(t = [\d.]+ s\)", err), err  # the file's own line, time
    assert not out.exists()


def test_x_next_a_step_ahead_is_refused_by_every_trainer(flight, tmp_path, capsys):
    t, x, u = flight
    xd, pwm, _ = _degrade(t, x, u)
    data = import_logs([_write(tmp_path, "deg.csv", t, xd, pwm)], T, AF,
                       command_range=(1000, 2000))[0]
    shifted = TransitionDataset(data.x[:-1], data.u[:-1], data.x_next[1:], T, AF, data.meta)
    path = shifted.save(tmp_path / "shifted.npz")
    assert main(["train", "gp", "--data", str(path), "--out", str(tmp_path / "m.gp"),
                 "--preset", "quick"]) == 2
    err = capsys.readouterr().err
    assert re.search(r"rule 'time_consistency'.*x_next is not the next state \(1\.\d+ steps "
                     r"ahead of x\)", err), err


def test_a_velocity_scale_is_named_as_such_and_positions_can_replace_it(flight, tmp_path,
                                                                       capsys):
    """Velocities 1.3 x the positions' derivative on a right clock: refused (beyond 20 %)
    as a velocity scale, not a clock ("recorded at" is what a wrong clock is told);
    --velocity positions imports the same log with the scale gone (central differences:
    the velocity error is h^2/6 |jerk|, ~1e-4 m/s here)."""
    t, x, u = flight
    xs = x.copy()
    xs[:, 7:10] *= 1.3
    csv = _csv(tmp_path / "fast.csv", t, xs, u)
    assert main(["import", "--csv", str(csv), "--dt", "0.05", "--out",
                 str(tmp_path / "D.npz")]) == 2
    err = capsys.readouterr().err
    assert re.search(r"rule 'time_consistency'.*the clock is right and the velocities are "
                     r"1\.(29|30)\d* x the positions' derivative.*--velocity positions", err), err
    assert "recorded at" not in err
    assert main(["import", "--csv", str(csv), "--dt", "0.05", "--velocity", "positions",
                 "--out", str(tmp_path / "D.npz")]) == 0
    counts = TransitionDataset.load(tmp_path / "D.npz").flights[0]["check_counts"]
    assert counts["velocity_scale"] == pytest.approx(1.0, abs=0.005)
    assert counts["velocity"] == "positions"


def test_one_pass_names_every_failing_file_and_rule(flight, tmp_path, capsys):
    t, x, u = flight
    good = _write(tmp_path, "good.csv", t, *_degrade(t, x, u)[:2])
    quat = _write(tmp_path, "quat.csv", t, *_degrade(t, x, u, "xyzw")[:2])
    deg = _write(tmp_path, "deg.csv", t, *_degrade(t, x, u, "degrees")[:2])
    broken = tmp_path / "broken.csv"
    broken.write_text("t,px\n0,1\n")
    args = ["import", "--dt", "0.05", "--command-range", "1000,2000",
            "--out", str(tmp_path / "D.npz")]
    for p in (good, quat, broken, deg):
        args += ["--csv", str(p)]
    assert main(args) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert re.search(r"checks failed in 3 flights:$", lines[0]), err
    named = {name: [ln for ln in lines[1:] if f"import: {name}:" in ln]
             for name in ("quat.csv", "deg.csv", "broken.csv", "good.csv")}
    assert any("likely quaternion order" in ln for ln in named["quat.csv"])
    assert any("likely rates in deg/s" in ln for ln in named["deg.csv"])
    assert any("CSV columns" in ln for ln in named["broken.csv"])
    assert not named["good.csv"], err


def test_held_samples_are_bridged_and_a_long_hole_splits_the_flight(flight):
    t, x, u = flight
    # a run of 3 held rows (40 ms fresh to fresh) is bridged by the grid's interpolation: the
    # held values are the clean log's to its interpolation error (velocity linear over 40 ms:
    # h^2/8 |jerk|, < 1e-3 m/s here)
    xh = x.copy()
    xh[501:504] = xh[500]
    bridged, kept, info = bridge_held(t, xh, 0.1, 0.5)
    assert kept == len(t) and info["held_rows"] == 3 and not info["unbridged"]
    np.testing.assert_allclose(bridged[501:504, 7:13], x[501:504, 7:13], atol=1e-3)
    np.testing.assert_allclose(bridged[501:504, 0:3], x[501:504, 0:3], atol=1e-5)
    # 0.3 s without a fresh sample: not bridged; the grid steps over it dropped
    xh[601:630] = xh[600]
    _, _, info = bridge_held(t, xh, 0.1, 0.5)
    (a, b), = info["unbridged"]
    assert (a, b) == (t[600], t[630])
    over = steps_over(t[0], T, 240, info["unbridged"])
    # steps [0.05 k, 0.05 (k + 1)] that overlap (6.0, 6.3): k = 120..125
    np.testing.assert_array_equal(np.flatnonzero(over), np.arange(120, 126))
    # a frozen logger (60 % of the rows repeat) is refused, named
    frozen = x.copy()
    frozen[1::5] = frozen[0::5][:len(frozen[1::5])]
    frozen[2::5] = frozen[1::5][:len(frozen[2::5])]
    frozen[3::5] = frozen[2::5][:len(frozen[3::5])]
    with pytest.raises(ConfigError, match=r"rule 'held_samples' = '720 of 1201 rows "
                                          r"\(60\.0%\)'.*max_held_fraction"):
        bridge_held(t, frozen, 0.1, 0.5)


@pytest.fixture(scope="module")
def good():
    return synthetic_dataset(600, T, AF, seed=5)


def _jumped(good, rows):
    xn = good.x_next.copy()
    xn[rows, 0] += 0.3  # a 0.3 m position jump in these transitions (resets, glitches)
    return TransitionDataset(good.x, good.u, xn, T, AF)


def test_rows_past_a_limit_are_dropped_up_to_a_share_then_the_flight_is_refused(good):
    rng = np.random.default_rng(1)
    few = np.sort(rng.choice(len(good), 30, replace=False))  # 5 %
    seen = validate_dataset(_jumped(good, few))
    np.testing.assert_array_equal(np.flatnonzero(~seen["keep"]), few)
    assert seen["dropped"]["time_consistency"] == 30
    # the old rule (the worst row decides) is the strict profile
    with pytest.raises(ConfigError, match=r"rule 'time_consistency' = '30 of 600 rows"):
        validate_dataset(_jumped(good, few), rules=rules_for("strict"))
    many = np.sort(rng.choice(len(good), 90, replace=False))  # 15 %
    with pytest.raises(ConfigError, match=r"'90 of 600 rows \(15\.0%\)'.*all but 10%"):
        validate_dataset(_jumped(good, many))
    seen = validate_dataset(_jumped(good, many), rules=rules_for("lenient"))
    assert (~seen["keep"]).sum() == 90
    seen = validate_dataset(_jumped(good, many),
                            rules=rules_for("default", parse_checks(["max_bad_fraction=0.2"])))
    assert (~seen["keep"]).sum() == 90


def test_trainers_re_run_the_checks_with_the_settings_given_or_stored(good, tmp_path,
                                                                     capsys):
    many = np.sort(np.random.default_rng(2).choice(len(good), 90, replace=False))
    bad = _jumped(good, many)
    plain = bad.save(tmp_path / "plain.npz")
    out = tmp_path / "m.gp"
    assert main(["train", "gp", "--data", str(plain), "--out", str(out),
                 "--preset", "quick"]) == 2
    assert "rule 'time_consistency'" in capsys.readouterr().err and not out.exists()
    assert main(["train", "gp", "--data", str(plain), "--out", str(out), "--preset",
                 "quick", "--check", "max_bad_fraction=0.2"]) == 0
    capsys.readouterr()
    stored = TransitionDataset(bad.x, bad.u, bad.x_next, T, AF,
                               {"checks": settings_of("lenient", {})})
    path = stored.save(tmp_path / "lenient.npz")
    assert main(["train", "gp", "--data", str(path), "--out", str(tmp_path / "l.gp"),
                 "--preset", "quick"]) == 0
    assert main(["train", "gp", "--data", str(path), "--out", str(tmp_path / "s.gp"),
                 "--preset", "quick", "--checks", "strict"]) == 2


def test_idle_commands_below_the_range_are_clipped_and_counted(flight, tmp_path, capsys):
    t, x, u = flight
    pwm = 1000 + 1000 * np.sqrt(u / (MAP_SCALE * AF.max_thrusts))
    pwm[10:13, 2] = 620.0  # idle below 1000 (the PWM 620-1999)
    csv = _write(tmp_path, "idle.csv", t, x, pwm)
    assert _import(csv, tmp_path / "D.npz") == 0
    assert "3 idle commands clipped to zero thrust" in capsys.readouterr().out
    # below min_command (normalised; -1 = 0 us with 1000,2000) the range itself is wrong
    assert _import(csv, tmp_path / "E.npz", "--check", "min_command=-0.2") == 2
    assert re.search(r"at row 10 \(line \d+\).*idle commands down to 800",
                     capsys.readouterr().err)


def test_each_warning_is_said_once_per_dataset_with_its_flights(flight, tmp_path, caplog):
    t, x, u = flight
    paths = []
    for i in range(3):
        xd, pwm, _ = _degrade(t, x, u, seed=10 + i)
        paths.append(_write(tmp_path, f"f{i}.csv", t, xd, pwm))
    with caplog.at_level(logging.WARNING, logger="rampnet.learning.validate"):
        import_logs(paths, T, AF, command_range=(1000, 2000))
    said = [r.getMessage() for r in caplog.records]
    velocity = [m for m in said if "x the positions' derivative" in m]
    assert len(velocity) == 1 and "3 flights: f0.csv 1.08, f1.csv 1.08, f2.csv 1.08" in \
        velocity[0], said
    assert len(said) == len(set(m.split(":")[1] for m in said))  # one line per kind
    assert all(str(tmp_path) not in m for m in said)  # file names, not the paths


def test_check_settings_refuse_unknown_rules_and_bad_values():
    with pytest.raises(ConfigError, match=r"max_bad_fractoin.*one of min_transitions, "):
        parse_checks(["max_bad_fractoin=0.2"])
    with pytest.raises(ConfigError, match="a fraction in"):
        parse_checks(["max_bad_fraction=2"])
    with pytest.raises(ConfigError, match="LO,HI"):
        parse_checks(["thrust_scale_range=0.5"])
    with pytest.raises(ConfigError, match="RULE=VALUE"):
        parse_checks(["max_bad_fraction"])
    with pytest.raises(ConfigError, match="strict, lenient|default, strict"):
        rules_for("loose")
    assert rules_for("default") == DataRules()
    assert rules_for("default", {"thrust_scale_range": "0.4,2.5"}).thrust_scale_range == \
        (0.4, 2.5)
    for name, values in PROFILES.items():  # every profile's value is a field, in range
        rules_for(name, values)


def test_every_limit_is_documented_with_its_default_and_profiles():
    """docs/data-checks.md has a row per DataRules field: its default, its strict and
    lenient values (- where the profile keeps the default)."""
    import dataclasses
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "data-checks.md").read_text()
    rows = {m[0]: m[1:] for m in re.findall(
        r"^\| `(\w+)` \| `([^`]*)` \| ([^|]*) \| ([^|]*) \|", text, re.M)}

    def shown(v):
        return ",".join(f"{a:g}" for a in v) if isinstance(v, tuple) else f"{v:g}"

    for f in dataclasses.fields(DataRules):
        assert f.name in rows, f"docs/data-checks.md: no row for {f.name}"
        default, strict, lenient = (c.strip().strip("`") for c in rows[f.name])
        assert default == shown(f.default), (f.name, default)
        for cell, name in ((strict, "strict"), (lenient, "lenient")):
            want = PROFILES[name].get(f.name)
            assert cell == ("-" if want is None else shown(want)), (f.name, name, cell)


def test_one_failure_reads_as_its_rule_and_many_are_listed_within_the_message_limit():
    from rampnet.errors import MESSAGE_MAX
    from rampnet.learning.validate import Failure

    one = Failure("a.csv", "speed", 31.0, "<= 30 m/s")
    assert str(DataCheckError("import", [one])) == str(
        ConfigError("import: a.csv: rule 'speed'", 31.0, "<= 30 m/s"))
    many = [Failure(f"f{i:02d}.csv", "speed", 31.0, "<= 30 m/s " + "x" * 300)
            for i in range(40)]
    text = str(DataCheckError("import", many))
    lines = text.splitlines()
    assert lines[0] == "import: 40 checks failed in 40 flights:"
    assert len(text) <= MESSAGE_MAX and re.search(r"\.\.\. and (\d+) more", lines[-1])
    shown = int(re.search(r"and (\d+) more", lines[-1]).group(1))
    assert len(lines) - 2 + shown == 40  # every failure shown or counted, none cut
    assert all(ln.startswith("  - import: f") and "rule 'speed' = 31.0" in ln
               for ln in lines[1:-1])


def test_simulated_data_is_judged_as_before_nothing_dropped(caplog):
    """The default profile on this project's simulated data: every row kept, no warning (the
    stored fixture and the synthetic plant; the disturbed collect is in test_log_import.py)."""
    from pathlib import Path

    fixture = TransitionDataset.load(Path(__file__).parent / "fixtures" / "dataset.npz")
    for data in (fixture, synthetic_dataset(2000, T, AF, seed=1)):
        with caplog.at_level(logging.WARNING, logger="rampnet.learning.validate"):
            seen = validate_dataset(data)
        assert seen["keep"].all() and not any(seen["dropped"].values())
        assert not caplog.records, caplog.text
        # the old worst-row rules (strict) pass too: nothing is past a row limit
        validate_dataset(data, rules=rules_for("strict"))


def test_the_degraded_flight_imports_with_velocities_from_the_positions(flight, tmp_path):
    t, x, u = flight
    xd, pwm, _ = _degrade(t, x, u)
    out = tmp_path / "D.npz"
    assert _import(_write(tmp_path, "deg.csv", t, xd, pwm), out, "--velocity", "positions") == 0
    counts = TransitionDataset.load(out).flights[0]["check_counts"]
    # the 8 % scale is gone; each reset now also spikes the derived velocity (0.3 m over
    # 20 ms): the steps around it are dropped, still a few rows
    assert counts["velocity_scale"] == pytest.approx(1.0, abs=0.01)
    assert len(RESETS) <= counts["dropped_time_consistency"] <= 3 * len(RESETS)


def test_chosen_checks_are_the_profile_and_items_or_none():
    """chosen_checks: (None, None) when neither --checks nor --check is given (a trainer then
    re-runs the dataset's own); else rules_for / settings_of of the profile (default:
    "default") and the parsed items."""
    from rampnet.learning.check_profiles import chosen_checks, settings_of

    assert chosen_checks(None, None) == (None, None) == chosen_checks(None, [])
    rules, settings = chosen_checks(None, ["max_bad_fraction=0.2"])
    assert rules == rules_for("default", {"max_bad_fraction": 0.2})
    assert settings == settings_of("default", {"max_bad_fraction": 0.2})
    assert chosen_checks("strict", None) == (rules_for("strict"), settings_of("strict", {}))
    with pytest.raises(ConfigError, match="--checks"):
        chosen_checks("loose", None)


@pytest.fixture(scope="module")
def pid_log(tmp_path_factory):
    """A rampnet PID flight's log at its 100 Hz control rate (rates that vary within 0.05 s)."""
    from rampnet.flight import fly
    from rampnet.flightspec import FlightSpec

    spec = FlightSpec(controller="pid", trajectory="circle", radius=3.0, speed=1.0,
                      duration=8.0)
    b = spec.build()
    log = fly(b.controller, b.plant, b.trajectory, control_rate=spec.control_rate,
              duration=spec.duration)
    return np.asarray(log.t), np.asarray(log.x), np.asarray(log.u)


def test_attitude_kinematics_are_judged_at_the_logs_own_rate(pid_log, tmp_path, caplog):
    """The rule: a layout mistake breaks the attitude kinematics at every rate, rates that
    vary within dt only on the coarse grid. A rampnet PID log (100 Hz) resampled to 0.05 s
    disagrees on the grid (> 0.5) but not at its own rate: it imports, says why, and its
    dataset re-validates; the same log with its quaternion written [x, y, z, w] is refused."""
    from rampnet.learning.dataset import write_log_csv
    from rampnet.learning.log_import import import_log
    from rampnet.learning.validate import LOG_RATE_KINEMATICS, attitude_kinematics

    t, x, u = pid_log
    q = x[:, 3:7]
    s = int(round(T / (t[1] - t[0])))
    grid = attitude_kinematics(q[:-s:s], q[s::s], x[:-s:s, 10:13], x[s::s, 10:13], T)["rel"]
    own = attitude_kinematics(q[:-1], q[1:], x[:-1, 10:13], x[1:, 10:13], t[1] - t[0])["rel"]
    assert grid > DataRules().max_kinematic_rel >= own  # the case the rule is for
    with caplog.at_level(logging.WARNING, logger="rampnet"):
        data = import_log(write_log_csv(tmp_path / "pid.csv", t, x, u), T, AF)
    assert data.flights[0][LOG_RATE_KINEMATICS] == pytest.approx(own, rel=0.05)
    assert any("the rates vary within dt" in r.getMessage() for r in caplog.records)
    data.save(tmp_path / "pid.npz")
    validate_dataset(TransitionDataset.load(tmp_path / "pid.npz"), AF)  # a trainer's re-check
    # the grid's verdict alone (no log rate recorded, or not a number) refuses it, as before
    for edited in ("0.1", float("nan"), True, None):
        data.flights[0][LOG_RATE_KINEMATICS] = edited
        with pytest.raises(DataCheckError, match="attitude_kinematics"):
            validate_dataset(data, AF)
    del data.flights[0][LOG_RATE_KINEMATICS]
    with pytest.raises(DataCheckError, match="attitude_kinematics"):
        validate_dataset(data, AF)
    wrong = x.copy()
    wrong[:, 3:7] = x[:, [4, 5, 6, 3]]
    with pytest.raises(DataCheckError, match=r"attitude_kinematics.*\[x, y, z, w\]"):
        import_log(write_log_csv(tmp_path / "xyzw.csv", t, wrong, u), T, AF)
