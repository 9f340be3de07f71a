"""Content checks of a transition dataset D before any trainer sees it.

A dataset file can be intact (its checksum matches) and still be garbage: two rows, one row
copied a thousand times, quaternions that are not unit, speeds of 1e6 m/s, thrusts of -10 N,
or ``x_next`` that does not follow from ``x`` over ``dt``. :func:`validate_dataset` judges
each flight of the dataset in one pass and raises a :class:`DataCheckError` (a ConfigError)
listing every rule every flight breaks, naming the value and the row (the file's line and
time at import). Every trainer goes through it (:func:`rampnet.registry.train`), and so does
``rampnet import``. The checks catch layout mistakes; sensor glitches, resets and small scale
errors pass, counted (docs/data-checks.md: every limit, what it catches, its calibration).

Rules (:class:`DataRules`, all bounds configurable; profiles in
:mod:`rampnet.learning.check_profiles`):

* ``min_transitions`` -- at least this many rows (default 100: a 20 % validation split then
  holds 20).
* range rules, refused on any row: ``unit_quaternions`` -- ``| |q| - 1 | <= quat_tol`` in
  ``x`` and ``x_next`` (q at 3:7); ``speed`` -- ``|v| <= max_speed`` m/s (world frame, 7:10);
  ``position`` -- ``|p|_inf <= max_position`` m; ``body_rates`` -- ``|w|_inf <= max_rate``
  rad/s (10:13); ``thrusts`` -- every ``u`` in ``[0, T_max]`` N (relative tolerance 1e-9).
* ``duplicates`` / ``near_duplicates`` -- at most ``max_duplicate_fraction`` of the rows
  repeat an earlier ``(x, u)`` exactly / after rounding; ``min_distinct`` -- at least
  ``min_distinct_fraction`` of the rows distinct beyond ``distinct_tolerance`` of each
  column's spread and ``distinct_floor`` in SI units (copies of a few rows with jitter).
* ``input_consistency`` -- the recorded ``u`` explains the body rates' and vertical
  velocity's steps better than ``u`` permuted across the rows (``max_input_ratio``) and than
  ``u`` shifted a row within each flight (``max_shift_ratio``): shuffled or misaligned columns.
* row rules, the rows past the limit dropped up to a share of the flight
  (``max_bad_fraction``; ``max_static_fraction`` for ``static_rows``): ``time_consistency``
  -- the one-step error of the nominal model (RK4 over ``dt``) as the unmodelled
  acceleration it needs, ``2 |p_next - p_nom| / dt^2`` and ``|v_next - v_nom| / dt`` at most
  ``max_residual_accel`` m/s^2, ``|w_next - w_nom| / dt`` at most ``max_residual_alpha``
  rad/s^2; ``attitude_kinematics`` -- an attitude step the rates do not explain by more than
  ``max_attitude_jump`` rad; ``static_rows`` -- ``x_next == x``.
* flight rules over the rows kept: ``attitude_kinematics`` (relative RMS of the attitude
  steps against the rates, ``max_kinematic_rel``, naming the mistake that explains it),
  ``time_consistency`` (the step the positions imply against ``dt``, ``max_step_error``:
  a velocity scale where the attitude agrees with ``dt``, the clock or ``x_next`` where it
  does not), ``thrust_units`` (the vertical motion's thrust scale).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from rampnet.errors import MESSAGE_MAX, ConfigError, RampnetError, shorten
from rampnet.quadrotor.params import Airframe

log = logging.getLogger(__name__)

#: deg/s -> rad/s: logged rates this many times the attitude steps are in degrees
DEG = 180.0 / np.pi


@dataclass(frozen=True)
class DataRules:
    """Limits of :func:`validate_dataset` and of the import's log cleaning (units: m, m/s,
    rad/s, rad, m/s^2, rad/s^2, s; fractions of a flight's rows). Each limit, what it catches
    and what it was calibrated on is in docs/data-checks.md; profiles and per-rule overrides:
    :mod:`rampnet.learning.check_profiles` (``--checks``, ``--check RULE=VALUE``).

    The physical bounds were measured on this project's disturbed data (``rampnet collect``
    with the ``paper`` and ``calibrated`` presets, D-wide up to 7.5 m/s, ``synthetic_dataset``
    and the stored fixture; figures in docs/reliability.md) and sit several times beyond the
    worst value seen there, so they refuse only what no drag, wind, noise or mismatch explains.
    Row rules (residuals, attitude jumps, static rows) drop the rows past their limit and
    refuse a flight only when more than a share of its rows is past it: sensor glitches and
    estimator resets are a few rows, layout mistakes (a wrong clock, dt, frame or unit) are
    most of them.
    """

    min_transitions: int = 100
    quat_tol: float = 1e-3
    max_position: float = 1e4
    max_speed: float = 30.0
    max_rate: float = 50.0
    max_duplicate_fraction: float = 0.05
    #: 3 g: D-wide at 7.5 m/s needs at most 6.1 m/s^2 (drag + wind + thrust noise), paper D
    #: 2.4; beyond 3 g nothing in the plant explains it (a wrong dt, misaligned x_next, a
    #: motion-capture glitch, an estimator reset)
    max_residual_accel: float = 30.0
    #: rad/s^2: paper D's thrust noise gives up to 40 (p99 29); 25x that is not a disturbance
    max_residual_alpha: float = 1000.0
    #: warn when the 99th percentile of the residual acceleration passes 1 g (D-wide: 4.6)
    warn_residual_accel_p99: float = 10.0
    #: rows with x_next == x (to 1e-12 relative): a flying quadrotor always moves over a step
    #: (gravity alone changes v by 0.49 m/s in 0.05 s unless thrust holds it, and then noise
    #: does); none in any dataset of this project. Dropped and warned; a flight with more
    #: than this share is refused (a frozen logger, not held samples)
    max_static_fraction: float = 0.1
    #: the velocities against the positions' derivative (p_next - p = dt (v + v_next) / 2):
    #: within 0.1 % on every dataset here (0.05001-0.05004 s at 0.05 s); a real estimator's
    #: velocities are 2-9 % off (measured on motion-capture flights): warned beyond 1 %,
    #: refused beyond 20 % (feet, km/h, a factor-2 clock or x_next a step ahead are >= 2x)
    max_step_error: float = 0.2
    warn_step_error: float = 0.01
    #: attitude steps against the logged rates, relative RMS disagreement over the rows
    #: kept: <= 0.17 here (paper D, whose thrust noise kicks the rates inside a step),
    #: 0.13-0.26 on real 100 Hz motion capture with quantised quaternions at 0.02 s, >= 0.9
    #: for a swapped quaternion order or rates in deg/s
    max_kinematic_rel: float = 0.5
    #: rad, one step's attitude change the rates do not explain (an estimator's attitude
    #: reset, a motion-capture flip): 0.1 rad = 5.7 deg; noise here <= 0.01 rad at 0.05 s
    max_attitude_jump: float = 0.1
    #: the share of a flight's rows past a row limit (residual acceleration, attitude jump)
    #: that refuses the flight; below it those rows are dropped and counted
    max_bad_fraction: float = 0.1
    #: the factor on the thrusts that the vertical motion needs (1 = thrusts in N on this
    #: airframe): 0.98-1.00 here, ~0.89 with the paper-mismatch preset's 10 % heavier frame;
    #: commands in [0, 1] read as N give ~6 on the Hummingbird
    thrust_scale_range: tuple[float, float] = (0.5, 2.0)
    warn_thrust_scale_range: tuple[float, float] = (0.8, 1.25)
    #: warn when a log's thrusts changed inside a step by more than this share of T_max (the
    #: dataset holds u constant over the step; 0 for a controller running at 1/T)
    warn_u_spread_fraction: float = 0.02
    #: input_consistency: the nominal model's one-step error of the body rates and vertical
    #: velocity with the recorded u over the same error with u permuted across the rows
    #: (after an affine map of the predictions); collected D 0.07, with a 0.03 s rotor lag
    #: 0.59, the fixture 0.18; u shuffled against x 1.00 (the recorded u explains x no better
    #: than any other row's), and also PX4's SITL takeoff and landing 0.997 (a near-vertical
    #: flight whose thrusts barely vary): hence a warning by default, a refusal only with
    #: refuse_foreign_inputs (the strict profile)
    max_input_ratio: float = 0.8
    #: the same error over the best of u shifted one row back or ahead within each flight:
    #: collected D 0.42, with a 0.03 s rotor lag 0.94 (the lag mixes the previous command
    #: into each step), the fixture 0.13; u one row ahead or behind 1.7-7.6
    max_shift_ratio: float = 1.25
    #: 1: input_consistency past its limits refuses the dataset (strict); 0: one warning
    refuse_foreign_inputs: float = 0.0
    #: min_distinct: rows equal within this share of each column's spread over the dataset,
    #: and within distinct_floor in SI units (m, m/s, rad/s, N; quaternion components), are
    #: one transition: 1 mm, 1 mm/s, 1 mrad/s, 1 mN is at or below a sensor's resolution, and
    #: a real step moves a row by dt |dx/dt| >> that in some column
    distinct_tolerance: float = 1e-3
    distinct_floor: float = 1e-3
    #: the share of distinct rows (within the tolerance) below which a dataset is refused:
    #: 1.000 on collected D, the fixtures and the degraded flight; copies with jitter <= 1e-4: <= 0.035
    min_distinct_fraction: float = 0.5
    #: import only, s: held (repeated) log samples are bridged by interpolation over at most
    #: this span from the last fresh sample to the next (the grid interpolates over one log
    #: step anyway; over 0.1 s the linear velocity's error is h^2/8 |jerk| <= 0.03 m/s at
    #: 20 m/s^3); the grid steps of a longer hole are dropped (the flight split there)
    max_held_gap: float = 0.1
    #: import only: a log with more than this share of held rows is refused (a frozen logger)
    max_held_fraction: float = 0.5
    #: import only, normalised command (0 = --command-range LO, 1 = HI): commands between this
    #: and 0 are idle (clipped to zero thrust, counted); below it the range is wrong
    min_command: float = -1.0


@dataclass(frozen=True)
class Failure:
    """One rule one flight breaks: ``flight`` its name ("" for the whole dataset)."""

    flight: str
    rule: str
    value: object
    allowed: str
    #: the whole message where it is not a rule's (a file that could not be read)
    message: str = ""

    def text(self, source: str) -> str:
        where = f"{source}: {self.flight}" if self.flight else source
        if self.message:
            return f"{where}: {self.message}"
        return str(ConfigError(f"{where}: rule '{self.rule}'", self.value, self.allowed))


#: most characters of one failure's line in a :class:`DataCheckError`
FAILURE_LINE_MAX = 600


class DataCheckError(ConfigError):
    """Every rule every flight breaks, found in one pass: one failure reads as the
    ConfigError of its rule (one line); several as a header and one line each (as many as
    fit in :data:`rampnet.errors.MESSAGE_MAX`, then how many more)."""

    def __init__(self, source: str, failures: list[Failure]) -> None:
        self.failures = list(failures)
        self.field, self.value, self.allowed = source, len(failures), "no failing rule"
        full = [f.text(source) for f in self.failures]
        if len(full) == 1:
            text = full[0]
        else:
            flights = len({f.flight for f in self.failures})
            text = (f"{source}: {len(full)} checks failed in {flights} "
                    f"{'flight' if flights == 1 else 'flights'}:")
            # each line shortened to share the message's room (>= 160 characters: the
            # flight, the rule and its value), every one in full on the info log (-v)
            room = max(160, min(FAILURE_LINE_MAX, (MESSAGE_MAX - len(text) - 80) // len(full)))
            lines = [shorten(line, room) for line in full]
            for line in full:
                log.info("%s", line)
            for i, line in enumerate(lines):
                more = f"\n  ... and {len(lines) - i} more (rampnet -v lists every one)"
                if len(text) + len(line) + 5 + len(more) > MESSAGE_MAX:
                    text += more
                    break
                text += "\n  - " + line
        RampnetError.__init__(self, text)


def _fail(source: str, rule: str, value, allowed: str) -> ConfigError:
    return ConfigError(f"{source}: rule '{rule}'", value, allowed)


def flight_names(data) -> list[str]:
    """A short name per flight of ``data``: its log file's name (``csv``, ``ulog`` or
    ``file`` in the flight's metadata; the whole path where two names clash), else
    ``flight i`` ("" for a dataset of one unnamed flight)."""
    flights = getattr(data, "flights", None) or [getattr(data, "meta", {})]
    paths = [next((str(f[k]) for k in ("csv", "ulog", "file") if isinstance(f, dict)
                   and f.get(k)), None) for f in flights]
    base = [None if p is None else p.replace("\\", "/").rsplit("/", 1)[-1] for p in paths]
    names = []
    for i, (p, b) in enumerate(zip(paths, base)):
        if b is None:
            names.append("" if len(flights) == 1 else f"flight {i}")
        else:
            names.append(b if base.count(b) == 1 else p)
    return names


def _worst(values: np.ndarray) -> tuple[float, int]:
    i = int(np.argmax(values))
    return float(values[i]), i


class _Warnings:
    """Warnings gathered over the flights and said once per dataset, with counts."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.items: dict[str, list[tuple[str, object]]] = {}

    def add(self, kind: str, flight: str, value) -> None:
        self.items.setdefault(kind, []).append((flight, value))

    @staticmethod
    def _flights(entries, fmt) -> str:
        named = [(f, v) for f, v in entries if f]
        if not named:
            return ""
        shown = ", ".join(f"{f} {fmt(v)}" for f, v in named[:6])
        word = "flight" if len(named) == 1 else "flights"
        return f" ({len(named)} {word}: {shown}{', ...' if len(named) > 6 else ''})"

    def say(self, rules: DataRules, n_rows: int) -> None:
        s = self.source
        for kind, entries in self.items.items():
            if kind == "static":
                total = sum(v for _, v in entries)
                log.warning("%s: %d of %d rows have x_next == x (dropped%s): repeated log "
                            "samples?", s, total, n_rows,
                            self._flights(entries, lambda v: f"{v} rows"))
            elif kind == "dropped":
                total = sum(v for _, v in entries)
                log.warning("%s: %d of %d rows dropped by the row limits%s: glitches or "
                            "estimator resets (counts per rule in each flight's metadata, "
                            "check_counts)", s, total, n_rows,
                            self._flights(entries, lambda v: f"{v} rows"))
            elif kind == "velocity_scale":
                worst = max(entries, key=lambda e: abs(e[1] - 1.0))[1]
                log.warning("%s: the velocities are %.4g x the positions' derivative%s (a "
                            "steady scale: the estimator's, the attitude steps agree with "
                            "dt; rampnet import --velocity positions derives the velocities "
                            "from the positions)", s, worst,
                            self._flights(entries, lambda v: f"{v:.3g}"))
            elif kind == "step":
                worst = max(entries, key=lambda e: abs(e[1] - 1.0))[1]
                log.warning("%s: the positions imply a step %.1f %% off dt%s", s,
                            100 * abs(worst - 1.0), self._flights(
                                entries, lambda v: f"{100 * (v - 1):+.1f} %"))
            elif kind == "thrust_scale":
                worst = max(entries, key=lambda e: abs(np.log(e[1])))[1]
                wlo, whi = rules.warn_thrust_scale_range
                log.warning("%s: the vertical motion needs %.3g x the recorded thrusts "
                            "(expected %g-%g%s): airframe mass or thrust map?", s, worst,
                            wlo, whi, self._flights(entries, lambda v: f"{v:.3g} x"))
            elif kind == "kinematics_within_step":
                worst = max(entries, key=lambda e: e[1][0])[1]
                log.warning("%s: on the dt grid the attitude steps disagree with the body "
                            "rates by %.3g (relative RMS), at the log's own rate by only "
                            "%.3g%s: the rates vary within dt (judged at the log's rate; a "
                            "log at a multiple of the controller's rate with dt = the "
                            "controller's step carries less of it)", s, worst[0], worst[1],
                            self._flights(entries, lambda v: f"{v[0]:.3g} / {v[1]:.3g}"))
            elif kind == "residual_p99":
                worst = max(v for _, v in entries)
                log.warning("%s: 1 %% of the rows need an unmodelled acceleration beyond "
                            "%.3g m/s^2 (more than any drag or wind of this project's "
                            "plants%s)", s, worst,
                            self._flights(entries, lambda v: f"{v:.3g}"))
            elif kind == "foreign_inputs":
                perm, shift = entries[0][1]
                log.warning("%s: the recorded u explains the body rates and vertical velocity "
                            "no better than other rows' u (%.3g x the error with u permuted, "
                            "%.3g x with u shifted a row): a u column shuffled or misaligned "
                            "against x, or a flight whose thrusts barely vary; --checks strict "
                            "refuses it (docs/data-checks.md)", s, perm, shift)
            elif kind == "u_spread":
                worst = max(v for _, v in entries)
                log.warning("%s: the thrusts change inside a step by up to %.3g N%s: the "
                            "dataset holds u constant over dt, so its transitions carry that "
                            "error (log at a multiple of the controller's rate, with dt = the "
                            "controller's step)", s, worst,
                            self._flights(entries, lambda v: f"{v:.3g} N"))


