"""The cross-experiment section "Solve times per controller": the controller's compute time
per control step (ms; for an MPC the SQP-RTI step with its model's Jacobians, for the PID the
control law) of every flight of the sweep, one distribution per controller.

From the flight logs (``flights/KEY/flight.npz``: every step's time) where the folder holds
them, else from the rows (each flight's median and p99: the distribution over flights). It
plans nothing and is not in :data:`~rampnet.experiments.catalog.MODULES`.
"""
from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from rampnet.experiments.report_kit import Ctx, fmt, new_figure, num, save, table
from rampnet.experiments.store import FLIGHTS_DIR
from rampnet.registry import COLOR, CONTROLLERS, LABEL
from rampnet.flightlog import FlightLog


def _log_times(out: Path, key: str) -> np.ndarray | None:
    """Every step's compute time (ms) of flight ``key``'s log, None without a readable one."""
    path = out / FLIGHTS_DIR / key / "flight.npz"
    if not path.is_file() or path.is_symlink():
        return None

    try:
        ms = np.asarray(FlightLog.load(path).solve_ms, dtype=float)
    except Exception:  # noqa: BLE001 - an unreadable log: the row's summary is used
        return None
    return ms[np.isfinite(ms)]


def collect(ctx: Ctx) -> tuple[dict, dict, bool]:
    """Per controller: every flight's (median, p99) from the rows, and every step's time
    from the logs; whether every flight had a log."""
    summary, steps, seen = defaultdict(list), defaultdict(list), set()
    all_logs = True
    for tasks in ctx.plan.values():
        for t in tasks:
            if t.kind != "fly" or t.key in seen:
                continue
            seen.add(t.key)
            row = ctx.row(t)
            med, p99 = num(row, "solve_ms_median"), num(row, "solve_ms_p99")
            if not math.isfinite(med):
                continue
            c = t.params["spec"]["controller"]
            summary[c].append((med, p99))
            ms = _log_times(ctx.out, t.key)
            if ms is None or not ms.size:
                all_logs = False
            else:
                steps[c].append(ms)
    return summary, steps, all_logs and bool(steps)


def section(ctx: Ctx) -> tuple[str, list[Path]]:
    """The table per controller and ``solve_times.png`` (box plots, log scale); empty when no
    flight recorded its solve times."""
    summary, steps, from_logs = collect(ctx)
    names = [c for c in CONTROLLERS if summary.get(c)]
    if not names:
        return "", []
    rows = []
    for c in names:
        meds = np.array([m for m, _ in summary[c]])
        p99 = np.array([p for _, p in summary[c] if math.isfinite(p)])
        rows.append([LABEL[c], str(len(meds)), fmt(float(np.median(meds)), 3),
                     fmt(float(meds.min()), 3) + "-" + fmt(float(meds.max()), 3),
                     fmt(float(p99.max()), 3) if p99.size else "-"])
    what = ("every control step of every flight (the flight logs)" if from_logs else
            "each flight's median (the rows; the folder holds no flight logs)")
    text = ["## Solve times per controller",
            "The controller's compute time per control step in ms (an MPC: one SQP-RTI "
            "iteration with its model's values and Jacobians; the PID: its control law), over "
            "every flight of the sweep; the figure draws " + what + ". Timed while the "
            "sweep's workers shared the machine's cores, so a spread, not a benchmark "
            "(Table III times one model step alone).", "",
            table(["controller", "flights", "median of the flights' medians ms",
                   "range of the medians ms", "worst p99 ms"], rows), ""]
    fig = new_figure(1.1 * len(names) + 2.5, 4.0)
    ax = fig.add_subplot(1, 1, 1)
    data = [np.concatenate(steps[c]) if from_logs else np.array([m for m, _ in summary[c]])
            for c in names]
    data = [np.maximum(d, 1e-4) for d in data]  # log axis
    box = ax.boxplot(data, whis=(1, 99), showfliers=False, patch_artist=True)
    for patch, c in zip(box["boxes"], names):
        patch.set_facecolor(COLOR.get(c, "0.7"))
        patch.set_alpha(0.6)
    if not from_logs:  # each flight's p99 beside its median
        for i, c in enumerate(names, 1):
            p99 = [p for _, p in summary[c] if math.isfinite(p)]
            ax.scatter(np.full(len(p99), i + 0.25), np.maximum(p99, 1e-4), marker="_",
                       color="k", s=40, label="a flight's p99" if i == 1 else None)
        ax.legend(fontsize=7, loc="upper left")
    ax.set_xticks(range(1, len(names) + 1))
    ax.set_xticklabels([LABEL[c] for c in names], rotation=25, ha="right", fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("compute time per control step, ms")
    ax.set_title("Solve times: " + ("every step (box 25-75 %, whiskers 1-99 %)" if from_logs
                                    else "the flights' medians (box 25-75 %, whiskers 1-99 %)"),
                 fontsize=9)
    ax.grid(True, alpha=0.3, which="both", axis="y")
    path = save(fig, ctx.out / "solve_times.png")
    text += [f"![Solve times]({path.name})", ""]
    return "\n".join(text), [path]


__all__ = ["collect", "section"]
