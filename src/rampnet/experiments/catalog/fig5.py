"""Fig. 5: heatmaps of DTW % of nominal over radius x max speed, circle and lemniscate, for
RAMP-Net, KNODE-MPC and GP-MPC trained on the default dataset D (circles r = 3, 4 m); the
mean and std over the heatmap's cells beside the paper's text.
"""
from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from rampnet.experiments.report_kit import (
    Ctx, advantage, fmt, mean_std, new_figure, pm, save, spec_of, table)
from rampnet.registry import LABEL

NAME = "fig5"
ALIASES: tuple[str, ...] = ()
PER_REGIME = True

#: Fig. 5 text: DTW % of nominal averaged over the heatmap, and its std over the cells
PAPER_FIG5_MEAN = {"circle": {"ramp-net": 46.07, "knode-mpc": 53.63, "gp-mpc": 78.0},
                   "lemniscate": {"ramp-net": 47.41, "knode-mpc": 80.65, "gp-mpc": 92.79}}
PAPER_FIG5_STD = {"circle": {"ramp-net": 8.45, "knode-mpc": 6.24, "gp-mpc": 4.98},
                  "lemniscate": {"ramp-net": 11.65, "knode-mpc": 10.17, "gp-mpc": 4.42}}

FULL = {"trajectories": ["circle", "lemniscate"], "radii": [2.0, 3.0, 4.0],
        "speeds": [0.5, 0.75, 1.0, 1.25, 1.5, 1.75],
        "methods": ["ramp-net", "ramp-net-id", "knode-mpc", "gp-mpc"]}
QUICK = {**FULL, "radii": [3.0], "speeds": [0.5, 1.75]}

NOTES = [
    "Fig. 5: radii 2, 3, 4 m (the paper's axis names no values) and max speeds 0.5-1.75 m/s; "
    "the mean and std are over the heatmap's cells.",
]


# ------------------------------------------------------------------ plan
def plan(cfg: dict, seed: int, tools) -> None:
    """The learned models on ``tools.data``; every cell flown by Nominal MPC and each model."""
    c, data = cfg[NAME], tools.data
    for method in c["methods"]:
        tools.add(tools.model(method, data, seed), role="model")
    for traj in c["trajectories"]:
        for r in c["radii"]:
            for v in c["speeds"]:
                for method in ["nominal-mpc", *c["methods"]]:
                    tools.add(tools.fly(method, data, seed, trajectory=traj, radius=r, speed=v),
                              role="baseline" if method == "nominal-mpc" else "flight")


