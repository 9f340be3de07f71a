"""PX4 flight logs (ULog, read with ``pyulog``) -> flights on the model grid (``rampnet import
--ulog``).

A log is cut to its airborne part (armed in ``vehicle_status`` and not ``landed`` in
``vehicle_land_detected``, intersected with ``window``); each airborne stretch is one flight.
Every topic is resampled onto the grid ``t_0 + k T`` of the flight and converted to the
project's conventions, giving a :class:`~rampnet.learning.log_import.LogTable` per flight that
the CSV import's path (:func:`~rampnet.learning.log_import.import_table`) turns into a dataset.

Topics (current PX4 and older; instance 0; ``timestamp_sample`` where the topic has it):

* position and velocity: ``vehicle_local_position`` (x, y, z, vx, vy, vz; NED, m, m/s);
* attitude: ``vehicle_attitude`` q[0..3] ([w, x, y, z], FRD body -> NED);
* body rates: ``vehicle_angular_velocity`` xyz[0..2] (FRD, rad/s), or the ``rollspeed``,
  ``pitchspeed``, ``yawspeed`` inside older logs' ``vehicle_attitude``;
* rotors: ``actuator_motors`` control[0..3] (normalised 0..1, rotor i of PX4's control
  allocation), else ``actuator_outputs`` output[0..3] (PWM, normalised by ``command_range``
  or the log's ``PWM_MAIN_MIN/MAXn`` / ``PWM_MIN/MAX``; a channel's motor from
  ``PWM_MAIN_FUNCn`` = 101 + motor index where the log has it).

Frames: world NED -> ours (x east, y north, z up): ``p = (p_E, p_N, -p_D) = (y, x, -z)``, the
same for velocity; body FRD -> FLU: ``w = (p, -q, -r)``; the attitude
``R = A R_px4 B`` with ``A`` the NED -> ENU map and ``B = diag(1, -1, -1)``, which for
quaternions is ``q = (w + z, x + y, x - y, w - z) / sqrt(2)`` (:func:`px4_to_ours_quat`, its
own inverse).

Resampling: position by cubic Hermite with the logged velocity as its derivative, velocity and
rates linearly, the attitude by sign-aligned normalised lerp; a grid time on a sample takes the
sample as it is. A rotor's input on step ``[t_k, t_k + T)`` is the time-weighted mean of its
zero-order-held samples over the step (thrust computed per sample first when the log gives
thrust coefficients).

Rotors: where the log has PX4's control-allocation parameters (``CA_ROTOR_COUNT`` = 4,
``CA_ROTOR{i}_PX/PY`` (FRD, m), ``_KM`` (its sign the spin, +: counter-clockwise seen from
above), ``_CT`` (thrust = CT u^2 N for a normalised command u)), the rotor geometry, spins,
``k_drag`` and max thrusts come from them and the inputs are thrusts in N; an airframe value
given in the file that disagrees is warned of (the log's is used). Without them the motor
order is PX4's mixer convention (quad X: front-right, back-left, front-left, back-right; quad
+: right, left, front, back) mapped onto the airframe file's rotors by position, and the
commands are mapped to thrust by the fitted map (:func:`~rampnet.learning.log_import.
fit_thrust_map`). Mass and inertia are never in a PX4 log: they come from the airframe.

Every refusal is a one-line ConfigError naming the file and why (exit 2 at the CLI).
"""
from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from rampnet.errors import ConfigError
from rampnet.learning.log_import import LogTable, import_tables
from rampnet.quadrotor.params import Airframe

log = logging.getLogger(__name__)

#: MAV_TYPE of a quadrotor (MAVLink MAV_TYPE_QUADROTOR); the only kind imported
MAV_QUADROTOR = 2
MAV_TYPE_NAMES = {0: "generic", 1: "fixed wing", 3: "coaxial helicopter", 4: "helicopter",
                  13: "hexarotor", 14: "octorotor", 15: "tricopter", 19: "VTOL tailsitter duo",
                  20: "VTOL tailsitter quad", 21: "VTOL tiltrotor", 22: "standard VTOL",
                  23: "VTOL tailsitter", 24: "VTOL tiltwing"}
