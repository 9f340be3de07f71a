"""Online adaptation (issue 21; not in the paper): the plant changes during the flight (a wind
step to 3 m/s, a payload of +25 % mass and inertia, one motor losing 15 % of its thrust, a
prop guard with 1.5 x the drag; :func:`rampnet.sim.with_change`, at ``change_time``), and
every method flies frozen and with each online adaptation that applies to it
(``MpcSettings.adapt``: observer, params, last-layer). Ideal MPC's oracle follows the change
(the floor). Reported: RMSE before and after the change, the time to recover to within
1.5 x the pre-change error, the worst transient, and, over time, the tracking error and the
estimates against the true values.

It has its own plant regimes (the base plants the changes are made on; D collected and the
models trained there), so it is planned and reported once.
"""
from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from rampnet.experiments.catalog.generalization import regime_tasks
from rampnet.experiments.report_kit import Ctx, fmt, mean_std, new_figure, num, save, spec_of, table
from rampnet.registry import LABEL
from rampnet.sim import Disturbances, with_change
from rampnet.quadrotor.dynamics import nominal_ode
from rampnet.quadrotor.params import Airframe
from rampnet.flightlog import FlightLog

NAME = "adaptation"
ALIASES: tuple[str, ...] = ()
PER_REGIME = False

#: the adaptations flown per method ("off": the frozen model); last-layer only for networks
METHODS = {"nominal-mpc": ["off", "observer", "params"], "ideal-mpc": ["off"],
           "ramp-net": ["off", "observer", "params", "last-layer"],
           "ramp-net-id": ["off", "observer", "params", "last-layer"],
           "knode-mpc": ["off", "observer", "params", "last-layer"],
           "gp-mpc": ["off", "observer", "params"]}
#: --full: the calibrated plant (its D and models shared with Fig. 5/6; nearly noise-free:
#: 0.1 N thrust noise, no gusts), the four changes, circle at 2.5 m/s, the change after the
#: 2.5 s ramp and 4.5 s of cruise, 7 s after it: sized to the 50x-quick budget of ``--full --seeds 3``
#: (docs/reproduce.md "What --full costs"); ``paper`` / ``paper-deterministic``, lemniscates
#: and 5 m/s by --overrides
FULL = {"regimes": ["calibrated"],
        "changes": ["wind-step", "payload", "motor-loss", "prop-guard"],
        "trajectories": ["circle"], "speeds": [2.5], "radius": 3.0,
        "change_time": 7.0, "duration": 14.0, "methods": METHODS}
#: the quick run: on the calibrated plant of the other experiments (its D and models shared)
QUICK = {**FULL, "changes": ["payload"], "change_time": 5.0,
         "duration": 10.0,
         "methods": {m: METHODS[m] for m in ("nominal-mpc", "ideal-mpc", "ramp-net")}}

NOTES: list[str] = [
    "Adaptation: the plant changes once, at `change_time` (`--full`: 7 s, after the 2.5 s "
    "speed ramp and 4.5 s of cruise; the quick run: 5 s), relative to the regime's own "
    "values; the learned models are the regime's (trained on D of the unchanged plant). "
    "The estimate of every adaptive variant starts at zero at take-off and adapts before "
    "the change too (to the model's error on the unchanged plant), so 'before' compares "
    "adaptive and frozen on the unchanged plant.",
    "Adaptation: Ideal MPC is the floor of what a model can know in advance (the plant's "
    "deterministic part, following the change), not of the tracking error: on a plant with "
    "slow random processes (the `paper` plant's 1 s wind gusts and 2 s voltage noise) an "
    "online estimate also tracks their current value, which the oracle does not know.",
]


# ------------------------------------------------------------------ plan
def plan(cfg: dict, seed: int, tools) -> None:
    """Per base regime: D and the models; per change, reference and speed every method with
    each of its adaptations on the changing plant."""
    c = cfg[NAME]
    for regime in c["regimes"]:
        d, models = regime_tasks(cfg, seed, tools, regime, c["methods"])
        base = Disturbances.preset(regime)
        for change in c["changes"]:
            plant = with_change(base, change, c["change_time"]).to_dict()
            for traj in c["trajectories"]:
                for speed in c["speeds"]:
                    for method, adapts in c["methods"].items():
                        for adapt in adapts:
                            spec = dict(trajectory=traj, speed=float(speed),
                                        radius=c["radius"], duration=c["duration"],
                                        disturbances=f"{regime}+{change}", plant=plant,
                                        mpc=None if adapt == "off" else {"adapt": adapt})
                            tools.add(tools.fly(method, d, seed, models.get(method), **spec),
                                      role="flight", regime=regime, change=change,
                                      adapt=adapt)


