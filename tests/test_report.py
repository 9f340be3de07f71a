"""The report opens with the verdict on the paper's claims, derived by a stated rule; tables
never empty; appendices linked; PID marked as oracle-fed; a report rebuilt from results.csv."""
from __future__ import annotations

import math
import re
import shutil

import numpy as np
import pytest
from helpers import fake_rows, report_of

from rampnet.experiments import build_plan, make_config
from rampnet.experiments.catalog import verdict
from rampnet.experiments.catalog.fig4 import PAPER_FIG4
from rampnet.experiments.catalog.verdict import (
    NOT_MEASURED, NOT_REPRODUCED, PARTLY, REPRODUCED, clearest_negative, judge)
from rampnet.experiments.report import csv_rows
from rampnet.experiments.report_kit import advantage, table
from rampnet.experiments.store import write_csv
from rampnet.registry import LABEL, METHODS, remarks


# ------------------------------------------------------------------ the rule
@pytest.mark.parametrize("ours,paper,expected", [
    (61.0, 61.0, REPRODUCED),
    (30.5, 61.0, REPRODUCED),     # exactly a factor 2 below: still the paper's size
    (122.0, 61.0, REPRODUCED),    # exactly a factor 2 above
    (30.4, 61.0, PARTLY),         # the sign, not the size
    (130.0, 61.0, PARTLY),
    (-0.7, 61.0, NOT_REPRODUCED),  # the Fig. 4 result of the full run
    (0.0, 61.0, NOT_REPRODUCED),
    (0.7, 61.0, NOT_REPRODUCED),   # the right sign, but a sliver of the claimed effect
    (6.0, 61.0, NOT_REPRODUCED),   # below a tenth of it
    (6.2, 61.0, PARTLY),
    (-20.0, -15.0, REPRODUCED),   # a claim that RAMP-Net is worse, measured so
    (float("nan"), 61.0, NOT_MEASURED),
    (10.0, float("nan"), NOT_MEASURED),
])
def test_the_verdict_rule(ours, paper, expected):
    assert judge(ours, paper) == expected
    assert f"factor {verdict.FACTOR:g}" in verdict.RULE  # the rule the report states
    assert f"1/{verdict.NEGLIGIBLE:g}" in verdict.RULE


def test_advantage_is_lower_is_better_percent():
    assert advantage(39.0, 100.0) == pytest.approx(61.0)
    assert advantage(101.0, 100.0) == pytest.approx(-1.0)
    assert math.isnan(advantage(1.0, 0.0)) and math.isnan(advantage(float("nan"), 1.0))


def test_the_clearest_negative_result_is_the_largest_claim_lost_against_no_oracle():
    claims = [{"claim": "vs PID", "ours": -1000.0, "paper": 62.7, "against": "pid"},
              {"claim": "vs GP", "ours": -100.0, "paper": 33.5, "against": "gp-mpc"},
              {"claim": "vs KNODE", "ours": -0.7, "paper": 61.0, "against": "knode-mpc"},
              {"claim": "vs RK4", "ours": 80.0, "paper": 89.0, "against": None}]
    assert METHODS["pid"].oracle and not METHODS["knode-mpc"].oracle
    assert clearest_negative(claims)["claim"] == "vs KNODE"
    assert clearest_negative(claims[3:]) is None


# ------------------------------------------------------------------ on synthetic rows
def _fig4_rows(cfg, ramp_over_knode: float) -> list[dict]:
    """Fake rows of a quick Fig. 4 sweep: nominal DTW 1, KNODE 0.5, RAMP-Net
    ``ramp_over_knode`` x KNODE's, on every flight."""
    rows = fake_rows(cfg, np.random.default_rng(0))
    by = {r["key"]: r for r in rows}
    for t in build_plan(cfg)["fig4"]:
        if t.kind == "fly":
            c = t.params["spec"]["controller"]
            dtw = {"nominal-mpc": 1.0, "knode-mpc": 0.5}.get(c, 0.5 * ramp_over_knode)
            by[t.key].update(dtw=dtw, rmse=dtw / 10)
    return rows


def _verdict_row(text: str, claim: str) -> list[str]:
    claim = claim.replace("|", "\\|")  # as the table escapes it
    line = next(ln for ln in text.splitlines() if claim in ln and ln.startswith("|"))
    return [c.strip() for c in re.split(r"(?<!\\)\|", line.strip("|"))]


