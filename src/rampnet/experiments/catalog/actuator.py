"""Motors that lag (issue 30; not in the paper): every method on vehicles whose rotors follow
their commands with a first-order lag tau, in each plant regime, D collected on each lagged
vehicle and the models trained on it, beside three MPC variants:

* ``unknown``: today's MPC and models, flow maps of the commands (the lag unmodelled);
* ``airframe``: tau known from the vehicle's airframe file: the MPC carries the rotor thrusts
  as states (:class:`rampnet.models.actuator.ActuatedModel`) and the models learn behind the
  lag (:func:`rampnet.learning.actuator_data.lagged_transitions`);
* ``identified``: the same with tau identified from D
  (:func:`rampnet.learning.actuator_data.identify_motor_time_constant`).

"Nominal" of a variant is the nominal MPC with that variant's knowledge of tau, so every
percentage compares a learned model with its own prior. Ideal MPC's oracle knows the plant's
lag in every variant (it is flown once per reference). The lag is the airframe's
``motor_time_constant`` (the regime's plant presets set none of their own).
"""
from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from rampnet.errors import ConfigError
from rampnet.experiments.report_kit import Ctx, fmt, mean_std, new_figure, save, spec_of, table
from rampnet.experiments.sweep import collect_task, fly_task
from rampnet.registry import COLOR, LABEL, MODEL_OF_CONTROLLER
from rampnet.flightspec import resolve_airframe

NAME = "actuator"
ALIASES: tuple[str, ...] = ()
PER_REGIME = False

VARIANTS = ("unknown", "airframe", "identified")
#: how each variant trains its models (``rampnet.registry.train``'s motor_time_constant)
TRAIN_LAG = {"unknown": 0.0, "airframe": "airframe", "identified": "identified"}
REFERENCES = [
    {"name": "circle 1.5 m/s", "trajectory": "circle", "radius": 3.0, "speed": 1.5},
    {"name": "lemniscate 1.5 m/s", "trajectory": "lemniscate", "radius": 3.0, "speed": 1.5},
    {"name": "circle 5 m/s", "trajectory": "circle", "radius": 3.0, "speed": 5.0},
    {"name": "lemniscate 5 m/s", "trajectory": "lemniscate", "radius": 3.0, "speed": 5.0},
]

#: tau in s: none, or 30 ms (real ESC + rotor lags are 10-50 ms)
#: --full: the calibrated regime, no lag and 30 ms, the MPC not knowing and knowing tau from
#: the airframe, circle at 1.5 m/s, every method: sized to the 50x-quick budget of
#: ``--full --seeds 3`` (docs/reproduce.md "What --full costs"; each lagged vehicle and
#: variant costs its own D and four trainings per seed); more taus, the identified variant
#: and ``REFERENCES`` by --overrides
FULL = {"regimes": ["calibrated"], "taus": [0.0, 0.03],
        "variants": ["unknown", "airframe"],
        "methods": ["nominal-mpc", "ideal-mpc", "ramp-net", "ramp-net-id", "knode-mpc",
                    "gp-mpc"],
        "references": REFERENCES[:1]}
QUICK = {**FULL, "methods": ["nominal-mpc", "ideal-mpc", "gp-mpc"]}

OVERRIDE_FIELDS = {"references": "flight"}
NOTES: list[str] = [
    "Motors that lag: the lag is the airframe's motor_time_constant (the plant presets of the "
    "regimes set none); with the rotor thrusts as MPC states, R weighs the thrusts and 0.01 R "
    "the commands (control/rti.py, COMMAND_WEIGHT).",
]


def _frame(cfg: dict, tau: float) -> dict:
    """The vehicle of the experiment (the run's airframe, else the Hummingbird) with lag tau."""
    frame = resolve_airframe(cfg.get("flight", {}).get("airframe"))
    return {**frame, "motor_time_constant": float(tau)}


