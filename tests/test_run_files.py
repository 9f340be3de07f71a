"""The files a run writes (issue 34, class 2; issue 14, failure 9): runs never overwrite runs,
provenance is true, adaptation results are in the output, every JSON file rampnet writes is
strict JSON (RFC 8259: no NaN), one flight a folder, no temp file left by a killed writer, and
files get the permissions of the umask."""
from __future__ import annotations

import ast
import hashlib
import json
import math
import os
import signal
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rampnet.cli import main
from rampnet.fileio import atomic_write
from rampnet.flightspec import FlightSpec, default_flight_folder

SRC = Path(__file__).resolve().parents[1] / "src" / "rampnet"


def strict_loads(text: str):
    """json.loads that refuses NaN / Infinity, as strict parsers (JavaScript, Go, jq) do."""
    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")
    return json.loads(text, parse_constant=refuse)


def _digest(folder: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.iterdir()
            if p.is_file() and not p.name.startswith(".")}


# ------------------------------------------------------------------ unique default folders
SPEC_CHANGES = [dict(seed=1), dict(speed=1.5), dict(controller="ideal-mpc"),
                dict(disturbances="none"), dict(trajectory="lemniscate"), dict(radius=2.0),
                dict(duration=9.0), dict(mpc={"adapt": "observer"})]


@pytest.mark.parametrize("change", SPEC_CHANGES, ids=lambda c: next(iter(c)))
def test_every_change_of_the_spec_gets_its_own_default_folder(change):
    base = FlightSpec()
    assert default_flight_folder(FlightSpec(**change), None) != default_flight_folder(base, None)
    assert default_flight_folder(base, None) == default_flight_folder(FlightSpec(), None)


def test_a_users_plant_gets_its_own_default_folder():
    s = FlightSpec()
    folders = {default_flight_folder(s, p) for p in (None, "a:make", "b:make")}
    assert len(folders) == 3


@pytest.mark.parametrize("explicit", [False, True], ids=["default-out", "--out"])
def test_a_second_flight_never_replaces_the_first(tmp_path, monkeypatch, capsys, explicit):
    """Three PID flights went to runs/fly-pid-circle, each replacing the last (issue 34)."""
    monkeypatch.chdir(tmp_path)
    out = ["--out", "here"] if explicit else []
    argv = ["fly", "--controller", "pid", "--duration", "5", "--disturbances", "none", *out]
    assert main(argv) == 0
    first = capsys.readouterr().out
    folder = Path(first.split("log:")[1].split()[0]).parent
    kept = _digest(folder)
    assert set(kept) >= {"summary.json", "flight.npz"}
    if not explicit:  # another spec: another folder, the first untouched
        assert main([*argv, "--seed", "1"]) == 0
        capsys.readouterr()
        assert len(list((tmp_path / "runs").iterdir())) == 2
    assert main(argv) == 2  # the same folder again: refused
    err = capsys.readouterr().err
    assert "--force" in err and "already there" in err
    assert _digest(folder) == kept
    assert main([*argv, "--force"]) == 0


# ------------------------------------------------------------------ provenance, adaptation
PLANTS = textwrap.dedent('''
    from rampnet.quadrotor import hummingbird
    from rampnet.sim import Disturbances, Plant

    def make_windy(seed):
        return Plant(hummingbird(), Disturbances(wind_mean=(1.5, 0.0, 0.0)), seed=seed)
''')


def test_a_users_plant_is_recorded_as_the_users_everywhere(tmp_path, monkeypatch, capsys):
    (tmp_path / "plants34.py").write_text(PLANTS)
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "f"
    assert main(["fly", "--plant", "plants34:make_windy", "--controller", "pid", "--duration",
                 "5", "--out", str(out)]) == 0  # --disturbances left at its default, paper
    text = capsys.readouterr().out
    summary = strict_loads((out / "summary.json").read_text())
    from rampnet.flightlog import FlightLog

    config = FlightLog.load(out / "flight.npz").config
    for where in (summary["disturbances"], config["disturbances"]):
        assert where == "custom: plants34:make_windy"
    assert summary["plant"] is None and "paper" not in text.split("\n")[2]
    assert "plant: custom: plants34:make_windy" in text