@pytest.mark.parametrize("ramp_over_knode,expected", [
    (1 - PAPER_FIG4["ramp_vs_knode_lower_error_pct"][3.0] / 100, REPRODUCED),  # the paper's 61 %
    (1.007, NOT_REPRODUCED),  # RAMP-Net 0.7 % worse than KNODE
])
def test_the_report_opens_with_the_verdict_derived_from_the_rows(tmp_path, ramp_over_knode,
                                                                 expected):
    cfg = make_config("quick", only="fig4")
    text = report_of(tmp_path, cfg, _fig4_rows(cfg, ramp_over_knode))
    heads = [ln for ln in text.splitlines() if ln.startswith("## ")]
    assert heads[0] == "## Verdict: did the paper reproduce?"
    row = _verdict_row(text, "RAMP-Net lower DTW than KNODE-MPC, |D|/|P| = 1, circle r = 3 m")
    ours = 100 * (1 - ramp_over_knode)
    assert row[3:] == [f"{ours:+.1f} %", "+61.0 %", expected if expected != NOT_REPRODUCED
                       else f"**{expected}**"]
    headline = (tmp_path / "headline.md").read_text()
    assert headline.startswith("## Verdict: did the paper reproduce?")
    said = re.search(r"\*\*Clearest negative result\*\*[^\n]*", text)
    if expected == NOT_REPRODUCED:  # the negative result is named, with both numbers
        assert "Fig. 4, RAMP-Net lower DTW than KNODE-MPC" in said.group(0)
        assert "ours -0.7 % where the paper reports +61.0 %" in said.group(0)
    else:
        assert said is None
    assert (tmp_path / "paper_vs_ours.png").stat().st_size > 10_000


# ------------------------------------------------------------------ no empty tables
def _tables(text: str) -> list[list[str]]:
    out, cur = [], []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            cur.append(line)
        elif cur:
            out.append(cur)
            cur = []
    return out


def test_a_table_without_rows_says_why():
    assert table(["a", "b"], []).startswith("*No rows: ")
    assert table(["a"], [], empty="nothing flown").startswith("*No rows: nothing flown")
    assert table(["a"], [["1"]]).count("\n") == 2


@pytest.mark.parametrize("fraction", [0.0, 0.5, 1.0])
def test_no_table_of_the_report_or_the_headline_is_without_rows(tmp_path, fraction):
    cfg = make_config("quick")
    rows = fake_rows(cfg, np.random.default_rng(4))
    text = report_of(tmp_path, cfg, rows[:int(fraction * len(rows))])
    for doc in (text, (tmp_path / "headline.md").read_text(),
                (tmp_path / "appendix.md").read_text()):
        for t in _tables(doc):
            assert len(t) >= 3, t  # header, rule, at least one row


# ------------------------------------------------------------------ PID marked
def test_pid_is_marked_oracle_fed_wherever_it_appears(tmp_path):
    assert "oracle-fed" in LABEL["pid"]
    assert remarks(["pid", "ramp-net", "pid"]) == [f"pid: {METHODS['pid'].remark}"]
    assert "flatness" in METHODS["pid"].remark
    cfg = make_config("quick", only="fig6,generalization")
    text = report_of(tmp_path, cfg, fake_rows(cfg, np.random.default_rng(5)))
    for line in text.splitlines():
        if line.startswith("|") and "PID" in line:
            assert "PID (oracle-fed)" in line, line
    assert "**PID is oracle-fed**" in text and "flatness inputs" in text
    assert re.search(r"looks \d+x better than nominal MPC", text)  # the measured factor


def test_readme_marks_the_pid_as_oracle_fed():
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    lines = [ln for ln in readme.splitlines() if "--controller pid" in ln]
    assert lines and all("oracle" in ln for ln in lines), lines


# ------------------------------------------------------------------ from results.csv
def test_a_folder_with_only_results_csv_reports_the_same_numbers(tmp_path):
    """A committed results folder keeps results.csv, not results.jsonl: the report from
    the CSV has the numbers of the report from the rows, and says it is not audited."""
    cfg = make_config("quick", only="fig4,fig5,table3")
    rows = fake_rows(cfg, np.random.default_rng(6))
    first = tmp_path / "a"
    first.mkdir()
    text = report_of(first, cfg, rows)
    second = tmp_path / "b"
    second.mkdir()
    shutil.copy(first / "config.json", second)
    write_csv([dict(r) for r in rows], second / "results.csv")
    back = {r["key"]: r for r in csv_rows(second / "results.csv")}
    for r in rows:
        for k, v in r.items():
            assert back[r["key"]][k] == v, (k, v)
    from rampnet.experiments import write_report

    again = write_report(second).read_text()
    assert "**not audited**" in again

    def numbers(t: str) -> list[str]:
        return [ln for ln in t.splitlines() if ln.startswith("|") and "tasks" not in ln]

    assert numbers(again) == numbers(text) and numbers(text)


