"""Comparing a value computed now with a value recorded earlier (a fixture in ``tests/fixtures``,
a number in a doc): the one rule, :func:`assert_matches_recorded` (issue 34, class 0).

A recorded value may have been computed on another CPU: libm, BLAS kernels, SIMD summation
order and FMA contraction differ between machines, so float64 results agree only to a few
units in the last place (ulp), multiplied by how much the computation amplifies a rounding
(its condition). Such comparisons therefore name their tolerance in ulps of the recorded
value's magnitude and say why that many. Exact equality (``ulps=0``) is allowed only where no
arithmetic stands between the recorded bytes and the compared ones (a file read back); two
runs in the same process are compared bit for bit with ``np.array_equal`` as before.
"""
from __future__ import annotations

import numpy as np

EPS = float(np.finfo(np.float64).eps)  # 2.22e-16: one ulp of 1.0


def recorded_tolerance(recorded, ulps: float) -> float:
    """The absolute tolerance ``ulps`` ulps of the largest magnitude in ``recorded``."""
    scale = float(np.max(np.abs(np.asarray(recorded, dtype=np.float64)), initial=0.0))
    return float(ulps) * float(np.spacing(scale)) if scale > 0 else float(ulps) * EPS


def assert_matches_recorded(got, recorded, *, ulps: float, why: str) -> None:
    """Assert ``got`` equals ``recorded`` elementwise within ``ulps`` ulps of max|recorded|.

    ``why`` states the reason for the number (the computation's length and condition, or "no
    arithmetic: bytes read back" for ``ulps=0``); an empty reason is refused, as are a shape
    mismatch and non-finite values that differ.
    """
    if not why or not why.strip():
        raise ValueError("assert_matches_recorded needs the reason for its tolerance (why=)")
    if ulps < 0:
        raise ValueError(f"ulps must be >= 0, got {ulps}")
    g = np.asarray(got, dtype=np.float64)
    r = np.asarray(recorded, dtype=np.float64)
    assert g.shape == r.shape, f"shape {g.shape} differs from the recorded {r.shape}"
    same_nonfinite = ~np.isfinite(r) & (np.isnan(g) & np.isnan(r) | (g == r))
    finite = np.isfinite(r)
    assert (finite | same_nonfinite).all(), "non-finite values differ from the recorded ones"
    tol = recorded_tolerance(r[finite], ulps) if finite.any() else 0.0
    diff = np.abs(g[finite] - r[finite])
    worst = float(diff.max(initial=0.0))
    unit = recorded_tolerance(r[finite], 1) if finite.any() else EPS
    assert np.isfinite(g[finite]).all() and worst <= tol, (
        f"differs from the recorded value by {worst:.3g} ({worst / unit:.3g} ulp of the "
        f"recorded magnitude), more than the {ulps} ulp allowed ({tol:.3g}): {why}")


__all__ = ["EPS", "assert_matches_recorded", "recorded_tolerance"]