#: vehicle_status.arming_state values that mean armed (2 ARMED; 3 ARMED_ERROR of older PX4)
ARMED_STATES = (2, 3)
#: a topic's median sample interval in a flight may exceed the step T by this factor (a
#: logger's jitter; PX4's 10 Hz topics are 0.096-0.104 s apart); slower, the topic does not
#: measure every step (a held motor sample is not the command that flew the step)
SPARSE_FACTOR = 1.05
#: default longest interval between a topic's samples inside a flight, in steps T: longer
#: (a logger dropout) splits the flight there
GAP_STEPS = 2.5
#: relative difference below which an airframe value and the log's (stored as float32)
#: describe the same vehicle: float32 keeps 6-7 digits
SAME_VALUE_RTOL = 1e-5
_S = 1.0 / math.sqrt(2.0)
#: where a flight's velocity comes from (read_ulog's ``velocity``)
VELOCITY_SOURCES = ("logged", "positions")


def px4_to_ours_quat(q: np.ndarray) -> np.ndarray:
    """PX4 attitude quaternions (K, 4) [w, x, y, z] (FRD body -> NED world) -> ours
    (FLU body -> ENU world, same layout): ``R = A R_px4 B``, A the NED -> ENU axis map
    (a rotation by pi about (1, 1, 0) / sqrt(2)), B = diag(1, -1, -1) (pi about x). The map
    is linear, orthogonal and its own inverse (ours -> PX4 is the same function)."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return _S * np.stack([w + z, x + y, x - y, w - z], axis=-1)


def ned_to_ours(v: np.ndarray) -> np.ndarray:
    """NED vectors (K, 3) -> ours (x east, y north, z up): (y, x, -z). Its own inverse."""
    v = np.asarray(v, dtype=np.float64)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def frd_to_flu(v: np.ndarray) -> np.ndarray:
    """FRD body vectors (K, 3) -> FLU: (x, -y, -z). Its own inverse."""
    v = np.asarray(v, dtype=np.float64)
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


@dataclass(frozen=True)
class Topic:
    """One topic's samples: times (K,) s from the log's start, strictly increasing, and its
    fields (name -> (K,) float64)."""

    name: str
    t: np.ndarray
    fields: dict

    def __getitem__(self, key: str) -> np.ndarray:
        return self.fields[key]

    def has(self, *keys: str) -> bool:
        return all(k in self.fields for k in keys)


#: the topics read (pyulog parses only these: a long log's other topics cost nothing)
TOPICS = ("vehicle_local_position", "vehicle_attitude", "vehicle_angular_velocity",
          "actuator_motors", "actuator_outputs", "vehicle_status", "actuator_armed",
          "vehicle_land_detected")


def _open(path: Path):
    from pyulog import ULog

    try:
        return ULog(str(path), message_name_filter_list=list(TOPICS))
    except Exception as exc:  # noqa: BLE001 - pyulog's parse errors of an untrusted file
        raise ConfigError("--ulog", str(path), f"a readable PX4 ULog file ({type(exc).__name__}: "
                                               f"{exc})") from None


def _topic(ulog, name: str) -> Topic | None:
    """Instance 0 of ``name`` (None when absent or empty), on ``timestamp_sample`` where it is
    there and set, rows with repeated times dropped (the last kept)."""
    data = next((d for d in ulog.data_list if d.name == name and d.multi_id == 0), None)
    if data is None or len(data.data["timestamp"]) == 0:
        return None
    stamp = data.data["timestamp"].astype(np.int64)
    if "timestamp_sample" in data.data and (data.data["timestamp_sample"] > 0).all():
        stamp = data.data["timestamp_sample"].astype(np.int64)
    order = np.argsort(stamp, kind="stable")
    stamp = stamp[order]
    keep = np.append(stamp[1:] != stamp[:-1], True)
    t = (stamp[keep] - int(ulog.start_timestamp)) * 1e-6
    fields = {k: np.asarray(v, dtype=np.float64)[order][keep] for k, v in data.data.items()
              if k not in ("timestamp", "timestamp_sample")}
    return Topic(name, t, fields)


def _held(topic: Topic, key: str, times: np.ndarray, before=np.nan) -> np.ndarray:
    """The zero-order hold of ``topic[key]`` at ``times`` (``before`` ahead of its first)."""
    i = np.searchsorted(topic.t, times, side="right") - 1
    out = topic[key][np.clip(i, 0, None)].astype(np.float64)
    return np.where(i >= 0, out, before)


def _intervals(mask_times: np.ndarray, mask: np.ndarray, end: float) -> list[tuple[float, float]]:
    """Maximal [a, b) where a step function (value ``mask[i]`` from ``mask_times[i]``) is
    true, up to ``end``."""
    out, start = [], None
    for ti, m in zip(mask_times, mask):
        if m and start is None:
            start = ti
        elif not m and start is not None:
            out.append((start, ti))
            start = None
    if start is not None and end > start:
        out.append((start, end))
    return out


def _airborne(ulog, path: Path, end: float) -> tuple[list[tuple[float, float]], dict]:
    """Times (s from the log's start) when armed and not landed, and how they were found."""
    status = _topic(ulog, "vehicle_status")
    armed_topic = _topic(ulog, "actuator_armed")
    land = _topic(ulog, "vehicle_land_detected")
    how = {}
    events = [np.zeros(1)]
    for topic in (status, armed_topic, land):
        if topic is not None:
            events.append(topic.t)
    times = np.unique(np.concatenate(events))
    if status is not None and status.has("arming_state"):
        armed = np.isin(_held(status, "arming_state", times), ARMED_STATES)
        how["armed"] = "vehicle_status.arming_state"
    elif armed_topic is not None and armed_topic.has("armed"):
        armed = _held(armed_topic, "armed", times, 0.0) > 0
        how["armed"] = "actuator_armed.armed"
    else:
        log.warning("%s: no vehicle_status or actuator_armed: taken as armed throughout", path)
        armed = np.ones(len(times), bool)
        how["armed"] = "assumed"
    if land is not None and land.has("landed"):
        flying = _held(land, "landed", times, 1.0) == 0
        how["airborne"] = "vehicle_land_detected.landed == 0"
    else:
        if armed.any():
            log.warning("%s: no vehicle_land_detected: the flights are the armed parts, "
                        "ground rows included (cut them with --window)", path)
        flying = np.ones(len(times), bool)
        how["airborne"] = "armed only (no vehicle_land_detected)"
    if not armed.any():
        how["never_armed"] = True
    return _intervals(times, armed & flying, end), how


def _param(params: dict, name: str):
    value = params.get(name)
    return None if value is None else float(value)


def _vehicle_type(ulog, params: dict) -> int | None:
    mav = params.get("MAV_TYPE")
    if mav is None:
        status = _topic(ulog, "vehicle_status")
        if status is not None and status.has("system_type"):
            mav = int(np.median(status["system_type"]))
    return None if mav is None else int(mav)


@dataclass(frozen=True)
class RotorSetup:
    """How a log's motor signals become the airframe's rotor inputs: the airframe to use,
    ``order[j]`` = the motor index (0..3, PX4's numbering) feeding airframe rotor j, the
    thrust coefficients CT (4,) N (None: commands, mapped by the fitted thrust map) and
    where each came from."""

    airframe: Airframe
    order: tuple[int, int, int, int]
    ct: np.ndarray | None
    source: str


def _differs(a, b) -> bool:
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return not np.allclose(a, b, rtol=SAME_VALUE_RTOL, atol=1e-9)


def rotor_setup(params: dict, airframe: Airframe, path, given: set | None = None
                ) -> RotorSetup:
    """The rotors of a log with parameters ``params`` flown by ``airframe`` (``given``: the
    airframe-file keys the user wrote, compared with the log's values; None: every field).

    With ``CA_ROTOR_COUNT`` and the ``CA_ROTOR{i}_*`` parameters: the log's geometry, spins,
    ``k_drag`` (mean |KM|) and max thrusts (CT at u = 1), each replaced by the airframe's own
    value where the two agree to float32 precision (so a file and a log of one vehicle give
    the file's exact numbers), with a warning where a given value disagrees. Without them:
    PX4's mixer order for the airframe's layout (module docstring)."""
    given = None if given is None else set(given)
    count = _param(params, "CA_ROTOR_COUNT")
    if count is not None and count != 4:
        raise ConfigError(f"{path}: CA_ROTOR_COUNT", int(count), "4 rotors (rampnet models "
                          "quadrotors)")
    keys = [f"CA_ROTOR{i}_{k}" for i in range(4) for k in ("PX", "PY", "KM", "CT")]
    if count is None or any(params.get(k) is None for k in keys):
        return RotorSetup(airframe, _mixer_order(airframe, path), None,
                          "PX4 mixer order (no CA_ROTOR parameters)")
    for i in range(4):
        ax = [_param(params, f"CA_ROTOR{i}_A{c}") for c in "XYZ"]
        if all(v is not None for v in ax) and _differs(ax, (0.0, 0.0, -1.0)):
            raise ConfigError(f"{path}: CA_ROTOR{i}_AX/AY/AZ", ax, "(0, 0, -1): rotors "
                              "thrusting along body up (rampnet models planar quadrotors)")
    px = np.array([_param(params, f"CA_ROTOR{i}_PX") for i in range(4)])
    py = np.array([_param(params, f"CA_ROTOR{i}_PY") for i in range(4)])
    km = np.array([_param(params, f"CA_ROTOR{i}_KM") for i in range(4)])
    ct = np.array([_param(params, f"CA_ROTOR{i}_CT") for i in range(4)])
    if (ct <= 0).any() or (km == 0).any():
        raise ConfigError(f"{path}: CA_ROTOR*_CT / _KM", {"CT": ct.tolist(), "KM": km.tolist()},
                          "thrust coefficients > 0 and moment ratios != 0")
    if np.ptp(np.abs(km)) > SAME_VALUE_RTOL * np.abs(km).max():
        log.warning("%s: the rotors' |CA_ROTOR*_KM| differ (%s): rampnet's airframe has one "
                    "thrust-to-torque ratio; their mean is used", path, np.abs(km).round(5).tolist())
    logged = {"rotor_positions": tuple((float(x), float(-y)) for x, y in zip(px, py)),
              "rotor_spin": tuple(int(np.sign(k)) for k in km),
              "k_drag": float(np.abs(km).mean()),
              "rotor_max_thrust": tuple(float(c) for c in ct)}
    mine = {"rotor_positions": airframe.rotor_positions, "rotor_spin": airframe.rotor_spin,
            "k_drag": airframe.k_drag, "rotor_max_thrust": tuple(airframe.max_thrusts)}
    file_keys = {"rotor_positions": ("rotor_positions", "layout", "arm_length"),
                 "rotor_spin": ("rotor_spin",), "k_drag": ("k_drag", "thrust_to_torque"),
                 "rotor_max_thrust": ("rotor_max_thrust", "max_thrust", "rotor_constant",
                                      "max_rotor_speed")}
    use = {}
    for name, value in logged.items():
        if not _differs(value, mine[name]):
            use[name] = mine[name]
            continue
        use[name] = value
        if given is None or any(k in given for k in file_keys[name]):
            log.warning("%s: the airframe's %s %s differ from the log's CA_ROTOR parameters "
                        "(%s); the log's are used", path, name, _fmt(mine[name]), _fmt(value))
    if use["rotor_max_thrust"] == mine["rotor_max_thrust"] and airframe.rotor_max_thrust is None:
        use.pop("rotor_max_thrust")  # the airframe's rotor_constant * speed^2: keep it so
    frame = replace(airframe, **use)
    return RotorSetup(frame, (0, 1, 2, 3), frame.max_thrusts.copy(), "CA_ROTOR parameters")


def _fmt(value) -> str:
    return str(np.round(np.asarray(value, dtype=np.float64), 4).tolist())


def _mixer_order(airframe: Airframe, path) -> tuple[int, int, int, int]:
    """order[j] = PX4 motor index of airframe rotor j, by position: a quad X (one rotor per
    quadrant, so also PX4's "wide" and H frames) has motors 0..3 = front-right, back-left,
    front-left, back-right; a quad + (one rotor within 20 deg of each body axis) right, left,
    front, back. PX4 spins motors 0, 1 counter-clockwise, 2, 3 clockwise (seen from above):
    an airframe file whose spins disagree is warned of."""
    xy = np.asarray(airframe.rotor_positions, dtype=np.float64)
    ang = np.degrees(np.arctan2(xy[:, 1], xy[:, 0])) % 360.0  # FLU, from +x towards +y (left)
    layouts = {"x": ((315.0, 135.0, 45.0, 225.0), 45.0), "+": ((270.0, 90.0, 0.0, 180.0), 20.0)}
    for layout, (want, tol) in layouts.items():
        order = []
        for a in ang:
            dist = [abs((a - w + 180.0) % 360.0 - 180.0) for w in want]
            order.append(int(np.argmin(dist)) if min(dist) < tol else -1)
        if layout == "x" and not (np.abs(xy) > 1e-9).all():
            continue  # a rotor on an axis: not one per quadrant
        if sorted(order) == [0, 1, 2, 3]:
            if any(airframe.rotor_spin[j] != (1, 1, -1, -1)[order[j]] for j in range(4)):
                log.warning("%s: the airframe's rotor_spin %s is not PX4's quad-%s convention "
                            "(motors 1, 2 counter-clockwise, 3, 4 clockwise seen from above)",
                            path, list(airframe.rotor_spin), layout)
            return tuple(order)
    raise ConfigError(f"{path}: motor order", _fmt(xy), "an airframe whose rotors sit in a "
                      "quad-X (one per quadrant) or quad-+ layout (PX4's mixer order), or a "
                      "log with CA_ROTOR parameters")


def _interp_linear(t: np.ndarray, v: np.ndarray, grid: np.ndarray) -> np.ndarray:
    i = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 2)
    s = np.clip((grid - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0)[:, None]
    return v[i] + s * (v[i + 1] - v[i])


def _interp_hermite(t, p, v, grid) -> np.ndarray:
    i = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 2)
    h = (t[i + 1] - t[i])[:, None]
    s = np.clip((grid - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0)[:, None]
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * p[i] + h10 * h * v[i] + h01 * p[i + 1] + h11 * h * v[i + 1]


def _interp_quat(t, q, grid) -> np.ndarray:
    i = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 2)
    s = np.clip((grid - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0)[:, None]
    q0, q1 = q[i], q[i + 1]
    q1 = np.where(np.sum(q0 * q1, axis=1, keepdims=True) < 0, -q1, q1)
    out = q0 + s * (q1 - q0)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def _step_means(t: np.ndarray, v: np.ndarray, grid: np.ndarray, T: float) -> np.ndarray:
    """Time-weighted means (G, C) of the zero-order hold of samples ``(t, v)`` over the
    steps ``[g, g + T)`` (the grid's last row: the held value at it)."""
    dt = np.diff(t)
    cum = np.vstack([np.zeros((1, v.shape[1])), np.cumsum(v[:-1] * dt[:, None], axis=0)])

    def integral(times):
        j = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 1)
        return cum[j] + v[j] * (times - t[j])[:, None]

    out = (integral(grid + T) - integral(grid)) / T
    j = np.clip(np.searchsorted(t, grid[-1], side="right") - 1, 0, len(t) - 1)
    out[-1] = v[j]
    return out


