"""The cross-experiment section "RAMP-Net against its nominal prior": every reference that
RAMP-Net and Nominal MPC both flew in the experiments of :data:`COMPARED` (same experiment,
regime, dataset, reference and plant), RAMP-Net's DTW and RMSE as % of nominal's (issue 9's
"never worse"). It plans nothing of its own.
"""
from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from rampnet.experiments.report_kit import Ctx, fmt, new_figure, num, save, spec_of, table
from rampnet.registry import LABEL

#: experiments whose flights are compared against the nominal prior (issue 9's "never worse");
#: the actuator experiment's lagged vehicles too, each MPC variant against the nominal MPC
#: with its own knowledge of the lag (issue 30)
COMPARED = ("fig5", "fig6", "generalization", "actuator")


def _cells(ctx: Ctx) -> list[dict]:
    """Every reference that RAMP-Net and Nominal MPC both flew (same experiment, regime,
    dataset, reference and plant): per-seed DTW and RMSE of every controller on it."""
    cells: dict = {}
    for exp in COMPARED:
        for t in ctx.flights(exp):
            s = dict(spec_of(t))
            controller, seed = s.pop("controller"), s.pop("seed")
            variant = t.labels.get("variant")
            if variant is not None:  # the MPC's lag is the variant's (and the model's)
                s.pop("mpc", None)
            key = (exp, t.labels.get("regime", s.get("disturbances")),
                   t.labels.get("dataset", "D"), json.dumps(s, sort_keys=True), variant)
            c = cells.setdefault(key, {"experiment": exp, "regime": key[1], "dataset": key[2],
                                       "spec": s, "case": t.labels.get("case"),
                                       "variant": variant, "tau": t.labels.get("tau"),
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
    if c.get("variant") is not None:
        name += f", rotor lag {1e3 * c['tau']:g} ms, MPC tau {c['variant']}"
    return name


def section(ctx: Ctx) -> tuple[str, list[Path]]:
    """RAMP-Net against the nominal model it is built on, over every shared reference."""
    cells = _cells(ctx)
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
            "datasets), the generalization suite and the lagged vehicles of the actuator "
            "experiment (each MPC variant against the nominal MPC with the same knowledge of "
            "the lag) that both flew, per plant regime; means over the seeds both finished.",
            "",
            table(["experiment", "regime", "references", "DTW above nominal",
                   "RMSE above nominal", "worst DTW %", "median DTW %"], rows), "",
            f"In all: RAMP-Net's DTW is above nominal's on **{n_dtw} of {n}** references, its "
            f"RMSE on **{n_rmse} of {n}**."]
    ctx.headline += [f"RAMP-Net above nominal MPC: DTW on {n_dtw} of {n} references, RMSE on "
                     f"{n_rmse} of {n} (Fig. 5, Fig. 6, generalization, lagged motors, every "
                     "regime)", ""]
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
    markers = {"fig5": "o", "fig6": "s", "generalization": "^", "actuator": "D"}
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