def validate_dataset(data, airframe: Airframe | None = None, rules: DataRules = DataRules(),
                     source: str = "dataset", *, locate=None) -> dict:
    """Check the content of ``data`` (a :class:`TransitionDataset`) flight by flight in one
    pass; raise :class:`DataCheckError` listing every rule every flight breaks (cheap range
    rules first, then the duplicates, then the physics against the nominal model).

    Rows past a row limit (``max_residual_*``, ``max_attitude_jump``, static rows) are not
    refused while their share of the flight stays within ``max_bad_fraction`` (static:
    ``max_static_fraction``): the returned ``keep`` marks the rows that pass, ``dropped`` the
    count per rule. ``locate(flight_id, k) -> str`` names the k-th row of a flight in its log
    (``rampnet import``: file line and time); by default its row in ``data``.

    Returns the measured values (the worst per range rule, the residuals' worst and p99, the
    implied step, the kinematic disagreement, the thrust scale over the kept rows) with
    ``keep`` (M,) bool, ``dropped`` {rule: rows} and ``flights`` (one dict per flight).
    """
    # the nominal model imports casadi: paid only by the code that steps it
    from rampnet.models.nominal import NominalModel

    airframe = airframe or data.airframe
    m = len(data)
    fails: list[Failure] = []
    if m < rules.min_transitions or m < 2:
        raise DataCheckError(source, [Failure("", "min_transitions", m,
                                              f"at least {max(rules.min_transitions, 2)} "
                                              "transitions")])
    x, u, xn, dt = data.x, data.u, data.x_next, data.dt
    names = flight_names(data)
    fid = np.asarray(getattr(data, "flight", np.zeros(m, int)))
    ids = [int(i) for i in np.unique(fid)]
    rows_of = {i: np.flatnonzero(fid == i) for i in ids}
    local = np.empty(m, dtype=np.int64)
    for i in ids:
        local[rows_of[i]] = np.arange(len(rows_of[i]))

    def at(row: int) -> str:
        row = int(row)
        if locate is not None:
            return locate(int(fid[row]), int(local[row]))
        return f"row {row}"

    def name(i: int) -> str:
        return names[i] if i < len(names) else f"flight {i}"

    def per_flight(rule: str, bad_row, value_of, allowed_of) -> None:
        """A range rule: a failure per flight with a bad row (its worst row named)."""
        for i in ids:
            r = rows_of[i]
            hit = r[bad_row[r]]
            if len(hit):
                fails.append(Failure(name(i), rule, value_of(hit), allowed_of(hit)))

    seen: dict = {}
    # ---- cheap: unit quaternions, ranges, thrusts (a value no vehicle reaches: any row)
    for which, arr in (("x", x), ("x_next", xn)):
        err = np.abs(np.linalg.norm(arr[:, 3:7], axis=1) - 1.0)
        seen[f"quat_{which}"] = float(err.max())
        per_flight("unit_quaternions", err > rules.quat_tol,
                   lambda h, e=err: float(e[h].max()),
                   lambda h, e=err, a=arr, w=which: (
                       f"| |q| - 1 | <= {rules.quat_tol:g} in every row of {w} ({len(h)} rows "
                       f"past it; {at(h[np.argmax(e[h])])} has |q| = "
                       f"{np.linalg.norm(a[h[np.argmax(e[h])], 3:7]):.6g})"))
    for which, arr in (("x", x), ("x_next", xn)):
        for rule, sl, bound, unit, norm in (
                ("position", slice(0, 3), rules.max_position, "m", False),
                ("speed", slice(7, 10), rules.max_speed, "m/s", True),
                ("body_rates", slice(10, 13), rules.max_rate, "rad/s", False)):
            mag = (np.linalg.norm(arr[:, sl], axis=1) if norm
                   else np.abs(arr[:, sl]).max(axis=1))
            seen[f"{rule}_{which}"] = float(mag.max())
            per_flight(rule, ~(mag <= bound), lambda h, g=mag: float(g[h].max()),
                       lambda h, g=mag, b=bound, un=unit, w=which: (
                           f"<= {b:g} {un} in every row of {w} ({len(h)} rows past it, worst "
                           f"{at(h[np.argmax(g[h])])})"))
    t_maxs = airframe.max_thrusts
    t_max = float(t_maxs.max())
    tol = 1e-9 * t_max
    below = -u.min(axis=1)
    above = (u - t_maxs).max(axis=1)
    badness = np.maximum(below, above)
    per_flight("thrusts", badness > tol,
               lambda h: float(u[h[np.argmax(badness[h])]].min() if below[
                   h[np.argmax(badness[h])]] > tol else u[h[np.argmax(badness[h])]].max()),
               lambda h: (f"every rotor thrust in [0, {t_max:.4g}] N (T_max of "
                          f"{airframe.name}; {len(h)} rows outside, worst "
                          f"{at(h[np.argmax(badness[h])])})"))
    # ---- duplicates (the whole dataset)
    xu = np.ascontiguousarray(np.concatenate([x, u], axis=1))
    n_unique = len(np.unique(xu.view(np.dtype((np.void, xu.dtype.itemsize * xu.shape[1])))))
    dup = (m - n_unique) / m
    seen["duplicate_fraction"] = dup
    if dup > rules.max_duplicate_fraction:
        fails.append(Failure("", "duplicates", round(dup, 4),
                             f"at most {rules.max_duplicate_fraction:g} of the rows repeating "
                             f"an earlier (x, u) ({m - n_unique} of {m} do)"))
    n_eff = effective_distinct(x, u)
    seen["effective_distinct"] = n_eff
    if (m - n_eff) / m > rules.max_duplicate_fraction and dup <= rules.max_duplicate_fraction:
        fails.append(Failure("", "near_duplicates", n_eff,
                             f"at least {1 - rules.max_duplicate_fraction:g} of the {m} rows "
                             f"distinct beyond 1e-6 of each column's spread (only {n_eff} "
                             "distinct (x, u): copies with jitter?)"))
    n_tol = effective_distinct(x, u, rules.distinct_tolerance, rules.distinct_floor)
    seen["distinct_fraction"] = n_tol / m
    if n_tol / m < rules.min_distinct_fraction and not any(
            f.rule in ("duplicates", "near_duplicates") for f in fails):
        fails.append(Failure("", "min_distinct", round(n_tol / m, 4),
                             f"at least {rules.min_distinct_fraction:g} of the {m} rows "
                             f"distinct beyond {rules.distinct_tolerance:g} of each column's "
                             f"spread and {rules.distinct_floor:g} in SI units (only {n_tol} "
                             "distinct (x, u): copies of a few transitions with jitter?)"))
    # ---- physics, per flight, against the nominal model's one step
    warn = _Warnings(source)
    static = np.all(np.abs(xn - x) <= 1e-12 * (1.0 + np.abs(x)), axis=1)
    seen["static_fraction"] = float(static.mean())
    pred = NominalModel(airframe, dt).step(x, u)
    a_p = 2.0 * np.linalg.norm(xn[:, 0:3] - pred[:, 0:3], axis=1) / dt**2
    a_v = np.linalg.norm(xn[:, 7:10] - pred[:, 7:10], axis=1) / dt
    alpha = np.linalg.norm(xn[:, 10:13] - pred[:, 10:13], axis=1) / dt
    resid_bad = ~((a_p <= rules.max_residual_accel) & (a_v <= rules.max_residual_accel)
                  & (alpha <= rules.max_residual_alpha))
    q0, q1 = _unit(x[:, 3:7]), _unit(xn[:, 3:7])
    wbar = 0.5 * (x[:, 10:13] + xn[:, 10:13])
    jump = np.linalg.norm(implied_body_rates(q0, q1, dt) - wbar, axis=1) * dt
    jump_bad = ~(jump <= rules.max_attitude_jump)
    keep = ~(static | resid_bad | jump_bad)
    flights = []
    for i in ids:
        r = rows_of[i]
        meta = data.flights[i] if i < len(getattr(data, "flights", ())) else {}
        log_rel = meta.get(LOG_RATE_KINEMATICS) if isinstance(meta, dict) else None
        if isinstance(log_rel, bool) or not isinstance(log_rel, (int, float)) \
                or not math.isfinite(log_rel):
            log_rel = None  # absent, or not a number (an edited file): the grid alone judges
        report = _check_flight(i, name(i), r, x, u, xn, pred, dt, airframe, rules, static,
                               resid_bad, jump_bad, (a_p, a_v, alpha), jump, at, fails, warn,
                               log_rel)
        flights.append(report)
    seen["keep"] = keep
    seen["dropped"] = {rule: int(sum(f["dropped"].get(rule, 0) for f in flights))
                       for rule in ("static_rows", "time_consistency", "attitude_kinematics")}
    seen["flights"] = flights
    k = keep if keep.sum() >= 2 else np.ones(m, bool)
    seen["implied_step_s"] = implied_step(x[k], xn[k])
    kin = attitude_kinematics(q0[k], q1[k], x[k, 10:13], xn[k, 10:13], dt)
    seen["kinematic_rel"] = kin["rel"] if kin["measurable"] else None
    seen["thrust_scale"], seen["vertical_residual"] = vertical_thrust_scale(
        x[k], xn[k], pred[k], dt, airframe.gravity)
    seen["residual_accel_p50"], seen["residual_accel_p99"] = (
        float(v) for v in np.percentile(a_v[k], [50, 99]))
    for what, vals in (("position", a_p), ("velocity", a_v), ("body_rates", alpha)):
        seen[f"residual_{what}"] = float(vals.max())
    cons = input_consistency(x, u, xn, NominalModel(airframe, dt), fid, keep)
    seen["input_consistency"] = cons
    # judged only where the states passed their own checks: a layout mistake in x (rates in
    # the world frame, degrees) also makes u look foreign, and is named by its own rule
    if cons["measurable"] and not fails:
        bad_perm = not cons["ratio_permuted"] <= rules.max_input_ratio
        bad_shift = not cons["ratio_shifted"] <= rules.max_shift_ratio
        if (bad_perm or bad_shift) and not rules.refuse_foreign_inputs:
            warn.add("foreign_inputs", "", (cons["ratio_permuted"], cons["ratio_shifted"]))
        elif bad_perm or bad_shift:
            fails.append(Failure(
                "", "input_consistency",
                round(cons["ratio_permuted"] if bad_perm else cons["ratio_shifted"], 3),
                f"the recorded u to explain x_next better than other rows' u: the nominal "
                f"model's one-step error of the body rates and vertical velocity with the "
                f"recorded u at most {rules.max_input_ratio:g} x the error with u permuted "
                f"across the rows ({cons['ratio_permuted']:.3g} x) and at most "
                f"{rules.max_shift_ratio:g} x the error with u shifted one row "
                f"{cons['best_shift']} within each flight ({cons['ratio_shifted']:.3g} x): "
                "the inputs do not match the states (u "
                + ("misaligned by a row against x" if not bad_perm else
                   "shuffled or from another log") + "?)"))
    if 0 < keep.sum() < rules.min_transitions:
        fails.append(Failure("", "min_transitions", int(keep.sum()),
                             f"at least {rules.min_transitions} transitions after dropping "
                             f"the {m - int(keep.sum())} rows past a row limit"))
    _warn_u_spread(data, names, rules, t_max, warn)
    if fails:
        raise DataCheckError(source, fails)
    warn.say(rules, m)
    return seen


