"""The notebook route: one-line reprs that name the key numbers (never arrays), and
examples/quickstart.py run whole as a script (slow)."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import SRC, child_env

from rampnet.flightlog import FlightLog
from rampnet.flightspec import FlightResult, FlightSpec, run_flight
from rampnet.learning.dataset import TransitionDataset
from rampnet.metrics import flight_metrics
from rampnet.registry import Trained, train

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures"
LIMIT = 200


def _one_line(text: str) -> str:
    assert "\n" not in text and len(text) < LIMIT, text
    assert "array(" not in text and "[" not in text, text   # no array dumped
    return text


def _number_after(text: str, word: str) -> float:
    return float(re.search(rf"{word} ([-+0-9.eE]+|nan)", text).group(1))


def _crashed_log(K: int = 300, nan_from: int = 250) -> FlightLog:
    rng = np.random.default_rng(1)
    t = np.arange(K) * 0.01
    x_ref = np.zeros((K, 13))
    x_ref[:, 0], x_ref[:, 2], x_ref[:, 3] = t, 1.0, 1.0
    x = x_ref + np.pad(0.1 * rng.normal(size=(K, 3)), ((0, 0), (0, 10)))
    x[nan_from:, :3] = np.nan                                  # a diverged tail
    fallback = np.zeros(K, dtype=int)
    fallback[[5, 50, 60]] = [1, 2, 1]
    return FlightLog(t=t, x=x, u=np.full((K, 4), 1.7), x_ref=x_ref, solve_ms=np.ones(K),
                     fallback=fallback, status="crashed", event="ground contact",
                     event_time=2.5, metric_start=0.5,
                     config={"controller": "nominal-mpc", "trajectory": "line"})


def test_flightlog_repr_names_steps_status_and_the_metrics_rmse():
    log = _crashed_log()
    text = _one_line(repr(log))
    assert text.startswith("FlightLog(nominal-mpc on line: 300 steps over 2.99 s, crashed "
                           "(ground contact)")
    assert "3 fallback steps" in text
    # the RMSE window is flight_metrics' (a second implementation): finite prefix, t >= start
    rmse = flight_metrics(log)["rmse"]
    assert _number_after(text, "rmse") == pytest.approx(rmse, rel=1e-3)
    assert log.position_rmse() == pytest.approx(rmse, rel=1e-12)


def test_flightlog_repr_of_a_saved_flight_and_of_an_empty_window():
    expected = json.loads((FIXTURES / "expected.json").read_text())
    log = FlightLog.load(FIXTURES / "flightlog.npz")
    text = _one_line(repr(log))
    assert f"{expected['flightlog_len']} steps" in text and ", ok," in text
    # the recorded RMSE as the repr prints it (4 significant digits: far coarser than any
    # machine's rounding of the recorded value)
    shown = f"rmse {expected['flightlog_rmse']:.4g} m"
    assert shown in text  # recorded-exact: a 4-digit rendering of the recorded number
    early = _crashed_log(nan_from=10)                          # crashed before metric_start
    assert "rmse nan m" in _one_line(repr(early)) and np.isnan(early.position_rmse())


def test_dataset_repr_names_size_step_and_flights():
    data = TransitionDataset.load(FIXTURES / "dataset.npz")
    text = _one_line(repr(data))
    assert f"({len(data)} transitions over dt = {data.dt:g} s, {len(data.flights)} flights" \
           in text and data.airframe.name in text
    both = TransitionDataset.concatenate([data, data])
    assert f"({2 * len(data)} transitions" in _one_line(repr(both))


@pytest.mark.parametrize("kind,opts", [
    ("gp", dict(n_points=4, per_bin=2)),
    ("pinn", dict(n_points=60, hidden=(8, 8), max_epochs=3, patience=2)),
])
def test_trained_repr_names_the_summary_numbers(tmp_path, kind, opts):
    trained = train(kind, FIXTURES / "dataset.npz", tmp_path / f"{kind}.safetensors",
                    preset="quick", seed=0, progress=False, **opts)
    text = _one_line(repr(trained))
    s = trained.summary
    assert text.startswith(f"Trained({kind} -> {kind}.safetensors: {s['n_data']} transitions")
    assert f"on {s['n_val']}" in text and f"{s['wall_s']:.1f} s" in text
    if kind == "gp":
        assert "/".join(f"{v:.3g}" for v in s["val_rmse"]) in text
    else:
        assert f"best val {s['best_val']:.3e}" in text
        assert f"nominal {s['val_nominal']:.3e}" in text


def test_trained_repr_without_numbers_stays_one_line():
    bare = Trained("knode", Path("/x/y/knode.safetensors"), {}, "line")
    assert _one_line(repr(bare)) == "Trained(knode -> knode.safetensors: ? transitions)"


def test_flight_result_repr_names_status_rmse_and_folder(tmp_path):
    spec = FlightSpec(controller="nominal-mpc", duration=5.0, control_rate=20.0,
                      backend="casadi")
    result = run_flight(spec, tmp_path / "f", plot=False)
    text = _one_line(repr(result))
    s = result.summary
    assert text.startswith("FlightResult(nominal-mpc on circle at 1.0 m/s: ok, rmse ")
    assert _number_after(text, "rmse") == pytest.approx(s["rmse"], rel=1e-3)
    assert f"{s['failures']} fallbacks" in text and str(tmp_path / "f") in text
    unsaved = FlightResult(s, result.log, None, None)
    assert _one_line(repr(unsaved)).endswith("not saved)")


@pytest.mark.slow
def test_quickstart_example_runs_as_a_script(tmp_path):
    """examples/quickstart.py: D collected, a GP fitted, nominal and GP-MPC flown, plotted."""
    # the subprocess imports the rampnet this test imports (helpers.SRC)
    done = subprocess.run([sys.executable, str(ROOT / "examples" / "quickstart.py"), "out"],
                          cwd=tmp_path, env=child_env(SRC), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    out = tmp_path / "out"
    for name in ("D.npz", "gp.safetensors", "gp-mpc.png", "nominal-mpc/flight.png",
                 "gp-mpc/flight.npz", "gp-mpc/summary.json"):
        assert (out / name).is_file(), name
    lines = done.stderr.splitlines()
    for prefix in ("TransitionDataset(", "Trained(gp", "FlightResult(nominal-mpc",
                   "FlightResult(gp-mpc", "FlightLog(gp-mpc"):
        assert any(line.startswith(prefix) for line in lines), (prefix, done.stderr[-3000:])
    rmse = {m: json.loads((out / m / "summary.json").read_text())["rmse"]
            for m in ("nominal-mpc", "gp-mpc")}
    printed = [ln for ln in lines if ln.startswith("FlightResult(gp-mpc")][0]
    assert _number_after(printed, "rmse") == pytest.approx(rmse["gp-mpc"], rel=1e-3)
    assert rmse["gp-mpc"] < rmse["nominal-mpc"]   # the GP learned the plant's drag