def test_fly_adapt_prints_the_mode_and_the_numbers_around_the_change(tmp_path, capsys):
    out = tmp_path / "f"
    assert main(["fly", "--disturbances", "clean-wind-step", "--speed", "2.5", "--duration",
                 "11", "--adapt", "observer", "--backend", "casadi", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    s = strict_loads((out / "summary.json").read_text())
    assert s["adapt"] == "observer" and s["adapt_updates"] > 0
    assert f"adaptation: observer ({s['adapt_updates']} updates" in text
    assert f"RMSE before {s['rmse_pre_change']:.4f} m, after {s['rmse_post_change']:.4f} m" \
        in text and "plant change at t = 8 s" in text


# ------------------------------------------------------------------ strict JSON
def test_json_text_writes_null_with_the_reason_for_every_non_finite_value():
    from rampnet.fileio import NULL_REASONS, json_text

    obj = {"rmse": float("nan"), "recovery_s": float("nan"), "x": [1.0, float("inf")],
           "deep": {"q": float("-inf")}, "ok": 2.5}
    back = strict_loads(json_text(obj))
    assert back["rmse"] is None and back["x"] == [1.0, None] and back["deep"]["q"] is None
    assert back["ok"] == 2.5
    reasons = back["null_reasons"]
    assert set(reasons) == {"rmse", "recovery_s", "x[1]", "deep.q"}
    assert reasons["recovery_s"] == "nan: " + NULL_REASONS["recovery_s"]
    assert reasons["x[1]"].startswith("inf")


def test_a_flight_without_a_metric_window_writes_strict_json(tmp_path, monkeypatch):
    """summary.json held NaN (issue 34); here every metric of the flight is undefined."""
    import rampnet.metrics as metrics
    from rampnet.flightspec import run_flight

    real = metrics.flight_metrics
    monkeypatch.setattr(metrics, "flight_metrics", lambda log: {
        **real(log), "rmse": math.nan, "dtw": math.nan, "solve_ms_p99": math.nan})
    res = run_flight(FlightSpec(controller="pid", duration=5.0, disturbances="none"),
                     out_dir=tmp_path, plot=False)
    s = strict_loads((tmp_path / "summary.json").read_text())
    assert s["rmse"] is None and set(s["null_reasons"]) == {"rmse", "dtw", "solve_ms_p99"}
    assert math.isnan(res.summary["rmse"])  # the Python value stays a float


def _writes_of_json(tree: ast.AST):
    """json.dumps calls whose text goes to a file: an argument of a write call."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) \
                in ("write_text", "atomic_write_text", "write"):
            for arg in node.args:
                for n in ast.walk(arg):
                    if isinstance(n, ast.Call) and getattr(n.func, "attr", "") == "dumps":
                        yield n


#: JSON files written by json.dumps on purpose: acados's own files (its reader is acados)
NOT_OURS = {"control/acados/build.py"}


def test_every_json_file_rampnet_writes_goes_through_the_strict_writer():
    """The rule: a JSON file is written from fileio.json_text (or json.dumps with
    allow_nan=False); a planted summary writer is caught."""
    def bad(source):
        return [n.lineno for n in _writes_of_json(ast.parse(source))
                if not any(k.arg == "allow_nan" and getattr(k.value, "value", True) is False
                           for k in n.keywords)]
    assert bad("atomic_write_text(p, json.dumps(summary, indent=2) + '\\n')") == [1]
    assert bad("p.write_text(json.dumps(s, allow_nan=False))") == []
    found = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        if rel not in NOT_OURS:
            found += [f"{rel}:{n}" for n in bad(path.read_text())]
    assert not found, found


def test_a_results_row_is_strict_json_on_disk_and_nan_again_when_read(tmp_path):
    """results.jsonl held NaN (strict parsers, jq among them, refuse it); on disk a
    non-finite value is null with its reason, read back it is the float it was."""
    from rampnet.experiments.store import ResultStore, load_results

    row = {"key": "a", "kind": "latency", "status": "ok", "stop_reason": "completed",
           "wall_s": math.nan, "latency": {"pinn": {"mean_s": math.inf, "runs": [1.0, math.nan]}}}
    ResultStore(tmp_path).append(row)
    line = (tmp_path / "results.jsonl").read_text()
    stored = strict_loads(line)
    assert stored["wall_s"] is None and stored["null_reasons"]["wall_s"].startswith("nan")
    back = load_results(tmp_path)[0]
    assert math.isnan(back["wall_s"]) and back["latency"]["pinn"]["mean_s"] == math.inf
    assert math.isnan(back["latency"]["pinn"]["runs"][1]) and "null_reasons" not in back
    assert not back["status"].startswith("refused")  # its checksum covers the stored form


@pytest.mark.parametrize("writer", ["airframe", "pid gains", "sweep config"])
def test_each_json_writer_writes_strict_json(tmp_path, writer):
    from rampnet.quadrotor import hummingbird

    path = tmp_path / "w.json"
    if writer == "airframe":
        from rampnet.quadrotor import save_airframe

        save_airframe(hummingbird(), path)
    elif writer == "pid gains":
        from rampnet.pid_tune import _write_json

        _write_json(path, {"gains": {}, "tuning": {"best_score": math.inf}})
    else:
        from rampnet.experiments import _write_json

        _write_json(path, {"speeds": [1.0, math.nan]})
    strict_loads(path.read_text())


# ------------------------------------------------------------ one flight a folder, no temp files, umask
def test_two_flights_on_one_out_folder_are_not_mixed(tmp_path, capsys):
    from rampnet.experiments.store import SweepLock

    out = tmp_path / "fly"
    with SweepLock(out, "flight"):  # a flight in progress there
        assert main(["fly", "--duration", "5", "--backend", "casadi", "--out", str(out)]) == 2
    assert "another flight" in capsys.readouterr().err
    assert not (out / "flight.npz").exists() and not (out / "summary.json").exists()
    assert main(["fly", "--duration", "5", "--backend", "casadi", "--out", str(out),
                 "--json"]) == 0
    assert not (out / ".lock").exists()
    import json

    from rampnet.flightlog import FlightLog

    summary = json.loads((out / "summary.json").read_text())
    log = FlightLog.load(out / "flight.npz")
    assert log.config["key"] == summary["key"]  # one flight's log beside its own summary


def test_a_killed_writer_leaves_no_temp_file_after_the_next_write(tmp_path):
    target = tmp_path / "loss.png"
    script = textwrap.dedent(f"""
        import os, signal
        from rampnet.fileio import atomic_write
        with atomic_write({str(target)!r}) as fh:
            fh.write(b"half a png")
            os.kill(os.getpid(), signal.SIGKILL)  # killed mid-plot
    """)
    res = subprocess.run([sys.executable, "-c", script], timeout=60)
    assert res.returncode == -signal.SIGKILL
    left = [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    assert len(left) == 1 and not target.exists()
    from rampnet.plots import plot_loss_curves

    plot_loss_curves({"total": [3.0, 2.0, 1.0]}, target)  # the next write of that plot
    assert target.exists()
    assert [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_files_get_the_permissions_of_the_umask(umask, tmp_path):
    from rampnet.experiments.store import ResultStore

    old = os.umask(umask)
    try:
        with atomic_write(tmp_path / "a.bin") as fh:
            fh.write(b"x")
        ResultStore(tmp_path).append({"key": "k", "status": "ok"})
    finally:
        os.umask(old)
    for name in ("a.bin", "results.jsonl"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o666 & ~umask, name


def test_a_folder_holding_a_flight_is_refused_from_python_too(tmp_path):
    """flightspec.refuse_overwrite: any one of FLIGHT_OUTPUTS marks a flight; --force (or
    an empty folder) lets it through."""
    from rampnet.errors import ConfigError
    from rampnet.flightspec import FLIGHT_OUTPUTS, refuse_overwrite

    refuse_overwrite(tmp_path, force=False)  # empty: nothing to refuse
    for name in FLIGHT_OUTPUTS:
        folder = tmp_path / name.replace(".", "-")
        folder.mkdir()
        (folder / name).write_text("x")
        with pytest.raises(ConfigError, match=f"{name} already there"):
            refuse_overwrite(folder, force=False)
        refuse_overwrite(folder, force=True)


def test_flight_notes_say_the_users_plant_the_adaptation_and_the_change():
    """flight_notes: nothing for a plain flight; a line each for the user's plant, the
    adaptation's counts and the plant change (an unmeasured value as "-")."""
    from rampnet.flightspec import flight_notes

    assert flight_notes({"adapt": "off"}) == []
    lines = flight_notes({"plant_source": "custom: m.P", "disturbances": "custom: m:p",
                          "adapt": "observer", "adapt_updates": 7, "change_time": 5.0,
                          "rmse_pre_change": 0.01, "rmse_post_change": float("nan"),
                          "recovery_s": None})
    assert lines[0] == "plant: custom: m:p (custom: m.P; not rampnet's --disturbances)"
    assert lines[1] == "adaptation: observer (7 updates, 0 resets, 0 rejected, 0 clipped)"
    assert lines[2] == ("plant change at t = 5 s: RMSE before 0.0100 m, after -, worst error "
                        "-, not recovered by the end")