# ------------------------------------------------------------------ heatmap colours
def test_the_fig5_heatmaps_are_centred_on_100_percent(tmp_path, monkeypatch):
    """The heatmaps' colour scale puts 100 % of nominal at its centre, symmetric."""
    import matplotlib.axes

    seen = []
    real = matplotlib.axes.Axes.imshow

    def spy(self, *a, **kw):
        seen.append(kw["norm"])
        return real(self, *a, **kw)

    monkeypatch.setattr(matplotlib.axes.Axes, "imshow", spy)
    cfg = make_config("quick", only="fig5")
    report_of(tmp_path, cfg, fake_rows(cfg, np.random.default_rng(7)))
    assert seen
    for norm in seen:
        assert norm(100.0) == pytest.approx(0.5)
        assert norm(130.0) - 0.5 == pytest.approx(0.5 - norm(70.0))


# ------------------------------------------------------------------ fly and tune-pid say it
def test_fly_pid_prints_the_oracle_remark(tmp_path, capsys):
    from rampnet.cli import main

    assert main(["fly", "--controller", "pid", "--duration", "5", "--out",
                 str(tmp_path / "f")]) == 0
    out = capsys.readouterr().out
    assert f"note: pid: {METHODS['pid'].remark}" in out


def test_tune_pid_starts_from_the_committed_gains_and_says_both_scores():
    from rampnet.control.pid import PidGains
    from rampnet.pid_tune import score_gains, tune_pid

    flights = ((3.0, 1.0),)
    res = tune_pid(budget=1, seed=0, flights=flights)
    committed, _ = score_gains(PidGains.load(), flights)  # a second evaluation of them
    assert res.initial_score == pytest.approx(committed, rel=1e-12)
    assert res.gains == PidGains.load() and res.start == "committed"
    line = res.line("g.json")
    assert f"committed gains {committed:.4f}, new {res.score:.4f}" in line
    assert "no better gains found" in line and line.endswith("-> g.json")
    given = tune_pid(budget=1, seed=0, flights=flights, start=PidGains())  # the hand-set ones
    assert given.initial_score > committed and "starting gains" in given.line()


# ------------------------------------------------------------------ solve times
def test_solve_times_come_from_the_flight_logs_when_the_folder_holds_them(tmp_path):
    """Every step's time of every log, per controller; without logs, each flight's median."""
    from test_plots import synthetic_log

    from rampnet.experiments.catalog import solvetimes
    from rampnet.experiments.report_kit import Ctx

    cfg = make_config("quick", only="fig4")
    plan = build_plan(cfg)
    rows = {r["key"]: r for r in fake_rows(cfg, np.random.default_rng(8))}
    ctx = Ctx(cfg, plan, rows, tmp_path)
    summary, steps, from_logs = solvetimes.collect(ctx)
    assert not from_logs and not steps
    flights = [t for t in plan["fig4"] if t.kind == "fly"]
    assert sum(map(len, summary.values())) == len(flights)
    assert summary["nominal-mpc"] == [(2.0, 4.0)] * sum(
        t.params["spec"]["controller"] == "nominal-mpc" for t in flights)
    logs = {}
    for t in flights:
        log = synthetic_log(crash=False)
        log.solve_ms = log.solve_ms + len(logs)  # each flight its own times
        log.save(tmp_path / "flights" / t.key / "flight.npz")
        logs[t.key] = (t.params["spec"]["controller"], log.solve_ms)
    _, steps, from_logs = solvetimes.collect(ctx)
    assert from_logs
    for c in steps:
        want = np.concatenate([ms for k, (cc, ms) in logs.items() if cc == c])
        np.testing.assert_array_equal(np.sort(np.concatenate(steps[c])), np.sort(want))
    text, paths = solvetimes.section(ctx)
    assert "every control step of every flight" in text and paths[0].stat().st_size > 10_000


def test_a_results_csv_that_is_not_a_regular_file_is_refused(tmp_path):
    import json
    import os

    from rampnet.errors import ConfigError
    from rampnet.experiments import write_report

    (tmp_path / "config.json").write_text(json.dumps(make_config("quick", only="table3")))
    os.mkfifo(tmp_path / "results.csv")  # would hang a reader
    with pytest.raises(ConfigError, match="not a regular file"):
        write_report(tmp_path)