def _check_flight(i, fname, r, x, u, xn, pred, dt, airframe, rules, static, resid_bad,
                  jump_bad, residuals, jump, at, fails, warn, log_rate_rel=None) -> dict:
    """The physical rules on the rows ``r`` of flight ``i`` (see :func:`validate_dataset`);
    appends its failures and warnings; returns its measures. ``log_rate_rel``: the
    flight's attitude kinematics measured at the rate it was logged at (its metadata's
    :data:`LOG_RATE_KINEMATICS`, recorded by the import), judged beside the grid's."""
    n = len(r)
    a_p, a_v, alpha = (v[r] for v in residuals)
    st, rb, jb = static[r], resid_bad[r] & ~static[r], jump_bad[r] & ~static[r]
    report = {"flight": fname, "rows": n, "dropped": {}}
    if st.any():
        report["dropped"]["static_rows"] = int(st.sum())
        if st.mean() > rules.max_static_fraction:
            fails.append(Failure(fname, "static_rows", f"{int(st.sum())} of {n} rows",
                                 f"at most {rules.max_static_fraction:g} of the rows with "
                                 f"x_next == x (the first at {at(r[np.argmax(st)])} does not "
                                 f"move over dt = {dt:g} s; a flying quadrotor always moves: "
                                 "held or repeated log samples?)"))
        else:
            warn.add("static", fname, int(st.sum()))
    lim, lim_w = rules.max_residual_accel, rules.max_residual_alpha
    if rb.any():
        report["dropped"]["time_consistency"] = int(rb.sum())
        if rb.mean() > rules.max_bad_fraction:
            worst = np.maximum.reduce([a_p / lim, a_v / lim, alpha / lim_w])
            j = int(np.argmax(np.where(rb, worst, -np.inf)))
            what = max((("position", a_p[j] / lim, a_p[j], "m/s^2"),
                        ("velocity", a_v[j] / lim, a_v[j], "m/s^2"),
                        ("body rates", alpha[j] / lim_w, alpha[j], "rad/s^2")),
                       key=lambda e: e[1])
            fails.append(Failure(
                fname, "time_consistency", f"{int(rb.sum())} of {n} rows ({rb.mean():.1%})",
                f"x_next to follow from x over dt = {dt:g} s in all but "
                f"{rules.max_bad_fraction:.0%} of the rows: an unmodelled acceleration <= "
                f"{lim:g} m/s^2 on the position and velocity steps, <= {lim_w:g} rad/s^2 on "
                f"the rates (the worst at {at(r[j])}: the {what[0]} step needs {what[2]:.4g} "
                f"{what[3]}); is dt the step the data was recorded at, and x_next aligned "
                "with x?"))
    kept = ~(st | rb | jb)
    # measured on the rows kept; where a rule refuses the flight for its share of bad rows,
    # on the rows its own limit would drop too (a few rows that happen to pass a wrong dt
    # are no sample of it)
    base = r if rb.mean() > rules.max_bad_fraction or (~(st | rb)).sum() < 2 \
        else r[~(st | rb)]
    sel = base if jb.mean() > rules.max_bad_fraction or kept.sum() < 2 else r[kept]
    q = lambda rows, a: _unit(a[rows, 3:7])  # noqa: E731
    kin = attitude_kinematics(q(sel, x), q(sel, xn), x[sel, 10:13], xn[sel, 10:13], dt)
    report["kinematic_rel"] = kin["rel"] if kin["measurable"] else None
    if jb.any():
        report["dropped"]["attitude_kinematics"] = int(jb.sum())
    # a layout mistake (quaternion order, rate frame, deg/s) fails at every rate; rates that
    # vary within dt fail only on the coarse grid, so the finer of the two is judged
    grid_bad = kin["measurable"] and not kin["rel"] <= rules.max_kinematic_rel
    if grid_bad and log_rate_rel is not None and log_rate_rel <= rules.max_kinematic_rel:
        grid_bad = False
        report[LOG_RATE_KINEMATICS] = float(log_rate_rel)
        warn.add("kinematics_within_step", fname, (kin["rel"], float(log_rate_rel)))
    kin_fails = grid_bad or jb.mean() > rules.max_bad_fraction
    if kin_fails:
        every = attitude_kinematics(q(base, x), q(base, xn), x[base, 10:13], xn[base, 10:13],
                                    dt)
        j = int(np.argmax(np.where(~st, jump[r], -np.inf)))
        fails.append(Failure(
            fname, "attitude_kinematics", round(kin["rel"], 3),
            f"attitude steps q -> q_next explained by the body rates over dt (relative RMS "
            f"disagreement <= {rules.max_kinematic_rel:g} over the rows kept; at most "
            f"{rules.max_bad_fraction:.0%} of the rows turning more than "
            f"{rules.max_attitude_jump:g} rad beyond the rates: {int(jb.sum())} of {n} do, "
            f"the worst at {at(r[j])} by {jump[r][j]:.3g} rad): "
            f"{kinematic_hint(every, rules.max_kinematic_rel)}"))
    # the velocities against the positions, the rates against the attitude: which is off
    step = implied_step(x[sel], xn[sel])
    report["implied_step_s"] = step
    if step is not None:
        ratio = step / dt
        rate_ratio = _rate_ratio(q(sel, x), q(sel, xn), x[sel, 10:13], xn[sel, 10:13], dt)
        report["velocity_scale"] = 1.0 / ratio
        report["rate_scale"] = rate_ratio
        # the clock (or x_next) is to blame only when the attitude steps say the same step
        clock = (rate_ratio is not None and rate_ratio > 0 and ratio > 0
                 and abs(np.log(rate_ratio / ratio)) < 0.5 * abs(np.log(ratio)))
        err = abs(ratio - 1.0)
        # the attitude agrees with dt: the rates' factor within half the step's limit of 1
        rates_agree = rate_ratio is not None and abs(rate_ratio - 1.0) <= max(
            0.5 * rules.max_step_error, 0.5 * err)
        if not err <= rules.max_step_error:
            fails.append(Failure(fname, "time_consistency", f"dt = {dt:g} s",
                                 _step_message(step, dt, rate_ratio, clock, rates_agree,
                                               rules)))
        elif err > rules.warn_step_error:
            if rates_agree and not clock:
                warn.add("velocity_scale", fname, 1.0 / ratio)
            else:
                warn.add("step", fname, ratio)
    scale, _ = vertical_thrust_scale(x[sel], xn[sel], pred[sel], dt, airframe.gravity)
    report["thrust_scale"] = scale
    lo, hi = rules.thrust_scale_range
    t_max = float(airframe.max_thrusts.max())
    if not lo <= scale <= hi:
        units = (" (thrusts up to {:.3g} N look like commands in [0, 1], not N)".format(
            float(u[r].max())) if float(u[r].max()) <= 1.0 + 1e-9 and t_max > 2.0 else "")
        fails.append(Failure(fname, "thrust_units", round(scale, 3),
                             f"thrusts in N that explain the vertical motion: the data need "
                             f"{scale:.3g} x the recorded thrusts (allowed {lo:g}-{hi:g}; a "
                             f"wrong airframe mass or a thrust map off by that factor){units}"
                             + ("; measured with the attitude as read, which fails "
                                "attitude_kinematics" if kin_fails else "")))
    else:
        wlo, whi = rules.warn_thrust_scale_range
        if not wlo <= scale <= whi:
            warn.add("thrust_scale", fname, scale)
    p99 = float(np.percentile(a_v[kept], 99)) if kept.any() else float("nan")
    report["residual_accel_p99"] = p99
    if p99 > rules.warn_residual_accel_p99:
        warn.add("residual_p99", fname, p99)
    dropped = int((~kept).sum() - st.sum())
    if dropped:
        warn.add("dropped", fname, dropped)
    return report


