"""examples/px4_log/run.py from end to end (slow): the shared PX4 SITL log imported with
``rampnet import --ulog``, pinn, pinn-id, knode and gp trained, their open-loop errors
tabulated beside nominal's."""
from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "px4_log" / "run.py"


@pytest.mark.slow
def test_px4_log_example_runs_and_tabulates_every_model(tmp_path):
    spec = importlib.util.spec_from_file_location("px4_log_run", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(["--out", str(tmp_path), "--max-epochs", "20"]) == 0
    table = (tmp_path / "results.md").read_text()
    rows = {}
    for line in table.splitlines():
        m = re.match(r"\| (\S+) \| (\d+) \| (\S+) \| (\S+) \| (\S+) \| (\S+) \| (\d+) \|", line)
        if m:
            rows[(m.group(1), int(m.group(2)))] = [float(v) for v in m.groups()[2:6]]
    assert {k for k, _ in rows} == {"nominal", "pinn", "pinn-id", "knode", "gp"}
    assert all(all(v >= 0 for v in r) for r in rows.values())
    # errors grow with the horizon for nominal (an open-loop drift, not a constant)
    assert rows[("nominal", 5)][0] > rows[("nominal", 1)][0]
