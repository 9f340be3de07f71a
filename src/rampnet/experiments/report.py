"""``report.md`` and the figures of a ``rampnet reproduce`` folder, our numbers beside the paper's.

The report is rebuilt from ``config.json`` (the plan: which task is which point of which
figure) and ``results.jsonl`` (the rows), so it can be regenerated at any time, also from a
partial sweep: a point whose task has not run, was skipped or failed shows as ``-`` (and is
listed under "Task status"); an unflyable reference shows as ``infeasible``.

Figures are PNGs drawn on matplotlib ``Figure`` objects with the Agg canvas (no pyplot state):
``fig4_skewness.png``, ``fig5_heatmaps.png``, ``fig6_rmse.png``.
"""
from __future__ import annotations

import json
import math
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from rampnet.fileio import atomic_write_text
from rampnet.experiments.paper import (
    PAPER_FIG4, PAPER_FIG5_MEAN, PAPER_FIG5_STD, PAPER_FIG6_TEXT, PAPER_TABLE2, PAPER_TABLE3,
    build_plan)
from rampnet.experiments.report_kit import (
    Ctx, fmt, mean_std, new_figure, num, pm, ratio_label, save, spec_of, table)
from rampnet.experiments.store import load_results
from rampnet.registry import COLOR, LABEL, MODEL_OF_CONTROLLER

CONFIG_JSON = "config.json"
REPORT_MD = "report.md"
HEADLINE_MD = "headline.md"  # the key tables alone, for the terminal


#: choices this reproduction makes where the paper is silent or cannot be followed literally
REPRODUCE_NOTES = [
    "Fig. 4: |P| + |D| is the preset's `n_points` (paper 5000; `--quick` 1000); the same "
    "|D|/|P| is passed to KNODE's trainer, which uses it as its sample count |D| "
    "(the paper: 'for KNODE-MPC this translates to the sample complexity').",
    "Fig. 4/5 and the ablations: DTW % of nominal = 100 * DTW(method) / DTW(Nominal MPC) on the "
    "same reference, the same plant and the same seed (plant noise identical).",
    "Fig. 5: radii 2, 3, 4 m (the paper's axis names no values) and max speeds 0.5-1.75 m/s; "
    "the mean and std are over the heatmap's cells.",
    "Table II: per trajectory, the RMSE of each controller is averaged over the speeds that "
    "Ideal and the controller both flew (status ok), then |x - ideal| / ideal; 'Average' is the "
    "mean of the three trajectories. References beyond the airframe's thrust (~10 m/s and up on "
    "r = 3 m) are not flown: they are recorded as infeasible and left out of the averages "
    "(docs/deviations.md #9).",
    "Table III: one step over T = 0.05 s on one CPU thread in NumPy float64 (the paper times "
    "RAMP-Net with TensorFlow on an RTX 2080 Ti); the PINN has the paper's 4 x 128 size.",
    "Mean +- std are over seeds; one seed sets the dataset D, the training and the plant.",
    "Plant regimes: `paper` is the literal reading (1 N white thrust noise, which dominates "
    "every MPC's error, so the dynamics models can hardly differ); `calibrated` is the plant "
    "whose Nominal-vs-Ideal rows come closest to the paper's (`rampnet calibrate`, "
    "docs/calibration.md; learned models and PID never enter the calibration). The "
    "calibrated regime is the headline: it is the one in which the paper's comparison can "
    "tell models apart. Each regime has its own dataset D and its own trained models.",
]



