"""Airframe parameters.

Units: kg, m, N, s, rad.  Frames: body z up; world z up, gravity along -z.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from rampnet.errors import ConfigError

GRAVITY = 9.81  # m/s^2 (docs/architecture.md; the paper's Eq. 8b writes 9.8: docs/deviations.md)


@dataclass(frozen=True)
class Airframe:
    """Rigid-body and rotor constants of a quadrotor.

    Attributes:
        name: identifier stored in model files (a file from another airframe is refused).
        mass: total mass m in kg.
        arm_length: L in m, as used by the torque map of paper Eq. (8c).
        k_drag: yaw-moment ratio of Eq. (8c), N m per N of thrust.
        inertia: (Jx, Jy, Jz) in kg m^2 (diagonal inertia).
        rotor_constant: thrust per squared rotor speed, N/(rad/s)^2.
        max_rotor_speed: rad/s.
    """

    name: str = "hummingbird"
    mass: float = 0.68 + 4 * 0.009
    arm_length: float = 0.17
    k_drag: float = 8.06428e-05
    inertia: tuple[float, float, float] = (0.007, 0.007, 0.012)
    rotor_constant: float = 8.54858e-06
    max_rotor_speed: float = 838.0
    gravity: float = field(default=GRAVITY)

    def __post_init__(self) -> None:
        for name in ("mass", "arm_length", "rotor_constant", "max_rotor_speed", "gravity"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"Airframe.{name}", value, "a finite number > 0")
        if not (math.isfinite(self.k_drag) and self.k_drag >= 0):
            raise ConfigError("Airframe.k_drag", self.k_drag, "a finite number >= 0")
        if len(self.inertia) != 3 or not all(math.isfinite(j) and j > 0 for j in self.inertia):
            raise ConfigError("Airframe.inertia", self.inertia, "three finite numbers > 0")
        object.__setattr__(self, "inertia", tuple(float(j) for j in self.inertia))

    @property
    def max_thrust(self) -> float:
        """Largest thrust of one rotor in N (rotor_constant * max_rotor_speed^2)."""
        return self.rotor_constant * self.max_rotor_speed**2

    @property
    def hover_thrust(self) -> float:
        """Thrust of one rotor in N that holds hover (m g / 4)."""
        return self.mass * self.gravity / 4.0

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "Airframe":
        known = {k: data[k] for k in cls.__dataclass_fields__ if k in data}
        if "inertia" in known:
            known["inertia"] = tuple(known["inertia"])
        return cls(**known)


def hummingbird() -> Airframe:
    """AscTec Hummingbird of paper Table I (= RotorS ``hummingbird.xacro``)."""
    return Airframe()


def airframe_mismatch(expected: Airframe, stored: dict) -> str | None:
    """A message naming the first airframe field that differs, or None when they agree."""
    want = expected.to_dict()
    for key, value in want.items():
        got = stored.get(key)
        if isinstance(value, (tuple, list)):
            same = got is not None and len(got) == len(value) and all(
                float(a) == float(b) for a, b in zip(got, value))
        elif isinstance(value, float):
            same = isinstance(got, (int, float)) and float(got) == value
        else:
            same = got == value
        if not same:
            return f"airframe.{key}: file has {got!r}, expected {value!r}"
    return None
