"""Parametric robustness (not in the paper; its claim that the physics loss makes RAMP-Net
"robust for parametric uncertainties", tested): the plant's mass, inertia and one motor's
efficiency changed, each alone and combined, every controller, with models trained on each
changed plant's own D and, separately, models trained on the unchanged plant's D flown on
the changed one. RMSE and DTW as % of Nominal MPC's on the same changed plant, reference and
seed.

The unchanged plant is the regime ``robustness.base`` (a preset); a case scales its mass
(``mass_scale``) and inertia (``inertia_scale``) and multiplies motor 0's efficiency by
``motor``. Its own regime list, so it is planned and reported once (not per regime).
"""
from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

from rampnet.experiments.report_kit import (Ctx, fmt, mean_std, new_figure, num, save, spec_of,
                                            table)
from rampnet.experiments.sweep import collect_task
from rampnet.registry import COLOR, CONTROLLERS, LABEL, MODEL_OF_CONTROLLER
from rampnet.sim import Disturbances

NAME = "robustness"
ALIASES: tuple[str, ...] = ()
PER_REGIME = False


def _case(factor: str, mass: float = 1.0, inertia: float = 1.0, motor: float = 1.0) -> dict:
    parts = [f"mass x{mass:g}" if mass != 1 else "", f"inertia x{inertia:g}" if inertia != 1
             else "", f"motor 0 at {motor:g}" if motor != 1 else ""]
    return {"name": ", ".join(p for p in parts if p) or "unchanged", "factor": factor,
            "mass_scale": float(mass), "inertia_scale": float(inertia), "motor": float(motor)}


CASES = ([_case("none")]
         + [_case("mass", mass=m) for m in (0.8, 0.9, 1.1, 1.2, 1.3)]
         + [_case("inertia", inertia=j) for j in (0.7, 0.85, 1.2, 1.5)]
         + [_case("motor", motor=e) for e in (0.85, 0.9, 0.95)]
         + [_case("combined", 1.3, 1.5, 0.85), _case("combined", 0.8, 0.7, 0.85)])
#: "own": trained on the changed plant's D; "nominal": on the unchanged plant's D
TRAININGS = ("own", "nominal")

#: --full: the combined change alone (each changed plant costs its own D and four trainings
#: per seed), circle at 2.5 m/s, every controller: sized to the 50x-quick budget of
#: ``--full --seeds 3`` (docs/reproduce.md "What --full costs"); ``CASES`` (each factor alone
#: at several values) is the grid to pass by --overrides
FULL = {"base": "calibrated", "trajectories": ["circle"], "radius": 3.0,
        "speeds": [2.5], "methods": list(CONTROLLERS), "cases": [CASES[-2]]}
#: the quick run: one changed plant, and the methods of the claim under test (the paper's
#: RAMP-Net and the identified one) between the nominal and the ideal MPC
QUICK = {**FULL, "methods": ["nominal-mpc", "ideal-mpc", "ramp-net", "ramp-net-id"]}

NOTES = [
    "Robustness: the unchanged plant is `robustness.base` (default `calibrated`); a case "
    "scales its mass and inertia and multiplies motor 0's efficiency; D of a changed plant is "
    "collected as D (circles r = 3, 4 m, 0.5-1.75 m/s) on that plant. The oracle of Ideal MPC "
    "and the PID knows the changed plant.",
]


def _is_unchanged(case: dict) -> bool:
    return case["mass_scale"] == 1 and case["inertia_scale"] == 1 and case["motor"] == 1


def _plant(base: str, case: dict) -> dict:
    """The changed plant's ``Disturbances.to_dict()``."""
    d = Disturbances.preset(base)
    eff = (d.motor_efficiency[0] * case["motor"], *d.motor_efficiency[1:])
    return replace(d, mass_scale=case["mass_scale"], inertia_scale=case["inertia_scale"],
                   motor_efficiency=eff).to_dict()