# ------------------------------------------------------------------ the experiments
def _section_fig4(ctx: Ctx) -> tuple[str, list[Path]]:
    c = ctx.cfg["fig4"]
    ratios, methods, radii = [float(r) for r in c["ratios"]], c["methods"], c["radii"]
    pct = defaultdict(list)     # (method, radius, ratio) -> [per seed]
    train_s = defaultdict(list)  # (method, ratio) -> [per seed]
    for t in ctx.flights("fig4", "flight"):
        s = spec_of(t)
        pct[(s["controller"], float(s["radius"]), t.labels["ratio"])].append(
            ctx.pct_nominal("fig4", t))
    for t in ctx.tasks("fig4"):
        if t.kind == "train" and t.labels.get("role") == "model":
            method = next(m for m in methods if MODEL_OF_CONTROLLER.get(m) == t.params["model"])
            train_s[(method, t.labels["ratio"])].append(num(ctx.row(t), "train_s"))
    header = ["|D|/|P|"] + [f"{LABEL[m]} r={r:g} m" for m in methods for r in radii] + \
        [f"{LABEL[m]} train s" for m in methods]
    body = []
    for ratio in ratios:
        body.append([ratio_label(ratio)]
                    + [pm(pct[(m, float(r), ratio)], 1) for m in methods for r in radii]
                    + [pm(train_s[(m, ratio)], 1) for m in methods])
    text = ["## Fig. 4 — data skewness |D|/|P|",
            f"Circle at {c['speed']:g} m/s; DTW as % of Nominal MPC's (lower is better) and "
            f"training time; |P| + |D| = {ctx.cfg['n_points']}, train preset "
            f"`{ctx.cfg['train_preset']}`.", "", table(header, body), ""]
    # paper comparison at |D|/|P| = 1
    if 1.0 in ratios and {"ramp-net", "knode-mpc"} <= set(methods):
        cmp_rows = []
        for r in radii:
            ramp, _, _ = mean_std(pct[("ramp-net", float(r), 1.0)])
            kn, _, _ = mean_std(pct[("knode-mpc", float(r), 1.0)])
            ours = 100.0 * (1 - ramp / kn) if math.isfinite(ramp) and math.isfinite(kn) and kn \
                else float("nan")
            cmp_rows.append([f"RAMP-Net lower DTW than KNODE, r = {r:g} m", fmt(ours, 1) + " %",
                             f"~{PAPER_FIG4['ramp_vs_knode_lower_error_pct'].get(float(r), float('nan')):g}"
                             " %"])
        tr, _, _ = mean_std(train_s[("ramp-net", 1.0)])
        tk, _, _ = mean_std(train_s[("knode-mpc", 1.0)])
        faster = 100.0 * (1 - tr / tk) if math.isfinite(tr) and math.isfinite(tk) and tk \
            else float("nan")
        cmp_rows.append(["RAMP-Net faster training than KNODE", fmt(faster, 1) + " %",
                         f"~{PAPER_FIG4['ramp_faster_training_pct']:g} %"])
        all_t = [v for vals in train_s.values() for v in vals if math.isfinite(v)]
        lo, hi = PAPER_FIG4["training_time_range_s"]
        cmp_rows.append(["training times (all points)",
                         f"{min(all_t):.1f}-{max(all_t):.1f} s" if all_t else "-",
                         f"{lo:g}-{hi:g} s (GPU, 2000 epochs)"])
        over = sum(1 for m in methods for r in radii
                   if mean_std(pct[(m, float(r), ratios[0])])[0] > 100)
        cmp_rows.append([f"DTW > 100 % of nominal at |D|/|P| = {ratio_label(ratios[0])}",
                         f"{over} of {len(methods) * len(radii)}", "3 of 4 (at 1/16)"])
        text += ["At |D|/|P| = 1, ours vs the paper's text:", "",
                 table(["quantity", "ours", "paper"], cmp_rows), ""]
    # figure
    fig = new_figure(11, 4.2)
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    styles = ["-o", "--s", ":^", "-.d"]
    for m in methods:
        for j, r in enumerate(radii):
            ms = [mean_std(pct[(m, float(r), q)]) for q in ratios]
            ax1.errorbar(ratios, [a for a, _, _ in ms], yerr=[s for _, s, _ in ms],
                         fmt=styles[j % len(styles)], color=COLOR.get(m), capsize=3,
                         label=f"{LABEL[m]} r={r:g} m")
        ts = [mean_std(train_s[(m, q)]) for q in ratios]
        ax2.errorbar(ratios, [a for a, _, _ in ts], yerr=[s for _, s, _ in ts], fmt="-o",
                     color=COLOR.get(m), capsize=3, label=LABEL[m])
    for ax in (ax1, ax2):
        ax.set_xscale("log", base=2)
        ax.set_xticks(ratios)
        ax.set_xticklabels([ratio_label(q) for q in ratios])
        ax.set_xlabel("|D| / |P|")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    ax1.axhline(100, color="0.5", lw=0.8, ls="--")
    ax1.set_ylabel("DTW, % of nominal")
    ax1.set_title("(a) 3-D DTW tracking error")
    ax2.set_ylabel("training time, s")
    ax2.set_title("(b) training time")
    path = save(fig, ctx.figure("fig4_skewness.png"))
    text += [f"![Fig. 4]({path.name})", ""]
    return "\n".join(text), [path]