@dataclass(frozen=True)
class _Signals:
    pos: Topic
    att: Topic
    rates: Topic
    rate_keys: tuple[str, str, str]
    motors: Topic
    motor_keys: tuple[str, ...]
    motor_range: tuple[float, float]


def _signals(ulog, path: Path, params: dict, command_range) -> _Signals:
    pos = _topic(ulog, "vehicle_local_position")
    att = _topic(ulog, "vehicle_attitude")
    missing = []
    if pos is None or not pos.has("x", "y", "z", "vx", "vy", "vz"):
        missing.append("vehicle_local_position (x, y, z, vx, vy, vz)")
    if att is None or not att.has("q[0]", "q[1]", "q[2]", "q[3]"):
        missing.append("vehicle_attitude (q)")
    rates = _topic(ulog, "vehicle_angular_velocity")
    rate_keys = ("xyz[0]", "xyz[1]", "xyz[2]")
    if rates is None or not rates.has(*rate_keys):
        rates, rate_keys = att, ("rollspeed", "pitchspeed", "yawspeed")
        if att is None or not att.has(*rate_keys):
            missing.append("vehicle_angular_velocity (or body rates in vehicle_attitude)")
    motors = _topic(ulog, "actuator_motors")
    motor_keys = tuple(f"control[{i}]" for i in range(4))
    motor_range = (0.0, 1.0)
    if motors is None or not motors.has(*motor_keys):
        motors = _topic(ulog, "actuator_outputs")
        channels = _motor_channels(params)
        motor_keys = tuple(f"output[{c}]" for c in channels)
        if motors is None or not motors.has(*motor_keys):
            missing.append("actuator_motors or actuator_outputs (4 motors)")
        else:
            motor_range = _pwm_range(params, channels, command_range, path)
    if missing:
        have = sorted({d.name for d in ulog.data_list})
        raise ConfigError(f"--ulog {path}", "missing topics",
                          f"a PX4 log with {'; '.join(missing)} (of the topics read, it has: "
                          f"{', '.join(have) or 'none'})")
    return _Signals(pos, att, rates, rate_keys, motors, motor_keys, motor_range)


