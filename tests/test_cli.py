"""The rampnet command line: summaries, files, exit codes."""
import json
import subprocess
import sys

import numpy as np
import pytest

from helpers import patch_everywhere
from rampnet.cli import main
from rampnet.flightlog import FlightLog

KEYS = {"rmse", "dtw", "solve_ms_median", "solve_ms_p99", "failures", "wall_s", "status"}


def test_fly_json_summary_and_files(tmp_path, capsys):
    code = main(["fly", "--disturbances", "none", "--duration", "8", "--out", str(tmp_path),
                 "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert KEYS <= summary.keys()
    assert summary["status"] == "ok" and summary["rmse"] < 0.02
    log = FlightLog.load(tmp_path / "flight.npz")
    err = np.linalg.norm(log.x[:, :3] - log.x_ref[:, :3], axis=1)[log.t >= log.metric_start]
    assert summary["rmse"] == pytest.approx(np.sqrt(np.mean(err**2)), rel=1e-12)
    assert (tmp_path / "flight.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "summary.json").read_text())["key"] == summary["key"]


def test_unflyable_reference_exits_2_with_the_numbers(capsys):
    assert main(["fly", "--speed", "12.5"]) == 2
    err = capsys.readouterr().err
    assert "33.5 m/s^2" in err and "53.0 m/s^2" in err and "Traceback" not in err


@pytest.mark.parametrize("argv", [["fly", "--radius", "-3"], ["fly", "--speed", "0"],
                                  ["fly", "--controller", "magic"], ["fly", "--nodes", "1"],
                                  ["fly", "--disturbances", "storm"]])
def test_bad_arguments_exit_2_without_traceback(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        code = main(argv)
        raise SystemExit(code)
    assert exc.value.code == 2
    assert "Traceback" not in capsys.readouterr().err


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "rampnet.cli", "fly", "--speed", "12.5"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "infeasible" in out.stderr


def test_flight_log_refuses_damaged_files(tmp_path):
    from rampnet.errors import ModelFileError
    from rampnet.flightspec import FlightSpec, run_flight

    path = run_flight(FlightSpec(disturbances="none", duration=5.0), out_dir=tmp_path,
                      plot=False).log_path
    assert FlightLog.load(path).status == "ok"
    blob = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(blob[: len(blob) // 2])
    with pytest.raises(ModelFileError):
        FlightLog.load(tmp_path / "cut.npz")
    log = FlightLog.load(path)
    log.x[10, 0] += 1e-9  # same structure, other numbers: the checksum must notice
    np.savez_compressed(tmp_path / "forged.npz", meta=np.load(path)["meta"],
                        **{k: getattr(log, k) for k in FlightLog.ARRAYS})
    with pytest.raises(ModelFileError, match="checksum"):
        FlightLog.load(tmp_path / "forged.npz")


def test_collect_named_datasets_and_overrides(monkeypatch, tmp_path):
    """``rampnet collect --dataset D-wide`` flies D's circles also at Fig. 6's speeds;
    --radii/--speeds override a named dataset; an unknown name exits 2."""
    import rampnet.collect as collect_mod
    from rampnet.collect import CollectConfig

    seen = []

    def fake_collect(config, progress=False, plant_factory=None):
        assert plant_factory is None  # no --plant: rampnet's own plant
        seen.append(config)
        raise SystemExit(0)

    patch_everywhere(monkeypatch, collect_mod, "collect", fake_collect)
    for argv in (["--dataset", "D-wide"], ["--dataset", "D-wide", "--speeds", "2,3"], []):
        with pytest.raises(SystemExit):
            main(["collect", "--out", str(tmp_path / "D.npz"), *argv])
    wide, override, default = seen
    assert wide.speeds[-3:] == (2.5, 5.0, 7.5) and wide.radii == (3.0, 4.0)
    assert override.speeds == (2.0, 3.0)
    assert default == CollectConfig()
    with pytest.raises(SystemExit) as exc:
        main(["collect", "--dataset", "nowhere"])
    assert exc.value.code == 2