# ------------------------------------------------------------------ plan
def plan(cfg: dict, seed: int, tools) -> None:
    """D and the learned models of the unchanged plant; per changed plant its own D and
    models; every reference flown on the changed plant by every controller (learned ones
    twice: own models, unchanged-plant models)."""
    c = cfg[NAME]
    base = c["base"]
    learned = [m for m in c["methods"] if m in MODEL_OF_CONTROLLER]
    d0 = tools.add(collect_task(seed=seed, **{**cfg["collect"], "disturbances": base}),
                   role="data", case=-1)
    models0 = {m: tools.add(tools.model(m, d0, seed), role="model", case=-1,
                            training="nominal") for m in learned}
    others = [m for m in c["methods"] if m != "nominal-mpc"]
    for i, case in enumerate(c["cases"]):
        if _is_unchanged(case):
            label, plant, d, own = base, None, d0, models0
        else:
            label, plant = f"{base}: {case['name']}", _plant(base, case)
            d = tools.add(collect_task(seed=seed, **{**cfg["collect"], "disturbances": label,
                                                     "plant": plant}), role="data", case=i)
            own = {m: tools.add(tools.model(m, d, seed), role="model", case=i, training="own")
                   for m in learned}
        for traj in c["trajectories"]:
            for v in c["speeds"]:
                geo = {"trajectory": traj, "radius": c["radius"], "speed": v,
                       "disturbances": label, "plant": plant}
                tools.add(tools.fly("nominal-mpc", d, seed, **geo), role="baseline", case=i)
                for m in others:
                    if m not in learned:
                        tools.add(tools.fly(m, d, seed, **geo), role="flight", case=i,
                                  training="none")
                        continue
                    for training, models, data in (("own", own, d), ("nominal", models0, d0)):
                        tools.add(tools.fly(m, data, seed, models[m], **geo), role="flight",
                                  case=i, training=training)


# ------------------------------------------------------------------ report section
def _collect(ctx: Ctx):
    """pct[(metric, training, case, method)] -> seed means over references, per seed."""
    per = defaultdict(lambda: defaultdict(list))  # key -> seed -> values
    for t in ctx.flights(NAME):
        s, tr = spec_of(t), t.labels.get("training", "none")
        values = {"m": num(ctx.row(t), "rmse")}  # metres, and % of nominal
        if t.labels.get("role") == "flight":
            values.update({metric: ctx.pct_nominal(NAME, t, metric) for metric in ("rmse", "dtw")})
        for metric, v in values.items():
            for training in ((tr,) if tr != "none" else TRAININGS):
                per[(metric, training, t.labels["case"], s["controller"])][s["seed"]].append(v)
    return {k: [mean_std(v)[0] for v in seeds.values()] for k, seeds in per.items()}


def section(ctx: Ctx) -> tuple[str, list[Path]]:
    """Per training: RMSE % (DTW %) of nominal per case and method, ``robustness.png``."""
    c = ctx.cfg[NAME]
    cases = c["cases"]
    methods = [m for m in c["methods"] if m != "nominal-mpc"]
    pct = _collect(ctx)
    text = ["## Robustness — parametric changes of the plant (not in the paper)",
            f"The plant `{c['base']}` with its mass, inertia or motor 0's efficiency changed; "
            f"{', '.join(c['trajectories'])} r = {c['radius']:g} m at "
            f"{', '.join(f'{v:g}' for v in c['speeds'])} m/s. RMSE (DTW) as % of Nominal MPC's "
            "on the same changed plant, reference and seed (mean over references, then "
            "mean ± std over seeds); below 100 = better than nominal. Learned models trained "
            "on the changed plant's own D, and on the unchanged plant's D.", ""]
    for training in TRAININGS:
        body = []
        for i, case in enumerate(cases):
            cells = []
            for m in methods:
                r, rs, n = mean_std(pct.get(("rmse", training, i, m), []))
                d, _, _ = mean_std(pct.get(("dtw", training, i, m), []))
                cells.append("-" if not n else
                             f"{fmt(r, 0)}{' ± ' + fmt(rs, 0) if n > 1 else ''} ({fmt(d, 0)})")
            body.append([case["name"]] + cells)
        for m in ("ramp-net", "ramp-net-id", "knode-mpc", "gp-mpc"):
            if m in methods:
                vals = [mean_std(pct.get(("rmse", training, i, m), []))[0]
                        for i in range(len(cases))]
                ctx.note(f"Robustness ({training} D), mean RMSE % of nominal", m,
                         mean_std(vals)[0])
        which = ("each changed plant's own D" if training == "own"
                 else "the unchanged plant's D, flown on the changed plant")
        text += [f"Models trained on {which} — RMSE % (DTW %) of nominal:", "",
                 table(["plant"] + [LABEL[m] for m in methods], body), ""]
    body = []
    for i, case in enumerate(cases):
        cells = [fmt(mean_std(pct.get(("m", "own", i, "nominal-mpc"), []))[0], 3)]
        for m in methods:
            own = mean_std(pct.get(("m", "own", i, m), []))[0]
            if m in MODEL_OF_CONTROLLER:
                cells.append(f"{fmt(own, 3)} / "
                             f"{fmt(mean_std(pct.get(('m', 'nominal', i, m), []))[0], 3)}")
            else:
                cells.append(fmt(own, 3))
        body.append([case["name"]] + cells)
    text += ["RMSE in m (learned models: own D / unchanged D), mean over references and seeds:",
             "", table(["plant", LABEL["nominal-mpc"]] + [LABEL[m] for m in methods], body), ""]
    text += _theta_table(ctx, c["base"], cases)
    path = _figure(ctx, cases, methods, pct)
    if path is None:  # e.g. the quick grid's combined change alone: no axis to draw
        text += ["No single-factor change was flown: no figure (the tables above hold the "
                 "cases flown).", ""]
        return "\n".join(text), []
    text += [f"![Robustness]({path.name})", ""]
    return "\n".join(text), [path]


