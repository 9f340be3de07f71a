"""Flight logs: what a closed-loop flight recorded, saved as NPZ (no pickle) with its config."""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rampnet.errors import ModelFileError
from rampnet.fileio import arrays_sha256, atomic_write, open_regular
from rampnet.filekind import require_kind

LOG_FORMAT = "rampnet.flightlog/1"


@dataclass
class FlightLog:
    """One flight sampled at the control rate.

    Attributes:
        t: (K,) control times in s.
        x: (K, 13) measured plant states at t.
        u: (K, 4) thrusts commanded at t, in N (held until the next control time).
        x_ref: (K, 13) reference states at t.
        solve_ms: (K,) controller compute time per step in ms.
        fallback: (K,) int, 0 = solver result used, 1 = shifted previous plan, 2 = hover thrust.
        status: "ok", "crashed" or "aborted".
        event: why a flight ended early ("" when it did not), e.g. "ground contact".
        event_time: time of that event in s (nan when none).
        metric_start: time in s from which tracking metrics are computed (end of ramp-up).
        config: the resolved settings of the flight (JSON-serialisable).
        series: further per-step arrays (K, ...) by name, e.g. ``"adapt"``: the online
            adaptation's estimates (``config["controller_config"]["adaptation"]["names"]``).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    x_ref: np.ndarray
    solve_ms: np.ndarray
    fallback: np.ndarray
    status: str = "ok"
    event: str = ""
    event_time: float = float("nan")
    metric_start: float = 0.0
    config: dict = field(default_factory=dict)
    series: dict = field(default_factory=dict)

    ARRAYS = ("t", "x", "u", "x_ref", "solve_ms", "fallback")
    #: prefix of the series' arrays in the file
    SERIES = "series_"

    def __repr__(self) -> str:
        """One line: controller, steps, duration, status (event), position RMSE, fallbacks."""
        t = np.asarray(self.t, dtype=float)
        span = float(t[-1] - t[0]) if t.size else 0.0
        status = self.status + (f" ({self.event})" if self.event else "")
        cfg = self.config or {}
        inner = cfg.get("controller_config")
        who = cfg.get("controller") or (inner.get("controller") if isinstance(inner, dict)
                                        else None)
        what = " on ".join(str(v)[:40] for v in (who, cfg.get("trajectory")) if v)
        return (f"FlightLog({what + ': ' if what else ''}{t.size} steps over {span:.2f} s, "
                f"{status[:60]}, rmse {self.position_rmse():.4g} m, "
                f"{self.failures} fallback steps)")

    def position_rmse(self) -> float:
        """Position RMSE in m over the metric window (as :func:`rampnet.metrics.flight_metrics`:
        the finite prefix of the flight, t >= ``metric_start``); nan when the window is empty."""
        p, p_ref = np.asarray(self.x)[:, 0:3], np.asarray(self.x_ref)[:, 0:3]
        ok = np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(p_ref), axis=1)
        n_flown = int(np.argmin(ok)) if not np.all(ok) else ok.size
        win = (np.arange(ok.size) < n_flown) & (np.asarray(self.t) >= self.metric_start)
        if not np.any(win):
            return float("nan")
        return float(np.sqrt(np.mean(np.sum((p[win] - p_ref[win]) ** 2, axis=1))))

    @property
    def failures(self) -> int:
        """Number of steps on which the controller fell back (solver or model fault)."""
        return int(np.count_nonzero(self.fallback))

    def save(self, path: str | os.PathLike) -> Path:
        """Write ``path`` (.npz) atomically: a killed process never leaves half a file."""
        path = Path(path)
        arrays = {k: np.asarray(getattr(self, k)) for k in self.ARRAYS}
        arrays.update({self.SERIES + k: np.asarray(v) for k, v in sorted(self.series.items())})
        meta = {
            "format": LOG_FORMAT, "sha256": arrays_sha256(*arrays.values()),
            "status": self.status, "event": self.event,
            "event_time": self.event_time, "metric_start": self.metric_start,
            "config": self.config,
        }
        with atomic_write(path) as fh:
            np.savez_compressed(fh, meta=np.array(json.dumps(meta)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "FlightLog":
        require_kind(path, ("zip",), "flight log", "a rampnet flight log (flight.npz, from "
                     "rampnet fly)")
        try:
            with open_regular(path, "flight log") as fh, np.load(fh, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                arrays = {k: data[k] for k in cls.ARRAYS}
                arrays.update({k: data[k] for k in sorted(data.files)
                               if k.startswith(cls.SERIES)})
        except Exception as exc:  # zip/CRC errors, truncation, bad JSON, missing arrays
            raise ModelFileError(f"{path}: not a readable rampnet flight log ({exc})") from exc
        if meta.get("format") != LOG_FORMAT:
            raise ModelFileError(f"{path}: format {meta.get('format')!r}, expected {LOG_FORMAT!r}")
        if arrays_sha256(*arrays.values()) != meta.get("sha256"):
            raise ModelFileError(f"{path}: checksum mismatch (file damaged?)")
        series = {k[len(cls.SERIES):]: arrays.pop(k) for k in list(arrays)
                  if k.startswith(cls.SERIES)}
        return cls(**arrays, status=meta["status"], event=meta["event"],
                   event_time=meta["event_time"], metric_start=meta["metric_start"],
                   config=meta["config"], series=series)
