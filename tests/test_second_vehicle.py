"""examples/second_vehicle/run.py from end to end (slow): a 2.5 kg X-frame's synthetic logger
CSV imported, the three models trained for its airframe, every controller flown on it."""
import json
import logging
import runpy
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "second_vehicle" / "run.py"


@pytest.mark.slow
def test_second_vehicle_example_runs_and_the_learned_models_fly(tmp_path, monkeypatch, caplog):
    monkeypatch.setattr(sys, "argv", [str(EXAMPLE), "--out", str(tmp_path)])
    with caplog.at_level(logging.INFO), pytest.raises(SystemExit) as done:
        runpy.run_path(str(EXAMPLE), run_name="__main__")
    assert done.value.code == 0
    # warnings said once, with counts (issue 34): none per step, none about its own design
    # (the clock drift's thrust change inside a step is said as expected, with why)
    warned = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(warned) <= 1, [r.getMessage()[:200] for r in warned]
    assert all("inside a step" not in r.getMessage() for r in warned)
    said = [ln for r in warned for ln in r.getMessage().splitlines()[1:]]
    assert len(said) == len(set(said))
    rows = json.loads((tmp_path / "results.json").read_text())
    assert {r["controller"] for r in rows} == {"nominal-mpc", "ideal-mpc", "pid", "ramp-net",
                                               "knode-mpc", "gp-mpc"}
    assert all(r["status"] == "ok" and r["failures"] == 0 for r in rows)  # no crash, no fault
    for ref in {r["trajectory"] for r in rows}:
        rmse = {r["controller"]: r["rmse"] for r in rows if r["trajectory"] == ref}
        assert rmse["ideal-mpc"] < 0.2 * rmse["nominal-mpc"]
        # the learned models beat nominal on the vehicle's disturbed plant (measured 39-83 %
        # of nominal's RMSE; examples/second_vehicle/README.md)
        for learned in ("ramp-net", "knode-mpc", "gp-mpc"):
            assert rmse[learned] < 0.95 * rmse["nominal-mpc"], (ref, learned, rmse)
    data = (tmp_path / "D.npz")
    from rampnet.learning.dataset import TransitionDataset
    from rampnet.quadrotor import load_airframe

    assert TransitionDataset.load(data).airframe == load_airframe(EXAMPLE.parent / "x_frame.toml")
