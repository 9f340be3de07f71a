"""Fig. 6 and Table II: robustness at speed. RMSE of all six controllers on r = 3 m at
2.5 .. 12.5 m/s, random, circle and lemniscate; Table II = relative increase from Ideal of the
speed-averaged RMSE, beside the paper's.

Fig. 6 runs once per dataset of ``fig6.datasets``: ``D`` (the default dataset, <= 1.75 m/s:
the fast references test extrapolation) and ``D-wide`` (D's circles also flown at the
evaluated speeds 2.5-7.5 m/s).
"""
from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from rampnet.experiments.report_kit import (
    Ctx, advantage, fmt, mean_std, new_figure, num, pm, save, spec_of, table)
from rampnet.experiments.catalog.verdict import PID_FACTOR, pid_remark
from rampnet.experiments.sweep import collect_task
from rampnet.collect import DATASETS
from rampnet.registry import COLOR, CONTROLLERS, LABEL, MODEL_OF_CONTROLLER

NAME = "fig6"
#: ``--only table2`` is this sweep
ALIASES = ("table2",)
PER_REGIME = True

#: Table II: relative increase of the average RMSE from Ideal, |x - ideal| / ideal
PAPER_TABLE2 = {
    "nominal-mpc": {"random": 4.61, "circle": 44.23, "lemniscate": 51.45, "average": 33.43},
    "pid": {"random": 3.59, "circle": 29.81, "lemniscate": 46.67, "average": 26.67},
    "gp-mpc": {"random": 1.49, "circle": 13.35, "lemniscate": 30.01, "average": 14.95},
    "knode-mpc": {"random": 1.38, "circle": 11.02, "lemniscate": 26.97, "average": 13.12},
    "ramp-net": {"random": 1.05, "circle": 8.43, "lemniscate": 20.34, "average": 9.94},
}
#: Fig. 6 text: final multiples of Ideal's RMSE
PAPER_FIG6_TEXT = {"pid": 27.0, "gp-mpc": 15.0, "knode-mpc": 13.0, "ramp-net": 10.0}

FULL = {"trajectories": ["random", "circle", "lemniscate"], "radius": 3.0,
        "speeds": [2.5, 5.0, 7.5, 10.0, 12.5], "methods": list(CONTROLLERS),
        # dataset name -> overrides of "collect"
        "datasets": {name: {k: list(v) for k, v in DATASETS[name].items()}
                     for name in ("D", "D-wide")}}
#: the quick run: one speed, and only D-wide (the models trained on D fly fig4/fig5; the
#: extrapolation table of D is --full's)
QUICK = {**FULL, "speeds": [5.0],
         "datasets": {"D-wide": {"speeds": [0.5, 1.0, 1.75, 2.5, 5.0, 7.5]}}}

#: settings dataclass of the entries of a grid key (the --overrides schema, paper.py):
#: each dataset is fields of CollectConfig (overrides of "collect")
OVERRIDE_FIELDS = {"datasets": "collect"}
NOTES = [
    "Table II: per trajectory, the RMSE of each controller is averaged over the speeds that "
    "Ideal and the controller both flew (status ok), then |x - ideal| / ideal; 'Average' is the "
    "mean of the three trajectories. References beyond the airframe's thrust (~10 m/s and up on "
    "r = 3 m) are not flown: they are recorded as infeasible and left out of the averages "
    "(docs/deviations.md #9).",
]


# ------------------------------------------------------------------ plan
def plan(cfg: dict, seed: int, tools) -> None:
    """Per dataset (``D`` is ``tools.data``, any other is collected in ``tools.regime``):
    the learned models, then every reference flown by every controller."""
    c, data = cfg[NAME], tools.data
    for ds_name, ds_opts in c.get("datasets", {"D": {}}).items():
        d = data if not ds_opts else tools.add(
            collect_task(seed=seed, **{**cfg["collect"], "disturbances": tools.regime,
                                       **ds_opts}), role="data", dataset=ds_name)
        for method in c["methods"]:
            if method in MODEL_OF_CONTROLLER:
                tools.add(tools.model(method, d, seed), role="model", dataset=ds_name)
        for traj in c["trajectories"]:
            for v in c["speeds"]:
                for method in c["methods"]:
                    # the references' own durations: at 2.5-12.5 m/s the speed ramps
                    # alone take most of them (no cap of the quick run applies)
                    tools.add(tools.fly(method, d, seed, trajectory=traj, radius=c["radius"],
                                        speed=v, duration=None), role="flight", dataset=ds_name)


# ------------------------------------------------------------------ report section
DATASET_TEXT = {
    "D": "models trained on the default dataset D (circles at <= 1.75 m/s): every speed here "
         "is an extrapolation",
    "D-wide": "models trained on D-wide (D's circles also flown at 2.5, 5 and 7.5 m/s): the "
              "evaluated speeds are in the data",
}