def _motor_channels(params: dict) -> tuple[int, ...]:
    """actuator_outputs channel of motors 0..3: PWM_MAIN_FUNCn = 101 + motor (n from 1)
    where the log sets them, else channels 0..3."""
    funcs = {int(v) - 101: int(k[len("PWM_MAIN_FUNC"):]) - 1 for k, v in params.items()
             if k.startswith("PWM_MAIN_FUNC") and k[len("PWM_MAIN_FUNC"):].isdigit()
             and 101 <= int(v) <= 104}
    if all(m in funcs for m in range(4)):
        return tuple(funcs[m] for m in range(4))
    return (0, 1, 2, 3)


def _pwm_range(params: dict, channels, command_range, path) -> tuple[float, float]:
    if command_range is not None:
        return tuple(float(v) for v in command_range)
    lo = [params.get(f"PWM_MAIN_MIN{c + 1}") for c in channels]
    hi = [params.get(f"PWM_MAIN_MAX{c + 1}") for c in channels]
    lo = [v if v is not None and v > 0 else params.get("PWM_MIN") for v in lo]
    hi = [v if v is not None and v > 0 else params.get("PWM_MAX") for v in hi]
    if any(v is None for v in lo + hi) or len(set(lo)) > 1 or len(set(hi)) > 1:
        raise ConfigError(f"--ulog {path}", "actuator_outputs without one PWM range",
                          "--command-range LO,HI (the PWM of zero and full thrust): the log's "
                          f"PWM_MAIN_MIN/MAX or PWM_MIN/MAX are {lo} / {hi}")
    return float(lo[0]), float(hi[0])


