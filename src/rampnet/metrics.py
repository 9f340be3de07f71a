"""Tracking metrics of the paper: position RMSE, DTW, and the normalisations of its figures/tables.

* :func:`position_rmse` -- 3-D Euclidean RMSE, ``sqrt(mean_k |p_k - p_ref_k|^2)`` in m.
* :func:`dtw_distance` -- exact dynamic time warping distance between the flown and the
  reference 3-D path, with a squared-Euclidean local cost and the square root of the
  accumulated cost: the value of ``tslearn.metrics.dtw``, which the paper uses. It is computed
  with dtaidistance's C implementation (``tests/test_metrics.py`` checks it equals tslearn).
* :func:`flight_metrics` -- all of them for one :class:`~rampnet.flightlog.FlightLog`.
* :func:`percent_of` (paper Fig. 4/5, "% of nominal") and :func:`relative_increase`
  (paper Table II, relative to Ideal MPC).
"""
from __future__ import annotations

import logging
import math

import numpy as np

from rampnet.errors import ShapeError
from rampnet.flightlog import FlightLog

_logger = logging.getLogger(__name__)

try:  # dtaidistance ships its C extension as an optional build product
    from dtaidistance import dtw as _dtai_dtw
    from dtaidistance import dtw_ndim as _dtai_ndim

    _HAVE_DTAI_C = getattr(_dtai_dtw, "dtw_cc", None) is not None
except ImportError:  # pragma: no cover - dtaidistance is a hard dependency
    _dtai_dtw = _dtai_ndim = None
    _HAVE_DTAI_C = False

_warned_no_c = False


