"""Content checks of a transition dataset D before any trainer sees it.

A dataset file can be intact (its checksum matches) and still be garbage: two rows, one row
copied a thousand times, quaternions that are not unit, speeds of 1e6 m/s, thrusts of -10 N,
or ``x_next`` that does not follow from ``x`` over ``dt``. :func:`validate_dataset` refuses
each of these with a :class:`~rampnet.errors.ConfigError` that names the rule, the worst
value and the row. Every trainer goes through it (:func:`rampnet.registry.train`).

Rules (:class:`DataRules`, all bounds configurable):

* ``min_transitions`` -- at least this many rows (default 100: a 20 % validation split then
  holds 20).
* ``unit_quaternions`` -- ``| |q| - 1 | <= quat_tol`` in ``x`` and ``x_next`` (q at 3:7).
* ``speed`` -- ``|v| <= max_speed`` m/s (world frame, 7:10); ``position`` -- ``|p|_inf <=
  max_position`` m; ``body_rates`` -- ``|w|_inf <= max_rate`` rad/s (10:13).
* ``thrusts`` -- every ``u`` in ``[0, T_max]`` N of the airframe (a relative tolerance 1e-9).
* ``duplicates`` -- at most ``max_duplicate_fraction`` of the rows repeat an earlier
  ``(x, u)`` exactly.
* ``time_consistency`` -- ``x_next`` follows from ``x`` over ``dt``: the one-step error of the
  nominal model (RK4 over ``dt``), expressed as the unmodelled acceleration it needs,
  ``2 |p_next - p_nom| / dt^2`` and ``|v_next - v_nom| / dt`` at most ``max_residual_accel``
  m/s^2, and ``|w_next - w_nom| / dt`` at most ``max_residual_alpha`` rad/s^2. A dataset
  whose ``dt`` is not the step it was recorded at, or whose ``x_next`` is shuffled against
  ``x``, fails this by orders of magnitude.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rampnet.errors import ConfigError
from rampnet.quadrotor.params import Airframe


@dataclass(frozen=True)
class DataRules:
    """Bounds of :func:`validate_dataset` (units: m, m/s, rad/s, m/s^2, rad/s^2)."""

    min_transitions: int = 100
    quat_tol: float = 1e-3
    max_position: float = 1e4
    max_speed: float = 30.0
    max_rate: float = 50.0
    max_duplicate_fraction: float = 0.05
    max_residual_accel: float = 50.0
    max_residual_alpha: float = 1000.0


def _fail(source: str, rule: str, value, allowed: str) -> ConfigError:
    return ConfigError(f"{source}: rule '{rule}'", value, allowed)


def _worst(values: np.ndarray) -> tuple[float, int]:
    i = int(np.argmax(values))
    return float(values[i]), i


def validate_dataset(data, airframe: Airframe | None = None, rules: DataRules = DataRules(),
                     source: str = "dataset") -> dict:
    """Check the content of ``data`` (a :class:`TransitionDataset`); raise ConfigError naming
    the first rule it breaks. Returns the measured worst values per rule (for logs/tests)."""
    from rampnet.models.nominal import NominalModel

    airframe = airframe or data.airframe
    m = len(data)
    if m < rules.min_transitions:
        raise _fail(source, "min_transitions", m,
                    f"at least {rules.min_transitions} transitions")
    x, u, xn, dt = data.x, data.u, data.x_next, data.dt
    seen = {}
    for name, arr in (("x", x), ("x_next", xn)):
        err = np.abs(np.linalg.norm(arr[:, 3:7], axis=1) - 1.0)
        worst, row = _worst(err)
        seen[f"quat_{name}"] = worst
        if worst > rules.quat_tol:
            raise _fail(source, "unit_quaternions", worst,
                        f"| |q| - 1 | <= {rules.quat_tol:g} in every row of {name} "
                        f"(row {row} has |q| = {np.linalg.norm(arr[row, 3:7]):.6g})")
    for name, arr in (("x", x), ("x_next", xn)):
        for rule, sl, bound, unit, norm in (
                ("position", slice(0, 3), rules.max_position, "m", False),
                ("speed", slice(7, 10), rules.max_speed, "m/s", True),
                ("body_rates", slice(10, 13), rules.max_rate, "rad/s", False)):
            mag = (np.linalg.norm(arr[:, sl], axis=1) if norm
                   else np.abs(arr[:, sl]).max(axis=1))
            worst, row = _worst(mag)
            seen[f"{rule}_{name}"] = worst
            if worst > bound:
                raise _fail(source, rule, worst, f"<= {bound:g} {unit} in every row of {name} "
                                                 f"(row {row})")
    t_maxs = airframe.max_thrusts
    t_max = float(t_maxs.max())
    tol = 1e-9 * t_max
    lo = float(u.min())
    over = u - t_maxs
    if lo < -tol or over.max() > tol:
        bad = lo if lo < -tol else float(u.flat[np.argmax(over)])
        row = int(np.argmin(u.min(axis=1)) if lo < -tol else np.argmax(over.max(axis=1)))
        raise _fail(source, "thrusts", bad, f"every rotor thrust in [0, {t_max:.4g}] N "
                                            f"(T_max of {airframe.name}; row {row})")
    xu = np.ascontiguousarray(np.concatenate([x, u], axis=1))
    n_unique = len(np.unique(xu.view(np.dtype((np.void, xu.dtype.itemsize * xu.shape[1])))))
    dup = (m - n_unique) / m
    seen["duplicate_fraction"] = dup
    if dup > rules.max_duplicate_fraction:
        raise _fail(source, "duplicates", round(dup, 4),
                    f"at most {rules.max_duplicate_fraction:g} of the rows repeating an "
                    f"earlier (x, u) ({m - n_unique} of {m} do)")
    pred = NominalModel(airframe, dt).step(x, u)
    a_p = 2.0 * np.linalg.norm(xn[:, 0:3] - pred[:, 0:3], axis=1) / dt**2
    a_v = np.linalg.norm(xn[:, 7:10] - pred[:, 7:10], axis=1) / dt
    alpha = np.linalg.norm(xn[:, 10:13] - pred[:, 10:13], axis=1) / dt
    for what, vals, bound, unit in (("position", a_p, rules.max_residual_accel, "m/s^2"),
                                    ("velocity", a_v, rules.max_residual_accel, "m/s^2"),
                                    ("body rates", alpha, rules.max_residual_alpha, "rad/s^2")):
        worst, row = _worst(vals)
        seen[f"residual_{what.replace(' ', '_')}"] = worst
        if not worst <= bound:
            raise _fail(source, "time_consistency", worst,
                        f"x_next to follow from x over dt = {dt:g} s: the {what} step needs an "
                        f"unmodelled acceleration <= {bound:g} {unit} (row {row}); is dt the "
                        "step the data was recorded at, and x_next aligned with x?")
    return seen


#: a trained model is "worse than nominal" when its one-step velocity error (the group every
#: learned model corrects: drag, wind, motor efficiency) on the validation split exceeds the
#: nominal model's by more than WORSE_TOL (a physics-only PINN equals nominal to ~1e-4), or
#: when any state group's error is more than GROSS_RATIO times nominal's
WORSE_TOL = 0.01
GROSS_RATIO = 2.0


def versus_nominal(model, data, val_fraction: float, seed: int) -> dict:
    """One-step RMSE of ``model`` over the nominal model's, per state group (p, q, v, w as in
    :func:`rampnet.learning.evaluate.group_rmse`), on the validation split of ``data`` (the
    split the trainers hold out), and the verdict ``worse_than_nominal`` (see
    :data:`GROSS_RATIO`)."""
    import math

    from rampnet.learning.evaluate import group_rmse
    from rampnet.models.nominal import NominalModel

    _, val = data.split(val_fraction, seed) if val_fraction > 0 else (None, data)
    if len(val) == 0:
        val = data
    mine = group_rmse(np.asarray(model.step(val.x, val.u)), val.x_next)
    nominal = group_rmse(NominalModel(data.airframe, data.dt).step(val.x, val.u), val.x_next)
    ratio = {g: (mine[g] / nominal[g] if nominal[g] > 0 else
                 (1.0 if mine[g] == 0 else math.inf)) for g in mine}
    worse = not (ratio["v"] <= 1.0 + WORSE_TOL and max(ratio.values()) <= GROSS_RATIO)
    return {**{f"val_rmse_ratio_{g}": float(r) for g, r in ratio.items()},
            "worse_than_nominal": bool(worse)}


__all__ = ["DataRules", "validate_dataset", "versus_nominal", "GROSS_RATIO", "WORSE_TOL"]