def _section_fig5(ctx: Ctx) -> tuple[str, list[Path]]:
    c = ctx.cfg["fig5"]
    trajs, radii, speeds, methods = c["trajectories"], c["radii"], c["speeds"], c["methods"]
    cell = defaultdict(list)  # (traj, method, radius, speed) -> [per seed]
    for t in ctx.flights("fig5", "flight"):
        s = spec_of(t)
        cell[(s["trajectory"], s["controller"], float(s["radius"]), float(s["speed"]))].append(
            ctx.pct_nominal("fig5", t))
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
    means_table = table(["trajectory", "method", "mean % (ours)", "std (ours)", "cells",
                         "mean % (paper)", "std (paper)"], body)
    text += [means_table, ""]
    ctx.headline += ["Fig. 5: mean DTW, % of nominal (lower is better)", "", means_table, ""]
    for traj in trajs:
        header = ["speed m/s"] + [f"{LABEL[m]} r={r:g}" for m in methods for r in radii]
        rows = [[f"{v:g}"] + [pm(cell[(traj, m, float(r), float(v))], 1)
                              for m in methods for r in radii] for v in speeds]
        text += [f"{traj} (DTW % of nominal):", "", table(header, rows), ""]
    # figure: one panel per method (columns) per trajectory (rows); radius on x, speed on y
    fig = new_figure(3.3 * len(methods) + 1.0, 3.0 * len(trajs) + 0.4)
    allv = [mean_std(v)[0] for v in cell.values()]
    allv = [v for v in allv if math.isfinite(v)]
    vmin, vmax = (min(allv), max(allv)) if allv else (0.0, 100.0)
    if vmax <= vmin:
        vmax = vmin + 1.0
    image = None
    for i, traj in enumerate(trajs):
        for j, m in enumerate(methods):
            ax = fig.add_subplot(len(trajs), len(methods), i * len(methods) + j + 1)
            grid = np.array([[mean_std(cell[(traj, m, float(r), float(v))])[0] for r in radii]
                             for v in speeds])
            image = ax.imshow(np.ma.masked_invalid(grid), origin="lower", aspect="auto",
                              cmap="viridis_r", vmin=vmin, vmax=vmax)
            for a in range(len(speeds)):
                for b in range(len(radii)):
                    val = grid[a, b]
                    ax.text(b, a, "-" if not math.isfinite(val) else f"{val:.0f}",
                            ha="center", va="center", fontsize=8,
                            color="white" if math.isfinite(val) and
                            val > vmin + 0.6 * (vmax - vmin) else "black")
            ax.set_xticks(range(len(radii)))
            ax.set_xticklabels([f"{r:g}" for r in radii])
            ax.set_yticks(range(len(speeds)))
            ax.set_yticklabels([f"{v:g}" for v in speeds] if j == 0 else [])
            ax.set_title(f"{LABEL[m]} — {traj}", fontsize=10)
            if i == len(trajs) - 1:
                ax.set_xlabel("radius, m")
            if j == 0:
                ax.set_ylabel("max speed, m/s")
    if image is not None:
        fig.colorbar(image, ax=fig.axes, shrink=0.8, label="DTW, % of nominal")
    path = save(fig, ctx.figure("fig5_heatmaps.png"))
    text += [f"![Fig. 5]({path.name})", ""]
    return "\n".join(text), [path]


FIG6_DATASET_TEXT = {
    "D": "models trained on the default dataset D (circles at <= 1.75 m/s): every speed here "
         "is an extrapolation",
    "D-wide": "models trained on D-wide (D's circles also flown at 2.5, 5 and 7.5 m/s): the "
              "evaluated speeds are in the data",
}


def _section_fig6(ctx: Ctx) -> tuple[str, list[Path]]:
    datasets = list(ctx.cfg["fig6"].get("datasets", {"D": {}}))
    texts, paths = [], []
    for name in datasets:
        text, p = _fig6_block(ctx, name, "" if name == datasets[0] else
                              "_" + name.lower().replace("d-", ""))
        texts.append(text)
        paths += p
    return "\n".join(texts), paths