def _path_array(name: str, a, min_len: int = 1) -> np.ndarray:
    """``a`` as a C-contiguous float64 (N, 3) array, N >= min_len, all finite."""
    arr = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < min_len:
        raise ShapeError(name, arr.shape, f"(N, 3) positions in m with N >= {min_len}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(arr), axis=1))[0])
        raise ValueError(f"{name} contains non-finite values (first at row {bad}); "
                         "positions must be finite numbers in m")
    return arr


def position_rmse(p: np.ndarray, p_ref: np.ndarray) -> float:
    """3-D Euclidean position RMSE in m: ``sqrt(mean_k |p_k - p_ref_k|^2)``.

    Args:
        p: (K, 3) flown positions in m.
        p_ref: (K, 3) reference positions in m at the same times.
    """
    p = _path_array("p", p)
    p_ref = _path_array("p_ref", p_ref)
    if p.shape != p_ref.shape:
        raise ShapeError("p_ref", p_ref.shape, f"{p.shape}, the shape of p")
    d = p - p_ref
    return float(math.sqrt(np.mean(np.einsum("ij,ij->i", d, d))))


def dtw_distance(path: np.ndarray, ref: np.ndarray) -> float:
    """Exact (unconstrained) DTW distance between two 3-D paths, in m.

    Local cost ``|path_i - ref_j|^2``, result ``sqrt`` of the minimum accumulated cost over
    all monotone, continuous warping paths from (0, 0) to (K-1, M-1): the same value as
    ``tslearn.metrics.dtw(path, ref)``. Uses dtaidistance's C code (O(K*M) time, O(M) memory);
    if that extension is missing, falls back to dtaidistance's (slow) pure-Python code.

    Args:
        path: (K, 3) flown positions in m.
        ref: (M, 3) reference positions in m; M may differ from K.
    """
    global _warned_no_c
    path = _path_array("path", path)
    ref = _path_array("ref", ref)
    if _HAVE_DTAI_C:
        return float(_dtai_ndim.distance_fast(path, ref))
    if _dtai_ndim is None:
        raise ImportError("dtw_distance needs dtaidistance (pip install dtaidistance)")
    if not _warned_no_c:
        _logger.warning("dtaidistance C extension unavailable: dtw_distance uses the pure-Python "
                        "path, which is far slower (reinstall dtaidistance with a C compiler)")
        _warned_no_c = True
    return float(_dtai_ndim.distance(path, ref, use_c=False))


def _stat(values: np.ndarray, fn) -> float:
    values = values[np.isfinite(values)]
    return float(fn(values)) if values.size else float("nan")


def flight_metrics(log: FlightLog) -> dict:
    """Tracking metrics of one flight over the samples with ``t >= log.metric_start``.

    Returns a dict with ``rmse`` (m), ``dtw`` (m, flown vs reference 3-D path), ``solve_ms_median``,
    ``solve_ms_p99``, ``solve_ms_mean`` (ms; non-finite entries ignored), ``failures`` (steps
    that fell back), ``steps`` (samples evaluated) -- all over the metric window -- plus
    ``failures_total`` / ``steps_total`` over the whole flight and ``status``.

    A crashed or aborted flight reports metrics over what was flown: samples from the first
    non-finite position on (a diverged simulation) are dropped, and ``truncated`` says so.
    A finished ("ok") flight with non-finite positions is an error (ValueError). When no
    sample lies in the window, ``rmse`` and ``dtw`` are nan and ``steps`` is 0.
    """
    t = np.asarray(log.t, dtype=np.float64)
    if t.ndim != 1:
        raise ShapeError("log.t", t.shape, "(K,)")
    K = t.shape[0]
    x = np.asarray(log.x, dtype=np.float64)
    x_ref = np.asarray(log.x_ref, dtype=np.float64)
    for name, arr in (("log.x", x), ("log.x_ref", x_ref)):
        if arr.shape != (K, 13):
            raise ShapeError(name, arr.shape, f"({K}, 13) states, K = len(log.t)")
    solve_ms = np.asarray(log.solve_ms, dtype=np.float64)
    fallback = np.asarray(log.fallback)
    for name, arr in (("log.solve_ms", solve_ms), ("log.fallback", fallback)):
        if arr.shape != (K,):
            raise ShapeError(name, arr.shape, f"({K},), K = len(log.t)")
    if not np.all(np.isfinite(t)):
        raise ValueError("log.t contains non-finite times")
    if not math.isfinite(float(log.metric_start)):
        raise ValueError(f"log.metric_start = {log.metric_start!r} must be a finite time in s")

    finite = np.all(np.isfinite(x[:, :3]), axis=1) & np.all(np.isfinite(x_ref[:, :3]), axis=1)
    n_flown = K
    if not np.all(finite):
        first_bad = int(np.flatnonzero(~finite)[0])
        if log.status == "ok":
            raise ValueError(f"flight log with status 'ok' has non-finite positions "
                             f"(first at t = {t[first_bad]:.3f} s, sample {first_bad})")
        n_flown = first_bad
    window = np.zeros(K, dtype=bool)
    window[:n_flown] = t[:n_flown] >= log.metric_start
    steps = int(np.count_nonzero(window))

    p, p_ref = x[window, :3], x_ref[window, :3]
    if steps:
        rmse = position_rmse(p, p_ref)
        dtw = dtw_distance(p, p_ref)
    else:
        _logger.warning("flight has no samples at t >= metric_start = %.3f s (status %s): "
                        "rmse and dtw are nan", log.metric_start, log.status)
        rmse = dtw = float("nan")
    sm = solve_ms[window]
    return {
        "rmse": rmse,
        "dtw": dtw,
        "solve_ms_median": _stat(sm, np.median),
        "solve_ms_p99": _stat(sm, lambda v: np.percentile(v, 99)),
        "solve_ms_mean": _stat(sm, np.mean),
        "failures": int(np.count_nonzero(fallback[window])),
        "steps": steps,
        "failures_total": int(np.count_nonzero(fallback)),
        "steps_total": int(K),
        "truncated": bool(n_flown < K),
        "status": log.status,
    }


def _scalar(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} must be a real number") from None
    return v


def percent_of(value, baseline) -> float:
    """``100 * value / baseline`` (paper Fig. 4/5: metric as % of the Nominal MPC's).

    ``baseline`` must be finite and non-zero; a nan ``value`` (e.g. a flight with no metric
    window) gives nan.
    """
    v, b = _scalar("value", value), _scalar("baseline", baseline)
    if not math.isfinite(b) or b == 0.0:
        raise ValueError(f"baseline = {baseline!r} must be a finite, non-zero number")
    if math.isinf(v):
        raise ValueError(f"value = {value!r} must be finite (or nan for a missing metric)")
    return 100.0 * v / b


def relative_increase(value, ideal) -> float:
    """``|value - ideal| / ideal`` (paper Table II: error relative to Ideal MPC's).

    ``ideal`` must be finite and > 0 (an error metric); a nan ``value`` gives nan.
    """
    v, i = _scalar("value", value), _scalar("ideal", ideal)
    if not math.isfinite(i) or i <= 0.0:
        raise ValueError(f"ideal = {ideal!r} must be a finite number > 0")
    if math.isinf(v):
        raise ValueError(f"value = {value!r} must be finite (or nan for a missing metric)")
    return abs(v - i) / i


#: s: the window before a change whose RMSE is the pre-change error, and the rolling window
#: of the recovery time
PRE_CHANGE_WINDOW = 4.0
RECOVERY_WINDOW = 1.0


def change_metrics(log: FlightLog, change_time: float, factor: float = 1.5) -> dict:
    """Tracking around a change of the plant at ``change_time`` s.

    ``rmse_pre_change``: position RMSE (m) over the :data:`PRE_CHANGE_WINDOW` s before it
    (from ``metric_start`` at the earliest); ``rmse_post_change``: after it, to the end;
    ``worst_transient``: the largest position error (m) after it; ``recovery_s``: from the
    change to the end of the last stretch where the rolling RMS error (over
    :data:`RECOVERY_WINDOW` s) exceeds ``factor`` x the pre-change RMSE (0: never; nan: not
    recovered by the end of the flight, or no pre-change error).
    """
    t = np.asarray(log.t, dtype=np.float64)
    x, ref = np.asarray(log.x, dtype=np.float64), np.asarray(log.x_ref, dtype=np.float64)
    e = np.linalg.norm(x[:, :3] - ref[:, :3], axis=1)
    ok = np.isfinite(e)
    pre = ok & (t >= max(log.metric_start, change_time - PRE_CHANGE_WINDOW)) & (t < change_time)
    post = ok & (t >= change_time)
    nan = float("nan")
    out = {"rmse_pre_change": float(np.sqrt(np.mean(e[pre] ** 2))) if pre.any() else nan,
           "rmse_post_change": float(np.sqrt(np.mean(e[post] ** 2))) if post.any() else nan,
           "worst_transient": float(e[post].max()) if post.any() else nan, "recovery_s": nan}
    if not (post.any() and math.isfinite(out["rmse_pre_change"])) or log.status != "ok":
        return out
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    w = max(1, int(round(RECOVERY_WINDOW / dt)))
    sq = np.where(ok, e, 0.0) ** 2
    c = np.concatenate([[0.0], np.cumsum(sq)])
    k = np.arange(t.size)
    lo = np.maximum(k - w + 1, 0)
    rolling = np.sqrt((c[k + 1] - c[lo]) / (k + 1 - lo))
    above = np.flatnonzero(post & (rolling > factor * out["rmse_pre_change"]))
    if above.size == 0:
        out["recovery_s"] = 0.0
    elif above[-1] < t.size - 1:
        out["recovery_s"] = float(t[above[-1] + 1] - change_time)
    return out
