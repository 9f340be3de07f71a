"""Real-log cleaning before resampling (``rampnet import``): held samples, derived velocity.

A logger that re-sends a stale sample (a motion-capture frame missed, a topic logged faster
than it is published) writes rows whose values repeat the previous row's exactly. Each group
of columns -- the pose (p, q), the velocity, the rates -- is judged on its own (topics of
different rates), a row repeating its group's previous values exactly is *held*: its values
are replaced by interpolation between the fresh samples around it (the grid's own
interpolation: position cubic Hermite with the velocity, velocity and rates linear, the
quaternion by normalised lerp), so the held row's time and its inputs are kept. A stretch
from the last fresh sample to the next longer than ``max_held_gap`` is not bridged: the grid
steps over it are dropped (the flight splits there). Held rows at the end are cropped.
"""
from __future__ import annotations

import numpy as np

from rampnet.errors import ConfigError
from rampnet.learning.dataset import _resample_states

#: column groups judged on their own (state layout of rampnet.learning.dataset)
GROUPS = {"velocity": slice(7, 10), "rates": slice(10, 13), "pose": slice(0, 7)}


def held_rows(x: np.ndarray, cols: slice) -> np.ndarray:
    """(K,) bool: rows whose ``cols`` equal the previous row's exactly (row 0 never)."""
    held = np.zeros(len(x), dtype=bool)
    held[1:] = np.all(x[1:, cols] == x[:-1, cols], axis=1)
    return held


def bridge_held(t: np.ndarray, x: np.ndarray, max_gap: float, max_fraction: float, *,
                skip: tuple[str, ...] = (), name: str = "log") -> tuple[np.ndarray, int, dict]:
    """Held samples of a log bridged by interpolation (module doc).

    Args:
        t: (K,) s, increasing; x: (K, 13) states (the project's layout).
        max_gap: s, the longest stretch between fresh samples that is bridged.
        max_fraction: ConfigError when more than this share of the rows is held.
        skip: groups not judged (``"velocity"`` when it is derived from the positions).
    Returns:
        (x (K', 13) bridged, K' (rows kept: trailing held rows cropped), info) with info
        ``{"held_rows": rows with any group held, "held_by_group": {group: rows},
        "unbridged": [(t_a, t_b), ...] stretches longer than max_gap, "cropped_rows": n}``.
    """
    x = np.array(x, dtype=np.float64)
    k = len(t)
    any_held = np.zeros(k, dtype=bool)
    by_group, spans = {}, []
    last_fresh = k - 1
    for group, cols in GROUPS.items():
        if group in skip:
            continue
        held = held_rows(x, cols)
        by_group[group] = int(held.sum())
        if not held.any():
            continue
        any_held |= held
        fresh = np.flatnonzero(~held)
        last_fresh = min(last_fresh, int(fresh[-1]))
        inner = np.flatnonzero(held)
        inner = inner[inner < fresh[-1]]
        if len(inner):
            after = fresh[np.searchsorted(fresh, inner)]
            before = fresh[np.searchsorted(fresh, inner) - 1]
            x[inner, cols] = _resample_states(t[fresh], x[fresh], t[inner],
                                              0.0)[:, cols]
            gap = t[after] - t[before]
            for a, b in sorted({(float(t[i]), float(t[j])) for i, j, g in
                                zip(before, after, gap) if g > max_gap + 1e-12}):
                spans.append((a, b))
    share = float(any_held.mean())
    if share > max_fraction:
        first = int(np.argmax(any_held))
        raise ConfigError(f"{name}: rule 'held_samples'" if name else "rule 'held_samples'",
                          f"{int(any_held.sum())} of {k} rows ({share:.1%})",
                          f"at most {max_fraction:g} of the rows repeating the previous "
                          f"sample (the first at t = {t[first]:.6g} s; a frozen logger or "
                          "topic? rampnet import --check max_held_fraction=F)")
    info = {"held_rows": int(any_held[:last_fresh + 1].sum()), "held_by_group": by_group,
            "unbridged": sorted(set(spans)), "cropped_rows": k - 1 - last_fresh}
    return x[:last_fresh + 1], last_fresh + 1, info


def velocity_from_positions(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """x (K, 13) with the velocity replaced by the positions' derivative (second-order
    central differences on the rows' own times, one-sided at the ends; ``np.gradient``).
    Position noise sigma at row step h gives velocity noise ~ sigma / (sqrt(2) h)."""
    if len(t) < 3:
        raise ConfigError("--velocity positions", f"{len(t)} rows", "at least 3 log rows")
    x = np.array(x, dtype=np.float64)
    x[:, 7:10] = np.gradient(x[:, 0:3], t, axis=0)
    return x


def steps_over(grid_t0: float, T: float, n: int, spans) -> np.ndarray:
    """(n,) bool: transitions k (over [t0 + k T, t0 + (k+1) T]) that overlap a stretch of
    ``spans`` ((t_a, t_b) open intervals)."""
    start = grid_t0 + T * np.arange(n)
    bad = np.zeros(n, dtype=bool)
    for a, b in spans:
        bad |= (start < b) & (start + T > a)
    return bad


__all__ = ["GROUPS", "held_rows", "bridge_held", "velocity_from_positions", "steps_over"]
