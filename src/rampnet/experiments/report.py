"""``report.md`` and the figures of a ``rampnet reproduce`` folder, our numbers beside the paper's.

The report is rebuilt from ``config.json`` (the plan: which task is which point of which
figure) and ``results.jsonl`` (the rows), so it can be regenerated at any time, also from a
partial sweep: a point whose task has not run, was skipped or failed shows as ``-`` (and is
listed under "Task status"); an unflyable reference shows as ``infeasible``.

This module assembles the report: the head, the task status, the plant regimes side by side,
the cross-experiment section of :mod:`~rampnet.experiments.catalog.prior`, one section per
experiment of :data:`rampnet.experiments.catalog.MODULES` (each module's ``section``, once per
plant regime unless it is not ``PER_REGIME``), the choices (each module's ``NOTES``) and the
deviations. The sections' helpers are in :mod:`~rampnet.experiments.report_kit`.

Figures are PNGs drawn on matplotlib ``Figure`` objects with the Agg canvas (no pyplot state):
``fig4_skewness.png``, ``fig5_heatmaps.png``, ``fig6_rmse.png``, ``generalization.png``,
``prior.png`` (a regime after the first adds its name: ``fig4_skewness_calibrated.png``).
"""
from __future__ import annotations

import json
import math
import os
import re
from collections import Counter
from collections.abc import Callable
from pathlib import Path

from rampnet.experiments.catalog import MODULES, prior, solvetimes, verdict
from rampnet.experiments.paper import build_plan, plan_regimes
from rampnet.experiments.report_kit import Ctx, drop_empty_sections, fmt, table
from rampnet.errors import STILL_IMPROVING_TAIL, ConfigError
from rampnet.experiments.store import RESULTS_CSV, RESULTS_JSONL, audited_results
from rampnet.fileio import atomic_write_text, read_json, read_text
from rampnet.registry import LABEL
from rampnet.benchreport import machine_line

CONFIG_JSON = "config.json"
REPORT_MD = "report.md"
HEADLINE_MD = "headline.md"  # the key tables alone, for the terminal
APPENDIX_MD = "appendix.md"  # the choices and deviations, linked from report.md
#: the largest results.csv read back (the full grid's 6375 rows are ~5 MB)
MAX_CSV_BYTES = 256 * 2**20


#: choices this reproduction makes where the paper is silent or cannot be followed literally,
#: for every experiment (each experiment's own are its module's NOTES, listed first)
COMMON_NOTES = [
    "Mean +- std are over seeds; one seed sets the dataset D, the training and the plant.",
    "Plant regimes: `paper` is the literal reading (1 N white thrust noise, which dominates "
    "every MPC's error, so the dynamics models can hardly differ); `calibrated` is the plant "
    "whose Nominal-vs-Ideal rows come closest to the paper's (`rampnet calibrate`, "
    "docs/calibration.md; learned models and PID never enter the calibration). The "
    "calibrated regime is the headline: it is the one in which the paper's comparison can "
    "tell models apart. Each regime has its own dataset D and its own trained models.",
]


def _side_by_side(ctx: Ctx, regimes: list[str]) -> str:
    """The key numbers of every regime in one table (what each section noted)."""
    quantities = []
    for (_, q) in ctx.summary:
        if q not in quantities:
            quantities.append(q)
    methods = [m for m in LABEL if any(m in v for v in ctx.summary.values())]
    rows = []
    for q in quantities:
        for m in methods:
            vals = [ctx.summary.get((r, q), {}).get(m, float("nan")) for r in regimes]
            if any(math.isfinite(v) for v in vals):
                rows.append([q, LABEL[m]] + [fmt(v, 2) for v in vals])
    if not rows:  # no experiment run per regime (e.g. --only adaptation): no empty table
        return ""
    head = " and ".join(f"`{r}`" for r in regimes)
    return "\n".join([f"## Plant regimes side by side: {head}",
                      "Mean over seeds; the sections below give the spread and the paper's "
                      "values.", "", table(["quantity", "method"] + regimes, rows)])