def _unit(q: np.ndarray) -> np.ndarray:
    """Quaternions (K, 4) normalised; a zero one (refused by its own rule) as identity."""
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    return np.where(norm > 1e-6, q / np.where(norm > 1e-6, norm, 1.0), [1.0, 0.0, 0.0, 0.0])


def _rate_ratio(q0, q1, w0, w1, dt) -> float | None:
    """Least-squares factor of the rates the attitude steps imply over the logged ones (1 on
    a right clock; the clock's error factor when dt is wrong); None when the attitude barely
    turns (RMS rate < :data:`KINEMATIC_MIN_RATE`)."""
    wbar = 0.5 * (w0 + w1)
    den = float(np.sum(wbar * wbar))
    if den <= KINEMATIC_MIN_RATE ** 2 * len(wbar):
        return None
    return float(np.sum(implied_body_rates(q0, q1, dt) * wbar) / den)


def _step_message(step: float, dt: float, rate_ratio, clock: bool, rates_agree: bool,
                  rules: DataRules) -> str:
    """What a failed step rule says: the clock only when the attitude agrees with it."""
    head = (f"the step the data imply (positions against velocities: p_next - p = dt (v + "
            f"v_next) / 2 gives {step:.4g} s) within {rules.max_step_error:.0%} of dt")
    if clock:
        return (f"{head}; the attitude steps against the rates imply {rate_ratio * dt:.4g} s "
                f"too: dt is not the step the data was recorded at (was it recorded at "
                f"{step:.4g} s?) or x_next is not the next state ({step / dt:.3g} steps "
                "ahead of x)")
    if rates_agree:
        return (f"{head}; the attitude steps agree with dt (rates x{rate_ratio:.3g}), so the "
                f"clock is right and the velocities are {dt / step:.4g} x the positions' "
                "derivative: a velocity unit or scale error (rampnet import --velocity "
                "positions derives them from the positions)")
    return (f"{head}: the velocities are {dt / step:.4g} x the positions' derivative, or the "
            f"data was recorded at {step:.4g} s (the rates cannot tell which: the attitude "
            "barely turns, or fails attitude_kinematics)")