def _fig6_block(ctx: Ctx, dataset: str, suffix: str) -> tuple[str, list[Path]]:
    c = ctx.cfg["fig6"]
    trajs, speeds, methods = c["trajectories"], [float(v) for v in c["speeds"]], c["methods"]
    rmse = defaultdict(dict)    # (traj, method, speed) -> {seed: rmse}
    status = defaultdict(list)  # (traj, method, speed) -> statuses
    for t in ctx.flights("fig6", "flight"):
        if t.labels.get("dataset", "D") != dataset:
            continue
        s = spec_of(t)
        k = (s["trajectory"], s["controller"], float(s["speed"]))
        row = ctx.row(t)
        status[k].append(row.get("status", "not run") if row else "not run")
        rmse[k][s["seed"]] = num(row, "rmse")
    infeasible = {(tr, v) for (tr, m, v), sts in status.items() if "infeasible" in sts}
    n_inf = sum(sts.count("infeasible") for sts in status.values())
    n_crash = sum(sts.count("crashed") for sts in status.values())

    def cell(traj, m, v):
        sts = status.get((traj, m, v), [])
        if sts and all(s == "infeasible" for s in sts):
            return "infeasible"
        txt = pm(list(rmse[(traj, m, v)].values()), 3)
        if "crashed" in sts:
            txt += f" ({sts.count('crashed')} crashed)"
        return txt

    text = [f"## Fig. 6 and Table II — robustness at speed ({dataset})",
            FIG6_DATASET_TEXT.get(dataset, f"models trained on {dataset}") + ".", "",
            f"r = {c['radius']:g} m, max speeds {', '.join(f'{v:g}' for v in speeds)} m/s. "
            f"References the airframe cannot fly are not flown: {n_inf} flights are recorded as "
            f"infeasible ({len(infeasible)} trajectory/speed pairs: "
            f"{', '.join(f'{tr} {v:g} m/s' for tr, v in sorted(infeasible)) or 'none'}); "
            f"{n_crash} flights crashed.", ""]
    # Table II
    seeds = ctx.cfg["seeds"]
    t2 = {}
    for m in methods:
        if m == "ideal-mpc":
            continue
        for traj in trajs:
            per_seed = []
            for seed in seeds:
                pairs = [(rmse[(traj, m, v)].get(seed, float("nan")),
                          rmse[(traj, "ideal-mpc", v)].get(seed, float("nan"))) for v in speeds]
                pairs = [(a, b) for a, b in pairs if math.isfinite(a) and math.isfinite(b)]
                if pairs:
                    xm, im = np.mean([a for a, _ in pairs]), np.mean([b for _, b in pairs])
                    per_seed.append(abs(xm - im) / im if im > 0 else float("nan"))
            t2[(m, traj)] = per_seed
        avg = []
        for i in range(len(seeds)):
            vals = [t2[(m, tr)][i] for tr in trajs if len(t2[(m, tr)]) > i]
            if len(vals) == len(trajs):
                avg.append(float(np.mean(vals)))
        t2[(m, "average")] = avg
        ctx.note(f"Table II average ({dataset})", m, mean_std(avg)[0])
    below = []  # |x - ideal| hides the sign: say where a controller beat the oracle
    for m in methods:
        for traj in trajs:
            xs = [rmse[(traj, m, v)].get(sd, float("nan")) for v in speeds for sd in seeds]
            ids = [rmse[(traj, "ideal-mpc", v)].get(sd, float("nan")) for v in speeds
                   for sd in seeds]
            pairs = [(a, b) for a, b in zip(xs, ids) if math.isfinite(a) and math.isfinite(b)]
            if m != "ideal-mpc" and pairs and np.mean([a for a, _ in pairs]) < \
                    np.mean([b for _, b in pairs]):
                below.append(f"{LABEL[m]} on {traj}")
    cols = trajs + ["average"]
    body = [[LABEL[m]] + [f"{pm(t2[(m, tr)], 2)} ({fmt(PAPER_TABLE2.get(m, {}).get(tr, float('nan')), 2)})"
                          for tr in cols] for m in methods if m != "ideal-mpc"]
    table2 = table(["controller"] + cols, body)
    text += ["Table II: relative increase of the speed-averaged RMSE from Ideal, "
             "|x - ideal| / ideal — ours (paper):", "", table2, ""]
    ctx.headline += [f"Table II ({dataset}): relative RMSE increase from Ideal — ours (paper)",
                     "", table2, ""]
    if below:
        text += ["Note: lower RMSE than Ideal MPC (so the relative *increase* is really a "
                 "decrease) for " + ", ".join(below) + ".", ""]
    # per-speed RMSE tables
    for traj in trajs:
        rows = [[f"{v:g}"] + [cell(traj, m, v) for m in methods] for v in speeds]
        text += [f"RMSE (m), {traj}:", "", table(["speed m/s"] + [LABEL[m] for m in methods],
                                                 rows), ""]
    text += ["Paper text (Fig. 6): errors within ~"
             + ", ".join(f"{v:g}x ({LABEL[m]})" for m, v in PAPER_FIG6_TEXT.items())
             + " of Ideal's.", ""]
    # figure
    fig = new_figure(4.6 * len(trajs), 4.0)
    for i, traj in enumerate(trajs):
        ax = fig.add_subplot(1, len(trajs), i + 1)
        for m in methods:
            ms = [mean_std(list(rmse[(traj, m, v)].values())) for v in speeds]
            y = np.array([a for a, _, _ in ms])
            if np.any(np.isfinite(y)):
                ax.errorbar(speeds, y, yerr=[s for _, s, _ in ms], fmt="-o", ms=4, capsize=3,
                            color=COLOR.get(m), label=LABEL[m])
        bad = [v for v in speeds if (traj, v) in infeasible]
        for j, v in enumerate(bad):
            ax.axvspan(v - 0.6, v + 0.6, color="0.85", zorder=0,
                       label="infeasible (not flown)" if j == 0 else None)
            ax.text(v, 0.5, "infeasible", rotation=90, transform=ax.get_xaxis_transform(),
                    ha="center", va="center", fontsize=8, color="0.3")
        ax.set_yscale("log")
        ax.set_xticks(speeds)
        ax.set_xlabel("max speed, m/s")
        if i == 0:
            ax.set_ylabel("position RMSE, m")
        ax.set_title(traj)
        ax.grid(True, alpha=0.3, which="both")
        if i == len(trajs) - 1 and ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="best")
    path = save(fig, ctx.figure(f"fig6_rmse{suffix}.png"))
    text += [f"![Fig. 6 ({dataset})]({path.name})", ""]
    return "\n".join(text), [path]