# ------------------------------------------------------------------ context sections
def versions() -> dict:
    import importlib.metadata as md

    out = {}
    for dist in ("rampnet", "torch", "casadi", "comma-deps-acados", "numpy", "ray"):
        try:
            out[dist] = md.version(dist)
        except md.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def _versions_line(swept: dict | None) -> str:
    """The sweep's package versions where recorded, with this report's where they differ."""
    now = versions()
    if not isinstance(swept, dict):
        return "of the sweep: not recorded; of this report: " + ", ".join(
            f"{k} {v}" for k, v in now.items())
    text = ", ".join(f"{k} {v}" for k, v in swept.items())
    differ = {k: v for k, v in now.items() if swept.get(k) != v}
    return text + ("" if not differ else "; this report written with " + ", ".join(
        f"{k} {v}" for k, v in differ.items()))


def _deviations_text() -> str:
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent / "docs" / "deviations.md"
        if cand.exists():
            body = read_text(cand, "docs/deviations.md")
            lines = body.splitlines()
            if lines and lines[0].startswith("# "):
                lines = lines[1:]
            return "\n".join(lines).replace("\n## ", "\n#### ").strip()
    return "(docs/deviations.md not found next to the installed package)"


def _status_section(ctx: Ctx) -> str:
    lines = ["## Task status", ""]
    body = []
    reasons = Counter()
    for exp, tasks in ctx.plan.items():
        keys = {t.key for t in tasks}
        cnt = Counter()
        for k in keys:
            row = ctx.rows.get(k)
            st = row.get("status", "?") if row else "not run"
            cnt[st.split(":", 1)[0]] += 1
            if row and ":" in st:
                reasons[st[:200]] += 1
        body.append([exp, str(len(keys))] + [str(cnt.get(s, 0)) for s in
                                             ("ok", "infeasible", "crashed", "skipped", "error",
                                              "refused", "not run")])
    lines += [table(["experiment", "tasks", "ok", "infeasible", "crashed", "skipped", "error",
                     "refused", "not run"], body), ""]
    if any(cnt for cnt in body if cnt[7] != "0"):
        lines += ["**Refused rows** (checksum mismatch, implausible values, or a task that did "
                  "not end normally) are not used in any number below; the next "
                  "`rampnet reproduce` runs them again.", ""]
    worse = sorted({k for tasks in ctx.plan.values() for t in tasks
                    for k in [t.key] if (ctx.rows.get(k) or {}).get("worse_than_nominal")})
    if worse:
        lines += [f"**WARNING: {len(worse)} trained model(s) predict their validation split "
                  "worse than the nominal model** (one-step velocity RMSE above nominal's, or "
                  "a state group beyond 2x); their flights are in the tables below:", ""]
        for k in worse:
            info = ctx.rows[k].get("train_info", {})
            ratios = ", ".join(f"{g} x{info[f'val_rmse_ratio_{g}']:.3g}" for g in "pqvw"
                               if isinstance(info.get(f"val_rmse_ratio_{g}"), (int, float)))
            lines.append(f"- `{k}` {ctx.rows[k].get('method', '')} "
                         f"{json.dumps(ctx.rows[k].get('opts', {}), sort_keys=True)}: {ratios}")
        lines.append("")
    unconverged = sorted({t.key for tasks in ctx.plan.values() for t in tasks
                          if (ctx.rows.get(t.key) or {}).get("still_improving")})
    if unconverged:
        lines += [f"**{len(unconverged)} training(s) stopped at `max_epochs` while still "
                  "improving** (best validation epoch in the last "
                  f"{100 * STILL_IMPROVING_TAIL:g} % of the epochs): not converged; their models fly "
                  "in the tables below:", ""]
        lines += [f"- `{k}` {ctx.rows[k].get('method', '')}: {ctx.rows[k]['still_improving']}"
                  for k in unconverged] + [""]
    warned, tasks_warned, texts = Counter(), Counter(), {}
    in_run = _run_file_paths(ctx.rows.values())
    for row in ctx.rows.values():
        for name, n in (row.get("warnings") or {}).items():
            text = (row.get("warning_text") or {}).get(name)
            name = in_run(name)
            warned[name] += int(n)
            tasks_warned[name] += 1
            texts.setdefault(name, in_run(text) if text else text)
    if warned:
        lines += ["Warnings raised inside the tasks, said once here (count x category or "
                  "logged warning, its first text; GP fits warn with scikit-learn's "
                  "`ConvergenceWarning` when a hyperparameter ends at a bound of its range):",
                  ""]
        lines += [(f"- {n} x `{name}` in {tasks_warned[name]} task(s)"
                   + (f" (e.g. '{texts[name][:160]}')" if texts.get(name) else ""))
                  if name.isidentifier() else  # a category; else a logged warning's gist
                  f"- {n} x in {tasks_warned[name]} task(s): {texts.get(name) or name}"
                  for name, n in warned.most_common()]
        lines.append("")
    if reasons:
        lines += ["Reasons of skipped / failed tasks (count x reason):", ""]
        lines += [f"- {n} x `{r}`" for r, n in reasons.most_common(15)]
        lines.append("")
    return "\n".join(lines)


