"""Airframe parameters: any planar quadrotor (X, +, asymmetric arms), the Hummingbird by default.

Units: kg, m, N, s, rad.  Frames: body x forward, y left, z up (FLU); world z up, gravity
along -z.  Rotor i sits at ``rotor_positions[i] = (x_i, y_i)`` in the body plane and pushes
along body +z with thrust T_i; it spins about +z with sign ``rotor_spin[i]`` (+1 counter-
clockwise seen from above) and so puts a drag torque ``-rotor_spin[i] * k_drag * T_i`` on the
body about z.  The mixer (collective thrust and body torque from the four thrusts) is

    [F; tau_x; tau_y; tau_z] = M @ T,   M = [[1, 1, 1, 1], [y_i], [-x_i], [-k_drag s_i]],

i.e. tau = sum_i r_i x (0, 0, T_i) plus the rotors' drag torques.  The Hummingbird of paper
Table I / Eq. (8c) is the instance with x_i = L (1, -1, -1, 1), y_i = L (-1, -1, 1, 1),
s = (1, -1, 1, -1), L = 0.17 m (:func:`eq8c_positions`).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from functools import cached_property

import numpy as np

from rampnet.errors import ConfigError

GRAVITY = 9.81  # m/s^2 (docs/architecture.md; the paper's Eq. 8b writes 9.8: docs/deviations.md)
NROTORS = 4
#: the Hummingbird's Eq. (8c) offset L of each rotor along body x and y, m
HUMMINGBIRD_ARM = 0.17
#: condition number of the row-normalised mixer beyond which it counts as singular
MIXER_COND_MAX = 1e8


def eq8c_positions(arm_length: float) -> tuple[tuple[float, float], ...]:
    """Rotor positions (4, 2) in m of paper Eq. (8c)'s torque map with offset ``arm_length``
    along body x and y (rotor distance ``sqrt(2) * arm_length`` from the centre)."""
    a = float(arm_length)
    return ((a, -a), (-a, -a), (-a, a), (a, a))


def layout_positions(layout: str, arm_length: float) -> tuple[tuple[float, float], ...]:
    """Rotor positions (4, 2) in m of a symmetric layout, rotor distance ``arm_length``.

    ``"x"``: rotors at 45, 135, 225, 315 deg from body +x (front-left, back-left, back-right,
    front-right); ``"+"``: at 0, 90, 180, 270 deg (front, left, back, right); ``"eq8c"``: paper
    Eq. (8c) (:func:`eq8c_positions`, ``arm_length`` the offset along x and y).  Give
    ``rotor_positions`` explicitly for any other motor order or an asymmetric frame.
    """
    if not (isinstance(arm_length, (int, float)) and math.isfinite(arm_length) and arm_length > 0):
        raise ConfigError("Airframe.arm_length", arm_length, "a finite distance > 0 m")
    if layout == "eq8c":
        return eq8c_positions(arm_length)
    start = {"x": 45.0, "+": 0.0}.get(layout)
    if start is None:
        raise ConfigError("Airframe.layout", layout, "'x', '+' or 'eq8c' (or give rotor_positions)")
    ang = [math.radians(start + 90.0 * i) for i in range(NROTORS)]
    return tuple((arm_length * math.cos(a), arm_length * math.sin(a)) for a in ang)


#: the largest magnitude of any airframe number (a 401-digit integer mass overflowed float)
NUMBER_MAX = 1e9
#: the largest thrust-to-weight ratio of an airframe (racing quadrotors reach ~15; 1e308 N
#: rotors passed and the flight crashed in the solver)
MAX_THRUST_TO_WEIGHT = 100.0


def _number(name: str, value, ok, allowed: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not -NUMBER_MAX <= value <= NUMBER_MAX or not ok(value):  # nan fails the range
        shown = value if not isinstance(value, int) or abs(value) < 10**20 else \
            f"an integer of {len(str(abs(value)))} digits"
        raise ConfigError(f"Airframe.{name}", shown, f"{allowed}, |value| <= {NUMBER_MAX:g}")
    return float(value)


def _numbers(name: str, value, n: int, ok, allowed: str) -> tuple[float, ...]:
    try:
        items = tuple(value)
    except TypeError:
        raise ConfigError(f"Airframe.{name}", value, f"{n} numbers, {allowed}") from None
    if len(items) != n:
        raise ConfigError(f"Airframe.{name}", value, f"{n} numbers, {allowed}")
    return tuple(_number(name, v, ok, f"{n} numbers, {allowed}") for v in items)


@dataclass(frozen=True)
class Airframe:
    """Rigid-body and rotor constants of a planar quadrotor (module docstring: frames, mixer).

    Attributes:
        name: identifier stored in model files and datasets.
        mass: total mass m in kg.
        inertia: (Jxx, Jyy, Jzz) in kg m^2, the diagonal of the body inertia matrix.
        inertia_products: (Jxy, Jxz, Jyz) in kg m^2, its off-diagonal entries (0 = principal
            axes along the body axes).  J must be positive definite with moments that satisfy
            the triangle inequality (every rigid body's do).
        rotor_positions: ((x_i, y_i), ...) in m, body frame, 4 rotors (default: Eq. 8c).
        rotor_spin: (s_i) +1 / -1 per rotor, its spin about body +z (+1 counter-clockwise seen
            from above); two of each.
        k_drag: thrust-to-torque ratio in N m per N: rotor i's drag torque about body z is
            ``-s_i * k_drag * T_i``.
        rotor_constant: thrust per squared rotor speed, N/(rad/s)^2.
        max_rotor_speed: rad/s.
        rotor_max_thrust: (T_max,i) in N per rotor; None (default) = ``rotor_constant *
            max_rotor_speed^2`` for every rotor.
        motor_time_constant: s, first-order lag of a rotor's thrust to its command (0 = none);
            the plant applies it when its disturbances set no lag of their own.
        gravity: m/s^2.
    """

    name: str = "hummingbird"
    mass: float = 0.68 + 4 * 0.009
    inertia: tuple[float, float, float] = (0.007, 0.007, 0.012)
    inertia_products: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotor_positions: tuple[tuple[float, float], ...] = eq8c_positions(HUMMINGBIRD_ARM)
    rotor_spin: tuple[int, int, int, int] = (1, -1, 1, -1)
    k_drag: float = 8.06428e-05
    rotor_constant: float = 8.54858e-06
    max_rotor_speed: float = 838.0
    rotor_max_thrust: tuple[float, float, float, float] | None = None
    motor_time_constant: float = 0.0
    gravity: float = field(default=GRAVITY)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if not isinstance(self.name, str) or not self.name.strip():
            raise ConfigError("Airframe.name", self.name, "a non-empty string")
        for name in ("mass", "rotor_constant", "max_rotor_speed", "gravity"):
            set_(self, name, _number(name, getattr(self, name), lambda v: v > 0,
                                     "a finite number > 0"))
        set_(self, "k_drag", _number("k_drag", self.k_drag, lambda v: v >= 0,
                                     "a finite number >= 0 (N m per N; rotor_spin gives signs)"))
        set_(self, "motor_time_constant", _number(
            "motor_time_constant", self.motor_time_constant, lambda v: 0 <= v <= 1,
            "a number in [0, 1] s"))
        set_(self, "inertia", _numbers("inertia", self.inertia, 3, lambda v: v > 0,
                                       "each finite and > 0 (kg m^2)"))
        set_(self, "inertia_products", _numbers("inertia_products", self.inertia_products, 3,
                                                lambda v: True, "each finite (kg m^2)"))
        try:
            positions = tuple(tuple(p) for p in self.rotor_positions)
        except TypeError:
            positions = ()
        if len(positions) != NROTORS or any(len(p) != 2 for p in positions):
            raise ConfigError("Airframe.rotor_positions", self.rotor_positions,
                              "4 body-frame (x, y) pairs in m")
        set_(self, "rotor_positions", tuple(
            _numbers("rotor_positions", p, 2, lambda v: abs(v) <= 10, "finite, |x|, |y| <= 10 m")
            for p in positions))
        spin = tuple(self.rotor_spin) if isinstance(self.rotor_spin, (tuple, list)) else ()
        if len(spin) != NROTORS or any(s not in (1, -1) or isinstance(s, bool) for s in spin) \
                or sum(spin) != 0:
            raise ConfigError("Airframe.rotor_spin", self.rotor_spin,
                              "4 signs +1 / -1 (counter-clockwise / clockwise seen from "
                              "above), two of each")
        set_(self, "rotor_spin", tuple(int(s) for s in spin))
        if self.rotor_max_thrust is not None:
            set_(self, "rotor_max_thrust", _numbers(
                "rotor_max_thrust", self.rotor_max_thrust, NROTORS, lambda v: v > 0,
                "each finite and > 0 (N), or None"))
        self._check_inertia()
        self._check_mixer()
        hover = self.hover_thrusts
        ratio = float(self.max_thrusts.sum()) / (self.mass * self.gravity)
        if not ratio <= MAX_THRUST_TO_WEIGHT:
            raise ConfigError("Airframe.rotor_max_thrust", self.max_thrusts.tolist(),
                              f"rotors of at most {MAX_THRUST_TO_WEIGHT:g} x the weight in all "
                              f"(thrust-to-weight {ratio:.3g} for a {self.mass:g} kg vehicle)")
        if (hover <= 0).any() or (hover > self.max_thrusts).any():
            raise ConfigError("Airframe.mass", self.mass,
                              f"a mass the rotors can hold in hover (hover thrusts "
                              f"{np.round(hover, 4).tolist()} N against rotor_max_thrust "
                              f"{np.round(self.max_thrusts, 4).tolist()} N)")

    def _check_inertia(self) -> None:
        moments = np.linalg.eigvalsh(self.inertia_matrix)
        if moments.min() <= 0:
            raise ConfigError("Airframe.inertia_products", self.inertia_products,
                              "products that keep the inertia matrix positive definite")
        a, b, c = np.sort(moments)
        if a + b < c * (1 - 1e-9):
            raise ConfigError("Airframe.inertia", self.inertia,
                              f"moments that satisfy the triangle inequality (principal moments "
                              f"{a:.4g} + {b:.4g} < {c:.4g}: no rigid body has these)")

    def _check_mixer(self) -> None:
        m = self.mixer
        if self.k_drag == 0:
            raise ConfigError("Airframe.k_drag", self.k_drag,
                              "a thrust-to-torque ratio > 0 (with 0 the rotors cannot make yaw "
                              "torque: the mixer is singular)")
        if np.linalg.matrix_rank(_unit_rows(m[:3]), tol=1e-8) < 3:
            raise ConfigError("Airframe.rotor_positions", self.rotor_positions,
                              "positions that give roll and pitch torque independently of "
                              "thrust (these are collinear or symmetric about a line through "
                              "the centre in the wrong way: singular mixer)")
        if np.linalg.cond(_unit_rows(m)) > MIXER_COND_MAX:
            raise ConfigError("Airframe.rotor_spin", self.rotor_spin,
                              "spin directions whose yaw torques are independent of thrust, roll "
                              "and pitch (with these rotor_positions the mixer is singular: "
                              "usually diagonal rotors must spin the same way)")

    # --- derived -------------------------------------------------------------------------
    @cached_property
    def mixer(self) -> np.ndarray:
        """M (4, 4): [collective thrust N; body torque N m] = M @ rotor thrusts (N)."""
        xy = np.asarray(self.rotor_positions, dtype=np.float64)
        spin = np.asarray(self.rotor_spin, dtype=np.float64)
        return np.vstack([np.ones(NROTORS), xy[:, 1], -xy[:, 0], -self.k_drag * spin])

    @cached_property
    def inertia_matrix(self) -> np.ndarray:
        """J (3, 3) in kg m^2, body frame."""
        jx, jy, jz = self.inertia
        jxy, jxz, jyz = self.inertia_products
        return np.array([[jx, jxy, jxz], [jxy, jy, jyz], [jxz, jyz, jz]])

    @property
    def principal_axes(self) -> bool:
        """True when J is diagonal (no products of inertia)."""
        return not any(self.inertia_products)

    @property
    def max_thrusts(self) -> np.ndarray:
        """Largest thrust of each rotor (4,) in N."""
        if self.rotor_max_thrust is not None:
            return np.asarray(self.rotor_max_thrust, dtype=np.float64)
        return np.full(NROTORS, self.rotor_constant * self.max_rotor_speed**2)

    @property
    def max_thrust(self) -> float:
        """Largest thrust of any rotor in N (the per-rotor bounds: :attr:`max_thrusts`)."""
        if self.rotor_max_thrust is not None:
            return float(max(self.rotor_max_thrust))
        return self.rotor_constant * self.max_rotor_speed**2

    @property
    def hover_thrust(self) -> float:
        """Mean rotor thrust in N that holds hover (m g / 4)."""
        return self.mass * self.gravity / 4.0

    @cached_property
    def hover_thrusts(self) -> np.ndarray:
        """Rotor thrusts (4,) in N holding hover: zero torque, collective m g (equal, m g / 4,
        on a layout whose centre of thrust is the centre of mass)."""
        mg = self.mass * self.gravity
        u = np.linalg.solve(self.mixer, np.array([mg, 0.0, 0.0, 0.0]))
        equal = np.full(NROTORS, mg / 4.0)
        # a symmetric layout's solve differs from m g / 4 by rounding only: keep the exact value
        return equal if np.allclose(u, equal, rtol=1e-12, atol=0.0) else u

    @property
    def arm_lengths(self) -> np.ndarray:
        """Distance (4,) of each rotor from the centre of mass, m."""
        return np.hypot(*np.asarray(self.rotor_positions, dtype=np.float64).T)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["rotor_positions"] = [list(p) for p in self.rotor_positions]
        for key in ("inertia", "inertia_products", "rotor_spin", "rotor_max_thrust"):
            if d[key] is not None:
                d[key] = list(d[key])
        return d

    @classmethod
    def from_dict(cls, data: dict) -> "Airframe":
        """An airframe from :meth:`to_dict`'s form, or from a file written before rotor
        positions existed (``arm_length`` = Eq. 8c's offset); unknown keys are ignored."""
        if not isinstance(data, dict):
            raise ConfigError("airframe", data, "a mapping of Airframe fields")
        known = {k: data[k] for k in (f.name for f in fields(cls)) if k in data}
        if "rotor_positions" not in known and "arm_length" in data:
            known["rotor_positions"] = eq8c_positions(
                _number("arm_length", data["arm_length"], lambda v: v > 0, "a finite number > 0"))
        for key in ("inertia", "inertia_products", "rotor_spin", "rotor_max_thrust"):
            if isinstance(known.get(key), list):
                known[key] = tuple(known[key])
        if isinstance(known.get("rotor_positions"), list):
            known["rotor_positions"] = tuple(tuple(p) if isinstance(p, list) else p
                                             for p in known["rotor_positions"])
        return cls(**known)


def _unit_rows(m: np.ndarray) -> np.ndarray:
    """Rows scaled to unit norm (a zero row stays zero), so a rank test ignores units."""
    norms = np.linalg.norm(m, axis=1, keepdims=True)
    return np.divide(m, norms, out=np.zeros_like(m), where=norms > 0)


def hummingbird() -> Airframe:
    """AscTec Hummingbird of paper Table I (= RotorS ``hummingbird.xacro``), Eq. (8c) mixer."""
    return Airframe()


def airframe_mismatch(expected: Airframe, stored: dict) -> str | None:
    """A message naming the first airframe field that differs, or None when they agree.

    ``stored`` is read as :meth:`Airframe.from_dict` reads it (files from before rotor
    positions existed compare by their Eq. 8c layout); one that is no airframe at all is a
    mismatch of its own.
    """
    try:
        got_frame = Airframe.from_dict(stored)
    except (ConfigError, TypeError) as exc:
        return f"airframe: the file's is invalid ({exc})"
    want, got = expected.to_dict(), got_frame.to_dict()
    diffs = [f"airframe.{key}: file has {got.get(key)!r}, expected {value!r}"
             for key, value in want.items() if _differs(value, got.get(key))]
    return "; ".join(diffs) if diffs else None


def airframe_differences(a: Airframe, b: Airframe) -> list[str]:
    """The fields in which ``b`` differs from ``a``, each as ``"field: a -> b"``."""
    da, db = a.to_dict(), b.to_dict()
    return [f"{k}: {da[k]!r} -> {db[k]!r}" for k in da if _differs(da[k], db.get(k))]


def _differs(want, got) -> bool:
    if isinstance(want, (tuple, list)):
        if not isinstance(got, (tuple, list)) or len(got) != len(want):
            return True
        return any(_differs(a, b) for a, b in zip(want, got))
    if isinstance(want, float):
        return not (isinstance(got, (int, float)) and float(got) == want)
    return got != want
