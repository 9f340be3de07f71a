"""Real flight logs -> transition datasets (``rampnet import``).

A CSV flight log (one flight) is read with a header naming its columns (any order; lines
starting with ``#`` are comments, and a comment ``# key = value`` is flight metadata, e.g.
``# condition = 100wind``, kept per flight through :meth:`TransitionDataset.concatenate` and
used by :meth:`TransitionDataset.split_by`):

* ``t`` time, s; ``px,py,pz`` position, m, world, z up; ``vx,vy,vz`` velocity, m/s, world;
  ``wx,wy,wz`` angular rates, rad/s, body frame (``rate_frame="world"``: world frame);
* the attitude, body to world, unit: ``qw,qx,qy,qz`` (named columns, any order, so a logger's
  ``qx,qy,qz,qw`` reads right) or ``q0,q1,q2,q3`` in the order ``quat_order`` says
  (``"wxyz"``, default, or ``"xyzw"``: scipy / RotorPy / ROS);
* the inputs: rotor thrusts ``T0..T3`` in N, or motor commands ``m0..m3`` (in
  ``command_range``, default [0, 1]; e.g. (1000, 2000) for PWM in microseconds), mapped to
  thrust by the fitted map of :func:`fit_thrust_map`.

Every refusal is a ConfigError naming the rule and the row (exit 2 on the CLI).
"""
from __future__ import annotations

import logging
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from rampnet.errors import ConfigError
from rampnet.fileio import read_text
from rampnet.learning.thrust_map import (MAX_MAP_SCALE, apply_map, fit_thrust_map,  # noqa: F401
                                         fit_vehicle_map, flight_scale, limits_note,
                                         thrust_impulse, warn_departures)
from rampnet.learning.dataset import (MAX_CSV_BYTES, TransitionDataset, check_columns,
                                      check_comments, csv_rows)
from rampnet.learning.validate import (LOG_RATE_KINEMATICS, DataCheckError, DataRules,
                                       Failure, attitude_kinematics, implied_body_rates,
                                       kinematic_hint, validate_dataset)
from rampnet.quadrotor.params import Airframe
from rampnet.quadrotor.quaternion import quat_rotate_inverse
from rampnet.learning.log_clean import bridge_held, steps_over, velocity_from_positions

log = logging.getLogger(__name__)

BASE_COLUMNS = ("t", "px", "py", "pz", "vx", "vy", "vz", "wx", "wy", "wz")
NAMED_QUAT = ("qw", "qx", "qy", "qz")
POSITIONAL_QUAT = ("q0", "q1", "q2", "q3")
THRUST_COLUMNS = ("T0", "T1", "T2", "T3")
COMMAND_COLUMNS = ("m0", "m1", "m2", "m3")
#: flight metadata rampnet writes itself (provenance): a ``# key = value`` comment may not set
#: them (``# csv = /etc/passwd`` or ``# source = sim`` replaced the recorded values)
PROVENANCE_KEYS = frozenset({
    "csv", "ulog", "file", "source", "quat_columns", "quat_order", "rate_frame", "inputs",
    "thrust_map", "thrust_scale_flight", "flight_in_log", "log_time_s", "airframe_name",
    "t0_s", "idle_rows", "check_counts", "checks", "log_rows",
    "log_step_median_s", "steps_per_T", "step_tol", "clock_drift_steps", "max_gap_s",
    "u_spread_within_step_N", "u_spread_within_step_mean_N"})


@dataclass(frozen=True)
class LogTable:
    """A log as read: times (K,) s, states (K, 13) in the project's layout (q [w, x, y, z],
    body rates), inputs (K, 4) (N or commands in [0, 1]), their kind and the flight's
    metadata from ``# key = value`` comments."""

    t: np.ndarray
    x: np.ndarray
    inputs: np.ndarray
    input_kind: str  # "thrust" (N) or "command" (normalised to [0, 1])
    meta: dict
    #: (K,) the file's line number of each row (messages name it), None where not a text file
    line: np.ndarray | None = None