def _section_table3(ctx: Ctx) -> tuple[str, list[Path]]:
    per = defaultdict(lambda: defaultdict(list))
    for t in ctx.plan["table3"]:
        row = ctx.row(t)
        if row and row.get("status") == "ok":
            for name, r in row.get("latency", {}).items():
                per[name]["mean"].append(r["mean_s"])
                per[name]["median"].append(r["median_s"])
    c = ctx.cfg["table3"]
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
    text = ["## Table III — latency of one model step",
            f"T = {c['T']:g} s, PINN {' x '.join(map(str, c['hidden']))} tanh, one CPU thread, "
            f"{c['repeats']} repeats (RK45: a tenth). Seconds per step.", "",
            table(["method", "mean s (ours)", "median s (ours)", "median / RK4 (ours)",
                   "mean s (paper)", "median s (paper)"], body), ""]
    return "\n".join(text), []


def _section_ablations(ctx: Ctx) -> tuple[str, list[Path]]:
    c = ctx.cfg["ablations"]
    pct, dtw, rm, ts = (defaultdict(list) for _ in range(4))
    for t in ctx.flights("ablations", "flight"):
        v = t.labels["variant"]
        pct[v].append(ctx.pct_nominal("ablations", t))
        dtw[v].append(num(ctx.row(t), "dtw"))
        rm[v].append(num(ctx.row(t), "rmse"))
    for t in ctx.tasks("ablations"):
        if t.kind == "train":
            ts[t.labels["variant"]].append(num(ctx.row(t), "train_s"))
    base = [num(ctx.row(t), "dtw") for t in ctx.flights("ablations", "baseline")]
    body = [[v, pm(pct[v], 1), pm(dtw[v], 3), pm(rm[v], 4), pm(ts[v], 1)]
            for v in c["variants"]]
    body.append(["Nominal MPC", "100", pm(base, 3), pm(
        [num(ctx.row(t), "rmse") for t in ctx.flights("ablations", "baseline")], 4), "-"])
    text = ["## Ablations",
            f"{c['trajectory']} r = {c['radius']:g} m at {c['speed']:g} m/s. Variants of the "
            "RAMP-Net training: sigma = 0 (no parametric uncertainty f_hat), physics loss only "
            "(no data), data loss only (no collocation points), the paper's literal network "
            "input with the position, collocation points in D's box only (no flight envelope), "
            "the paper's loss weights 1 / 1, and the `taylor` ansatz x0 + t f + t^2/T N instead "
            "of the nominal RK4 base (docs/pinn.md). The paper reports no ablation numbers.", "",
            table(["variant", "DTW % of nominal", "DTW", "RMSE m", "train s"], body), ""]
    return "\n".join(text), []