def _median_interval(t: np.ndarray, a: float, b: float) -> float:
    inside = t[(t >= a) & (t <= b)]
    return float(np.median(np.diff(inside))) if len(inside) > 2 else math.inf


@dataclass(frozen=True)
class UlogFlights:
    """What :func:`read_ulog` found: one LogTable per airborne flight (on the grid of step
    T), the airframe they were flown with (rotors from the log where it has them) and the
    log's description (``info``)."""

    tables: list
    airframe: Airframe
    info: dict


def read_ulog(path: str | os.PathLike, T: float, airframe: Airframe, *,
              window: tuple[float, float] | None = None,
              command_range: tuple[float, float] | None = None,
              max_gap: float | None = None, airframe_keys: set | None = None,
              velocity: str = "logged") -> UlogFlights:
    """Read one PX4 log into flights on the grid of step ``T`` s (module docstring).

    Args:
        path: the ``.ulg`` file.
        T: the grid step, s (at least the slowest used topic's median interval).
        airframe: the vehicle (mass and inertia are not in a PX4 log).
        window: (T0, T1) s from the log's start: only this part of the log is used.
        command_range: PWM of zero and full command for ``actuator_outputs``.
        max_gap: s, the longest interval between a topic's samples inside a flight (default
            :data:`GAP_STEPS` T): a longer one splits the flight there.
        airframe_keys: the keys the airframe file gave (only those are compared with the log).
        velocity: ``"logged"`` (the estimator's vx, vy, vz) or ``"positions"`` (the
            positions' derivative, ``np.gradient`` on the topic's own times, as the Hermite
            tangents and the velocity; the import then derives it again on the grid,
            :func:`rampnet.learning.log_clean.velocity_from_positions`): for an estimator
            whose velocity disagrees with its own positions, e.g. PX4 SITL's (1.135 x).

    Raises:
        ConfigError, one line naming the file: not a ULog, not a quadrotor (MAV_TYPE), topics
        missing, never armed or never airborne (in the window), a used topic sampled more
        slowly than the step, rotor parameters rampnet cannot model.
    """
    path = Path(path)
    T = float(T)
    if velocity not in VELOCITY_SOURCES:
        raise ConfigError("--velocity", velocity, " or ".join(VELOCITY_SOURCES))
    ulog = _open(path)
    params = dict(ulog.initial_parameters)
    end = (int(ulog.last_timestamp) - int(ulog.start_timestamp)) * 1e-6
    reasons = []
    mav = _vehicle_type(ulog, params)
    if mav is not None and mav != MAV_QUADROTOR:
        reasons.append(f"not a plain quadrotor (MAV_TYPE {mav}: "
                       f"{MAV_TYPE_NAMES.get(mav, 'another vehicle')}; rampnet models "
                       "quadrotors, MAV_TYPE 2)")
    sig = _signals(ulog, path, params, command_range)
    spans, how = _airborne(ulog, path, end)
    if window is not None:
        w0, w1 = (float(v) for v in window)
        spans = [(max(a, w0), min(b, w1)) for a, b in spans if min(b, w1) > max(a, w0)]
    state_topics = [sig.pos, sig.att, sig.rates]
    lo = max(tp.t[0] for tp in state_topics + [sig.motors])
    hi = min(tp.t[-1] for tp in state_topics)
    flying = spans
    spans = [(max(a, lo), min(b, hi)) for a, b in spans if min(b, hi) > max(a, lo)]
    if flying and not spans:
        reasons.append(f"the used topics (samples from {lo:.4g} s to {hi:.4g} s) do not cover "
                       f"the airborne part ({flying[0][0]:.4g}-{flying[-1][1]:.4g} s)")
    elif not spans:
        where = f" in --window {window[0]:g},{window[1]:g} s" if window is not None else ""
        why = ("never armed (vehicle_status.arming_state)" if how.get("never_armed")
               else f"never airborne{where} ({how['airborne']}, {how['armed']})")
        reasons.append(f"no airborne part: {why}")
    else:
        a, b = spans[0][0], spans[-1][1]
        sparse = []
        for topic in (sig.pos, sig.att, sig.rates, sig.motors):
            gaps = [_median_interval(topic.t, s0, s1) for s0, s1 in spans]
            med = min(gaps)
            if not med <= SPARSE_FACTOR * T:
                every = (f"every {med:.3g} s" if math.isfinite(med)
                         else f"{int(((topic.t >= a) & (topic.t <= b)).sum())} times")
                sparse.append(f"{topic.name} logged {every} in the airborne part")
        if sparse:
            slowest = [m for m in (min(_median_interval(tp.t, s0, s1) for s0, s1 in spans)
                                   for tp in (sig.pos, sig.att, sig.rates, sig.motors))
                       if math.isfinite(m)]
            hint = (f"--dt >= {max(slowest) * SPARSE_FACTOR:.3g} s, or" if slowest
                    and max(slowest) * SPARSE_FACTOR < (b - a) / 2 else "")
            reasons.append(f"too sparse for the step --dt {T:g} s: {'; '.join(sparse)} "
                           f"(needs a sample per step: {hint} log faster, SDLOG_PROFILE)")
    if reasons:
        raise ConfigError(f"--ulog {path}", ", ".join(r.split(" (")[0].split(":")[0]
                                                      for r in reasons),
                          "a PX4 log of a quadrotor with an airborne part whose topics are "
                          "sampled at least once per step; this log: " + "; ".join(reasons))
    rotors = rotor_setup(params, airframe, path, airframe_keys)
    max_gap = GAP_STEPS * T if max_gap is None else float(max_gap)
    tables = []
    for s0, s1 in _split_at_gaps(spans, [sig.pos, sig.att, sig.rates, sig.motors], max_gap,
                                 path):
        n = int(math.floor((s1 - s0) / T + 1e-9)) + 1
        if n < 3:
            log.warning("%s: an airborne part of %.3g s at t = %.3g s is shorter than two steps "
                        "of %g s: left out", path, s1 - s0, s0, T)
            continue
        grid = s0 + T * np.arange(n)
        tables.append(_table(sig, rotors, grid, T, path, (s0, s1), how, len(tables),
                             velocity))
    if not tables:
        raise ConfigError(f"--ulog {path}", "no airborne part of at least two steps",
                          f"flights longer than 2 T = {2 * T:g} s")
    info = {"ulog": str(path), "mav_type": mav, "ver_hw": ulog.msg_info_dict.get("ver_hw"),
            "sys_autostart": params.get("SYS_AUTOSTART"), "rotors": rotors.source,
            "motors_topic": sig.motors.name, "rates_topic": sig.rates.name}
    for table in tables:
        table.meta.update(info)
    return UlogFlights(tables, rotors.airframe, info)


