"""Issue 14, failure 9: the smaller items, one test each."""
from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import textwrap

import pytest

from rampnet.cli import main
from rampnet.errors import SEED_MAX, ConfigError
from rampnet.fileio import atomic_write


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


def test_large_seeds_are_refused_with_a_clear_error(tmp_path, capsys):
    data = tmp_path / "D.npz"
    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.quadrotor.params import hummingbird

    synthetic_dataset(300, 0.05, hummingbird(), seed=1).save(data)
    big = str(10**20)
    for argv in (["train", "knode", "--data", str(data), "--out", str(tmp_path / "m")],
                 ["collect", "--out", str(tmp_path / "c.npz")], ["fly"], ["tune-pid"],
                 ["calibrate"]):
        with pytest.raises(SystemExit) as exc:
            main([*argv, "--seed", big])
        assert exc.value.code == 2
        assert f"[0, {SEED_MAX}]" in capsys.readouterr().err
    from rampnet.flightspec import FlightSpec
    from rampnet.learning.knode_train import KnodeTrainConfig
    from rampnet.learning.gp_fit import GpConfig
    from rampnet.learning.pinn_train import TrainConfig

    for make in (lambda: TrainConfig(seed=2**40), lambda: KnodeTrainConfig(seed=2**40),
                 lambda: GpConfig(seed=2**33), lambda: FlightSpec(seed=2**63)):
        with pytest.raises(ConfigError, match="seed"):
            make()
    assert main(["train", "gp", "--data", str(data), "--out", str(tmp_path / "m.gp"),
                 "--preset", "quick", "--seed", str(SEED_MAX)]) == 0  # the largest works


@pytest.mark.parametrize("flag,value", [("--height", "1e300"), ("--radius", "1e300"),
                                        ("--speed", "1e200")])
def test_absurd_flight_sizes_are_refused(flag, value, tmp_path, capsys):
    assert main(["fly", flag, value, "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err
    assert flag.lstrip("-") in err and "Traceback" not in err
    assert not (tmp_path / "f" / "summary.json").exists()


def test_rate_mismatch_names_the_control_rate(tmp_path, capsys):
    assert main(["fly", "--control-rate", "300", "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err
    assert "control_rate" in err and "sim_rate = 500 Hz" in err and "duration" not in err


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