def _quat_from_world_rates(q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """World-frame rates (K, 3) -> body rates: R(q)^T w."""
    return np.stack(quat_rotate_inverse(q.T, w.T), axis=1)


def read_flight_csv(path: str | os.PathLike, quat_order: str | None = None,
                    rate_frame: str = "body",
                    command_range: tuple[float, float] = (0.0, 1.0), *,
                    min_command: float = -1.0) -> LogTable:
    """Read one CSV flight log (columns: module docstring) into the project's conventions.

    Commands below ``command_range``'s low end down to ``min_command`` (normalised: 0 = LO,
    1 = HI; e.g. -1: PWM 0 with 1000,2000) are idle: clipped to 0 (zero thrust) and counted
    (``meta["idle_rows"]``).

    ConfigError names a missing, unknown or repeated column, an option that does not fit
    the header, the first line that is not numbers and the first command above
    ``command_range`` or below ``min_command`` (row, line and value).
    """
    if quat_order not in (None, "wxyz", "xyzw"):
        raise ConfigError("--quat-order", quat_order, "wxyz or xyzw")
    if rate_frame not in ("body", "world"):
        raise ConfigError("--rate-frame", rate_frame, "body or world")
    lo, hi = (float(v) for v in command_range)
    if not (np.isfinite([lo, hi]).all() and hi > lo):
        raise ConfigError("--command-range", command_range, "LO,HI with HI > LO")
    path = Path(path)
    try:
        lines = read_text(path, "CSV log", MAX_CSV_BYTES).splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError("--csv", str(path), f"a readable text file ({exc})") from None
    check_comments(lines, path)
    meta: dict = {"csv": str(path)}
    for n, line in enumerate(lines, 1):
        text = line.strip()
        if text.startswith("#") and "=" in text:
            key, _, value = text.lstrip("#").partition("=")
            key = key.strip()
            if key in PROVENANCE_KEYS:
                raise ConfigError(f"--csv {path} line {n}: metadata key", key,
                                  "a key rampnet does not record itself (not one of "
                                  f"{', '.join(sorted(PROVENANCE_KEYS))}: their values say "
                                  "where the data came from and how it was read)")
            if key:
                meta[key] = value.strip()
    body = [(i + 1, line) for i, line in enumerate(lines)
            if line.strip() and not line.lstrip().startswith("#")]
    if not body:
        raise ConfigError("--csv", str(path), "a header line and rows")
    header = [c.strip() for c in body[0][1].split(",")]
    quat = NAMED_QUAT if any(c in header for c in NAMED_QUAT) else POSITIONAL_QUAT
    if quat == NAMED_QUAT and quat_order is not None:
        raise ConfigError("--quat-order", quat_order, "only with q0..q3 columns: qw,qx,qy,qz "
                                                      "columns say their order by name")
    inputs = COMMAND_COLUMNS if any(c in header for c in COMMAND_COLUMNS) else THRUST_COLUMNS
    wanted = BASE_COLUMNS + quat + inputs
    check_columns(header, wanted, "t,px,py,pz,vx,vy,vz,wx,wy,wz, the quaternion as "
                  "qw,qx,qy,qz or q0..q3, and T0..T3 (N) or m0..m3 (commands), each once")
    rows = csv_rows(body, header, wanted)
    lines_of = np.array([n for n, _ in body[1:]], dtype=np.int64)
    col = {c: rows[:, i] for i, c in enumerate(wanted)}
    q = np.stack([col[c] for c in quat], axis=1)
    if quat == POSITIONAL_QUAT and quat_order == "xyzw":
        q = q[:, [3, 0, 1, 2]]
    x = np.column_stack([col["px"], col["py"], col["pz"], q, col["vx"], col["vy"], col["vz"],
                         col["wx"], col["wy"], col["wz"]])
    if rate_frame == "world":
        norms = np.linalg.norm(q, axis=1, keepdims=True)
        x[:, 10:13] = _quat_from_world_rates(q / np.where(norms > 0, norms, 1.0), x[:, 10:13])
    u = np.stack([col[c] for c in inputs], axis=1)
    kind = "thrust"
    if inputs == COMMAND_COLUMNS:
        kind = "command"
        u = (u - lo) / (hi - lo)
        floor = min(float(min_command), 0.0) - 1e-9
        bad = ~((u >= floor) & (u <= 1 + 1e-9)).all(axis=1) & np.isfinite(u).all(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ConfigError("log m0..m3", f"{(u[i] * (hi - lo) + lo).tolist()} at row {i} "
                              f"(line {lines_of[i]})",
                              f"motor commands in --command-range [{lo:g}, {hi:g}] (idle "
                              f"commands down to {lo + min(min_command, 0.0) * (hi - lo):g}: "
                              "--check min_command=C, normalised)")
        meta["idle_rows"] = int((u < -1e-9).any(axis=1).sum())
        u = np.clip(u, 0.0, 1.0)
    meta.update({"quat_columns": ",".join(quat), "quat_order": quat_order or "wxyz",
                 "rate_frame": rate_frame, "inputs": kind})
    return LogTable(col["t"], x, u, kind, meta, lines_of)


def check_log_kinematics(table: LogTable, rules: DataRules | None = None) -> dict:
    """Attitude steps between consecutive log rows against the logged body rates
    (:func:`rampnet.learning.validate.attitude_kinematics`); ConfigError naming the likely
    layout mistake (quaternion order, rate frame, deg/s) and the worst row. A diagnostic of
    the raw rows: the import judges the same on the grid (:func:`import_tables`), where a
    quantised quaternion's noise does not dominate."""
    rules = rules or DataRules()
    x = table.x
    q, dt, kin = _row_kinematics(table.t, x)
    if kin["measurable"] and not kin["rel"] <= rules.max_kinematic_rel:
        err = np.linalg.norm(implied_body_rates(q[:-1], q[1:], dt)
                             - 0.5 * (x[:-1, 10:13] + x[1:, 10:13]), axis=1)
        raise ConfigError("log: rule 'attitude_kinematics'", round(kin["rel"], 3),
                          f"quaternion steps explained by the logged body rates (relative "
                          f"RMS disagreement <= {rules.max_kinematic_rel:g}; worst row "
                          f"{int(np.argmax(err))}): {kinematic_hint(kin, rules.max_kinematic_rel)}")
    if not kin["measurable"]:
        qw = np.abs(q[:, 0])
        if np.median(qw) < 0.2 and np.median(np.abs(q[:, 3])) > 0.98:
            log.warning("log %s: |q_w| < 0.2 in most rows and |q_z| ~ 1 (a level flight yawed "
                        "180 deg, or [x, y, z, w] data under a [w, x, y, z] header); the rates "
                        "are too small to tell", table.meta.get("csv"))
    return kin


def import_log(path: str | os.PathLike, T: float, airframe: Airframe, *,
               quat_order: str | None = None, rate_frame: str = "body",
               command_range: tuple[float, float] | None = None,
               thrust_curve: float | None = None,
               step_tol: float | None = None, max_gap: float | None = None,
               rules: DataRules | None = None, velocity: str = "logged",
               check: bool = True) -> TransitionDataset:
    """One CSV flight log -> a dataset of one flight over step ``T`` (s):
    :func:`import_logs` of that one file (``check=False``: read, cleaned and resampled, the
    physical checks left to the caller). ``command_range`` (default (0, 1)) and
    ``thrust_curve`` (default 1: quadratic) map motor commands: given for a log of rotor
    thrusts, they are refused (:func:`refuse_unused`). ``airframe``: the vehicle that flew
    the log (required, as in every library function of the import; the command line's
    default, the Hummingbird with a warning, is the edge's)."""
    if not check:
        rules = rules or DataRules()
        table = read_flight_csv(path, quat_order, rate_frame, command_range or (0.0, 1.0),
                                min_command=rules.min_command)
        refuse_unused(table, path, command_range, thrust_curve)
        return table_dataset(table, T, airframe, thrust_curve=thrust_curve,
                             step_tol=step_tol, max_gap=max_gap, rules=rules,
                             velocity=velocity)[0]
    return import_logs([path], T, airframe, quat_order=quat_order, rate_frame=rate_frame,
                       command_range=command_range, thrust_curve=thrust_curve,
                       step_tol=step_tol, max_gap=max_gap, rules=rules, velocity=velocity)[0]


def refuse_unused(table: "LogTable", path, command_range, thrust_curve) -> None:
    """ConfigError when ``--command-range`` or ``--thrust-curve`` was given (not None) for
    a log of rotor thrusts, where nothing would use it (no option is silently ignored)."""
    if table.input_kind != "thrust":
        return
    for flag, value in (("--command-range", command_range), ("--thrust-curve", thrust_curve)):
        if value is not None:
            raise ConfigError(flag, value if flag == "--thrust-curve" else
                              ",".join(f"{v:g}" for v in value),
                              f"absent for {path}: it logs rotor thrusts T0..T3 in N, not "
                              "motor commands m0..m3, so nothing would use it")


def import_logs(paths, T: float, airframe: Airframe, *,
                quat_order: str | None = None, rate_frame: str = "body",
                command_range: tuple[float, float] | None = None, **options
                ) -> tuple[TransitionDataset, dict]:
    """CSV flight logs -> one dataset (a flight per file) and the checks' measures:
    every file read (:func:`read_flight_csv`), then :func:`import_tables`; a file that cannot
    be read is reported with every other failure at once."""
    rules = options.get("rules") or DataRules()
    tables, failed = [], []
    for path in paths:
        try:
            table = read_flight_csv(path, quat_order, rate_frame, command_range or (0.0, 1.0),
                                    min_command=rules.min_command)
        except ConfigError as exc:
            failed.append(Failure(Path(path).name, "", None, "", message=str(exc)))
            continue
        refuse_unused(table, path, command_range, options.get("thrust_curve"))
        tables.append(table)
    return import_tables(tables, T, airframe, failed=failed, **options)


def import_tables(tables: list[LogTable], T: float, airframe: Airframe, *,
                  thrust_curve: float | None = None, step_tol: float | None = None,
                  max_gap: float | None = None, rules: DataRules | None = None,
                  velocity: str = "logged", settings: dict | None = None,
                  source: str = "import", failed: list | None = None,
                  thrust_map: dict | None = None, holdout: tuple[str, str] | None = None
                  ) -> tuple[TransitionDataset, dict]:
    """Logs as read -> one dataset of their flights, checked in one pass.

    Motor commands get one thrust map for the vehicle (:mod:`rampnet.learning.thrust_map`):
    ``thrust_map`` (given: applied unchanged), else fitted on the flights with commands
    that ``holdout`` ((key, value) of flight metadata) does not hold out, and stored in the
    dataset's metadata (``thrust_map``); one flight alone fits its own (the same map).

    Each table is cleaned and resampled (:func:`table_dataset`); the flights together go
    through :func:`rampnet.learning.validate.validate_dataset` (its messages name each
    flight's file, line and time); rows past a row limit are dropped, counted in the
    flight's metadata (``check_counts``). ``settings`` (profile and overrides,
    :func:`rampnet.learning.check_profiles.settings_of`) are stored in the dataset's
    metadata (``checks``) for the trainers to re-run the same checks. DataCheckError lists
    every file that cannot be read or resampled and every rule every flight breaks.

    Returns (dataset, measures of validate_dataset).
    """
    rules = rules or DataRules()
    thrust_curve = 1.0 if thrust_curve is None else thrust_curve  # refuse_unused: not given

    fails = list(failed or [])
    names = [Path(str(t.meta.get("csv") or t.meta.get("ulog") or "log")).name
             + (f" flight {t.meta['flight_in_log']}" if "flight_in_log" in t.meta else "")
             for t in tables]
    map_failure = None
    try:
        vehicle = vehicle_map(tables, names, airframe, rules, velocity, thrust_curve,
                              thrust_map, holdout)
    except ConfigError as exc:
        # each flight then fits its own map, so a flight's layout mistake is named as such
        # (the vehicle's map fails for its sake); the map's failure is said when none is
        vehicle, map_failure = None, Failure("", "", None, "", message=str(exc))
    parts, located = [], []
    for table, name in zip(tables, names):
        try:
            part, where = table_dataset(table, T, airframe, thrust_curve=thrust_curve,
                                        step_tol=step_tol, max_gap=max_gap, rules=rules,
                                        velocity=velocity, name=name, thrust_map=vehicle)
        except DataCheckError as exc:
            fails.extend(exc.failures)
            continue
        except ConfigError as exc:
            fails.append(Failure(name, "", None, "", message=str(exc)))
            continue
        parts.append(part)
        located.append(where)
    if not parts:
        raise DataCheckError(source, fails)
    if map_failure is not None and not fails:
        raise DataCheckError(source, [map_failure])
    data = TransitionDataset.concatenate(parts) if len(parts) > 1 else parts[0]
    try:
        seen = validate_dataset(data, airframe, replace(rules, min_transitions=1), source,
                                locate=lambda f, k: located[f](k))
    except DataCheckError as exc:
        raise DataCheckError(source, fails + exc.failures) from None
    if fails:
        raise DataCheckError(source, fails)
    keep = seen["keep"]
    for f, report in zip(data.flights, seen["flights"]):
        f.setdefault("check_counts", {}).update({f"dropped_{k}": v
                                                 for k, v in report["dropped"].items()})
        for key in ("velocity_scale", "thrust_scale", "kinematic_rel"):
            if report.get(key) is not None:
                f["check_counts"][key] = float(report[key])
    if not keep.all():
        data = data.take(np.flatnonzero(keep), f"rows past the data checks' limits dropped "
                                               f"({int((~keep).sum())})")
    if settings is not None:
        data.meta["checks"] = settings
    fits = [(n, f["thrust_map"]) for n, f in zip(names, data.flights) if f.get("thrust_map")]
    if vehicle is None and len(fits) == 1:  # one flight with commands: its map is the vehicle's
        vehicle = {**fits[0][1], "fitted_on": [fits[0][0]]}
    if vehicle is not None:
        data.meta["thrust_map"] = vehicle
        warn_departures(vehicle, names, data.flights)
        note = limits_note(vehicle, airframe)
        if note:
            log.warning("%s", note)
    return data, seen


def vehicle_map(tables: list[LogTable], names: list[str], airframe: Airframe, rules,
                velocity: str, curve: float, given: dict | None = None,
                holdout: tuple[str, str] | None = None) -> dict | None:
    """The map every flight with commands of an import gets: ``given``, else fitted on the
    training flights (those ``holdout`` does not hold out) cleaned as the import cleans them
    (:func:`clean_table`). None where no flight has commands,
    or where one flight without a holdout fits its own (the same map, with the import's
    diagnostics of a failing fit)."""
    commands = [i for i, t in enumerate(tables) if t.input_kind == "command"]
    if given is not None:
        if not commands:
            log.warning("--thrust-map: the flights give thrusts in N (T0..T3, or PX4 "
                        "CA_ROTOR thrust coefficients), not commands: the map is not used")
        return dict(given)
    if not commands or (holdout is None and len(commands) == 1):
        return None
    train = [i for i in commands
             if holdout is None or str(tables[i].meta.get(holdout[0])) != str(holdout[1])]
    if not train:
        raise ConfigError("--holdout", f"{holdout[0]}={holdout[1]}", "training flights with "
                          "motor commands to fit the vehicle's thrust map on (every flight "
                          "with commands is held out; give --thrust-map FROM)")
    flights = []
    for i in train:
        try:
            t, x, u, _ = clean_table(tables[i], rules, velocity)
        except ConfigError:
            continue  # the import reports this flight's failure with every other one
        flights.append((names[i], t, x, u))
    if not flights:
        return None
    return fit_vehicle_map(flights, airframe, curve)


def clean_table(table: LogTable, rules: DataRules, velocity: str = "logged"):
    """A log's rows cleaned before resampling: (t, x, u, held) with held samples bridged and
    velocities derived (:mod:`rampnet.learning.log_clean`; ``held`` its counts). ConfigError
    for NaN inputs, times that do not increase, too many held rows."""
    if velocity not in ("logged", "positions"):
        raise ConfigError("--velocity", velocity, "logged or positions")
    bad = ~np.isfinite(table.inputs).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ConfigError("log u", f"NaN/inf at row {i} (t = {float(table.t[i])!r} s)",
                          "finite values in every row")
    t = np.asarray(table.t, dtype=np.float64)
    if len(t) >= 2 and not (np.diff(t) > 0).all():
        i = int(np.flatnonzero(np.diff(t) <= 0)[0])  # before the held rows are looked at
        raise ConfigError("log t", f"t[{i}] = {float(t[i])!r}, t[{i + 1}] = {float(t[i + 1])!r}",
                          "strictly increasing times")
    x, n_rows, held = bridge_held(t, table.x, rules.max_held_gap, rules.max_held_fraction,
                                  skip=("velocity",) if velocity == "positions" else (),
                                  name="")  # the caller names the file
    t, u = t[:n_rows], table.inputs[:n_rows]
    if velocity == "positions":
        x = velocity_from_positions(t, x)
    return t, x, u, held


def table_dataset(table: LogTable, T: float, airframe: Airframe, *,
                  thrust_curve: float | None = None, step_tol: float | None = None,
                  max_gap: float | None = None, rules: DataRules | None = None,
                  velocity: str = "logged", name: str = "log", thrust_map: dict | None = None):
    """One log as read -> (its dataset of one flight over step ``T``, ``where(k) -> str``
    naming transition k's file line and time): cleaned (:func:`clean_table`), the clock
    checked, commands mapped to thrust (by ``thrust_map``, the vehicle's,
    :mod:`rampnet.learning.thrust_map`, this flight's own scale kept as
    ``thrust_scale_flight``; None: the map fitted on this flight, :func:`fit_thrust_map`;
    the map in the flight's metadata under ``thrust_map``), resampled onto the grid
    (:meth:`TransitionDataset.from_log`), the grid steps over a hole longer than
    ``rules.max_held_gap`` dropped. The counts are in the flight's metadata
    (``check_counts``). Not the physical checks (:func:`import_tables`)."""
    rules = rules or DataRules()
    thrust_curve = 1.0 if thrust_curve is None else thrust_curve  # refuse_unused: not given
    t, x, u, held = clean_table(table, rules, velocity)
    meta = dict(table.meta)
    lines = table.line
    grid_k = None

    def where(k: int) -> str:
        tk = float(t[0]) + T * int(k if grid_k is None else grid_k[k])
        i = max(int(np.searchsorted(t, tk + 1e-9 * T, side="right")) - 1, 0)
        return (f"line {int(lines[i])} (t = {tk:.6g} s)" if lines is not None
                else f"t = {tk:.6g} s")

    if table.input_kind == "command" and thrust_map is not None:
        meta["thrust_map"] = thrust_map
        meta["thrust_scale_flight"] = flight_scale(t, x, u, airframe, thrust_map["curve"])
        u = apply_map(thrust_map, u, airframe)
    elif table.input_kind == "command":
        try:
            fit = fit_thrust_map(t, x, u, airframe, thrust_curve)
        except ConfigError as exc:
            # a map fitted on a wrong clock or attitude fails for their sake: the clock, gaps
            # and quaternion norms first (raised by from_log, with thrusts that pass), then
            # the rules that do not need the thrusts, on the grid, beside the map's failure
            probe = TransitionDataset.from_log(
                t, x, np.broadcast_to(airframe.hover_thrusts, u.shape), T, airframe,
                step_tol=step_tol, max_gap=max_gap, meta={"csv": name})
            raise DataCheckError(name, _thrust_free_failures(probe, airframe, rules, where)
                                 + [Failure(name, "", None, "", message=str(exc))]) from None
        meta["thrust_map"] = fit
        u = fit["scale"] * airframe.max_thrusts * (thrust_curve * u**2
                                                   + (1.0 - thrust_curve) * u)
    meta["airframe_name"] = airframe.name
    meta["t0_s"] = float(t[0])
    meta[LOG_RATE_KINEMATICS] = _log_rate_kinematics(t, x)
    meta["check_counts"] = {"held_rows_bridged": held["held_rows"],
                            "held_by_group": held["held_by_group"],
                            "held_rows_cropped": held["cropped_rows"],
                            "idle_rows": int(meta.get("idle_rows", 0)),
                            "velocity": velocity}
    data = TransitionDataset.from_log(t, x, u, T, airframe, step_tol=step_tol,
                                      max_gap=max_gap, meta=meta)
    grid_k = np.arange(len(data))
    over = steps_over(float(t[0]), T, len(data), held["unbridged"])
    if over.any():
        if over.all():
            raise ConfigError("rule 'held_samples'", f"{len(held['unbridged'])} "
                              f"holes over {rules.max_held_gap:g} s",
                              "some fresh samples (the log repeats one sample throughout)")
        grid_k = grid_k[~over]
        data = data.take(grid_k, "grid steps over unbridged held samples dropped")
        data.flights[0]["check_counts"]["held_gap_steps_dropped"] = int(over.sum())
    return data, where


def _row_kinematics(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
    """(unit quaternions (K, 4), steps (K - 1,), :func:`attitude_kinematics`) of a log's
    consecutive rows: the attitude steps against the rates at the log's own rate."""
    q = x[:, 3:7] / np.linalg.norm(x[:, 3:7], axis=1, keepdims=True)
    dt = np.diff(t)
    return q, dt, attitude_kinematics(q[:-1], q[1:], x[:-1, 10:13], x[1:, 10:13], dt)


def _log_rate_kinematics(t: np.ndarray, x: np.ndarray) -> float | None:
    """The relative RMS disagreement of :func:`_row_kinematics` of a cleaned log, None where
    the rates are too small to say."""
    if len(t) < 3:
        return None
    kin = _row_kinematics(t, x)[2]
    return float(kin["rel"]) if kin["measurable"] and np.isfinite(kin["rel"]) else None


def _thrust_free_failures(probe: TransitionDataset, airframe: Airframe, rules: DataRules,
                          where) -> list:
    """The failures of the rules that do not use the thrusts (attitude kinematics, the
    velocities against the positions) on ``probe`` (a log resampled with hover thrusts)."""
    try:
        validate_dataset(probe, airframe, replace(rules, min_transitions=1),
                         locate=lambda f, k: where(k))
    except DataCheckError as exc:
        return [f for f in exc.failures if f.rule == "attitude_kinematics"
                or (f.rule == "time_consistency" and str(f.value).startswith("dt ="))]
    return []


#: the import's per-flight counts (``check_counts``) said in words, in this order
COUNT_WORDS = (("held_rows_bridged", "held samples bridged"),
               ("held_rows_cropped", "held rows cropped at the end"),
               ("held_gap_steps_dropped", "steps over longer holes dropped"),
               ("idle_rows", "idle commands clipped to zero thrust"),
               ("dropped_static_rows", "static rows dropped"),
               ("dropped_time_consistency", "rows past the residual limits dropped"),
               ("dropped_attitude_kinematics", "attitude jumps dropped"))


def counts_line(counts: dict) -> str:
    """What the import's checks did to one flight (its ``check_counts``), in words ("" when
    nothing): rows bridged, cropped or dropped, a velocity scale off 1 by over 1 %."""
    said = [f"{counts[key]} {words}" for key, words in COUNT_WORDS if counts.get(key)]
    scale = counts.get("velocity_scale")
    if scale is not None and abs(scale - 1.0) > 0.01:
        said.append(f"velocities {scale:.4g} x the positions' derivative")
    if counts.get("velocity") == "positions":
        said.append("velocities from the positions")
    return ", ".join(said)


def import_notes(data: TransitionDataset) -> list[str]:
    """The lines that say what an import did: the vehicle's thrust map (its scale, where it
    comes from, the full command's thrust in N, the vertical residual in m/s^2), then per
    flight (named by its log) its own thrust map scale and :func:`counts_line`."""
    lines = []
    vehicle = data.meta.get("thrust_map")
    if vehicle is not None:
        origin = (f"from {vehicle['from']}" if "from" in vehicle else
                  f"fitted on {len(vehicle['fitted_on'])} training flight(s)")
        lines.append(f"thrust map scale {vehicle['scale']:.4g} (one per vehicle, {origin}; "
                     f"full command {max(vehicle['full_command_N']):.4g} N)"
                     + (f", vertical residual {vehicle['residual_mps2']:.3g} m/s^2 RMS"
                        if "residual_mps2" in vehicle else ""))
    for flight in data.flights:
        said = []
        if flight.get("thrust_scale_flight") is not None:
            said.append(f"its own thrust map scale {flight['thrust_scale_flight']:.4g} "
                        "(diagnostic)")
        line = counts_line(flight.get("check_counts") or {})
        if line:
            said.append(line)
        if said:
            lines.append(f"{flight.get('csv') or flight.get('ulog')}: {', '.join(said)}")
    return lines


__all__ = ["LogTable", "read_flight_csv", "fit_thrust_map", "thrust_impulse",
           "check_log_kinematics", "import_log", "import_logs", "import_tables", "clean_table",
           "table_dataset", "counts_line", "import_notes", "MAX_MAP_SCALE"]
