"""What a run says (issue 22, class 8): progress off a terminal, the report's path first, no
empty headings, warnings said once, trainings that did not converge named."""
from __future__ import annotations

import io
import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from helpers import fake_rows, report_of

from rampnet.progress import LINE_PERIOD_S, LINE_STEP, LineProgress, progress


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


LINE = re.compile(r"^(\w[\w-]*): (\d+)/(\d+) (\w+)s \((\d+) %\), (\S+) elapsed(, ETA (\S+))?")


@pytest.mark.parametrize("total,dt", [(1000, 0.1), (10, 60.0), (243, 0.7), (5000, 0.001)])
def test_lines_off_a_terminal_have_counts_an_eta_and_a_sensible_rate(total, dt):
    """Off a terminal: a line at least every LINE_STEP of the total or every LINE_PERIOD_S,
    and never more often than the union of both; each line has the count, the total, the
    share and an ETA; the last says total/total."""
    clock, out = FakeClock(), io.StringIO()
    bar = LineProgress(total, "reproduce", "task", stream=out, clock=clock)
    emitted_at = []
    for _ in range(total):
        clock.t += dt
        before = out.getvalue().count("\n")
        bar.update(1)
        if out.getvalue().count("\n") > before:
            emitted_at.append((clock.t, bar.n))
    bar.close()
    lines = out.getvalue().splitlines()
    parsed = [LINE.match(line) for line in lines]
    assert all(parsed), lines
    assert int(parsed[-1].group(2)) == total == int(parsed[-1].group(3))
    for m in parsed[:-1]:
        assert m.group(8), m.group(0)  # an ETA while unfinished
        done = int(m.group(2))  # the ETA is the rate so far times what is left
        assert abs(_seconds(m.group(8)) - dt * (total - done)) <= 1.0, m.group(0)
    # the rate: no gap longer than the period (plus one task) and no share longer than a step
    last_t, last_n = 0.0, 0
    for t, n in emitted_at + [(clock.t, total)]:
        assert t - last_t <= LINE_PERIOD_S + dt + 1e-9 or n - last_n <= LINE_STEP * total + 1
        last_t, last_n = t, n
    most = 1 / LINE_STEP + total * dt / LINE_PERIOD_S + 2
    assert 2 <= len(lines) <= most, (len(lines), most)


def _seconds(text: str) -> float:
    """``1m15s`` -> 75, ``2h03m`` -> 7380."""
    units = {"h": 3600, "m": 60, "s": 1}
    return sum(int(v) * units[u] for v, u in re.findall(r"(\d+)([hms])", text))


def test_a_long_task_still_gets_a_line_every_period():
    """No finished task for minutes (a long training): ``update(0)`` (the sweep's heartbeat)
    writes a line once a period has passed, and not before."""
    clock, out = FakeClock(), io.StringIO()
    bar = LineProgress(40, "reproduce", "task", stream=out, clock=clock)
    bar.set_postfix_str("1 running, e.g. train pinn")
    for _ in range(int(3 * LINE_PERIOD_S)):
        clock.t += 1.0
        bar.update(0)
    lines = out.getvalue().splitlines()
    assert len(lines) == 3 and all("0/40 tasks" in ln and "train pinn" in ln for ln in lines)


def test_a_terminal_gets_a_bar_and_disabled_gets_nothing():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    from tqdm import tqdm

    bar = progress(True, 5, "collect", "flight", stream=Tty())
    assert isinstance(bar, tqdm)
    bar.close()
    assert isinstance(progress(True, 5, "collect", "flight", stream=io.StringIO()), LineProgress)
    assert progress(False, 5, "collect", "flight") is None


SCRIPT = textwrap.dedent("""
    import sys
    from pathlib import Path
    import rampnet.experiments as ex
    from rampnet.experiments.executors import run_sweep
    from rampnet.experiments.sweep import fly_task
    out = Path(sys.argv[1])
    tasks = [fly_task(controller="nominal-mpc", trajectory="circle", radius=3.0,
                      speed=1.0 + 0.1 * i, duration=5.0, seed=0)
             for i in range(4)]
    def reproduce(*a, progress=False, **k):  # the real scheduler, tiny tasks
        res = run_sweep(tasks, out, workers=0, progress=progress)
        (out / "report.md").write_text("stub")
        return res, out / "report.md"
    ex.reproduce = reproduce
    from rampnet.cli import main
    sys.exit(main(["reproduce", "--out", str(out)]))
""")