def _section_generalization(ctx: Ctx) -> tuple[str, list[Path]]:
    c = ctx.cfg["generalization"]
    regimes, cases = c["regimes"], c["cases"]
    methods = [m for m in c["methods"] if m != "nominal-mpc"]
    pct = {"dtw": defaultdict(list), "rmse": defaultdict(list)}  # (regime, case, m) -> seeds
    for t in ctx.flights("generalization", "flight"):
        key = (t.labels["regime"], t.labels["case"], spec_of(t)["controller"])
        for metric in pct:
            pct[metric][key].append(ctx.pct_nominal("generalization", t, metric))
    text = ["## Generalization — references absent from D",
            "D: circles r = 3, 4 m about the origin at 1 m height, 0.5-1.75 m/s. Each case "
            "differs from D in shape, centre, height, radius or speed; random references use "
            "trajectory seeds >= 1000 (never used for D). In each plant regime D is collected "
            "and the models trained in that regime. DTW (RMSE) as % of Nominal MPC's on the "
            "same reference, plant and seed; below 100 = better than nominal.", ""]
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
                if m == "ramp-net" and n and (d > 100 or r > 100):
                    losses.append(f"{regime}: {case['name']} (DTW {d:.0f} %, RMSE {r:.0f} %)")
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
    text += ["RAMP-Net above nominal: " + ("; ".join(losses) if losses else "none") + ".", "",
             f"![Generalization]({path.name})", ""]
    return "\n".join(text), [path]


#: experiments whose flights are compared against the nominal prior (issue 9's "never worse")
PRIOR_EXPERIMENTS = ("fig5", "fig6", "generalization")


def _prior_cells(ctx: Ctx) -> list[dict]:
    """Every reference that RAMP-Net and Nominal MPC both flew (same experiment, regime,
    dataset, reference and plant): per-seed DTW and RMSE of every controller on it."""
    cells: dict = {}
    for exp in PRIOR_EXPERIMENTS:
        for t in ctx.flights(exp):
            s = dict(spec_of(t))
            controller, seed = s.pop("controller"), s.pop("seed")
            key = (exp, t.labels.get("regime", s.get("disturbances")),
                   t.labels.get("dataset", "D"), json.dumps(s, sort_keys=True))
            c = cells.setdefault(key, {"experiment": exp, "regime": key[1], "dataset": key[2],
                                       "spec": s, "case": t.labels.get("case"),
                                       "values": defaultdict(dict)})
            row = ctx.row(t)
            c["values"][controller][seed] = (num(row, "dtw"), num(row, "rmse"))
    out = []
    for c in cells.values():
        vals = c["values"]
        seeds = [sd for sd in vals.get("ramp-net", {}) if sd in vals.get("nominal-mpc", {})
                 and all(math.isfinite(v) for v in (*vals["ramp-net"][sd],
                                                    *vals["nominal-mpc"][sd]))]
        if not seeds:
            continue
        mean = {m: tuple(float(np.mean([vals[m][sd][i] for sd in seeds if sd in vals[m]
                                        and math.isfinite(vals[m][sd][i])] or [np.nan]))
                         for i in (0, 1)) for m in vals}
        c.update(seeds=seeds, mean=mean)
        out.append(c)
    return out


def _cell_name(ctx: Ctx, c: dict) -> str:
    s = c["spec"]
    name = f"{s['trajectory']} r={s['radius']:g} m {s['speed']:g} m/s"
    if c["experiment"] == "generalization" and c.get("case") is not None:
        name = ctx.cfg["generalization"]["cases"][c["case"]]["name"]
    if c["experiment"] == "fig6":
        name += f" (trained on {c['dataset']})"
    return name


