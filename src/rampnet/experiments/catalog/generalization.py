"""Generalization (not in the paper): references absent from D (other shapes, centres,
heights, speeds, random references with seeds never used for D, a plant whose rotors lag),
every controller, in each
plant regime of ``generalization.regimes`` (D collected and the models trained in that
regime): DTW and RMSE % of nominal per case.

It has its own regimes (labelled per task), so it is planned and reported once, not once per
regime of ``regimes``.
"""
from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from rampnet.experiments.report_kit import Ctx, fmt, mean_std, new_figure, save, spec_of, table
from rampnet.experiments.sweep import collect_task
from rampnet.registry import CONTROLLERS, LABEL, MODEL_OF_CONTROLLER
from rampnet.sim import Disturbances

NAME = "generalization"
ALIASES: tuple[str, ...] = ()
PER_REGIME = False

#: references absent from D (circles r = 3, 4 m about the origin at 1 m height, <= 1.75 m/s);
#: random references use trajectory seeds >= 1000, never used for D or tuning
CASES = [
    {"name": "circle, 2 m height", "trajectory": "circle", "radius": 3.0, "speed": 1.0,
     "height": 2.0},
    {"name": "circle r = 2 m", "trajectory": "circle", "radius": 2.0, "speed": 1.5,
     "height": 1.0},
    {"name": "ellipse off-centre, 1.5 m height", "trajectory": "ellipse", "radius": 4.0,
     "speed": 1.5, "height": 1.5, "trajectory_params": {"centre": [6.0, -4.0], "aspect": 0.5}},
    {"name": "lemniscate 2.5 m/s", "trajectory": "lemniscate", "radius": 3.0, "speed": 2.5,
     "height": 1.0},
    {"name": "circle 4 m/s", "trajectory": "circle", "radius": 3.0, "speed": 4.0,
     "height": 1.0},
    {"name": "ellipse 3 m/s, 3 m height", "trajectory": "ellipse", "radius": 3.0,
     "speed": 3.0, "height": 3.0, "trajectory_params": {"centre": [-5.0, 5.0], "aspect": 0.6}},
    {"name": "random #1001 at 2 m/s", "trajectory": "random", "radius": 3.0, "speed": 2.0,
     "height": 1.0, "trajectory_seed": 1001},
    {"name": "random #1002 at 3 m/s, 2 m height", "trajectory": "random", "radius": 4.0,
     "speed": 3.0, "height": 2.0, "trajectory_seed": 1002},
    # a plant whose rotors lag (30 ms, absent from D; issue 30): the regime's plant with it
    {"name": "circle 1.5 m/s, rotors lag 30 ms", "trajectory": "circle", "radius": 3.0,
     "speed": 1.5, "height": 1.0, "motor_time_constant": 0.03},
]

#: --full: the calibrated regime (D and models shared with Fig. 5/6), every case but the
#: circle at 2 m height (three other cases leave D's height) and the lagging rotors (the
#: actuator experiment's subject): sized to the 50x-quick budget of ``--full --seeds 3``
#: (docs/reproduce.md "What --full costs"); the other regimes and cases are one
#: --overrides entry away
FULL = {"regimes": ["calibrated"], "methods": list(CONTROLLERS),
        "cases": [c for c in CASES[1:] if "motor_time_constant" not in c]}
QUICK = {**FULL, "regimes": ["calibrated"], "cases": [CASES[6]]}

#: settings dataclass of the entries of a grid key (the --overrides schema, paper.py):
#: each case is a FlightSpec's fields (and its "name")
OVERRIDE_FIELDS = {"cases": "flight"}
NOTES: list[str] = []


# ------------------------------------------------------------------ plan
def regime_tasks(cfg: dict, seed: int, tools, regime: str, methods) -> tuple:
    """D collected in plant ``regime`` and the learned models of ``methods`` trained on it
    (an experiment with its own regimes): (data task, {method: train task})."""
    d = tools.add(collect_task(seed=seed, **{**cfg["collect"], "disturbances": regime}),
                  role="data", regime=regime)
    models = {m: tools.add(tools.model(m, d, seed), role="model", regime=regime)
              for m in methods if m in MODEL_OF_CONTROLLER}
    return d, models