def _csv_cell(name: str, text: str):
    """One cell of ``results.csv`` back as the row's value (write_csv: nested values as JSON,
    the rest as ``str``)."""
    if name == "key" or not text:
        return text
    if text in ("True", "False"):
        return text == "True"
    if text[0] in "[{":
        try:
            return json.loads(text)
        except ValueError:
            return text
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def csv_rows(path: Path) -> list[dict]:
    """The rows of a ``results.csv`` (:func:`rampnet.experiments.store.write_csv`), an empty
    cell an absent value. Read only where a folder has no ``results.jsonl`` (a committed
    results folder keeps the table, not the flights and models its rows' files were)."""
    import csv
    import stat

    st = path.lstat()
    if not stat.S_ISREG(st.st_mode) or st.st_size > MAX_CSV_BYTES:
        raise ConfigError(str(path), f"{st.st_size} bytes" if stat.S_ISREG(st.st_mode) else
                          "not a regular file", f"a regular results.csv of at most "
                                                f"{MAX_CSV_BYTES} bytes")
    import io

    text = read_text(path, RESULTS_CSV, MAX_CSV_BYTES)  # the one opener (issue 34)
    return [{k: _csv_cell(k, v) for k, v in r.items() if v != ""}
            for r in csv.DictReader(io.StringIO(text, newline="")) if r.get("key")]


def _rows_of(out: Path) -> tuple[list[dict], str]:
    """The rows of the sweep in ``out`` and where they came from (a line of the report)."""
    if not os.path.lexists(out / RESULTS_JSONL) and os.path.lexists(out / RESULTS_CSV):
        rows = csv_rows(out / RESULTS_CSV)
        return rows, (f"`{RESULTS_CSV}` ({len(rows)} rows; this folder has no "
                      f"`{RESULTS_JSONL}`, so its rows are **not audited** against their "
                      "flight and model files, which it does not hold)")
    rows = audited_results(out)  # only rows their files back
    return rows, f"`{RESULTS_JSONL}` ({len(rows)} rows), `{RESULTS_CSV}`"


def _run_file_paths(rows) -> Callable[[str], str]:
    """A function that writes every path ending in one of the run's own files (the rows'
    ``files``, relative to the run folder) as that relative path: rows of a run that was
    moved (or recorded before the tasks stored them relative) read the same."""
    known = {f for row in rows for f in (row.get("files") or {})}
    if not known:
        return lambda text: text
    pattern = re.compile(r"/[^\s:'\"]*?/("
                         + "|".join(re.escape(f) for f in sorted(known, key=len, reverse=True))
                         + r")(?![\w.])")
    return lambda text: pattern.sub(lambda m: m.group(1), text)


