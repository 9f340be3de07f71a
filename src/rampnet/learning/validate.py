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

import logging
from dataclasses import dataclass

import numpy as np

from rampnet.errors import ConfigError
from rampnet.quadrotor.params import Airframe

log = logging.getLogger(__name__)

#: deg/s -> rad/s: logged rates this many times the attitude steps are in degrees
DEG = 180.0 / np.pi


@dataclass(frozen=True)
class DataRules:
    """Bounds of :func:`validate_dataset` (units: m, m/s, rad/s, m/s^2, rad/s^2, s).

    The physical bounds were measured on this project's disturbed data (``rampnet collect``
    with the ``paper`` and ``calibrated`` presets, D-wide up to 7.5 m/s, ``synthetic_dataset``
    and the stored fixture; figures in docs/reliability.md) and sit several times beyond the
    worst value seen there, so they refuse only what no drag, wind, noise or mismatch explains.
    """

    min_transitions: int = 100
    quat_tol: float = 1e-3
    max_position: float = 1e4
    max_speed: float = 30.0
    max_rate: float = 50.0
    max_duplicate_fraction: float = 0.05
    #: 3 g: D-wide at 7.5 m/s needs at most 6.1 m/s^2 (drag + wind + thrust noise), paper D
    #: 2.4; beyond 3 g nothing in the plant explains it (a wrong dt, misaligned x_next)
    max_residual_accel: float = 30.0
    #: rad/s^2: paper D's thrust noise gives up to 40 (p99 29); 25x that is not a disturbance
    max_residual_alpha: float = 1000.0
    #: warn when the 99th percentile of the residual acceleration passes 1 g (D-wide: 4.6)
    warn_residual_accel_p99: float = 10.0
    #: rows with x_next == x (to 1e-12 relative): a flying quadrotor always moves over a step
    #: (gravity alone changes v by 0.49 m/s in 0.05 s unless thrust holds it, and then noise
    #: does); none in any dataset of this project. Refused beyond 1 %, warned from one row.
    max_static_fraction: float = 0.01
    #: the step the positions imply (p_next - p = dt (v + v_next) / 2) against the label:
    #: within 0.1 % on every dataset here (0.05001-0.05004 at 0.05 s); refused beyond 5 %,
    #: warned beyond 1 %
    max_step_error: float = 0.05
    warn_step_error: float = 0.01
    #: attitude steps against the logged rates, relative RMS disagreement: <= 0.17 here
    #: (paper D, whose thrust noise kicks the rates inside a step), >= 0.9 for a swapped
    #: quaternion order or rates in deg/s
    max_kinematic_rel: float = 0.5
    #: the factor on the thrusts that the vertical motion needs (1 = thrusts in N on this
    #: airframe): 0.98-1.00 here, ~0.89 with the paper-mismatch preset's 10 % heavier frame;
    #: commands in [0, 1] read as N give ~6 on the Hummingbird
    thrust_scale_range: tuple[float, float] = (0.5, 2.0)
    warn_thrust_scale_range: tuple[float, float] = (0.8, 1.25)
    #: warn when a log's thrusts changed inside a step by more than this share of T_max (the
    #: dataset holds u constant over the step; 0 for a controller running at 1/T)
    warn_u_spread_fraction: float = 0.02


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
    n_eff = effective_distinct(x, u)
    seen["effective_distinct"] = n_eff
    near = (m - n_eff) / m
    if near > rules.max_duplicate_fraction:
        raise _fail(source, "near_duplicates", n_eff,
                    f"at least {1 - rules.max_duplicate_fraction:g} of the {m} rows distinct "
                    "beyond 1e-6 of each column's spread (only "
                    f"{n_eff} distinct (x, u): copies with jitter?)")
    static = np.all(np.abs(xn - x) <= 1e-12 * (1.0 + np.abs(x)), axis=1)
    seen["static_fraction"] = float(static.mean())
    if static.mean() > rules.max_static_fraction:
        raise _fail(source, "static_rows", f"{int(static.sum())} of {m} rows",
                    f"at most {rules.max_static_fraction:g} of the rows with x_next == x (row "
                    f"{int(np.argmax(static))} does not move over dt = {dt:g} s; a flying "
                    "quadrotor always moves: held or repeated log samples?)")
    if static.any():
        log.warning("%s: %d of %d rows have x_next == x (first: row %d): repeated log samples?",
                    source, int(static.sum()), m, int(np.argmax(static)))
    step = implied_step(x, xn)
    seen["implied_step_s"] = step
    if step is not None:
        err = abs(step / dt - 1.0)
        if not err <= rules.max_step_error:
            raise _fail(source, "time_consistency", f"dt = {dt:g} s",
                        f"the step the data imply (positions against velocities: "
                        f"p_next - p = dt (v + v_next) / 2 gives {step:.4g} s) within "
                        f"{rules.max_step_error:.0%} of dt; was the data recorded at "
                        f"{step:.4g} s?")
        if err > rules.warn_step_error:
            log.warning("%s: the positions imply a step of %.4g s, %.1f %% off dt = %g s",
                        source, step, 100 * err, dt)
    kin = attitude_kinematics(x[:, 3:7], xn[:, 3:7], x[:, 10:13], xn[:, 10:13], dt)
    seen["kinematic_rel"] = kin["rel"] if kin["measurable"] else None
    if kin["measurable"] and not kin["rel"] <= rules.max_kinematic_rel:
        raise _fail(source, "attitude_kinematics", round(kin["rel"], 3),
                    f"attitude steps q -> q_next explained by the body rates over dt "
                    f"(relative RMS disagreement <= {rules.max_kinematic_rel:g}): "
                    f"{kinematic_hint(kin, rules.max_kinematic_rel)}")
    pred = NominalModel(airframe, dt).step(x, u)
    scale, vres = vertical_thrust_scale(x, xn, pred, dt, airframe.gravity)
    seen["thrust_scale"], seen["vertical_residual"] = scale, vres
    lo, hi = rules.thrust_scale_range
    if not lo <= scale <= hi:
        units = (" (thrusts up to {:.3g} N look like commands in [0, 1], not N)".format(
            float(u.max())) if float(u.max()) <= 1.0 + 1e-9 and t_max > 2.0 else "")
        raise _fail(source, "thrust_units", round(scale, 3),
                    f"thrusts in N that explain the vertical motion: the data need {scale:.3g}"
                    f" x the recorded thrusts (allowed {lo:g}-{hi:g}; a wrong airframe mass or "
                    f"a thrust map off by that factor){units}")
    wlo, whi = rules.warn_thrust_scale_range
    if not wlo <= scale <= whi:
        log.warning("%s: the vertical motion needs %.3g x the recorded thrusts (expected "
                    "%g-%g): airframe mass or thrust map?", source, scale, wlo, whi)
    a_p = 2.0 * np.linalg.norm(xn[:, 0:3] - pred[:, 0:3], axis=1) / dt**2
    a_v = np.linalg.norm(xn[:, 7:10] - pred[:, 7:10], axis=1) / dt
    alpha = np.linalg.norm(xn[:, 10:13] - pred[:, 10:13], axis=1) / dt
    seen["residual_accel_p50"], seen["residual_accel_p99"] = (
        float(v) for v in np.percentile(a_v, [50, 99]))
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
    if seen["residual_accel_p99"] > rules.warn_residual_accel_p99:
        log.warning("%s: 1 %% of the rows need an unmodelled acceleration beyond %.3g m/s^2 "
                    "(more than any drag or wind of this project's plants)", source,
                    seen["residual_accel_p99"])
    _warn_u_spread(data, source, rules, t_max)
    return seen