def _split_at_gaps(spans, topics, max_gap: float, path) -> list[tuple[float, float]]:
    out = []
    for a, b in spans:
        cuts = []
        for topic in topics:
            t = topic.t
            inside = np.concatenate([[a], t[(t > a) & (t < b)], [b]])
            big = np.flatnonzero(np.diff(inside) > max_gap)
            cuts += [(inside[i], inside[i + 1]) for i in big]
        if cuts:
            log.warning("%s: %d interval(s) longer than max_gap = %g s between samples split "
                        "the flight from t = %.4g s", path, len(cuts), max_gap, a)
        pieces, start = [], a
        for c0, c1 in sorted(cuts):
            if c0 > start:
                pieces.append((start, c0))
            start = max(start, c1)
        if b > start:
            pieces.append((start, b))
        out += pieces
    return out


def _table(sig: _Signals, rotors: RotorSetup, grid, T, path, span, how, index,
           velocity: str = "logged") -> LogTable:
    pos, att, rates = sig.pos, sig.att, sig.rates
    p_ned = np.stack([pos["x"], pos["y"], pos["z"]], axis=1)
    v_ned = np.stack([pos["vx"], pos["vy"], pos["vz"]], axis=1)
    if velocity == "positions":  # the positions' own derivative as the Hermite tangents
        v_ned = np.gradient(p_ned, pos.t, axis=0)
    p = ned_to_ours(_interp_hermite(pos.t, p_ned, v_ned, grid))
    v = ned_to_ours(_interp_linear(pos.t, v_ned, grid))
    q_px4 = np.stack([att[f"q[{i}]"] for i in range(4)], axis=1)
    q = px4_to_ours_quat(_interp_quat(att.t, q_px4, grid))
    w = frd_to_flu(_interp_linear(rates.t, np.stack([rates[k] for k in sig.rate_keys], axis=1),
                                  grid))
    lo, hi = sig.motor_range
    raw = np.stack([sig.motors[sig.motor_keys[m]] for m in rotors.order], axis=1)
    c = (raw - lo) / (hi - lo)
    inside = (sig.motors.t >= grid[0]) & (sig.motors.t <= grid[-1])
    bad = ~np.isfinite(c)
    clipped = int(((c < -1e-6) | (c > 1 + 1e-6) | bad)[inside].any(axis=1).sum())
    if clipped:
        log.warning("%s: %d of %d motor samples in flight %d outside [0, 1] after "
                    "normalisation (idle below the range, NaN of a stopped motor): clipped",
                    path, clipped, int(inside.sum()), index)
    c = np.clip(np.where(bad, 0.0, c), 0.0, 1.0)
    if rotors.ct is not None:
        u = _step_means(sig.motors.t, rotors.ct * c**2, grid, T)
        kind = "thrust"
    else:
        u = _step_means(sig.motors.t, c, grid, T)
        kind = "command"
    x = np.column_stack([p, q, v, w])
    meta = {"flight_in_log": index, "log_time_s": [round(float(span[0]), 6),
                                                   round(float(span[1]), 6)],
            "airborne_from": how.get("airborne"), "inputs": kind, "velocity": velocity,
            "motor_samples_clipped": clipped}
    return LogTable(grid, x, u, kind, meta)