# ------------------------------------------------------------------ report section
def section(ctx: Ctx) -> tuple[str, list[Path]]:
    """The heatmaps' means and stds vs the paper's, one table per trajectory,
    ``fig5_heatmaps.png``."""
    c = ctx.cfg[NAME]
    trajs, radii, speeds, methods = c["trajectories"], c["radii"], c["speeds"], c["methods"]
    cell = defaultdict(list)  # (traj, method, radius, speed) -> [per seed]
    for t in ctx.flights(NAME, "flight"):
        s = spec_of(t)
        cell[(s["trajectory"], s["controller"], float(s["radius"]), float(s["speed"]))].append(
            ctx.pct_nominal(NAME, t))
    text = ["## Fig. 5 — DTW heatmaps, % of nominal",
            "Models trained on circles r = 3, 4 m only (the default dataset D); lower is better. "
            "Mean and std over the heatmap's cells (seed means), ours vs the paper's text.", ""]
    body = []
    for traj in trajs:
        for m in methods:
            means = [mean_std(cell[(traj, m, float(r), float(v))])[0]
                     for r in radii for v in speeds]
            mm, ss, n = mean_std(means)
            ctx.note(f"Fig. 5 {traj}, DTW % of nominal", m, mm)
            body.append([traj, LABEL[m], fmt(mm, 1), fmt(ss, 1) if n > 1 else "-",
                         f"{n}/{len(means)}",
                         fmt(PAPER_FIG5_MEAN.get(traj, {}).get(m, float("nan")), 2),
                         fmt(PAPER_FIG5_STD.get(traj, {}).get(m, float("nan")), 2)])
    for traj in trajs:  # the paper's claims: RAMP-Net's mean below each other's
        ramp = mean_std([mean_std(cell[(traj, "ramp-net", float(r), float(v))])[0]
                         for r in radii for v in speeds])[0]
        paper = PAPER_FIG5_MEAN.get(traj, {})
        if "ramp-net" not in methods or "ramp-net" not in paper:
            continue
        for m in ["nominal-mpc"] + [m for m in methods if m in paper and m != "ramp-net"]:
            other = 100.0 if m == "nominal-mpc" else mean_std(
                [mean_std(cell[(traj, m, float(r), float(v))])[0] for r in radii
                 for v in speeds])[0]
            ctx.claim("Fig. 5", f"RAMP-Net lower mean DTW than {LABEL[m]}, {traj}",
                      advantage(ramp, other),
                      advantage(paper["ramp-net"], paper.get(m, 100.0)), against=m)
        for m in methods:
            if m in paper:
                ctx.pair("Fig. 5: mean DTW, % of nominal", f"{LABEL[m]} {traj}",
                         mean_std([mean_std(cell[(traj, m, float(r), float(v))])[0]
                                   for r in radii for v in speeds])[0], paper[m])
    means_table = table(["trajectory", "method", "mean % (ours)", "std (ours)", "cells",
                         "mean % (paper)", "std (paper)"], body)
    text += [means_table, ""]
    ctx.headline += ["Fig. 5: mean DTW, % of nominal (lower is better)", "", means_table, ""]
    for traj in trajs:
        header = ["speed m/s"] + [f"{LABEL[m]} r={r:g}" for m in methods for r in radii]
        rows = [[f"{v:g}"] + [pm(cell[(traj, m, float(r), float(v))], 1)
                              for m in methods for r in radii] for v in speeds]
        text += [f"{traj} (DTW % of nominal):", "", table(header, rows), ""]
    # figure: one panel per method (columns) per trajectory (rows); radius on x, speed on y;
    # a diverging map centred on 100 % (white: as good as nominal; blue: better; red: worse),
    # the 100 % contour where the grid has one, and every cell above 100 % outlined
    from matplotlib.colors import Normalize
    from matplotlib.patches import Rectangle

    fig = new_figure(3.3 * len(methods) + 1.0, 3.2 * len(trajs) + 0.6)
    allv = [mean_std(v)[0] for v in cell.values()]
    allv = [v for v in allv if math.isfinite(v)]
    vmin, vmax = (min(allv), max(allv)) if allv else (0.0, 100.0)
    span = max(100.0 - vmin, vmax - 100.0, 1.0)  # symmetric: equal distances, equal colours
    norm = Normalize(vmin=100.0 - span, vmax=100.0 + span)
    image = None
    for i, traj in enumerate(trajs):
        for j, m in enumerate(methods):
            ax = fig.add_subplot(len(trajs), len(methods), i * len(methods) + j + 1)
            grid = np.array([[mean_std(cell[(traj, m, float(r), float(v))])[0] for r in radii]
                             for v in speeds])
            image = ax.imshow(np.ma.masked_invalid(grid), origin="lower", aspect="auto",
                              cmap="RdBu_r", norm=norm)
            if min(grid.shape) >= 2 and np.isfinite(grid).all() and \
                    grid.min() < 100 < grid.max():
                ax.contour(grid, levels=[100.0], colors="k", linewidths=1.2)
            for a in range(len(speeds)):
                for b in range(len(radii)):
                    val = grid[a, b]
                    ax.text(b, a, "-" if not math.isfinite(val) else f"{val:.0f}",
                            ha="center", va="center", fontsize=8,
                            color="white" if math.isfinite(val) and abs(norm(val) - 0.5) > 0.35
                            else "black")
                    if math.isfinite(val) and val > 100:
                        ax.add_patch(Rectangle((b - 0.5, a - 0.5), 1, 1, fill=False,
                                               edgecolor="k", lw=1.5))
            ax.set_xticks(range(len(radii)))
            ax.set_xticklabels([f"{r:g}" for r in radii])
            ax.set_yticks(range(len(speeds)))
            ax.set_yticklabels([f"{v:g}" for v in speeds] if j == 0 else [])
            published = PAPER_FIG5_MEAN.get(traj, {}).get(m)
            ours = mean_std([v for v in grid.ravel() if math.isfinite(v)])[0]
            ax.set_title(f"{LABEL[m]} — {traj}\nmean {fmt(ours, 0)} %"
                         + (f" (paper {published:.0f} %)" if published else " (paper: -)"),
                         fontsize=9)
            if i == len(trajs) - 1:
                ax.set_xlabel("radius, m")
            if j == 0:
                ax.set_ylabel("max speed, m/s")
    fig.subplots_adjust(hspace=0.5)
    if image is not None:
        bar = fig.colorbar(image, ax=fig.axes, shrink=0.8,
                           label="DTW, % of nominal (100 = nominal; outlined: above)")
        bar.ax.axhline(100.0, color="k", lw=1.5)
        ticks = sorted({*[t for t in bar.get_ticks() if norm.vmin <= t <= norm.vmax], 100.0})
        bar.set_ticks(ticks)
    path = save(fig, ctx.figure("fig5_heatmaps.png"))
    text += [f"![Fig. 5]({path.name})", ""]
    return "\n".join(text), [path]