def test_reproduce_without_a_terminal_says_the_report_first_then_progress_lines(tmp_path):
    """`rampnet reproduce` from a script (stdout and stderr files, no TTY): the report's path
    is the first line of stdout, written before any task ran; stderr has counted lines."""
    out = tmp_path / "sweep"
    with (tmp_path / "o.txt").open("w") as fo, (tmp_path / "e.txt").open("w") as fe:
        proc = subprocess.run([sys.executable, "-c", SCRIPT, str(out)], stdout=fo, stderr=fe,
                              stdin=subprocess.DEVNULL, timeout=300)
    stdout, stderr = (tmp_path / "o.txt").read_text(), (tmp_path / "e.txt").read_text()
    assert proc.returncode == 0, stderr
    assert stdout.splitlines()[0] == f"report:  {out / 'report.md'} (written when the run " \
                                     "ends; progress on stderr)"
    counted = [LINE.match(ln) for ln in stderr.splitlines() if ln.startswith("reproduce:")]
    assert counted and all(counted), stderr
    assert [int(m.group(2)) for m in counted] == [1, 2, 3, 4]  # 4 tasks: each is 25 %
    assert "\r" not in stderr  # no bar


# ------------------------------------------------------------------ headings
def empty_headings(text: str) -> list[str]:
    """Markdown headings with no non-blank, non-heading line before the next heading of their
    level or above (written independently of report_kit.drop_empty_sections)."""
    lines, fence, heads = text.split("\n"), False, []
    for i, line in enumerate(lines):
        if line.startswith("```"):
            fence = not fence
        m = re.match(r"^(#{1,6}) ", line)
        if m and not fence:
            heads.append((i, len(m.group(1))))
    bad = []
    for n, (i, level) in enumerate(heads):
        end = next((j for j, lv in heads[n + 1:] if lv <= level), len(lines))
        body = [ln for k, ln in enumerate(lines[i + 1:end], i + 1)
                if ln.strip() and k not in {j for j, _ in heads}]
        if not body:
            bad.append(lines[i])
    return bad


@pytest.mark.parametrize("only,regimes,fraction", [
    ("fig4,fig5,fig6,table3,ablations", ["paper", "calibrated"], 1.0),  # the case
    ("fig4,fig5,fig6,table3,ablations", ["paper", "calibrated"], 0.0),  # nothing ran yet
    ("fig4,ablations", ["paper", "calibrated"], 1.0),  # no headline at all
    ("fig5,fig6", ["paper", "calibrated", "paper-deterministic"], 0.5),
    ("fig4,fig5", ["paper"], 1.0),
])
def test_no_heading_without_content_in_the_report_or_the_headline(tmp_path, only, regimes,
                                                                 fraction):
    from rampnet.experiments import make_config

    cfg = make_config("quick", only=only, overrides={"regimes": regimes})
    rows = fake_rows(cfg, np.random.default_rng(3))
    report = report_of(tmp_path, cfg, rows[:int(fraction * len(rows))])
    headline = (tmp_path / "headline.md").read_text()
    assert empty_headings(report) == [] and empty_headings(headline) == []
    assert "plant:" not in headline  # the old plain-text regime headers
    for regime in regimes:  # a regime's heading is there when and only when it has tables
        has = f"## `{regime}` plant" in headline  # (Fig. 5, Table II: the paper's beside ours)
        assert has == (("fig5" in only or "fig6" in only) and len(regimes) > 1), headline
        n_tables = headline.count("Fig. 5: mean DTW") + headline.count("Table II (")
        assert headline.count("plant\n") <= n_tables


# ------------------------------------------------------------------ warnings said once
def _windless_dataset(tmp_path):
    """No drag, no wind: the GP's residual is pure noise, its length scale runs to its lower
    bound, and scikit-learn warns (ConvergenceWarning) on each axis."""
    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.quadrotor.params import hummingbird

    data = synthetic_dataset(600, 0.05, hummingbird(), seed=0, drag=0.0, wind_accel=(0, 0, 0))
    return data, data.save(tmp_path / "D.npz")