def plan(cfg: dict, seed: int, tools) -> None:
    """Per regime of its own list: D collected and the learned models trained in that
    regime, every case flown by every method."""
    c = cfg[NAME]
    for regime in c["regimes"]:
        d, models = regime_tasks(cfg, seed, tools, regime, c["methods"])
        for i, case in enumerate(c["cases"]):
            geo = {k: v for k, v in case.items() if k != "name"}
            lag = geo.pop("motor_time_constant", 0.0)
            if lag:  # the regime's plant, its rotors lagging
                from dataclasses import replace

                geo["plant"] = replace(Disturbances.preset(regime),
                                       motor_time_constant=float(lag)).to_dict()
            others = [m for m in c["methods"] if m != "nominal-mpc"]
            for method in ["nominal-mpc", *others]:
                tools.add(tools.fly(method, d, seed, models.get(method),
                                    **{**geo, "disturbances": regime}),
                          role="baseline" if method == "nominal-mpc" else "flight",
                          regime=regime, case=i)


# ------------------------------------------------------------------ report section
def section(ctx: Ctx) -> tuple[str, list[Path]]:
    """Per regime: DTW (RMSE) % of nominal per case and method,
    ``generalization.png``."""
    c = ctx.cfg[NAME]
    regimes, cases = c["regimes"], c["cases"]
    methods = [m for m in c["methods"] if m != "nominal-mpc"]
    pct = {"dtw": defaultdict(list), "rmse": defaultdict(list)}  # (regime, case, m) -> seeds
    for t in ctx.flights(NAME, "flight"):
        key = (t.labels["regime"], t.labels["case"], spec_of(t)["controller"])
        for metric in pct:
            pct[metric][key].append(ctx.pct_nominal(NAME, t, metric))
    text = ["## Generalization — references absent from D",
            "D: circles r = 3, 4 m about the origin at 1 m height, 0.5-1.75 m/s. Each case "
            "differs from D in shape, centre, height, radius or speed; random references use "
            "trajectory seeds >= 1000 (never used for D). In each plant regime D is collected "
            "and the models trained in that regime. DTW (RMSE) as % of Nominal MPC's on the "
            "same reference, plant and seed; below 100 = better than nominal.", ""]
    if not methods:  # only the baseline flew: no column to draw (matplotlib warned on it)
        text += ["Only Nominal MPC was flown: no method to compare with it.", ""]
        return "\n".join(text), []
    losses = []
    fig = new_figure(4.2 + 0.9 * len(methods) * len(regimes), 0.45 * len(cases) + 1.8)
    for ir, regime in enumerate(regimes):
        body = []
        grid = np.full((len(cases), len(methods)), np.nan)
        for i, case in enumerate(cases):
            cells = []
            for j, m in enumerate(methods):
                d, _, n = mean_std(pct["dtw"][(regime, i, m)])
                r, _, _ = mean_std(pct["rmse"][(regime, i, m)])
                grid[i, j] = d
                cells.append(f"{fmt(d, 0)} ({fmt(r, 0)})" if n else "-")
                if m in ("ramp-net", "ramp-net-id") and n and (d > 100 or r > 100):
                    losses.append(f"{LABEL[m]}, {regime}: {case['name']} (DTW {d:.0f} %, "
                                  f"RMSE {r:.0f} %)")
            body.append([case["name"]] + cells)
        wins = [sum(1 for i in range(len(cases)) if grid[i, j] <= 100)
                for j in range(len(methods))]
        body.append(["at or below nominal (DTW)"] + [f"{w} of {len(cases)}" for w in wins])
        text += [f"Plant regime `{regime}` — DTW % (RMSE %) of nominal:", "",
                 table(["case"] + [LABEL[m] for m in methods], body), ""]
        ax = fig.add_subplot(1, len(regimes), ir + 1)
        img = ax.imshow(np.ma.masked_invalid(np.log10(np.maximum(grid, 1e-3))), aspect="auto",
                        cmap="RdYlGn_r", vmin=0.0, vmax=4.0)
        for i in range(len(cases)):
            for j in range(len(methods)):
                v = grid[i, j]
                ax.text(j, i, "-" if not math.isfinite(v) else f"{v:.0f}", ha="center",
                        va="center", fontsize=7)
        ax.set_xticks(range(len(methods)))
        ax.set_xticklabels([LABEL[m] for m in methods], rotation=30, fontsize=8)
        ax.set_yticks(range(len(cases)))
        ax.set_yticklabels([cs["name"] for cs in cases] if ir == 0 else [], fontsize=8)
        ax.set_title(f"{regime}: DTW % of nominal", fontsize=9)
    fig.colorbar(img, ax=fig.axes, shrink=0.8, label="log10 DTW % of nominal (2 = nominal)")
    path = save(fig, ctx.out / "generalization.png")
    text += ["RAMP-Net (paper or identified) above nominal: "
             + ("; ".join(losses) if losses else "none") + ".", "",
             f"![Generalization]({path.name})", ""]
    return "\n".join(text), [path]
