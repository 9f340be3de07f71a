"""Fig. 4: data skewness. |D|/|P| in {1/16 .. 1} with |P| + |D| fixed, RAMP-Net and KNODE-MPC
trained on D at each ratio and flown on circles r = 3, 4 m at 1 m/s: DTW % of nominal and the
training time, beside the numbers of the paper's text.

The point |D|/|P| = 1 is the model of Fig. 5, Fig. 6 and the ablations (the same task key).
"""
from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

from rampnet.experiments.report_kit import (
    Ctx, fmt, mean_std, new_figure, num, pm, ratio_label, save, spec_of, table)
from rampnet.registry import COLOR, LABEL, MODEL_OF_CONTROLLER

NAME = "fig4"
ALIASES: tuple[str, ...] = ()
PER_REGIME = True

#: Fig. 4 text / caption
PAPER_FIG4 = {"ramp_vs_knode_lower_error_pct": {3.0: 61.0, 4.0: 59.0},
              "ramp_faster_training_pct": 11.0, "training_time_range_s": (568.0, 1687.0),
              "ratio_1_16_over_100pct": "3 of 4 DTW errors exceed 100 % of nominal"}

FULL = {"ratios": [1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0],
        "methods": ["ramp-net", "ramp-net-id", "knode-mpc"],
        "trajectory": "circle", "radii": [3.0, 4.0], "speed": 1.0}
QUICK = {**FULL, "ratios": [1 / 4, 1.0], "radii": [3.0]}

#: the second note is the rule of every "% of nominal" of the report (Fig. 4, 5, ablations)
NOTES = [
    "Fig. 4: |P| + |D| is the preset's `n_points` (paper 5000; `--quick` 1000); the same "
    "|D|/|P| is passed to KNODE's trainer, which uses it as its sample count |D| "
    "(the paper: 'for KNODE-MPC this translates to the sample complexity').",
    "Fig. 4/5 and the ablations: DTW % of nominal = 100 * DTW(method) / DTW(Nominal MPC) on the "
    "same reference, the same plant and the same seed (plant noise identical).",
]


# ------------------------------------------------------------------ plan
def plan(cfg: dict, seed: int, tools) -> None:
    """Per ratio and method a model trained on ``tools.data`` and its circle flights; one
    Nominal MPC baseline per radius."""
    c, data = cfg[NAME], tools.data
    for ratio in c["ratios"]:
        for method in c["methods"]:
            m = tools.add(tools.model(method, data, seed, data_ratio=float(ratio)),
                          role="model", ratio=float(ratio))
            for r in c["radii"]:
                tools.add(tools.fly(method, data, seed, m, trajectory=c["trajectory"], radius=r,
                                    speed=c["speed"]), role="flight", ratio=float(ratio))
    for r in c["radii"]:
        tools.add(tools.fly("nominal-mpc", data, seed, trajectory=c["trajectory"], radius=r,
                            speed=c["speed"]), role="baseline")


# ------------------------------------------------------------------ report section
def section(ctx: Ctx) -> tuple[str, list[Path]]:
    """The ratio table, ours vs the paper's text at |D|/|P| = 1, ``fig4_skewness.png``."""
    c = ctx.cfg[NAME]
    ratios, methods, radii = [float(r) for r in c["ratios"]], c["methods"], c["radii"]
    pct = defaultdict(list)     # (method, radius, ratio) -> [per seed]
    train_s = defaultdict(list)  # (method, ratio) -> [per seed]
    for t in ctx.flights(NAME, "flight"):
        s = spec_of(t)
        pct[(s["controller"], float(s["radius"]), t.labels["ratio"])].append(
            ctx.pct_nominal(NAME, t))
    for t in ctx.tasks(NAME):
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
            published = PAPER_FIG4["ramp_vs_knode_lower_error_pct"].get(float(r), float("nan"))
            cmp_rows.append([f"RAMP-Net lower DTW than KNODE, r = {r:g} m", fmt(ours, 1) + " %",
                             f"~{published:g} %"])
            if math.isfinite(published):
                ctx.claim("Fig. 4", f"RAMP-Net lower DTW than KNODE-MPC, |D|/|P| = 1, "
                          f"circle r = {r:g} m", ours, published, against="knode-mpc")
        tr, _, _ = mean_std(train_s[("ramp-net", 1.0)])
        tk, _, _ = mean_std(train_s[("knode-mpc", 1.0)])
        faster = 100.0 * (1 - tr / tk) if math.isfinite(tr) and math.isfinite(tk) and tk \
            else float("nan")
        cmp_rows.append(["RAMP-Net faster training than KNODE", fmt(faster, 1) + " %",
                         f"~{PAPER_FIG4['ramp_faster_training_pct']:g} %"])
        ctx.claim("Fig. 4", "RAMP-Net trains faster than KNODE-MPC, |D|/|P| = 1", faster,
                  PAPER_FIG4["ramp_faster_training_pct"], against="knode-mpc")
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
    if 1.0 in ratios and "knode-mpc" in methods:  # where the paper's text puts RAMP-Net
        for r in radii:
            claim = PAPER_FIG4["ramp_vs_knode_lower_error_pct"].get(float(r))
            kn = mean_std(pct[("knode-mpc", float(r), 1.0)])[0]
            if claim is not None and math.isfinite(kn):
                ax1.scatter([1.0], [kn * (1 - claim / 100)], marker="*", s=140,
                            color=COLOR.get("ramp-net"), edgecolor="k", zorder=4,
                            label=f"paper: RAMP-Net {claim:g} % below KNODE, r={r:g} m")
        ax1.legend(fontsize=8)
    ax1.axhline(100, color="0.5", lw=0.8, ls="--")
    ax1.set_ylabel("DTW, % of nominal")
    ax1.set_title("(a) 3-D DTW tracking error")
    lo, hi = PAPER_FIG4["training_time_range_s"]  # the paper's, beside ours
    ax2.axhspan(lo, hi, color="0.6", alpha=0.25, label=f"paper: {lo:g}-{hi:g} s (GPU, 2000 "
                                                      "epochs, every point)")
    ax2.set_yscale("log")
    ax2.legend(fontsize=8)
    ax2.set_ylabel("training time, s")
    ax2.set_title("(b) training time")
    path = save(fig, ctx.figure("fig4_skewness.png"))
    text += [f"![Fig. 4]({path.name})", ""]
    return "\n".join(text), [path]