def test_gp_convergence_warnings_are_counted_and_said_once(tmp_path, capsys, caplog):
    import logging
    import warnings

    from rampnet.cli import main
    from rampnet.learning.gp_fit import GpConfig, body_residuals, fit_gp, fit_sklearn_gp, \
        select_support

    data, path = _windless_dataset(tmp_path)
    cfg = GpConfig.preset("quick")
    # a second count: the same three fits, by hand, warnings recorded
    train, _ = data.split(cfg.val_fraction, cfg.seed)
    vb, ab = body_residuals(train)
    with warnings.catch_warnings(record=True) as direct:
        warnings.simplefilter("always")
        for j in range(3):
            vs, ys = select_support(vb[:, j], ab[:, j], cfg.n_points, cfg.per_bin,
                                    cfg.quantile)
            fit_sklearn_gp(vs, ys, cfg.n_restarts, cfg.seed + j)
    expected = sum(w.category.__name__ == "ConvergenceWarning" for w in direct)
    assert expected >= 1
    with warnings.catch_warnings(record=True) as escaped:
        warnings.simplefilter("always")
        with caplog.at_level(logging.WARNING, logger="rampnet"):
            result = fit_gp(cfg, data)
    assert escaped == []  # none printed one by one
    assert result.model.header["training"]["warnings"] == {"ConvergenceWarning": expected}
    said = [r for r in caplog.records if "ConvergenceWarning" in r.getMessage()]
    assert len(said) == 1 and f"{expected} x ConvergenceWarning" in said[0].getMessage()
    # the command line: one logged line (stderr), the count in the summary line
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="rampnet"):
        assert main(["train", "gp", "--data", str(path), "--out", str(tmp_path / "m.gp"),
                     "--preset", "quick"]) == 0
    out, err = capsys.readouterr()
    assert sum("ConvergenceWarning" in r.getMessage() for r in caplog.records) == 1
    assert "ConvergenceWarning" not in err  # (in-process the log goes to caplog)
    assert f"{expected} scikit-learn ConvergenceWarnings" in out
    from rampnet.safefile import header_of

    assert header_of(tmp_path / "m.gp")["training"]["warnings"] == {"ConvergenceWarning":
                                                                    expected}


def test_the_report_sums_the_warnings_of_the_tasks_once(tmp_path):
    from rampnet.experiments import make_config

    cfg = make_config("quick", only="fig6")
    rows = fake_rows(cfg, np.random.default_rng(0))
    trains = [r for r in rows if r["kind"] == "train"][:3]
    for r, n in zip(trains, (4, 2, 1)):
        r["warnings"] = {"ConvergenceWarning": n}
    trains[0]["warnings"]["RuntimeWarning"] = 5
    text = report_of(tmp_path, cfg, rows)
    assert text.count("said once here") == 1
    assert "- 7 x `ConvergenceWarning` in 3 task(s)" in text
    assert "- 5 x `RuntimeWarning` in 1 task(s)" in text


# ------------------------------------------------------------------ not converged
class _Run:
    def __init__(self, val, stopped="max_epochs"):
        self.history = {"val": list(val)}
        self.epochs_run = len(val)
        self.best_epoch = int(np.argmin(val))
        self.best_val = float(np.min(val))
        self.stopped_reason = stopped


@pytest.mark.parametrize("val,stopped,says", [
    (np.linspace(1.0, 0.1, 2000), "max_epochs", True),       # falling to the last epoch
    (np.r_[np.linspace(1, 0.2, 1823), np.full(177, 0.21)], "max_epochs", True),  # best 1822
    (np.r_[np.linspace(1, 0.2, 500), np.full(1500, 0.3)], "max_epochs", False),  # flat since
    (np.linspace(1.0, 0.1, 2000), "early_stopping", False),
    (np.linspace(1.0, 0.1, 2000), "time_budget", False),
    ([1.0], "max_epochs", False),
])
def test_still_improving_at_max_epochs_is_the_best_epoch_in_the_last_tenth(val, stopped, says):
    from rampnet.errors import STILL_IMPROVING_TAIL
    from rampnet.learning.loop import still_improving

    run = _Run(val, stopped)
    note = still_improving(run)
    assert (note is not None) == says
    expected = (stopped == "max_epochs" and run.epochs_run >= 2
                and run.best_epoch >= run.epochs_run * (1 - STILL_IMPROVING_TAIL) - 1)
    assert says == expected
    if says:
        assert f"epoch {run.best_epoch}" in note and f"after {run.epochs_run} epochs" in note