def _flown_as(tau: float, variant: str) -> str:
    """The variant whose tasks stand for ``variant`` at ``tau``: at tau = 0 the airframe says
    "no lag", so that variant is "unknown" itself (the same tasks)."""
    return "unknown" if (tau == 0.0 and variant == "airframe") else variant


def _variants(c: dict, tau: float) -> list[str]:
    """The variants planned at ``tau`` (each once)."""
    return [v for v in c["variants"] if _flown_as(tau, v) == v]


# ------------------------------------------------------------------ plan
def plan(cfg: dict, seed: int, tools) -> None:
    """Per regime and tau: D on the lagged vehicle, each variant's models trained on it, each
    reference flown by every method of each variant (Ideal once)."""
    c = cfg[NAME]
    bad = [v for v in c["variants"] if v not in VARIANTS]
    if bad:
        raise ConfigError("actuator.variants", bad[0], f"some of {', '.join(VARIANTS)}")
    flight = dict(cfg.get("flight", {}))
    for regime in c["regimes"]:
        for tau in c["taus"]:
            frame = _frame(cfg, tau)
            d = tools.add(collect_task(seed=seed, **{**cfg["collect"], "disturbances": regime,
                                                     "airframe": frame}),
                          role="data", regime=regime, tau=tau)
            labels = {"regime": regime, "tau": tau}
            models = {(m, v): tools.add(tools.model(m, d, seed, motor_time_constant=TRAIN_LAG[v]),
                                        role="model", variant=v, **labels)
                      for v in _variants(c, tau) for m in c["methods"] if m in MODEL_OF_CONTROLLER}
            for i, ref in enumerate(c["references"]):
                geo = {**{k: v for k, v in ref.items() if k != "name"},
                       "disturbances": regime, "airframe": frame}
                if "ideal-mpc" in c["methods"]:
                    tools.add(tools.fly("ideal-mpc", d, seed, **geo), role="flight",
                              variant="oracle", case=i, **labels)
                for v in _variants(c, tau):
                    at = {"role": "baseline", "variant": v, "case": i, **labels}
                    if v == "identified":
                        tools.add(fly_task(None, lag_from=d, controller="nominal-mpc",
                                           seed=seed, **{**flight, **geo}), **at)
                    else:
                        mpc = {**flight.get("mpc", {}),
                               "motor_time_constant": tau if v == "airframe" else 0.0}
                        tools.add(tools.fly("nominal-mpc", d, seed, mpc=mpc, **geo), **at)
                    for m in c["methods"]:
                        if m in MODEL_OF_CONTROLLER:
                            tools.add(tools.fly(m, d, seed, models[(m, v)], **geo),
                                      role="flight", variant=v, case=i, **labels)


# ------------------------------------------------------------------ report section
def _cells(ctx: Ctx) -> dict:
    """(regime, tau, variant, method, metric) -> [% of that variant's nominal, per case and
    seed]; Ideal under each variant's nominal."""
    base = {}
    for t in ctx.flights(NAME, "baseline"):
        lab = t.labels
        base[(lab["regime"], lab["tau"], lab["variant"], lab["case"], spec_of(t)["seed"])] = \
            ctx.row(t) or {}
    out: dict = defaultdict(list)
    variants = {k[2] for k in base}
    for t in ctx.flights(NAME, "flight"):
        lab, row = t.labels, ctx.row(t) or {}
        method = spec_of(t)["controller"]
        for v in (variants if lab["variant"] == "oracle" else [lab["variant"]]):
            b = base.get((lab["regime"], lab["tau"], v, lab["case"], spec_of(t)["seed"]))
            for metric in ("rmse", "dtw"):
                mine, ref = (row or {}).get(metric), (b or {}).get(metric)
                if isinstance(mine, (int, float)) and isinstance(ref, (int, float)) and ref > 0 \
                        and math.isfinite(mine):
                    out[(lab["regime"], lab["tau"], v, method, metric)].append(
                        100.0 * mine / ref)
    return out


