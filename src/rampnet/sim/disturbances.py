"""Switchable disturbances of the true plant, and named presets.

Every field is validated on construction (``ConfigError`` naming the field, the value and the
allowed range).  The ``paper`` preset and the reasons for its numbers are documented in
``docs/deviations-sim.md``.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from rampnet.errors import ConfigError


#: readings of ``Disturbances.thrust_noise_std``: N on thrust, or rad/s on rotor speed
THRUST_NOISE_READINGS = ("thrust", "rotor-speed")


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


#: the fields a :class:`Change` may set, in the order of the parameter vector ``theta``
#: (:meth:`Disturbances.theta`), with their sizes
CHANGEABLE: dict[str, int] = {"mass_scale": 1, "inertia_scale": 1, "drag_linear": 3,
                              "drag_quadratic": 3, "motor_efficiency": 4, "wind_mean": 3}
#: length of ``theta``
N_THETA = sum(CHANGEABLE.values())
#: s: a change at ``time`` acts on sim steps starting at ``time - TIME_TOL`` or later
TIME_TOL = 1e-9


@dataclass(frozen=True)
class Change:
    """A change of the plant during a flight: from ``time`` (s) the fields in ``values`` go
    linearly, over ``ramp`` s (0 = a step), from what they were to the given values.

    ``values``: ``(name, value)`` pairs of fields of :data:`CHANGEABLE` (a mapping is
    accepted and stored sorted); each value is checked as the :class:`Disturbances` field.
    """

    time: float
    values: tuple = ()
    ramp: float = 0.0

    def __post_init__(self) -> None:
        if not (_finite(self.time) and 0 <= self.time <= 1e5):
            raise ConfigError("Change.time", self.time, "a time in [0, 1e5] s")
        if not (_finite(self.ramp) and 0 <= self.ramp <= 1e5):
            raise ConfigError("Change.ramp", self.ramp, "a duration in [0, 1e5] s (0 = step)")
        items = self.values.items() if isinstance(self.values, dict) else self.values
        try:
            pairs = sorted((str(k), v) for k, v in items)
        except (TypeError, ValueError):
            raise ConfigError("Change.values", self.values,
                              "a mapping of field names to values") from None
        if not pairs:
            raise ConfigError("Change.values", self.values,
                              "at least one of " + ", ".join(CHANGEABLE))
        for name, _ in pairs:
            if name not in CHANGEABLE:
                raise ConfigError(f"Change.values.{name}", dict(pairs)[name],
                                  "a field a change may set: " + ", ".join(CHANGEABLE))
        pairs = [(k, tuple(v) if isinstance(v, list) else v) for k, v in pairs]
        object.__setattr__(self, "time", float(self.time))
        object.__setattr__(self, "ramp", float(self.ramp))
        object.__setattr__(self, "values", tuple(pairs))

    def to_dict(self) -> dict:
        """``{"time", "ramp", FIELD: value, ...}`` (JSON-able)."""
        return {"time": self.time, "ramp": self.ramp,
                **{k: list(v) if isinstance(v, tuple) else v for k, v in self.values}}

    @classmethod
    def from_dict(cls, data) -> "Change":
        if isinstance(data, Change):
            return data
        if not isinstance(data, dict) or "time" not in data:
            raise ConfigError("Change", data, "a mapping with 'time', optional 'ramp' and the "
                              "fields it sets (" + ", ".join(CHANGEABLE) + ")")
        rest = {k: v for k, v in data.items() if k not in ("time", "ramp")}
        return cls(time=data["time"], ramp=data.get("ramp", 0.0), values=rest)


@dataclass(frozen=True)
class Disturbances:
    """Disturbances of the simulated plant (all zero / one = the nominal Eq. 8 quadrotor).

    Attributes:
        thrust_noise_std: N, zero-mean Gaussian added to each rotor's thrust, resampled every
            sim step (paper: "zero-mean Gaussian noise with 1 standard deviation on the rotor
            thrusts").  White at the sim rate: its effect scales with 1/sqrt(sim_rate).  Its
            unit depends on ``thrust_noise_reading``.
        thrust_noise_reading: how that std is read. ``"thrust"``: N added to each rotor's
            thrust.  ``"rotor-speed"``: rad/s added to each rotor's speed
            ``omega = sqrt(T / c)`` (c the airframe's rotor constant), thrust ``c * omega^2``
            (RotorS commands rotor speeds; 1 rad/s at hover is about 0.008 N).
        drag_linear: (k1x, k1y, k1z) N/(m/s), body axes (rotor drag).
        drag_quadratic: (k2x, k2y, k2z) N/(m/s)^2, body axes (parasitic drag).  The drag force
            in body axes is ``-(k1 * vb + k2 * vb * |vb|)`` per axis, ``vb`` the air-relative
            velocity ``v - wind`` rotated into the body frame.
        motor_efficiency: static thrust efficiency per rotor (asymmetric motors), in (0, 1.5].
        voltage_noise_std: relative std of a slow Ornstein-Uhlenbeck process per rotor that
            multiplies the efficiencies: thrust_i = eff_i * (1 + nu_i(t)) * command_i.
        voltage_noise_tau: s, correlation time of that process.
        wind_mean: m/s, world frame.
        wind_gust_std: m/s, stationary std of an OU gust process on each world axis.
        wind_gust_tau: s, correlation time of the gusts.
        motor_time_constant: s, first-order lag of the rotor thrust to its command; 0 = off.
        mass_scale: plant mass = mass_scale * airframe mass.
        inertia_scale: plant inertia = inertia_scale * airframe inertia.
        events: :class:`Change` records (or their dicts), in time order, each starting after
            the previous one's ramp has ended: the plant's deterministic values change during
            the flight (the fields of :data:`CHANGEABLE`); the other fields hold from t = 0.
    """

    thrust_noise_std: float = 0.0
    thrust_noise_reading: str = "thrust"
    drag_linear: tuple[float, float, float] = (0.0, 0.0, 0.0)
    drag_quadratic: tuple[float, float, float] = (0.0, 0.0, 0.0)
    motor_efficiency: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    voltage_noise_std: float = 0.0
    voltage_noise_tau: float = 2.0
    wind_mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wind_gust_std: float = 0.0
    wind_gust_tau: float = 1.0
    motor_time_constant: float = 0.0
    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    events: tuple = ()

    def __post_init__(self) -> None:
        def scalar(name: str, ok, allowed: str) -> None:
            value = getattr(self, name)
            if not (_finite(value) and ok(value)):
                raise ConfigError(f"Disturbances.{name}", value, allowed)
            object.__setattr__(self, name, float(value))

        def vector(name: str, n: int, ok, allowed: str) -> None:
            value = getattr(self, name)
            try:
                items = tuple(value)
            except TypeError:
                raise ConfigError(f"Disturbances.{name}", value, f"{n} numbers, {allowed}") from None
            if len(items) != n or not all(_finite(v) and ok(v) for v in items):
                raise ConfigError(f"Disturbances.{name}", value, f"{n} numbers, {allowed}")
            object.__setattr__(self, name, tuple(float(v) for v in items))

        scalar("thrust_noise_std", lambda v: v >= 0, "a finite number >= 0 (N or rad/s)")
        if self.thrust_noise_reading not in THRUST_NOISE_READINGS:
            raise ConfigError("Disturbances.thrust_noise_reading", self.thrust_noise_reading,
                              " or ".join(map(repr, THRUST_NOISE_READINGS)))
        vector("drag_linear", 3, lambda v: v >= 0, "each finite and >= 0 (N/(m/s))")
        vector("drag_quadratic", 3, lambda v: v >= 0, "each finite and >= 0 (N/(m/s)^2)")
        vector("motor_efficiency", 4, lambda v: 0 < v <= 1.5, "each in (0, 1.5]")
        scalar("voltage_noise_std", lambda v: 0 <= v <= 0.5, "a number in [0, 0.5] (relative)")
        scalar("voltage_noise_tau", lambda v: v > 0, "a finite number > 0 (s)")
        vector("wind_mean", 3, lambda v: abs(v) <= 50, "each finite with |w| <= 50 (m/s)")
        scalar("wind_gust_std", lambda v: 0 <= v <= 20, "a number in [0, 20] (m/s)")
        scalar("wind_gust_tau", lambda v: v > 0, "a finite number > 0 (s)")
        scalar("motor_time_constant", lambda v: 0 <= v <= 1, "a number in [0, 1] (s)")
        scalar("mass_scale", lambda v: v > 0, "a finite number > 0")
        scalar("inertia_scale", lambda v: v > 0, "a finite number > 0")
        self._check_events()

    def _check_events(self) -> None:
        """Events as Change records, in order, each one's values valid from its time on."""
        if isinstance(self.events, (str, bytes, dict)):
            raise ConfigError("Disturbances.events", self.events, "a list of changes")
        try:
            raw = tuple(self.events)
        except TypeError:
            raise ConfigError("Disturbances.events", self.events, "a list of changes") from None
        events, state, end = [], self, -math.inf
        for i, item in enumerate(raw):
            try:
                ev = Change.from_dict(item)
            except ConfigError as exc:
                field = exc.field.removeprefix("Change.")
                raise ConfigError(f"Disturbances.events[{i}].{field}", exc.value,
                                  exc.allowed) from None
            if ev.time < end - TIME_TOL:
                raise ConfigError(f"Disturbances.events[{i}].time", ev.time,
                                  f"a time >= {end:g} s (the previous change's end)")
            try:
                state = replace(state, events=(), **dict(ev.values))
            except ConfigError as exc:
                raise ConfigError(f"Disturbances.events[{i}].{exc.field.split('.')[-1]}",
                                  exc.value, exc.allowed) from None
            events.append(replace(ev, values=tuple((k, getattr(state, k))
                                                    for k, _ in ev.values)))
            end = ev.time + ev.ramp
        object.__setattr__(self, "events", tuple(events))

    # --- derived flags -------------------------------------------------------------------
    @property
    def is_stochastic(self) -> bool:
        """True when any noise process is on (thrust noise, voltage noise or gusts)."""
        return self.thrust_noise_std > 0 or self.voltage_noise_std > 0 or self.wind_gust_std > 0

    def deterministic(self) -> "Disturbances":
        """The same disturbances with every noise process off (what an oracle model knows)."""
        return replace(self, thrust_noise_std=0.0, voltage_noise_std=0.0, wind_gust_std=0.0)

    # --- changes during a flight ---------------------------------------------------------
    def theta(self) -> np.ndarray:
        """The changeable values as one vector (N_THETA,), in :data:`CHANGEABLE` order."""
        return np.concatenate([np.atleast_1d(np.asarray(getattr(self, k), dtype=np.float64))
                               for k in CHANGEABLE])

    def theta_at(self, times) -> np.ndarray:
        """``theta`` at ``times`` (n,) s under the events: (n, N_THETA); ramps linear."""
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        out = np.tile(self.theta(), (t.shape[0], 1))
        if not self.events:
            return out
        offsets = np.cumsum([0] + list(CHANGEABLE.values()))
        index = {k: slice(offsets[i], offsets[i + 1]) for i, k in enumerate(CHANGEABLE)}
        for ev in self.events:   # in time order: each starts from the value its start sees
            if ev.ramp > 0:
                a = np.clip((t - ev.time) / ev.ramp, 0.0, 1.0)
            else:
                a = (t >= ev.time - TIME_TOL).astype(np.float64)
            for k, v in ev.values:
                sl = index[k]
                out[:, sl] += a[:, None] * (np.asarray(v, dtype=np.float64) - out[:, sl])
        return out

    def at(self, t: float) -> "Disturbances":
        """The disturbances in force at time ``t`` s: the events applied, ``events=()``."""
        if not self.events:
            return self
        theta = self.theta_at([t])[0]
        values, i = {}, 0
        for k, n in CHANGEABLE.items():
            v = theta[i:i + n]
            values[k] = float(v[0]) if n == 1 else tuple(float(a) for a in v)
            i += n
        return replace(self, events=(), **values)

    def change_times(self) -> list[tuple[float, float]]:
        """(start, end) s of each change (end = start for a step)."""
        return [(ev.time, ev.time + ev.ramp) for ev in self.events]

    # --- presets and (de)serialisation ------------------------------------------------------
    @classmethod
    def preset(cls, name: str) -> "Disturbances":
        """A named preset: one of :data:`PRESETS`."""
        if not isinstance(name, str) or name not in _PRESETS:
            raise ConfigError("disturbances preset", name, "one of " + ", ".join(PRESETS))
        return cls(**_PRESETS[name])

    def to_dict(self) -> dict:
        d = asdict(self)
        for key, value in d.items():
            if isinstance(value, tuple):
                d[key] = list(value)
        d["events"] = [ev.to_dict() for ev in self.events]
        if not d["events"]:  # a plant without changes keeps its dict (and task keys) as before
            del d["events"]
        return d

    @classmethod
    def from_dict(cls, data: dict) -> "Disturbances":
        """Inverse of :meth:`to_dict`; an unknown key is an error (a typo must not pass)."""
        if not isinstance(data, dict):
            raise ConfigError("disturbances", data, "a mapping of Disturbances fields")
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"Disturbances.{unknown[0]}", data[unknown[0]],
                              "a known field: " + ", ".join(sorted(names)))
        return cls(**data)


# Numbers and their reasons: docs/deviations-sim.md.
_PAPER = dict(
    thrust_noise_std=1.0,                      # paper: "1 standard deviation" on rotor thrusts
    drag_linear=(0.216, 0.216, 0.42),          # RotorPy Hummingbird rotor drag at hover speed
    drag_quadratic=(0.03, 0.03, 0.05),         # parasitic drag, between RotorPy and Torrente
    motor_efficiency=(0.98, 1.0, 0.96, 0.97),  # a few % asymmetric
    voltage_noise_std=0.02,
    voltage_noise_tau=2.0,
    wind_mean=(0.6, 0.3, 0.0),                 # 0.67 m/s
    wind_gust_std=0.3,
    wind_gust_tau=1.0,
)

_PRESETS: dict[str, dict] = {
    "none": {},
    "paper": _PAPER,
    "paper-lag": {**_PAPER, "motor_time_constant": 0.03},
    "paper-deterministic": {**_PAPER, "thrust_noise_std": 0.0, "voltage_noise_std": 0.0,
                            "wind_gust_std": 0.0},
    "thrust-noise": {"thrust_noise_std": 1.0},
    "paper-mismatch": {**_PAPER, "mass_scale": 1.1, "inertia_scale": 1.2},
    "paper-low-noise": {**_PAPER, "thrust_noise_std": 0.1},
    "calibrated": {**_PAPER, "thrust_noise_std": 0.1, "wind_gust_std": 0.0,
                   "voltage_noise_std": 0.0, "wind_mean": (0.0, 0.0, 0.0),
                   "motor_efficiency": (1.0, 1.0, 1.0, 1.0)},
}

#: one line per preset of :data:`PRESETS`: what the plant is (the help of ``--disturbances``;
#: the ``*-CHANGE`` presets' lines are made with them below)
PRESET_NOTES: dict[str, str] = {
    "none": "no disturbances: the nominal ODE (paper Eq. 8) itself",
    "paper": "the paper's plant: 1 N thrust noise, rotor and parasitic drag, 0.67 m/s mean "
             "wind with gusts, asymmetric motors, voltage noise",
    "paper-lag": "paper + a 30 ms first-order rotor lag (not in the paper; typical of small "
                 "BLDC motors)",
    "paper-deterministic": "the deterministic part of paper: drag, motor efficiencies, mean "
                           "wind; no noise, no gusts",
    "thrust-noise": "1 N thrust noise only (the one disturbance the paper quantifies)",
    "paper-mismatch": "paper + parametric mismatch: 10 % heavier, 20 % more inertia",
    "paper-low-noise": "paper with 10x less thrust noise (0.1 N): structured disturbances "
                       "dominate, the regime of the paper's Table II",
    "calibrated": "rampnet calibrate's choice (docs/calibration.md): 0.1 N thrust noise and "
                  "the paper's drag; no wind, gusts or voltage noise, symmetric motors",
}

#: s, when the changes of the ``*-wind-step`` ... presets happen (after the speed ramp-up and
#: a few seconds of cruise: docs/adaptation.md)
CHANGE_TIME = 8.0
#: the four changes of issue 21: a step of the mean wind (to 3 m/s along x), a payload
#: (+25 % mass and the same share of inertia, a payload spread like the airframe), one motor
#: losing 15 % of its thrust, a prop guard (linear and quadratic drag x1.5)
CHANGES: dict[str, str] = {
    "wind-step": "mean wind steps to (3, 0, 0) m/s",
    "payload": "mass and inertia x 1.25",
    "motor-loss": "motor 0's efficiency x 0.85",
    "prop-guard": "linear and quadratic drag x 1.5 (the paper's drag on a drag-free base)",
}


def with_change(dist: Disturbances, change: str, time: float = CHANGE_TIME,
                ramp: float = 0.0) -> Disturbances:
    """``dist`` with the change ``change`` (one of :data:`CHANGES`) at ``time`` s over
    ``ramp`` s (0 = a step), relative to its own values (e.g. motor 0 to 0.85 of its own)."""
    if change not in CHANGES:
        raise ConfigError("change", change, "one of " + ", ".join(CHANGES))
    if change == "wind-step":
        values = {"wind_mean": (3.0, 0.0, 0.0)}
    elif change == "payload":
        values = {"mass_scale": 1.25 * dist.mass_scale,
                  "inertia_scale": 1.25 * dist.inertia_scale}
    elif change == "motor-loss":
        values = {"motor_efficiency": (0.85 * dist.motor_efficiency[0],
                                       *dist.motor_efficiency[1:])}
    else:
        lin = dist.drag_linear if any(dist.drag_linear) else _PAPER["drag_linear"]
        quad = dist.drag_quadratic if any(dist.drag_quadratic) else _PAPER["drag_quadratic"]
        values = {"drag_linear": tuple(1.5 * v for v in lin),
                  "drag_quadratic": tuple(1.5 * v for v in quad)}
    return replace(dist, events=(*dist.events, {"time": time, "ramp": ramp, **values}))


# each change on the paper plant, and on its noise-free part ("paper-deterministic")
for _change in CHANGES:
    for _prefix, _base in (("paper", "paper"), ("clean", "paper-deterministic")):
        _PRESETS[f"{_prefix}-{_change}"] = with_change(
            Disturbances(**_PRESETS[_base]), _change).to_dict()
        PRESET_NOTES[f"{_prefix}-{_change}"] = (f"{_base}, then at t = {CHANGE_TIME:g} s: "
                                                f"{CHANGES[_change]}")

PRESETS: tuple[str, ...] = tuple(_PRESETS)