def test_a_training_still_improving_at_max_epochs_says_so_everywhere(tmp_path, capsys, caplog):
    """Output (a WARNING line), the model file's metadata and the sweep row / report."""
    import logging

    from rampnet.cli import main
    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.quadrotor.params import hummingbird
    from rampnet.safefile import header_of

    path = synthetic_dataset(600, 0.05, hummingbird(), seed=0).save(tmp_path / "D.npz")
    out = tmp_path / "k.safetensors"
    with caplog.at_level(logging.WARNING, logger="rampnet"):
        assert main(["train", "knode", "--data", str(path), "--out", str(out), "--preset",
                     "quick", "--set", "max_epochs=6"]) == 0
    said = capsys.readouterr().out
    training = header_of(out)["training"]
    assert "WARNING: not converged (still improving at max_epochs)" in said
    assert "still improving" in training["still_improving"]
    assert any("still improving" in r.getMessage() for r in caplog.records)
    # a run that converged (early stopping on a long budget) says nothing
    out2 = tmp_path / "k2.safetensors"
    assert main(["train", "knode", "--data", str(path), "--out", str(out2), "--preset",
                 "quick", "--set", "max_epochs=400", "--set", "patience=3"]) == 0
    said = capsys.readouterr().out
    assert "not converged" not in said and header_of(out2)["training"]["still_improving"] is None


def test_the_report_lists_trainings_that_did_not_converge(tmp_path):
    from rampnet.experiments import make_config

    cfg = make_config("quick", only="fig6")
    rows = fake_rows(cfg, np.random.default_rng(0))
    trains = [r for r in rows if r["kind"] == "train"][:2]
    for r in trains:
        r["still_improving"] = "stopped at max_epochs after 40 epochs while still improving"
    text = report_of(tmp_path, cfg, rows)
    assert "**2 training(s) stopped at `max_epochs` while still improving**" in text
    assert all(f"`{r['key']}`" in text for r in trains)


def test_a_generalization_of_nominal_alone_has_no_empty_figure(tmp_path):
    """Only the baseline flown: the section says so and draws nothing (it drew a heatmap of
    no columns, and matplotlib warned 'identical low and high xlims')."""
    import warnings

    from rampnet.experiments import make_config

    cfg = make_config("quick", only="generalization",
                      overrides={"generalization": {"methods": ["nominal-mpc"]}})
    rows = fake_rows(cfg, np.random.default_rng(4))
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        text = report_of(tmp_path, cfg, rows)
    assert "Only Nominal MPC was flown" in text
    assert not (tmp_path / "generalization.png").exists()
    assert [str(w.message) for w in seen if "xlim" in str(w.message)] == []


def test_robustness_without_a_single_factor_case_has_no_empty_figure(tmp_path):
    """The quick grid flies the combined change alone: there is no factor axis, and the
    section wrote a blank robustness.png and linked it. It now says so and draws nothing;
    with a single-factor case the figure is drawn."""
    from rampnet.experiments import make_config

    cfg = make_config("quick", only="robustness")
    assert all(c["factor"] not in ("mass", "inertia", "motor")
               for c in cfg["robustness"]["cases"])
    text = report_of(tmp_path, cfg, fake_rows(cfg, np.random.default_rng(5)))
    assert "No single-factor change was flown" in text
    assert not (tmp_path / "robustness.png").exists() and "robustness.png" not in text
    from rampnet.experiments.catalog.robustness import CASES

    one = [c for c in CASES if c["factor"] == "mass"][:2]
    cfg = make_config("quick", only="robustness", overrides={"robustness": {"cases": one}})
    (tmp_path / "mass").mkdir()
    text = report_of(tmp_path / "mass", cfg, fake_rows(cfg, np.random.default_rng(6)))
    assert "](robustness.png)" in text
    assert (tmp_path / "mass" / "robustness.png").stat().st_size > 10_000


def test_no_side_by_side_table_without_an_experiment_run_per_regime(tmp_path):
    """`--full --only adaptation` (its own regimes; nothing run per plant regime) wrote a
    "Plant regimes side by side" heading over a table with no rows."""
    from rampnet.experiments import make_config

    cfg = make_config("quick", only="adaptation", overrides={"regimes": ["paper", "calibrated"]})
    text = report_of(tmp_path, cfg, fake_rows(cfg, np.random.default_rng(5)))
    assert "## Online adaptation" in text and "side by side" not in text
    assert "| quantity | method |" not in text