def kinematic_hint(kin: dict, tol: float) -> str:
    """The layout mistake that explains a failed :func:`attitude_kinematics`, in words."""
    name, rel = min(kin["alternatives"].items(), key=lambda kv: kv[1])
    if rel <= tol:
        return f"{kin['rel']:.3g} as read, {rel:.3g} if {name}: likely {name}"
    return (f"{kin['rel']:.3g} as read (no quaternion order, rate frame or unit explains it: "
            f"best {name} at {rel:.3g}); is x_next aligned with x?")


def _warn_u_spread(data, names: list[str], rules: DataRules, t_max: float,
                   warn: "_Warnings") -> None:
    """Flights whose thrusts changed inside a step by more than ``warn_u_spread_fraction``
    of T_max (their metadata's ``u_spread_within_step_N``, from the log import)."""
    flights = getattr(data, "flights", None) or [data.meta]
    for i, meta in enumerate(flights):
        spread = meta.get("u_spread_within_step_N") if isinstance(meta, dict) else None
        if isinstance(spread, (int, float)) and spread > rules.warn_u_spread_fraction * t_max:
            warn.add("u_spread", names[i] if i < len(names) else f"flight {i}", float(spread))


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

    # ~10 ms of every command's start-up (the parser reads this module)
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


__all__ = ["DataRules", "DataCheckError", "Failure", "flight_names", "validate_dataset",
           "versus_nominal", "GROSS_RATIO", "WORSE_TOL",
           "attitude_kinematics", "implied_body_rates", "implied_step",
           "vertical_thrust_scale", "effective_distinct", "kinematic_hint",
           "input_consistency"]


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