def kinematic_hint(kin: dict, tol: float) -> str:
    """The layout mistake that explains a failed :func:`attitude_kinematics`, in words."""
    name, rel = min(kin["alternatives"].items(), key=lambda kv: kv[1])
    if rel <= tol:
        return f"{kin['rel']:.3g} as read, {rel:.3g} if {name}: likely {name}"
    return (f"{kin['rel']:.3g} as read (no quaternion order, rate frame or unit explains it: "
            f"best {name} at {rel:.3g}); is x_next aligned with x?")


def _warn_u_spread(data, source: str, rules: DataRules, t_max: float) -> None:
    flights = getattr(data, "flights", None) or [data.meta]
    for i, meta in enumerate(flights):
        spread = meta.get("u_spread_within_step_N") if isinstance(meta, dict) else None
        if isinstance(spread, (int, float)) and spread > rules.warn_u_spread_fraction * t_max:
            log.warning("%s: flight %d's thrusts change inside a step by up to %.3g N (%.0f %% "
                        "of T_max): the dataset holds u constant over dt, so its transitions "
                        "carry that error (log at a multiple of the controller's rate, with "
                        "dt = the controller's step)", source, i, spread, 100 * spread / t_max)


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


__all__ = ["DataRules", "validate_dataset", "versus_nominal", "GROSS_RATIO", "WORSE_TOL",
           "attitude_kinematics", "implied_body_rates", "implied_step",
           "vertical_thrust_scale", "effective_distinct", "kinematic_hint"]


# ---------------------------------------------------------------------- physical measures
def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products (K, 4) of quaternions (K, 4) [w, x, y, z]."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=1)


def _conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (K, 3), rad, of unit quaternions (K, 4) (the shorter rotation)."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    q = np.where(q[:, :1] < 0, -q, q)
    s = np.linalg.norm(q[:, 1:], axis=1)
    angle = 2.0 * np.arctan2(s, q[:, 0])
    scale = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return q[:, 1:] * scale[:, None]


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """v (K, 3) rotated by unit quaternions q (K, 4) (body -> world)."""
    qv = np.concatenate([np.zeros((len(v), 1)), v], axis=1)
    return _qmul(_qmul(q, qv), _conj(q))[:, 1:]


def implied_body_rates(q0: np.ndarray, q1: np.ndarray, dt) -> np.ndarray:
    """Body rates (K, 3), rad/s, that turn attitude ``q0`` into ``q1`` (both (K, 4) [w, x, y,
    z], body -> world) in ``dt`` s (scalar or (K,)): ``rotvec(conj(q0) q1) / dt``."""
    return _rotvec(_qmul(_conj(q0), q1)) / np.reshape(dt, (-1, 1))


