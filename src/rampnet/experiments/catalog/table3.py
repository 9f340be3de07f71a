"""Table III: latency of one model step, the PINN against Euler, RK4 and RK45 (measured by
:mod:`rampnet.experiments.latency`), beside the paper's. Planned once per seed, in no plant
regime.
"""
from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

from rampnet.experiments.report_kit import Ctx, advantage, fmt, mean_std, pm, table
from rampnet.experiments.sweep import latency_task

NAME = "table3"
ALIASES: tuple[str, ...] = ()
PER_REGIME = False

#: Table III: seconds per model step, (mean, median); RAMP-Net on an RTX 2080 Ti (TensorFlow)
PAPER_TABLE3 = {"ramp-net": (4.14e-4, 2.67e-4), "euler": (5.25e-3, 5.09e-3),
                "rk4": (2.6e-3, 2.52e-3), "rk45": (9.4e-3, 5.4e-3)}

FULL = {"repeats": 2000, "T": 0.05, "hidden": [128, 128, 128, 128], "N": 20}
QUICK = {**FULL, "repeats": 200}

NOTES = [
    "Table III: one step over T = 0.05 s on one CPU thread in NumPy float64 (the paper times "
    "RAMP-Net with TensorFlow on an RTX 2080 Ti); the PINN has the paper's 4 x 128 size.",
]


# ------------------------------------------------------------------ plan
def plan(cfg: dict, seed: int, tools) -> None:
    """One latency task per seed, on the run's airframe where it names one (its key is
    unchanged where it does not)."""
    params = dict(cfg[NAME])
    if cfg.get("airframe") is not None:
        params["airframe"] = cfg["airframe"]
    tools.add(latency_task(**params, seed=seed), seed=seed)


# ------------------------------------------------------------------ report section
def section(ctx: Ctx) -> tuple[str, list[Path]]:
    """Seconds per model step, ours vs the paper's (no figure)."""
    per = defaultdict(lambda: defaultdict(list))
    for t in ctx.plan[NAME]:
        row = ctx.row(t)
        if row and row.get("status") == "ok":
            for name, r in row.get("latency", {}).items():
                per[name]["mean"].append(r["mean_s"])
                per[name]["median"].append(r["median_s"])
    c = ctx.cfg[NAME]
    names = list(PAPER_TABLE3) + [n for n in per if n not in PAPER_TABLE3]
    rk4 = mean_std(per["rk4"]["median"])[0] if "rk4" in per else float("nan")
    body = []
    for n in names:
        published = PAPER_TABLE3.get(n, (float("nan"), float("nan")))
        med = mean_std(per[n]["median"])[0] if n in per else float("nan")
        body.append([n, pm(per[n]["mean"], 2, True) if n in per else "-",
                     pm(per[n]["median"], 2, True) if n in per else "-",
                     fmt(med / rk4, 2) if math.isfinite(med) and math.isfinite(rk4) else "-",
                     fmt(published[0], 2, True), fmt(published[1], 2, True)])
    ramp = mean_std(per["ramp-net"]["median"])[0] if "ramp-net" in per else float("nan")
    for n in names:
        if n in PAPER_TABLE3 and n != "ramp-net":
            other = mean_std(per[n]["median"])[0] if n in per else float("nan")
            ctx.claim("Table III", f"RAMP-Net's step faster than {n.upper()}'s (median)",
                      advantage(ramp, other),
                      advantage(PAPER_TABLE3["ramp-net"][1], PAPER_TABLE3[n][1]))
        if n in PAPER_TABLE3 and n in per:
            for i, what in enumerate(("mean", "median")):
                ctx.pair("Table III: s per model step", f"{n} {what}",
                         mean_std(per[n][what])[0], PAPER_TABLE3[n][i])
    text = ["## Table III — latency of one model step",
            f"T = {c['T']:g} s, PINN {' x '.join(map(str, c['hidden']))} tanh, one CPU thread, "
            f"{c['repeats']} repeats (RK45: a tenth). Seconds per step.", "",
            table(["method", "mean s (ours)", "median s (ours)", "median / RK4 (ours)",
                   "mean s (paper)", "median s (paper)"], body), ""]
    return "\n".join(text), []