def _section_prior(ctx: Ctx) -> tuple[str, list[Path]]:
    """RAMP-Net against the nominal model it is built on, over every shared reference."""
    cells = _prior_cells(ctx)
    if not cells:
        return "", []
    learned = [m for m in ("knode-mpc", "gp-mpc") if any(m in c["mean"] for c in cells)]
    rows, losses = [], []
    by = defaultdict(list)
    for c in cells:
        by[(c["experiment"], c["regime"])].append(c)
    for (exp, regime), cs in sorted(by.items()):
        ratio = {i: [c["mean"]["ramp-net"][i] / c["mean"]["nominal-mpc"][i] for c in cs]
                 for i in (0, 1)}
        above = [sum(1 for r in ratio[i] if r > 1) for i in (0, 1)]
        rows.append([exp, regime, str(len(cs)), f"{above[0]}", f"{above[1]}",
                     fmt(100 * max(ratio[0]), 0), fmt(100 * float(np.median(ratio[0])), 0)])
        for c, rd, rr in zip(cs, ratio[0], ratio[1]):
            if rd > 1 or rr > 1:
                others = [f"{LABEL[m]} {100 * c['mean'][m][0] / c['mean']['nominal-mpc'][0]:.0f} %"
                          for m in learned if m in c["mean"]
                          and math.isfinite(c["mean"][m][0])]
                losses.append([exp, regime, _cell_name(ctx, c), str(len(c["seeds"])),
                               fmt(c["mean"]["nominal-mpc"][0], 3), fmt(100 * rd, 0),
                               fmt(100 * rr, 0), ", ".join(others) or "-"])
    n = len(cells)
    n_dtw = sum(int(r[3]) for r in rows)
    n_rmse = sum(int(r[4]) for r in rows)
    text = ["## RAMP-Net against its nominal prior",
            "The paper's claim is robustness: RAMP-Net should never track worse than the "
            "nominal MPC whose model it corrects. Every reference of Fig. 5, Fig. 6 (both "
            "datasets) and the generalization suite that both flew, per plant regime; means "
            "over the seeds both finished.", "",
            table(["experiment", "regime", "references", "DTW above nominal",
                   "RMSE above nominal", "worst DTW %", "median DTW %"], rows), "",
            f"In all: RAMP-Net's DTW is above nominal's on **{n_dtw} of {n}** references, its "
            f"RMSE on **{n_rmse} of {n}**."]
    ctx.headline += [f"RAMP-Net above nominal MPC: DTW on {n_dtw} of {n} references, RMSE on "
                     f"{n_rmse} of {n} (Fig. 5, Fig. 6, generalization, every regime)", ""]
    if losses:
        text += ["", "Where it is above (DTW and RMSE as % of nominal's; the other learned "
                 "models' DTW on the same reference: where they are above nominal too, the "
                 "reference is one where the data do not help any model, not a fault of the "
                 "physics prior alone):", "",
                 table(["experiment", "regime", "reference", "seeds", "nominal DTW",
                        "RAMP-Net DTW %", "RAMP-Net RMSE %", "others (DTW %)"], losses)]
    # figure: every reference, DTW % against RMSE % of nominal
    fig = new_figure(6.2, 4.6)
    ax = fig.add_subplot(1, 1, 1)
    markers = {"fig5": "o", "fig6": "s", "generalization": "^"}
    regimes = sorted({c["regime"] for c in cells})
    colors = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple"]
    for c in cells:
        d = 100 * c["mean"]["ramp-net"][0] / c["mean"]["nominal-mpc"][0]
        r = 100 * c["mean"]["ramp-net"][1] / c["mean"]["nominal-mpc"][1]
        ax.scatter([d], [r], marker=markers.get(c["experiment"], "x"), s=18, alpha=0.7,
                   color=colors[regimes.index(c["regime"]) % len(colors)])
    for exp, mk in markers.items():
        ax.scatter([], [], marker=mk, color="0.4", label=exp)
    for i, reg in enumerate(regimes):
        ax.scatter([], [], marker="o", color=colors[i % len(colors)], label=f"`{reg}`")
    ax.axvline(100, color="0.3", lw=0.8, ls="--")
    ax.axhline(100, color="0.3", lw=0.8, ls="--")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("RAMP-Net DTW, % of nominal")
    ax.set_ylabel("RAMP-Net RMSE, % of nominal")
    ax.set_title("RAMP-Net vs its nominal prior (below 100 = better)", fontsize=10)
    ax.grid(True, alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="lower right")
    path = save(fig, ctx.out / "prior.png")
    text += ["", f"![RAMP-Net vs nominal]({path.name})", ""]
    return "\n".join(text), [path]