#: below this RMS body rate (rad/s) the attitude barely turns: the kinematic check says
#: nothing (noise-only rates)
KINEMATIC_MIN_RATE = 0.02


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """RMS |a - b| over the larger RMS of |a| and |b|."""
    den = max(float(np.sqrt(np.mean(np.sum(a * a, axis=1)))),
              float(np.sqrt(np.mean(np.sum(b * b, axis=1)))), 1e-300)
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1)))) / den


def attitude_kinematics(q0: np.ndarray, q1: np.ndarray, w0: np.ndarray, w1: np.ndarray,
                        dt) -> dict:
    """How well the logged body rates explain the attitude steps, and which layout mistake
    would explain them better.

    Args:
        q0, q1: (K, 4) attitudes [w, x, y, z] (as read) at the start and end of each step.
        w0, w1: (K, 3) logged body rates, rad/s, at both ends.
        dt: the step(s), s (scalar or (K,)).
    Returns:
        ``{"rms_rate": rad/s, "measurable": bool, "rel": relative RMS disagreement as read,
        "alternatives": {name: rel}}`` for the mistakes "quaternion order [x, y, z, w]",
        "world-frame rates", "rates in deg/s" (the smallest one names the likely mistake).
    """
    wbar = 0.5 * (w0 + w1)
    imp = implied_body_rates(q0, q1, dt)
    rms = max(float(np.sqrt(np.mean(np.sum(wbar ** 2, axis=1)))),
              float(np.sqrt(np.mean(np.sum(imp ** 2, axis=1)))))
    xyzw = [3, 0, 1, 2]  # columns read as [w, x, y, z] that hold [x, y, z, w]
    q0r, q1r = q0[:, xyzw], q1[:, xyzw]
    # world-frame rates: the increment q1 conj(q0) (rotvec/dt = world rates), to the body
    w_world = _rotvec(_qmul(q1, _conj(q0))) / np.reshape(dt, (-1, 1))
    alternatives = {
        "quaternion order [x, y, z, w] under a [w, x, y, z] header":
            _rel(implied_body_rates(q0r, q1r, dt), wbar),
        "world-frame rates (--rate-frame world)": _rel(w_world, wbar),
        "rates in deg/s": _rel(imp, wbar / DEG),
    }
    return {"rms_rate": rms, "measurable": rms >= KINEMATIC_MIN_RATE,
            "rel": _rel(imp, wbar), "alternatives": alternatives}


def implied_step(x: np.ndarray, x_next: np.ndarray) -> float | None:
    """The step (s) the positions imply: least squares of ``p_next - p = dt (v + v_next) / 2``
    (exact for a constant acceleration; the jerk term is dt^3/12 |j|); None when the data do
    not move (mean speed below 0.05 m/s)."""
    dp = x_next[:, 0:3] - x[:, 0:3]
    vbar = 0.5 * (x[:, 7:10] + x_next[:, 7:10])
    den = float(np.sum(vbar * vbar))
    if den <= (0.05 ** 2) * len(x):
        return None
    return float(np.sum(dp * vbar) / den)


def vertical_thrust_scale(x: np.ndarray, x_next: np.ndarray, pred: np.ndarray, dt: float,
                          gravity: float) -> tuple[float, float]:
    """(s, residual): the factor on the thrusts that makes the nominal model's vertical
    velocity change match the data's, least squares over the rows: ``dv_z + g dt = s (dv_z,nom
    + g dt)``; residual = RMS of the remaining vertical acceleration, m/s^2. s = 1 for thrusts
    in N on the right airframe; ~6 for commands in [0, 1] read as N on the Hummingbird."""
    meas = x_next[:, 9] - x[:, 9] + gravity * dt
    nom = pred[:, 9] - x[:, 9] + gravity * dt
    den = float(np.sum(nom * nom))
    if den <= 0:
        return float("inf"), float("inf")
    s = float(np.sum(meas * nom) / den)
    return s, float(np.sqrt(np.mean((meas - s * nom) ** 2))) / dt


def effective_distinct(x: np.ndarray, u: np.ndarray, quantum: float = 1e-6,
                       floor: float = 1e-7) -> int:
    """Number of distinct ``(x, u)`` rows after rounding each column to ``quantum`` times its
    standard deviation over the dataset, and at least to ``floor`` in its SI unit (m, m/s,
    rad/s, N; 1e-7 is far below any sensor's resolution), so 1e-9 jitter on copies of one row
    does not make them new transitions, while the smallest real step - dt |dx/dt|, >= 1e-4 of
    a column's spread and >= 1e-5 in SI units here - does."""
    xu = np.concatenate([x, u], axis=1)
    scale = np.maximum(xu.std(axis=0) * quantum, floor)
    q = np.round(xu / scale)
    q = np.ascontiguousarray(q)
    return len(np.unique(q.view(np.dtype((np.void, q.dtype.itemsize * q.shape[1])))))