def identified_taus(ctx: Ctx) -> dict:
    """(regime, tau) -> [identified tau (s)] from the identified variant's nominal flights."""
    found = defaultdict(list)
    for t in ctx.flights(NAME, "baseline"):
        if t.labels["variant"] == "identified":
            v = (ctx.row(t) or {}).get("motor_time_constant")
            if isinstance(v, (int, float)):
                found[(t.labels["regime"], t.labels["tau"])].append(float(v))
    return found


def section(ctx: Ctx) -> tuple[str, list[Path]]:
    """Per regime: RMSE % (DTW %) of each variant's nominal against tau, ``actuator.png``."""
    c = ctx.cfg[NAME]
    cells = _cells(ctx)
    methods = [m for m in c["methods"] if m != "nominal-mpc"]
    text = ["## Motors that lag — rotor lag tau, three MPC variants",
            "D collected on each lagged vehicle, the models trained on it. `unknown`: today's "
            "MPC and flow maps of the commands; `airframe`: tau from the airframe file, the "
            "rotor thrusts as MPC states and the models learned behind the lag; `identified`: "
            "the same with tau identified from D. RMSE % (DTW %) of the nominal MPC with the "
            "same knowledge of tau, same reference, plant and seed (mean over references and "
            "seeds); below 100 = better than that nominal. Ideal MPC's oracle knows the lag.",
            ""]
    found = identified_taus(ctx)
    if found:
        text += ["Identified tau (ms, mean over seeds) against the true one: " + "; ".join(
            f"{r} {1e3 * tau:g} ms -> {1e3 * np.mean(v):.1f}" for (r, tau), v in
            sorted(found.items())) + ".", ""]
    def cell(regime, tau, v, m, metric):
        return mean_std(cells.get((regime, tau, _flown_as(tau, v), m, metric), []))

    fig = new_figure(5.0 * len(c["regimes"]), 4.6)
    styles = {"unknown": ":", "airframe": "-", "identified": "--"}
    for ir, regime in enumerate(c["regimes"]):
        body = []
        for m in methods:
            for v in c["variants"]:
                row = [LABEL[m], v]
                for tau in c["taus"]:
                    r, _, n = cell(regime, tau, v, m, "rmse")
                    d, _, _ = cell(regime, tau, v, m, "dtw")
                    row.append(f"{fmt(r, 0)} ({fmt(d, 0)})" if n else "-")
                body.append(row)
        text += [f"Plant regime `{regime}`: RMSE % (DTW %) of the variant's nominal", "",
                 table(["method", "variant"] + [f"tau {1e3 * t:g} ms" for t in c["taus"]],
                       body), ""]
        ax = fig.add_subplot(1, len(c["regimes"]), ir + 1)
        for m in methods:
            for v in c["variants"]:
                ys = [cell(regime, t, v, m, "rmse")[0] for t in c["taus"]]
                if any(math.isfinite(y) for y in ys):
                    ax.plot([1e3 * t for t in c["taus"]], ys, styles.get(v, "-"), marker="o",
                            color=COLOR[m], ms=3)
        ax.axhline(100.0, color="k", lw=0.8)  # the variant's nominal
        ax.axhline(10.0, color="0.5", lw=0.6, ls="-.")  # Ideal's target (issue 30)
        ax.set_yscale("log")
        ax.set_xlabel("rotor lag tau (ms)")
        ax.set_ylabel("RMSE % of the variant's nominal (line styles: variants)")
        ax.set_title(f"{regime}", fontsize=9)
    # one legend for all panels: a colour per method, a line style per variant
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=COLOR[m], marker="o", ms=3, label=LABEL[m]) for m in methods]
    handles += [Line2D([], [], color="0.3", ls=styles.get(v, "-"), label=f"tau {v}")
                for v in c["variants"]]
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 5), fontsize=7,
               bbox_to_anchor=(0.5, 0.0))
    fig.subplots_adjust(bottom=0.28)
    path = save(fig, ctx.out / "actuator.png")
    text += [f"![Motors that lag]({path.name})", ""]
    return "\n".join(text), [path]
