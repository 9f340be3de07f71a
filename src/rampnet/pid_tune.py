"""Tuning of the PID baseline (:class:`rampnet.control.pid.PidController`) by flying it.

The gains file ``rampnet/control/pid_gains.json`` (the controller's default) comes from
:func:`tune_pid`, an automated search on the TRAINING trajectories
only (circles r = 3, 4 m at 0.5, 1.0, 1.5, 1.75 m/s on the ``paper`` plant, plant seeds fixed:
``seed0 + i`` for the i-th flight), scored by the mean position RMSE over those flights (a crash
scores ``CRASH_SCORE``): a seeded (1+1) evolution strategy in log-gain space (multiplicative
Gaussian steps of std ``sigma`` per gain, accepted when the score improves; ``sigma`` grows
x1.5 after a success and shrinks x0.8 after a failure, floored at 0.05). The committed file
came from the hand-set ``PidGains()`` defaults (``start=PidGains()``); a search starts from
the committed gains by default, so a small budget can only improve on them, and
:meth:`TuneResult.line` says the committed gains' score beside the new one.
``rampnet tune-pid --budget N`` runs it (N flights sets, each ~2-3 s on one core) and writes
``./pid_gains.json`` (the CLI never writes inside the installed package; a developer updating
the committed file copies it over); the committed file records the budget, the score and the
time.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from rampnet.control.pid import PidGains
from rampnet.errors import ConfigError
from rampnet.fileio import atomic_write_text, json_text
from rampnet.flight import fly
from rampnet.flightspec import FlightSpec
from rampnet.metrics import flight_metrics
from rampnet.progress import progress as progress_of  # tune_pid()'s flag is named progress

log = logging.getLogger(__name__)

CRASH_SCORE = 10.0
#: the gains the tuner searches (the others stay at their defaults)
TUNED = ("kp_xy", "kp_z", "kv_xy", "kv_z", "ki_xy", "ki_z", "kR_xy", "kw_xy")
TRAINING_FLIGHTS = tuple((r, v) for r in (3.0, 4.0) for v in (0.5, 1.0, 1.5, 1.75))


def score_gains(gains: PidGains, flights=TRAINING_FLIGHTS, disturbances: str = "paper",
                seed0: int = 100, control_rate: float = 100.0, duration: float | None = None,
                airframe: dict | None = None) -> tuple[float, list[float]]:
    """Mean position RMSE (m) of ``gains`` over the training ``flights`` (radius, speed) of
    the vehicle ``airframe`` (an ``Airframe.to_dict()``; None: the Hummingbird)."""
    rmses = []
    for i, (radius, speed) in enumerate(flights):
        spec = FlightSpec(controller="pid", trajectory="circle", radius=radius, speed=speed,
                          disturbances=disturbances, seed=seed0 + i,
                          control_rate=control_rate, airframe=airframe, allow_infeasible=True)
        built = spec.build(gains=gains)
        flight = fly(built.controller, built.plant, built.trajectory, control_rate=control_rate,
                     duration=duration)
        m = flight_metrics(flight)
        r = m["rmse"]
        rmses.append(CRASH_SCORE if flight.status != "ok" or not math.isfinite(r) else float(r))
    return float(np.mean(rmses)), rmses


@dataclass
class TuneResult:
    gains: PidGains
    score: float
    initial_score: float
    evaluations: int
    wall_s: float
    history: list
    #: what the search started from: "committed" (pid_gains.json) or "given"
    start: str = "committed"

    def line(self, out=None) -> str:
        """One line: the evaluations, the starting gains' score beside the new one (m)."""
        what = "committed gains" if self.start == "committed" else "starting gains"
        gain = 100.0 * (1.0 - self.score / self.initial_score) if self.initial_score > 0 \
            else 0.0
        verdict = (f"{gain:.1f} % lower" if self.score < self.initial_score else
                   f"no better gains found: the new file holds the {what}")
        return (f"pid: {self.evaluations} evaluations in {self.wall_s:.1f} s; mean training "
                f"RMSE (m): {what} {self.initial_score:.4f}, new {self.score:.4f} "
                f"({verdict})" + (f" -> {out}" if out is not None else ""))

    def to_json(self) -> dict:
        return {"gains": self.gains.to_dict(),
                "tuning": {"method": "(1+1)-ES in log-gain space, 1/5-style step adaptation",
                           "tuned": list(TUNED), "score": "mean position RMSE (m) over the "
                           "training circles r=3,4 m at 0.5,1,1.5,1.75 m/s, paper plant",
                           "best_score": self.score, "initial_score": self.initial_score,
                           "start": self.start,
                           "evaluations": self.evaluations, "wall_s": self.wall_s,
                           "history": self.history}}


def tune_pid(budget: int = 40, seed: int = 0, start: PidGains | None = None,
             sigma: float = 0.3, flights=TRAINING_FLIGHTS, disturbances: str = "paper",
             progress: bool = False, out: str | Path | None = None,
             airframe: dict | None = None) -> TuneResult:
    """Search the :data:`TUNED` gains on the training flights (see the module docstring) of
    the vehicle ``airframe`` (an ``Airframe.to_dict()``; None: the Hummingbird).

    ``budget``: evaluations (each flies every training flight once); ``start``: the gains
    the search starts from (None: the committed ``pid_gains.json``). Writes the result to
    ``out`` (JSON, atomically) when given.
    """
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise ConfigError("budget", budget, "an integer >= 1 (evaluations)")
    started = time.perf_counter()
    rng = np.random.default_rng(seed)
    begin = "committed" if start is None else "given"
    best = PidGains.load() if start is None else start
    best_score, _ = score_gains(best, flights, disturbances, airframe=airframe)
    initial = best_score
    history = [{"eval": 0, "score": best_score, "accepted": True}]

    bar = progress_of(progress, budget - 1, "tune-pid", "eval")
    for k in range(1, budget):
        step = np.exp(sigma * rng.standard_normal(len(TUNED)))
        cand = replace(best, **{n: getattr(best, n) * s for n, s in zip(TUNED, step)})
        score, _ = score_gains(cand, flights, disturbances, airframe=airframe)
        accepted = score < best_score
        if accepted:
            best, best_score = cand, score
            sigma = min(sigma * 1.5, 1.0)
        else:
            sigma = max(sigma * 0.8, 0.05)
        history.append({"eval": k, "score": score, "accepted": bool(accepted)})
        if bar is not None:
            bar.set_postfix_str(f"best={best_score:.4f}", refresh=False)
            bar.update(1)
        log.info("tune-pid eval %d score %.4f best %.4f", k, score, best_score)
    if bar is not None:
        bar.close()
    result = TuneResult(best, best_score, initial, budget, time.perf_counter() - started,
                        history, begin)
    if out is not None:
        _write_json(Path(out), result.to_json())
    return result


def _write_json(path: Path, data: dict) -> Path:
    return atomic_write_text(path, json_text(data, indent=2))


__all__ = ["tune_pid", "score_gains", "TuneResult", "TRAINING_FLIGHTS", "TUNED", "CRASH_SCORE"]