# ------------------------------------------------------------------ report section
QUANTITIES = (("rmse_pre_change", "RMSE before m", 3), ("rmse_post_change", "RMSE after m", 3),
              ("recovery_s", "recovery s", 2), ("worst_transient", "worst transient m", 3))


def _cells(ctx: Ctx) -> dict:
    """(regime, change, method, adapt) -> {quantity: [values over references, speeds,
    seeds]}; ``tasks``: the flights."""
    out: dict = defaultdict(lambda: defaultdict(list))
    for t in ctx.flights(NAME, "flight"):
        key = (t.labels["regime"], t.labels["change"], spec_of(t)["controller"],
               t.labels["adapt"])
        row = ctx.row(t)
        for q, _, _ in QUANTITIES:
            out[key][q].append(num(row, q))
        out[key]["resets"].append(num(row, "adapt_resets"))
        out[key]["tasks"].append(t)
    return out


def _verdicts(cells: dict, regime: str, change: str, methods: dict) -> list[str]:
    """Where an adaptive variant is not better after the change than its frozen counterpart,
    or worse before it beyond the seed spread."""
    out = []
    for m, adapts in methods.items():
        frozen = cells.get((regime, change, m, "off"))
        if frozen is None:
            continue
        fa, fs, _ = mean_std(frozen["rmse_post_change"])
        fb, fbs, _ = mean_std(frozen["rmse_pre_change"])
        for a in adapts:
            cell = cells.get((regime, change, m, a))
            if a == "off" or cell is None:
                continue
            aa, _, n = mean_std(cell["rmse_post_change"])
            ab, abs_, _ = mean_std(cell["rmse_pre_change"])
            if n and not aa < fa:
                out.append(f"{LABEL[m]} + {a} is not better after the change ({aa:.3f} m "
                           f"against {fa:.3f} m frozen)")
            if n and ab > fb + max(fbs, abs_, 0.0):
                out.append(f"{LABEL[m]} + {a} is worse before the change ({ab:.3f} m against "
                           f"{fb:.3f} m frozen, beyond the seed spread)")
    return out


def _truth_residual(log, spec: dict) -> np.ndarray:
    """The nominal model's true residual acceleration (K, 3), world, m/s^2, at the flown
    states and commands: the plant's deterministic part (the values in force at each time)
    minus the nominal ODE (what the observer of Nominal MPC estimates), both for the flight's
    own airframe (``spec``: the fly task's resolved FlightSpec fields)."""
    # the plant's module imports casadi: only a run that flies pays
    from rampnet.sim import Disturbances, plant_ode_theta

    af = Airframe.from_dict(spec["airframe"])
    dist = Disturbances.from_dict(spec["plant"])
    theta = dist.theta_at(log.t)
    return np.array([(plant_ode_theta(x, u, af, th) - nominal_ode(x, u, af))[7:10]
                     for x, u, th in zip(log.x, log.u, theta)])


def _figure(ctx: Ctx, cells: dict, regime: str, changes: list, path: Path) -> Path | None:
    """Per change: the tracking error over time (first reference, speed and seed) of each
    method frozen and adaptive, and Nominal MPC's observed residual against the truth."""
    fig = new_figure(4.0 * len(changes), 6.0)
    drawn = False
    styles = {"off": "-", "observer": "--", "params": ":", "last-layer": "-."}
    for j, change in enumerate(changes):
        ax = fig.add_subplot(2, len(changes), j + 1)
        ax2 = fig.add_subplot(2, len(changes), len(changes) + j + 1)
        first = None
        for (r, ch, m, a), cell in sorted(cells.items()):
            if r != regime or ch != change or not cell["tasks"]:
                continue
            t0 = cell["tasks"][0]
            first = first or {k: spec_of(t0)[k] for k in ("trajectory", "speed", "seed")}
            task = next((t for t in cell["tasks"] if all(spec_of(t)[k] == v
                                                         for k, v in first.items())), None)
            row = ctx.row(task) if task is not None else None
            if not row or not row.get("path") or row.get("status") != "ok" or \
                    not (ctx.out / row["path"] / "flight.npz").is_file():
                continue  # no log in this folder (committed results keep only the rows)
            log = FlightLog.load(ctx.out / row["path"] / "flight.npz")
            e = np.linalg.norm(log.x[:, :3] - log.x_ref[:, :3], axis=1)
            ax.plot(log.t, e, styles.get(a, "-"), lw=0.9, label=f"{LABEL[m]} {a}")
            drawn = True
            if m == "nominal-mpc" and a == "observer" and "adapt" in log.series:
                truth = _truth_residual(log, spec_of(task))
                est = log.series["adapt"][:, :3]
                for i, axis in enumerate("xyz"):
                    ax2.plot(log.t, truth[:, i], lw=0.8, color=f"C{i}", label=f"true a_{axis}")
                    ax2.plot(log.t, est[:, i], "--", lw=0.9, color=f"C{i}",
                             label=f"observed a_{axis}")
        ax.axvline(ctx.cfg[NAME]["change_time"], color="k", lw=0.5)
        ax.set_title(f"{change}" + (f": {first['trajectory']} {first['speed']:g} m/s"
                                    if first else ""), fontsize=9)
        ax.set_ylabel("position error m", fontsize=8)
        ax2.set_xlabel("t s", fontsize=8)
        ax2.set_ylabel("Nominal MPC residual m/s^2", fontsize=8)
        for a in (ax, ax2) if j == 0 else ():
            if a.get_legend_handles_labels()[0]:
                a.legend(fontsize=6, ncol=2)
    return save(fig, path) if drawn else None


