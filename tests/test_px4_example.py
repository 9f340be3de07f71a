"""examples/px4_log/run.py from end to end (slow): the shared PX4 SITL log imported with
``rampnet import --ulog``, pinn, pinn-id, knode and gp trained, their open-loop errors
tabulated beside nominal's by ``rampnet evaluate``."""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "px4_log" / "run.py"


@pytest.mark.slow
def test_px4_log_example_runs_and_tabulates_every_model(tmp_path):
    spec = importlib.util.spec_from_file_location("px4_log_run", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(["--out", str(tmp_path), "--max-epochs", "20"]) == 0
    doc = json.loads((tmp_path / "evaluate" / "evaluate.json").read_text())
    rmse = {m: e["rmse"] for m, e in doc["overall"].items()}
    assert set(rmse) == {"nominal", "pinn", "pinn-id", "knode", "gp"}
    assert doc["horizon_steps"] == 5 and doc["kinds"]["pinn-id"] == "pinn-id"
    assert all(v is not None and v >= 0 for r in rmse.values() for g in r.values() for v in g)
    # errors grow with the horizon for nominal (an open-loop drift, not a constant)
    assert rmse["nominal"]["position"][4] > rmse["nominal"]["position"][0]
    table = (tmp_path / "results.md").read_text()
    assert "| pinn-id | 5 (0.5 s) |" in table