def section(ctx: Ctx) -> tuple[str, list[Path]]:
    """One block per dataset: Table II vs the paper's, the RMSE per speed,
    ``fig6_rmse.png`` (``fig6_rmse_wide.png`` for D-wide)."""
    datasets = list(ctx.cfg[NAME].get("datasets", {"D": {}}))
    texts, paths = [], []
    for name in datasets:
        text, p = _block(ctx, name, "" if name == datasets[0] else
                         "_" + name.lower().replace("d-", ""))
        texts.append(text)
        paths += p
    return "\n".join(texts), paths


def _block(ctx: Ctx, dataset: str, suffix: str) -> tuple[str, list[Path]]:
    c = ctx.cfg[NAME]
    trajs, speeds, methods = c["trajectories"], [float(v) for v in c["speeds"]], c["methods"]
    rmse = defaultdict(dict)    # (traj, method, speed) -> {seed: rmse}
    status = defaultdict(list)  # (traj, method, speed) -> statuses
    for t in ctx.flights(NAME, "flight"):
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
            DATASET_TEXT.get(dataset, f"models trained on {dataset}") + ".", "",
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
    ramp_avg = mean_std(t2.get(("ramp-net", "average"), []))[0]
    for m in methods:  # the paper's claim: RAMP-Net's Table II average below every other's
        if m in PAPER_TABLE2 and m != "ramp-net" and "ramp-net" in PAPER_TABLE2:
            ctx.claim("Table II", f"RAMP-Net lower average RMSE increase than {LABEL[m]} "
                      f"(models on {dataset})", advantage(ramp_avg, mean_std(t2[(m, "average")])[0]),
                      advantage(PAPER_TABLE2["ramp-net"]["average"], PAPER_TABLE2[m]["average"]),
                      against=m)
        for tr in trajs + ["average"]:
            if tr in PAPER_TABLE2.get(m, {}):
                ctx.pair(f"Table II ({dataset}): RMSE increase from Ideal",
                         f"{LABEL[m]} {tr}", mean_std(t2[(m, tr)])[0], PAPER_TABLE2[m][tr])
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
    if "pid" in methods and "nominal-mpc" in methods:
        pairs = [(rmse[(tr, "nominal-mpc", v)].get(sd, float("nan")),
                  rmse[(tr, "pid", v)].get(sd, float("nan")))
                 for tr in trajs for v in speeds for sd in seeds]
        pairs = [(a, b) for a, b in pairs if math.isfinite(a) and math.isfinite(b) and b > 0]
        factor = float(np.mean([a for a, _ in pairs]) / np.mean([b for _, b in pairs])) \
            if pairs else float("nan")
        ctx.note(f"{PID_FACTOR} ({dataset})", "pid", factor)
        text += [pid_remark([factor]), ""]
    text += ["Paper text (Fig. 6): errors within ~"
             + ", ".join(f"{v:g}x ({'PID' if m == 'pid' else LABEL[m]})"  # the paper's PID
                         for m, v in PAPER_FIG6_TEXT.items())
             + " of Ideal's.", ""]
    # figure: RMSE per speed per trajectory, then Table II's average, ours beside the paper's
    fig = new_figure(4.6 * (len(trajs) + 1), 4.0)
    _table2_panel(fig.add_subplot(1, len(trajs) + 1, len(trajs) + 1), t2, methods, dataset)
    for i, traj in enumerate(trajs):
        ax = fig.add_subplot(1, len(trajs) + 1, i + 1)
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


def _table2_panel(ax, t2: dict, methods: list, dataset: str) -> None:
    """Table II's average per controller: ours (mean ± std over seeds) beside the paper's."""
    names = [m for m in methods if m != "ideal-mpc"]
    x = np.arange(len(names))
    ours = [mean_std(t2.get((m, "average"), [])) for m in names]
    paper = [PAPER_TABLE2.get(m, {}).get("average", float("nan")) for m in names]
    ax.bar(x - 0.2, [max(a, 1e-3) if math.isfinite(a) else 0 for a, _, _ in ours], 0.4,
           yerr=[s if math.isfinite(s) else 0 for _, s, _ in ours], capsize=3,
           color=[COLOR.get(m) for m in names], label="ours")
    ax.bar(x + 0.2, [p if math.isfinite(p) else 0 for p in paper], 0.4, color="none",
           edgecolor=[COLOR.get(m) for m in names], hatch="//", label="paper")
    for i, p in enumerate(paper):
        if not math.isfinite(p):
            ax.text(x[i] + 0.2, 0.5, "-", transform=ax.get_xaxis_transform(), ha="center",
                    fontsize=8, color="0.4")
    ax.set_xticks(x)
    ax.set_xticklabels([LABEL[m] for m in names], rotation=30, ha="right", fontsize=7)
    ax.set_yscale("log")
    ax.set_ylabel("|RMSE - Ideal's| / Ideal's, speed-averaged")
    ax.set_title(f"Table II average ({dataset}): ours, paper hatched", fontsize=9)
    ax.grid(True, alpha=0.3, which="both", axis="y")
    ax.legend(fontsize=7)
