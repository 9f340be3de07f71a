"""Ablations (the paper reports none): variants of the RAMP-Net training (f_hat sampled
every epoch instead of its exact expectation, physics loss only, data loss only, the position
input, collocation in D's box only, the paper's loss weights, the ``taylor`` ansatz) against
the full RAMP-Net, circle r = 3 m at 1 m/s: DTW % of nominal.
"""
from __future__ import annotations

from collections import defaultdict
from pathlib import Path

from rampnet.experiments.report_kit import Ctx, num, pm, table

NAME = "ablations"
ALIASES: tuple[str, ...] = ()
PER_REGIME = True

#: variant -> options of the PINN's training (on top of the preset)
FULL = {"variants": {"ramp-net": {}, "f_hat sampled": {"noise": "epoch"},
                     "physics only": {"mode": "physics"},
                     "data only": {"mode": "data"},
                     "position input": {"position_input": True},
                     "D's box only": {"envelope_fraction": 0.0},
                     "w_physics = 1 (paper)": {"w_physics": 1.0},
                     "taylor ansatz": {"ansatz": "taylor"}},
        "trajectory": "circle", "radius": 3.0, "speed": 1.0}
#: the quick run: the two halves of the loss against the whole
QUICK = {**FULL, "variants": {k: FULL["variants"][k]
                              for k in ("ramp-net", "physics only", "data only")}}

#: settings dataclass of the entries of a grid key (the --overrides schema, paper.py):
#: each variant is fields of the PINN's TrainConfig
OVERRIDE_FIELDS = {"variants": "train:pinn"}
NOTES: list[str] = []


# ------------------------------------------------------------------ plan
def plan(cfg: dict, seed: int, tools) -> None:
    """Per variant a PINN trained on ``tools.data`` and its flight; one Nominal MPC baseline."""
    c, data = cfg[NAME], tools.data
    geo = dict(trajectory=c["trajectory"], radius=c["radius"], speed=c["speed"])
    for variant, opts in c["variants"].items():
        m = tools.add(tools.model("ramp-net", data, seed, **opts), role="model", variant=variant)
        tools.add(tools.fly("ramp-net", data, seed, m, **geo), role="flight", variant=variant)
    tools.add(tools.fly("nominal-mpc", data, seed, **geo), role="baseline")


# ------------------------------------------------------------------ report section
def section(ctx: Ctx) -> tuple[str, list[Path]]:
    """DTW % of nominal, DTW, RMSE and training time per variant (no figure)."""
    c = ctx.cfg[NAME]
    pct, dtw, rm, ts = (defaultdict(list) for _ in range(4))
    for t in ctx.flights(NAME, "flight"):
        v = t.labels["variant"]
        pct[v].append(ctx.pct_nominal(NAME, t))
        dtw[v].append(num(ctx.row(t), "dtw"))
        rm[v].append(num(ctx.row(t), "rmse"))
    for t in ctx.tasks(NAME):
        if t.kind == "train":
            ts[t.labels["variant"]].append(num(ctx.row(t), "train_s"))
    base = [num(ctx.row(t), "dtw") for t in ctx.flights(NAME, "baseline")]
    body = [[v, pm(pct[v], 1), pm(dtw[v], 3), pm(rm[v], 4), pm(ts[v], 1)]
            for v in c["variants"]]
    body.append(["Nominal MPC", "100", pm(base, 3), pm(
        [num(ctx.row(t), "rmse") for t in ctx.flights(NAME, "baseline")], 4), "-"])
    text = ["## Ablations",
            f"{c['trajectory']} r = {c['radius']:g} m at {c['speed']:g} m/s. Variants of the "
            "RAMP-Net training: f_hat sampled (the parametric uncertainty redrawn every "
            "epoch, a Monte-Carlo estimate of the physics loss's expectation, which RAMP-Net "
            "minimises exactly; sigma = 0 trains RAMP-Net's own weights), physics loss only "
            "(no data), data loss only (no collocation points), the paper's literal network "
            "input with the position, collocation points in D's box only (no flight envelope), "
            "the paper's loss weights 1 / 1, and the `taylor` ansatz x0 + t f + t^2/T N instead "
            "of the nominal RK4 base (docs/pinn.md). The paper reports no ablation numbers.", "",
            table(["variant", "DTW % of nominal", "DTW", "RMSE m", "train s"], body), ""]
    return "\n".join(text), []