def write_report(out_dir, rows: list[dict] | None = None) -> Path:
    """Write ``report.md``, ``appendix.md`` (and the figures) for the sweep in ``out_dir``:
    its rows are ``rows`` if given, else the audited ``results.jsonl``, else (a folder of
    committed results without one) ``results.csv``, said so in the report."""
    out = Path(out_dir)
    cfg = read_json(out / CONFIG_JSON, CONFIG_JSON)
    plan = build_plan(cfg)
    if rows is None:
        rows, source = _rows_of(out)
    else:
        source = f"{len(rows)} rows given"
    ctx = Ctx(cfg, plan, {r["key"]: r for r in rows}, out)
    head = [f"# RAMP-Net reproduction report (`--{cfg['mode']}`)", "",
            "Sanyal & Roy, *RAMP-Net*, ICRA 2023, Section V: every table and figure with our "
            "numbers beside the published ones. Regenerate with `rampnet reproduce --report-only "
            f"--out {out}`.", ""]
    parts = [f"- experiments: {', '.join(cfg['experiments'])}; seeds: {cfg['seeds']}",
             f"- sweep's machine: {(cfg.get('sweep') or {}).get('machine') or 'not recorded'}"
             f"; this report written on: {machine_line()}",
             "- versions: " + _versions_line((cfg.get("sweep") or {}).get("versions")),
             f"- results: {source}; resolved config `{CONFIG_JSON}`", ""]
    if cfg.get("sweep"):
        s = cfg["sweep"]
        parts += [f"- last sweep: {s.get('line', '')}", ""]
    parts.append(_status_section(ctx))
    regimes = plan_regimes(cfg)
    body = []
    for exp in cfg["experiments"]:
        section = MODULES[exp].section
        if not MODULES[exp].PER_REGIME:  # reported once (its own regimes, or none)
            text, _ = section(ctx)
            body += [text, ""]
            continue
        for i, regime in enumerate(regimes):
            sub = ctx.for_regime(regime, "" if i == 0 else f"_{regime}")
            if len(regimes) > 1:  # dropped below when the section adds nothing to it
                ctx.headline += [f"## `{regime}` plant", ""]
            text, _ = section(sub)
            if len(regimes) > 1:  # say the regime in the section's title
                first, _, rest = text.partition("\n")
                text = f"{first} — `{regime}` plant\n{rest}"
            body += [text, ""]
    if len(regimes) > 1:
        side = _side_by_side(ctx, regimes)
        parts += [side, ""] if side else []
        # the prior's count spans every regime: not under the last regime's heading (an
        # empty heading is dropped below)
        ctx.headline += ["## Every regime", ""]
    prior_text, _ = prior.section(ctx)
    if prior_text:
        parts += [prior_text, ""]
    parts += body
    solve_text, _ = solvetimes.section(ctx)
    if solve_text:
        parts += [solve_text, ""]
    verdict_text, _ = verdict.section(ctx)  # after every section: it judges their claims
    parts = head + ([verdict_text, ""] if verdict_text else []) + parts
    notes = [n for m in MODULES.values() for n in m.NOTES] + COMMON_NOTES
    appendix = ["# Appendices of the RAMP-Net reproduction report", "",
                f"Of [{REPORT_MD}]({REPORT_MD}).", "",
                "## Choices of this reproduction", ""] + [f"- {n}" for n in notes] + [""]
    appendix += ["## Deviations from the paper (docs/deviations.md)", "", _deviations_text(),
                 ""]
    parts += ["## Appendices", "",
              f"- [Choices of this reproduction]({APPENDIX_MD}#choices-of-this-reproduction): "
              f"{len(notes)} choices where the paper is silent or cannot be followed literally",
              f"- [Deviations from the paper]({APPENDIX_MD}#deviations-from-the-paper-"
              "docsdeviationsmd): what the paper says, what rampnet does, and why "
              "(docs/deviations.md)",
              f"- [Resolved configuration]({CONFIG_JSON}): `{CONFIG_JSON}`, every grid and "
              "setting of this run", ""]
    path = out / REPORT_MD
    for target, lines in ((path, parts), (out / APPENDIX_MD, appendix),
                          (out / HEADLINE_MD, ctx.headline)):
        atomic_write_text(target, drop_empty_sections("\n".join(lines)))
    return path
