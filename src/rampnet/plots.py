"""PNG figures of one flight and of a training run (Agg canvas only; pyplot is never touched).

* :func:`plot_flight` -- 3-D and top views of flown vs reference path, position error over
  time (ramp-up shaded, RMSE in the legend, fallback steps and the crash marked) and rotor
  thrusts (with ``T_max``).
* :func:`plot_loss_curves` -- log-scale loss per term over epochs.
* :func:`plot_horizon_errors` -- open-loop error against horizon per state group, a line per
  model (``rampnet evaluate``).

All write atomically (:func:`rampnet.fileio.atomic_write`), so an interrupted run
never leaves a truncated PNG behind.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from rampnet.errors import ShapeError
from rampnet.fileio import atomic_write
from rampnet.flightlog import FlightLog
from rampnet.metrics import position_rmse

FIG_SIZE_PX = (1600, 900)
DPI = 125

_REF_STYLE = dict(color="0.35", linestyle="--", linewidth=1.2, label="reference")
_FLOWN_STYLE = dict(color="tab:blue", linewidth=1.4, label="flown")
_ROTOR_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple")


def _new_figure(size_px=FIG_SIZE_PX, dpi=DPI) -> Figure:
    fig = Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def _save_atomic(fig: Figure, path) -> Path:
    path = Path(path)
    with atomic_write(path) as fh:
        fig.savefig(fh, format="png", dpi=fig.dpi)
    return path


def _fmt(value, limit: int = 60) -> str:
    """Short text for a config entry: a dict of switches lists those that are on."""
    if isinstance(value, dict):
        if value and all(isinstance(v, bool) for v in value.values()):
            on = [k for k, v in value.items() if v]
            text = "+".join(on) if on else "none"
        else:
            name = value.get("name", value.get("kind", value.get("type")))
            rest = {k: v for k, v in value.items() if k not in ("name", "kind", "type")}
            inner = ", ".join(f"{k}={_fmt(v, 20)}" for k, v in rest.items())
            text = f"{name}({inner})" if name is not None else inner
    elif isinstance(value, (list, tuple)):
        text = "+".join(_fmt(v, 20) for v in value) if value else "none"
    elif isinstance(value, float):
        text = f"{value:g}"
    else:
        text = str(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _title(log: FlightLog, title: str | None) -> str:
    if title is None:
        cfg = log.config or {}
        parts = [f"{key}: {_fmt(cfg[key])}" for key in ("controller", "trajectory", "disturbances")
                 if key in cfg]
        title = " | ".join(parts) if parts else "flight"
    if log.status != "ok":
        title += f"  [{log.status}" + (f": {log.event}" if log.event else "") + "]"
    return title


def _check_log(log: FlightLog):
    t = np.asarray(log.t, dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise ShapeError("log.t", t.shape, "(K,) with K >= 1")
    K = t.size
    x = np.asarray(log.x, dtype=np.float64)
    x_ref = np.asarray(log.x_ref, dtype=np.float64)
    u = np.asarray(log.u, dtype=np.float64)
    fb = np.asarray(log.fallback)
    for name, arr, shape in (("log.x", x, (K, 13)), ("log.x_ref", x_ref, (K, 13)),
                             ("log.u", u, (K, 4)), ("log.fallback", fb, (K,))):
        if arr.shape != shape:
            raise ShapeError(name, arr.shape, f"{shape}, K = len(log.t)")
    return t, x, x_ref, u, fb


def plot_flight(log: FlightLog, path, title: str | None = None) -> Path:
    """Write a 1600x900 px PNG summarising one flight; returns the path written.

    Panels: (a) 3-D flown vs reference path; (b) top view x-y, equal aspect; (c) position
    error norm over time, ramp-up (t < metric_start) shaded, RMSE over the metric window in
    the legend, fallback steps as red ticks, crash time marked; (d) rotor thrusts with
    ``T_max`` (from ``log.config["max_thrust"]``) dashed. Non-finite samples (a diverged
    crashed simulation) are left out of the lines.

    Args:
        log: the flight (:func:`rampnet.flight.fly`'s return, ``run_flight(...).log`` or
            ``FlightLog.load("flight.npz")``).
        path: the PNG to write (folders are not created); replaced atomically.
        title: the figure's title; default the controller, reference and plant of
            ``log.config``.

    Returns:
        ``Path(path)``, the file written. In a notebook, show it with
        ``IPython.display.Image(filename=...)``::

            from rampnet.plots import plot_flight
            png = plot_flight(log, "flight.png")
    """
    t, x, x_ref, u, fb = _check_log(log)
    p, p_ref = x[:, 0:3], x_ref[:, 0:3]
    err = np.linalg.norm(p - p_ref, axis=1)
    ok = np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(p_ref), axis=1)
    # the metric window of rampnet.metrics.flight_metrics: flown (finite) prefix, t >= start
    n_flown = int(np.argmin(ok)) if not np.all(ok) else t.size
    win = np.arange(t.size) < n_flown
    win &= t >= log.metric_start
    rmse = position_rmse(p[win], p_ref[win]) if np.any(win) else float("nan")

    crashed = log.status == "crashed"
    t_event = float(log.event_time) if math.isfinite(float(log.event_time)) else float(t[-1])
    has_event = crashed or math.isfinite(float(log.event_time))
    last_ok = int(np.flatnonzero(ok)[-1]) if np.any(ok) else None
    event_label = (log.status if log.status != "ok" else "event") + (f": {log.event}" if log.event else "")

    fig = _new_figure()
    gs = fig.add_gridspec(2, 3, width_ratios=[1.0, 1.0, 1.45], left=0.04, right=0.985,
                          bottom=0.075, top=0.9, wspace=0.3, hspace=0.38)
    fig.suptitle(_title(log, title), fontsize=12)

    # (a) 3-D view
    ax3 = fig.add_subplot(gs[0, 0], projection="3d")
    ax3.plot(*p_ref.T, **_REF_STYLE)
    ax3.plot(*np.where(ok[:, None], p, np.nan).T, **_FLOWN_STYLE)
    if np.any(ok):
        i0 = int(np.flatnonzero(ok)[0])
        ax3.scatter(*p[i0], color="tab:green", s=25, label="start", depthshade=False)
        if has_event and last_ok is not None:
            ax3.scatter(*p[last_ok], color="red", marker="X", s=60, label=event_label,
                        depthshade=False)
    ax3.set_xlabel("x [m]", labelpad=-2)
    ax3.set_ylabel("y [m]", labelpad=-2)
    ax3.set_zlabel("z [m]", labelpad=-2)
    ax3.tick_params(labelsize=7, pad=0)
    ax3.set_title("(a) 3-D path", fontsize=10)
    ax3.legend(fontsize=7, loc="upper left")
    _equal_3d(ax3, np.concatenate([p[ok], p_ref[np.all(np.isfinite(p_ref), axis=1)]]))

    # (b) top view
    axt = fig.add_subplot(gs[1, 0])
    axt.plot(p_ref[:, 0], p_ref[:, 1], **_REF_STYLE)
    axt.plot(np.where(ok, p[:, 0], np.nan), np.where(ok, p[:, 1], np.nan), **_FLOWN_STYLE)
    if has_event and last_ok is not None:
        axt.plot(p[last_ok, 0], p[last_ok, 1], "X", color="red", markersize=8, label=event_label)
    axt.set_aspect("equal", adjustable="datalim")
    axt.set_xlabel("x [m]")
    axt.set_ylabel("y [m]")
    axt.set_title("(b) top view", fontsize=10)
    axt.grid(alpha=0.3)
    axt.legend(fontsize=7, loc="best")

    # (c) position error
    axe = fig.add_subplot(gs[0, 1:])
    if log.metric_start > t[0]:
        axe.axvspan(t[0], min(log.metric_start, t[-1]), color="0.85", alpha=0.7,
                    label=f"ramp-up (t < {log.metric_start:g} s, not scored)")
    rmse_txt = f"{rmse:.3f} m" if math.isfinite(rmse) else "n/a"
    axe.plot(t, np.where(ok, err, np.nan), color="tab:blue", linewidth=1.2,
             label=f"|p - p_ref|   (RMSE = {rmse_txt})")
    n_fb = int(np.count_nonzero(fb))
    if n_fb:
        axe.plot(t[fb > 0], np.full(n_fb, 0.0), linestyle="none", marker="|", markersize=14,
                 markeredgewidth=1.5, color="red", transform=axe.get_xaxis_transform(),
                 clip_on=False, label=f"fallback steps ({n_fb})")
    if has_event:
        axe.axvline(t_event, color="red", linestyle=":", linewidth=1.5,
                    label=f"{event_label} at t = {t_event:.2f} s")
    axe.set_ylim(bottom=0.0)
    axe.set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1.0)
    axe.set_xlabel("t [s]")
    axe.set_ylabel("position error [m]")
    axe.set_title("(c) position error norm", fontsize=10)
    axe.grid(alpha=0.3)
    axe.legend(fontsize=8, loc="upper left")

    # (d) rotor thrusts
    axu = fig.add_subplot(gs[1, 1:], sharex=axe)
    for i in range(4):
        axu.step(t, u[:, i], where="post", color=_ROTOR_COLORS[i], linewidth=1.0, label=f"T{i}")
    t_max = (log.config or {}).get("max_thrust")
    if isinstance(t_max, (int, float)) and math.isfinite(float(t_max)):
        axu.axhline(float(t_max), color="k", linestyle="--", linewidth=1.0,
                    label=f"T_max = {float(t_max):.2f} N")
    if has_event:
        axu.axvline(t_event, color="red", linestyle=":", linewidth=1.5)
    u_fin = u[np.isfinite(u)]
    top = max([float(u_fin.max()) if u_fin.size else 1.0] +
              ([float(t_max)] if isinstance(t_max, (int, float)) else []))
    axu.set_ylim(min(0.0, float(u_fin.min())) if u_fin.size else 0.0, 1.22 * top)  # room for legend
    axu.set_xlabel("t [s]")
    axu.set_ylabel("rotor thrust [N]")
    axu.set_title("(d) rotor thrusts (commanded)", fontsize=10)
    axu.grid(alpha=0.3)
    axu.legend(fontsize=8, loc="upper left", ncol=5)

    return _save_atomic(fig, path)


def _equal_3d(ax, pts: np.ndarray) -> None:
    """Equal scale on all three axes (a circle looks like a circle)."""
    if pts.size == 0:
        return
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, half = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 0.05)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))


def plot_loss_curves(history: dict[str, list[float]], path, title: str | None = None) -> Path:
    """Write a PNG of training-loss curves, one per term, log-scale y, epoch on x.

    Args:
        history: term name -> loss per epoch (e.g. "total", "physics", "data", "val"); lists
            may differ in length; non-positive or non-finite entries are left out (log scale).
        path: PNG to write (atomically).
        title: figure title (default "training loss").
    """
    if not isinstance(history, dict) or not history:
        raise ValueError("history must be a non-empty dict: term name -> list of losses")
    curves = {}
    for name, values in history.items():
        try:
            arr = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"history[{name!r}] must be a list of numbers") from None
        if arr.ndim != 1:
            raise ShapeError(f"history[{name!r}]", arr.shape, "(epochs,) losses")
        curves[str(name)] = arr
    if not any(np.any(np.isfinite(a) & (a > 0)) for a in curves.values()):
        raise ValueError("history has no positive finite loss to plot on a log scale")

    fig = _new_figure(size_px=(1200, 750))
    ax = fig.add_subplot(1, 1, 1)
    styles = {"val": dict(linestyle="--", color="k"), "total": dict(linewidth=2.0, color="tab:blue")}
    others = iter(("tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
                   "tab:olive", "tab:cyan", "tab:gray"))
    for name, arr in curves.items():
        good = np.isfinite(arr) & (arr > 0)
        if not np.any(good):
            continue
        epochs = np.arange(1, arr.size + 1)
        style = dict(styles.get(name, {}))
        if "color" not in style:
            style["color"] = next(others, None)
        style.setdefault("linewidth", 1.3)
        y = np.where(good, arr, np.nan)
        label = f"{name} (last {arr[good][-1]:.3g})"
        ax.plot(epochs, y, label=label, **style)
        if name == "val":
            best = int(np.nanargmin(y))
            ax.plot(epochs[best], y[best], "o", color="k", markersize=5,
                    label=f"best val {y[best]:.3g} @ epoch {epochs[best]}")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.set_title(title or "training loss")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=9)
    fig.tight_layout()
    return _save_atomic(fig, path)


def plot_horizon_errors(horizons_s, curves: dict[str, dict[str, np.ndarray]],
                        units: dict[str, str], path, title: str | None = None) -> Path:
    """Write a PNG of open-loop error against the prediction horizon: one panel per state
    group, one line per model (``rampnet evaluate``).

    Args:
        horizons_s: (H,) horizons, s.
        curves: model name -> group -> (H,) error (e.g. RMSE) in ``units[group]``; the first
            model (the baseline, nominal) is drawn dashed black, its variants ("nominal (..)")
            dotted grey; non-finite values are gaps.
        path: PNG to write (atomically).
    """
    h = np.asarray(horizons_s, dtype=np.float64)
    if h.ndim != 1 or h.size == 0:
        raise ShapeError("horizons_s", h.shape, "(H,) with H >= 1")
    if not curves:
        raise ValueError("curves must name at least one model")
    fig = _new_figure(size_px=(1400, 900))
    groups = list(units)
    colors = iter(("tab:red", "tab:purple", "tab:blue", "tab:green", "tab:orange", "tab:brown",
                   "tab:pink", "tab:olive", "tab:cyan", "tab:gray"))
    first = next(iter(curves))
    styles = {}
    for i, name in enumerate(curves):  # the baseline, and its variants ("nominal (lag ..)")
        styles[name] = (dict(color="k", linestyle="--", linewidth=1.8, zorder=3) if i == 0 else
                        dict(color="0.45", linestyle=":", linewidth=1.8, zorder=3)
                        if name.startswith(f"{first} (") else
                        dict(color=next(colors, None), linewidth=1.4))
    for j, g in enumerate(groups):
        ax = fig.add_subplot(2, (len(groups) + 1) // 2, j + 1)
        for name, by_group in curves.items():
            y = np.asarray(by_group[g], dtype=np.float64)
            if y.shape != h.shape:
                raise ShapeError(f"curves[{name!r}][{g!r}]", y.shape, f"{h.shape}")
            y = np.where(np.isfinite(y), y, np.nan)
            ax.plot(h, y, marker="." if h.size < 30 else None, label=name, **styles[name])
        ax.set_xlabel("horizon (s)")
        ax.set_ylabel(f"{g} ({units[g]})")
        ax.set_title(g)
        ax.grid(alpha=0.3)
        if j == 0:
            ax.legend(fontsize=9)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save_atomic(fig, path)