#: experiments reported once (their own regimes, or none)
REGIME_FREE = ("table3", "generalization")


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
    head = " and ".join(f"`{r}`" for r in regimes)
    return "\n".join([f"## Plant regimes side by side: {head}",
                      "Mean over seeds; the sections below give the spread and the paper's "
                      "values.", "", table(["quantity", "method"] + regimes, rows)])


SECTIONS = {"fig4": _section_fig4, "fig5": _section_fig5, "fig6": _section_fig6,
            "table3": _section_table3, "ablations": _section_ablations,
            "generalization": _section_generalization}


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


def _deviations_text() -> str:
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent / "docs" / "deviations.md"
        if cand.exists():
            body = cand.read_text()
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
    if reasons:
        lines += ["Reasons of skipped / failed tasks (count x reason):", ""]
        lines += [f"- {n} x `{r}`" for r, n in reasons.most_common(15)]
        lines.append("")
    return "\n".join(lines)


def write_report(out_dir, rows: list[dict] | None = None) -> Path:
    """Write ``report.md`` (and the figures) for the sweep in ``out_dir``."""
    from rampnet.benchreport import machine_line

    out = Path(out_dir)
    cfg = json.loads((out / CONFIG_JSON).read_text())
    plan = build_plan(cfg)
    rows = load_results(out) if rows is None else rows
    ctx = Ctx(cfg, plan, {r["key"]: r for r in rows}, out)
    parts = [f"# RAMP-Net reproduction report (`--{cfg['mode']}`)", "",
             "Sanyal & Roy, *RAMP-Net*, ICRA 2023, Section V: every table and figure with our "
             "numbers beside the published ones. Regenerate with `rampnet reproduce --report-only "
             f"--out {out}`.", "",
             f"- experiments: {', '.join(cfg['experiments'])}; seeds: {cfg['seeds']}",
             f"- machine: {machine_line()}",
             "- versions: " + ", ".join(f"{k} {v}" for k, v in versions().items()),
             f"- results: `{'results.jsonl'}` ({len(rows)} rows), `results.csv`, resolved "
             f"config `{CONFIG_JSON}`", ""]
    if cfg.get("sweep"):
        s = cfg["sweep"]
        parts += [f"- last sweep: {s.get('line', '')}", ""]
    parts.append(_status_section(ctx))
    regimes = list(cfg.get("regimes") or [cfg.get("flight", {}).get("disturbances", "paper")])
    body = []
    for exp in cfg["experiments"]:
        if exp in REGIME_FREE:
            text, _ = SECTIONS[exp](ctx)
            body += [text, ""]
            continue
        for i, regime in enumerate(regimes):
            sub = ctx.for_regime(regime, "" if i == 0 else f"_{regime}")
            if len(regimes) > 1:
                ctx.headline += [f"`{regime}` plant:", ""]
            text, _ = SECTIONS[exp](sub)
            if len(regimes) > 1:  # say the regime in the section's title
                first, _, rest = text.partition("\n")
                text = f"{first} — `{regime}` plant\n{rest}"
            body += [text, ""]
    if len(regimes) > 1:
        parts += [_side_by_side(ctx, regimes), ""]
    prior, _ = _section_prior(ctx)
    if prior:
        parts += [prior, ""]
    parts += body
    parts += ["## Choices of this reproduction", ""] + [f"- {n}" for n in REPRODUCE_NOTES] + [""]
    parts += ["## Deviations from the paper (docs/deviations.md)", "", _deviations_text(), ""]
    parts += ["## Resolved configuration", "", "```json",
              json.dumps({k: v for k, v in cfg.items() if k != "sweep"}, indent=1), "```", ""]
    path = out / REPORT_MD
    for target, lines in ((path, parts), (out / HEADLINE_MD, ctx.headline)):
        atomic_write_text(target, "\n".join(lines))
    return path
