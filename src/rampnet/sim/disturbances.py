"""Switchable disturbances of the true plant, and named presets.

Every field is validated on construction (``ConfigError`` naming the field, the value and the
allowed range).  The ``paper`` preset and the reasons for its numbers are documented in
``docs/deviations-sim.md``.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

from rampnet.errors import ConfigError


#: readings of ``Disturbances.thrust_noise_std``: N on thrust, or rad/s on rotor speed
THRUST_NOISE_READINGS = ("thrust", "rotor-speed")


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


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

    # --- derived flags -------------------------------------------------------------------
    @property
    def is_stochastic(self) -> bool:
        """True when any noise process is on (thrust noise, voltage noise or gusts)."""
        return self.thrust_noise_std > 0 or self.voltage_noise_std > 0 or self.wind_gust_std > 0

    def deterministic(self) -> "Disturbances":
        """The same disturbances with every noise process off (what an oracle model knows)."""
        return replace(self, thrust_noise_std=0.0, voltage_noise_std=0.0, wind_gust_std=0.0)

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
    # paper + a 30 ms first-order rotor lag (not in the paper; typical of small BLDC motors)
    "paper-lag": {**_PAPER, "motor_time_constant": 0.03},
    # the deterministic part of "paper": drag, efficiencies, mean wind; no noise
    "paper-deterministic": {**_PAPER, "thrust_noise_std": 0.0, "voltage_noise_std": 0.0,
                            "wind_gust_std": 0.0},
    # thrust noise only (the one disturbance the paper quantifies)
    "thrust-noise": {"thrust_noise_std": 1.0},
    # paper + parametric mismatch: 10 % heavier, 20 % more inertia
    "paper-mismatch": {**_PAPER, "mass_scale": 1.1, "inertia_scale": 1.2},
    # paper with 10x less thrust noise (0.1 N): the regime of the paper's Table II, where the
    # oracle tracks far better than nominal, i.e. structured disturbances dominate the noise
    "paper-low-noise": {**_PAPER, "thrust_noise_std": 0.1},
    # `rampnet calibrate` (docs/calibration.md): the setting whose Nominal-vs-Ideal rows come
    # closest to the paper's Table II nominal row - 0.1 N white thrust noise, the paper drag,
    # no wind, no gusts, no voltage noise, symmetric motors
    "calibrated": {**_PAPER, "thrust_noise_std": 0.1, "wind_gust_std": 0.0,
                   "voltage_noise_std": 0.0, "wind_mean": (0.0, 0.0, 0.0),
                   "motor_efficiency": (1.0, 1.0, 1.0, 1.0)},
}

PRESETS: tuple[str, ...] = tuple(_PRESETS)