def read_ulogs(paths, T: float, airframe: Airframe, *, field: str = "ulog",
               **options) -> UlogFlights:
    """Several PX4 logs of one vehicle: every log read (:func:`read_ulog`, ``options`` its
    keywords), their flights in order, and the one airframe they were flown with;
    ConfigError naming ``field`` when the logs' CA_ROTOR parameters give different
    vehicles (import them separately). ``info``: ``{"logs": [each log's info]}``."""
    reads = [read_ulog(path, T, airframe, **options) for path in paths]
    if not reads:
        raise ConfigError(field, [], "one PX4 log or more")
    if any(r.airframe != reads[0].airframe for r in reads[1:]):
        raise ConfigError(field, [str(u) for u in paths], "logs of one vehicle (their "
                          "CA_ROTOR parameters differ: import them separately)")
    return UlogFlights([t for r in reads for t in r.tables], reads[0].airframe,
                       {"logs": [r.info for r in reads]})


def import_ulog(path: str | os.PathLike, T: float, airframe: Airframe, *,
                window: tuple[float, float] | None = None,
                command_range: tuple[float, float] | None = None,
                max_gap: float | None = None, airframe_keys: set | None = None,
                velocity: str = "logged", **options):
    """One PX4 log -> (a dataset of its airborne flights over step ``T`` s, the airframe it
    was built for: rotors from the log's CA parameters where it has them): read
    (:func:`read_ulog`), then the flights through the CSV import's path
    (:func:`rampnet.learning.log_import.import_tables`: cleaning, one thrust map for the
    flights with commands, the physical checks; ``options`` are its keywords, e.g.
    ``rules``, ``thrust_map``, ``thrust_curve``, ``holdout``)."""
    read = read_ulog(path, T, airframe, window=window, command_range=command_range,
                     max_gap=max_gap, airframe_keys=airframe_keys, velocity=velocity)
    data, _ = import_tables(read.tables, T, read.airframe, velocity=velocity,
                            source=f"import of {path}", **options)
    return data, read.airframe


__all__ = ["read_ulog", "read_ulogs", "import_ulog", "rotor_setup", "RotorSetup", "UlogFlights",
           "px4_to_ours_quat", "ned_to_ours", "frd_to_flu", "VELOCITY_SOURCES",
           "MAV_QUADROTOR", "SPARSE_FACTOR", "GAP_STEPS", "TOPICS"]