#: a flight's metadata key: the relative RMS disagreement of its attitude steps with its
#: body rates between consecutive rows of the log it was imported from (at the log's own
#: rate; None where not measurable), which :func:`validate_dataset` judges beside the grid's
LOG_RATE_KINEMATICS = "kinematic_rel_log_rate"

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


#: state columns judged by :func:`input_consistency`: vertical velocity and body rates,
#: the ones the thrusts drive within one step
INPUT_COLUMNS = [9, 10, 11, 12]


def _affine_residual(step: np.ndarray, predicted: np.ndarray) -> float:
    """RMS over the columns of what a per-column least-squares ``a * predicted + b`` leaves of
    ``step`` (both (n, k)): a vehicle far from the nominal model (its thrust scale, mass, mean
    drag) scales and shifts the predicted steps, which this takes out, so the rule judges
    whether the inputs match the states, not whether the nominal model does."""
    res = []
    for j in range(step.shape[1]):
        design = np.stack([predicted[:, j], np.ones(len(step))], axis=1)
        coef, *_ = np.linalg.lstsq(design, step[:, j], rcond=None)
        res.append(np.mean((step[:, j] - design @ coef) ** 2))
    return float(np.sqrt(np.mean(res)))


def input_consistency(x: np.ndarray, u: np.ndarray, x_next: np.ndarray, model,
                      flight: np.ndarray, keep: np.ndarray) -> dict:
    """How much better the recorded thrusts explain the states than other rows' thrusts.

    The nominal model's (``model.step``) one-step error of v_z and the body rates (columns
    :data:`INPUT_COLUMNS`, each over the RMS of its own step ``x_next - x``, after the best
    per-column affine map of the predicted steps: :func:`_affine_residual`) with the recorded
    u, against the same with u permuted across the rows (seeded) and with u one row
    back / ahead within each flight, over the kept rows (M,) bool that have both neighbours in
    their flight. Returns ``{"rows", "error", "permuted", "previous", "next",
    "ratio_permuted", "ratio_shifted", "best_shift", "measurable"}``; not measurable with
    fewer than 10 rows or when no other u changes the prediction by half the recorded u's
    error (a hover whose thrusts barely vary: u carries no information to check)."""
    m = len(x)
    idx = np.arange(1, m - 1)
    ok = ((flight[idx] == flight[idx - 1]) & (flight[idx] == flight[idx + 1])
          & keep[idx] & keep[idx - 1] & keep[idx + 1])
    rows = idx[ok]
    out = {"rows": int(len(rows)), "measurable": False, "ratio_permuted": float("nan"),
           "ratio_shifted": float("nan"), "best_shift": ""}
    if len(rows) < 10:
        return out
    c = INPUT_COLUMNS
    xr, xnr = x[rows], x_next[rows]
    scale = np.sqrt(np.mean((xnr[:, c] - xr[:, c]) ** 2, axis=0))
    scale = np.where(scale > 0, scale, 1.0)
    pred = {"error": model.step(xr, u[rows]),
            "permuted": model.step(xr, u[np.random.default_rng(0).permutation(rows)]),
            "previous": model.step(xr, u[rows - 1]), "next": model.step(xr, u[rows + 1])}
    step = (xnr[:, c] - xr[:, c]) / scale
    for k, p in pred.items():
        out[k] = _affine_residual(step, (p[:, c] - xr[:, c]) / scale)
    effect = float(np.sqrt(np.mean(((pred["permuted"][:, c] - pred["error"][:, c])
                                    / scale) ** 2)))
    shift = min(("previous", "next"), key=lambda k: out[k])
    out["best_shift"] = "back" if shift == "previous" else "ahead"
    out["ratio_permuted"] = out["error"] / max(out["permuted"], 1e-300)
    out["ratio_shifted"] = out["error"] / max(out[shift], 1e-300)
    out["measurable"] = bool(effect >= 0.5 * out["error"] and effect > 0)
    return out


def effective_distinct(x: np.ndarray, u: np.ndarray, quantum: float = 1e-6,
                       floor: float = 1e-7) -> int:
    """Number of distinct ``(x, u)`` rows after rounding each column to ``quantum`` times its
    standard deviation over the dataset, and at least to ``floor`` in its SI unit (m, m/s,
    rad/s, N; 1e-7 is far below any sensor's resolution), so 1e-9 jitter on copies of one row
    does not make them new transitions, while the smallest real step - dt |dx/dt|, >= 1e-4 of
    a column's spread and >= 1e-5 in SI units here - does."""
    xu = np.concatenate([x, u], axis=1)
    scale = np.maximum(xu.std(axis=0) * quantum, floor)
    # + 0.0: -0.0 (a tiny negative value rounded) and 0.0 are one value, not two byte strings
    q = np.ascontiguousarray(np.round(xu / scale) + 0.0)
    return len(np.unique(q.view(np.dtype((np.void, q.dtype.itemsize * q.shape[1])))))