def _theta_table(ctx: Ctx, base: str, cases: list) -> list[str]:
    """What RAMP-Net (identified) found on each plant's own D against the plant's values
    (thrust per unit mass, motor 0's relative efficiency, inertia per unit mass)."""
    # ~8 ms of the start-up of every command (the catalog is read by the parser): report only
    from rampnet.quadrotor.idphysics import PhysicsParams

    found = defaultdict(lambda: defaultdict(list))  # case -> name -> seeds
    for t in ctx.tasks(NAME):
        if t.kind == "train" and t.params.get("model") == MODEL_OF_CONTROLLER.get(
                "ramp-net-id") and t.labels.get("role") == "model":
            row = ctx.row(t) or {}
            if row.get("status") != "ok":
                continue
            info = row.get("train_info") or {}
            for name in ("thrust_scale", "eff0", "inertia_scale"):
                found[t.labels["case"]][name].append(float(info.get(f"theta_{name}",
                                                                    math.nan)))
    if not found:
        return []
    rows = []
    for i, case in enumerate(cases):
        key = -1 if _is_unchanged(case) else i
        if key not in found:
            continue
        d = Disturbances.from_dict(_plant(base, case))
        truth = PhysicsParams.from_physical(d.mass_scale, d.inertia_scale, d.motor_efficiency,
                                            d.drag_linear, d.drag_quadratic, d.wind_mean)
        rows.append([case["name"]] + [
            f"{fmt(mean_std(found[key][n])[0], 3)} ({fmt(v, 3)})"
            for n, v in (("thrust_scale", truth.thrust_scale), ("eff0", truth.efficiency[0]),
                         ("inertia_scale", truth.inertia_scale))])
    return ["Physics identified by RAMP-Net (identified) on each plant's own D (the plant's "
            "value in brackets; per unit mass, docs/pinn.md):", "",
            table(["plant", "thrust scale", "motor 0 efficiency", "inertia scale"], rows), ""]


def _figure(ctx: Ctx, cases: list, methods: list, pct: dict) -> Path | None:
    """RMSE % of nominal against each factor's value (solid: own D, dashed: unchanged D);
    None when no single-factor case was flown."""
    factors = [f for f in ("mass", "inertia", "motor") if any(c["factor"] == f for c in cases)]
    if not factors:
        return None
    key = {"mass": "mass_scale", "inertia": "inertia_scale", "motor": "motor"}
    fig = new_figure(4.0 * len(factors) + 1.5, 3.4)
    for j, factor in enumerate(factors):
        ax = fig.add_subplot(1, len(factors), j + 1)
        idx = [i for i, cs in enumerate(cases) if cs["factor"] in (factor, "none")]
        idx.sort(key=lambda i: cases[i][key[factor]])
        xs = [cases[i][key[factor]] for i in idx]
        for m in methods:
            for training, style in (("own", "-"), ("nominal", "--")):
                if training == "nominal" and m not in MODEL_OF_CONTROLLER:
                    continue
                ys = [mean_std(pct.get(("rmse", training, i, m), []))[0] for i in idx]
                if any(math.isfinite(y) for y in ys):
                    ax.plot(xs, ys, style, marker="o", ms=3, color=COLOR[m],
                            label=LABEL[m] if training == "own" else None)
        ax.axhline(100.0, color="tab:gray", lw=0.8)
        ax.set_yscale("log")
        ax.set_xlabel({"mass": "mass scale", "inertia": "inertia scale",
                       "motor": "motor 0 efficiency factor"}[factor])
        if j == 0:
            ax.set_ylabel("RMSE, % of nominal")
        ax.set_title(f"{factor} (dashed: trained on unchanged D)", fontsize=9)
    if fig.axes[-1].get_legend_handles_labels()[0]:
        fig.axes[-1].legend(fontsize=7, loc="best")
    return save(fig, ctx.out / "robustness.png")