def section(ctx: Ctx) -> tuple[str, list[Path]]:
    """Per base regime and change: the four quantities per method and adaptation (mean ±
    std over references, speeds and seeds), the verdicts, ``adaptation[_REGIME].png``."""
    c = ctx.cfg[NAME]
    cells = _cells(ctx)
    text = ["## Online adaptation — plants that change in flight",
            f"At t = {c['change_time']:g} s the plant changes ({', '.join(c['changes'])}; "
            f"{', '.join(c['trajectories'])} r = {c['radius']:g} m at "
            f"{', '.join(f'{v:g}' for v in c['speeds'])} m/s, {c['duration']:g} s flights). "
            "Each method flies frozen (`off`) and with each online adaptation of its MPC model "
            "(docs/adaptation.md): `observer` (a Kalman-filtered residual acceleration), "
            "`params` (RLS of thrust scale, drag, wind force), `last-layer` (RLS on the "
            "network's last hidden features). Ideal MPC's oracle follows the change. RMSE "
            f"before: the 4 s before the change; after: the {c['duration'] - c['change_time']:g}"
            " s after it; recovery: until the 1 s rolling RMS error stays within 1.5 x the "
            "pre-change RMSE, over the flights that recovered (how many in brackets: an "
            "adaptive variant's own pre-change error is small, so its bar is strict); worst "
            "transient: the largest error after the change. Mean ± std over references, "
            "speeds and seeds.", ""]
    figures = []
    for i, regime in enumerate(c["regimes"]):
        for change in c["changes"]:
            body = []
            for m, adapts in c["methods"].items():
                for a in adapts:
                    cell = cells.get((regime, change, m, a))
                    if cell is None:
                        continue
                    vals = []
                    for q, _, digits in QUANTITIES:
                        mu, sd, n = mean_std(cell[q])
                        v = "-" if not n else (fmt(mu, digits) if n == 1 else
                                               f"{fmt(mu, digits)} ± {fmt(sd, digits)}")
                        if q == "recovery_s":  # over the flights that recovered: say how many
                            v += f" ({n} of {len(cell[q])})"
                        vals.append(v)
                    resets = sum(v for v in cell["resets"] if math.isfinite(v))
                    body.append([LABEL[m], a, *vals, f"{resets:g}"])
            if not body:
                continue
            text += [f"Base plant `{regime}`, change `{change}`:", "",
                     table(["method", "adaptation", *(h for _, h, _ in QUANTITIES), "resets"],
                           body), ""]
            bad = _verdicts(cells, regime, change, c["methods"])
            text += ["Adaptive variants not better after the change, or worse before it: "
                     + ("; ".join(bad) if bad else "none") + ".", ""]
        target = ctx.out / f"adaptation{'' if i == 0 else '_' + regime}.png"
        path = _figure(ctx, cells, regime, c["changes"], target)
        if path is not None:
            figures.append(path)
            text += [f"![Adaptation, base plant {regime}]({path.name})", ""]
        elif any(k[0] == regime for k in cells):
            text += ["The time-series figure is drawn from the flight logs, which this "
                     "folder does not hold" + (f"; `{target.name}` beside it is the one the "
                                               "run drew" if target.is_file() else "") + ".",
                     ""]
            if target.is_file():
                text += [f"![Adaptation, base plant {regime} (as the run drew it)]"
                         f"({target.name})", ""]
    return "\n".join(text), figures
