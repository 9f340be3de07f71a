"""A family of quadrotor ODEs with physical parameters theta, written once for NumPy, CasADi
and PyTorch (like :func:`rampnet.quadrotor.dynamics.nominal_ode`; at the nominal theta it *is*
``nominal_ode``, to the bit).

theta (15, :data:`THETA_NAMES`), for any planar quadrotor:
  * ``thrust_scale`` a (-): every rotor's thrust per unit mass relative to the airframe's
    (a heavier vehicle, or weaker motors, gives a < 1);
  * ``efficiency`` e_i (4, -): relative per-rotor thrust efficiency (mean 1 by convention);
    rotor i pushes ``a e_i T_i`` and its drag torque follows its thrust (the airframe's mixer);
  * ``drag_linear`` k1 (3, N/(m/s)) and ``drag_quadratic`` k2 (3, N/(m/s)^2), body axes: the
    force ``-(k1 vb + k2 vb |vb|)`` per axis on the air-relative body velocity
    ``vb = R^T (v - wind)`` (rotor drag is linear in vb, parasitic drag quadratic);
  * ``wind`` (3, m/s, world): a constant wind;
  * ``inertia_scale`` s_J (-): inertia per unit mass relative to the airframe's (J -> s_J J).

Forces act on the airframe's mass m: the dynamics of a rigid body under thrust and drag
depend on mass, forces and inertia only through force / m and torque / J, so a mass change
is not identifiable apart from the thrust, drag and inertia per unit mass. A vehicle of mass
``mass_scale m``, motor efficiencies eff, drag k and inertia ``inertia_scale J`` flies as
theta = (mean(eff) / mass_scale, eff / mean(eff), k / mass_scale, wind,
inertia_scale / mass_scale) (:meth:`PhysicsParams.from_physical`, tested against a second
implementation). Inertia s_J J: ``(s_J J)^-1 (tau - w x s_J J w) = J^-1 (tau / s_J - w x J w)``,
so the body torque is divided by s_J before the rigid body of
:func:`rampnet.quadrotor.dynamics.rigid_body_derivative` (one set of rigid-body equations).

:data:`BOUNDS` (relative to the airframe: drag per kg of its mass) are the physically
plausible ranges an identification may reach; :class:`PhysicsParams` validates them.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np

from rampnet.errors import ConfigError
from rampnet.quadrotor.dynamics import NU, body_torque, rigid_body_derivative, split
from rampnet.quadrotor.params import Airframe
from rampnet.quadrotor.quaternion import quat_rotate_inverse

#: the entries of theta, in order
THETA_NAMES = ("thrust_scale", "eff0", "eff1", "eff2", "eff3", "k1x", "k1y", "k1z",
               "k2x", "k2y", "k2z", "wind_x", "wind_y", "wind_z", "inertia_scale")
NTHETA = len(THETA_NAMES)
#: the unit of each entry of theta (module doc; "-": a ratio)
THETA_UNITS = ("-", "-", "-", "-", "-", "N/(m/s)", "N/(m/s)", "N/(m/s)", "N/(m/s)^2",
               "N/(m/s)^2", "N/(m/s)^2", "m/s", "m/s", "m/s", "-")
#: theta of the airframe itself (nominal_ode)
NOMINAL_THETA = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1.0])
#: (m/s)^2 under the square root of the smooth |vb| = sqrt(vb^2 + eps) of the quadratic drag
ABS_EPS = 1e-6
#: physical ranges: (low, high) per entry; drag entries per kg of the airframe's mass
#: (1 N/(m/s) per kg: a 1 s^-1 deceleration per m/s, several times a typical rotor drag;
#: 0.5 N/(m/s)^2 per kg: a flat plate of ~1 m^2 per kg)
BOUNDS = {"thrust_scale": (0.5, 1.5), "eff": (0.6, 1.4), "k1": (0.0, 1.0), "k2": (0.0, 0.5),
          "wind": (-15.0, 15.0), "inertia_scale": (0.3, 3.0)}


def theta_bounds(frame: Airframe) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) (15,) of theta for ``frame`` (drag bounds scale with its mass)."""
    lo, hi = np.empty(NTHETA), np.empty(NTHETA)
    for i, name in enumerate(THETA_NAMES):
        key = name if name in BOUNDS else name[:4] if name.startswith("wind") else name[:3] \
            if name.startswith("eff") else name[:2]
        a, b = BOUNDS[key]
        scale = frame.mass if key in ("k1", "k2") else 1.0
        lo[i], hi[i] = a * scale, b * scale
    return lo, hi


def _is_float(a: Any) -> bool:
    return isinstance(a, (float, int, np.floating, np.integer))


def family_ode(x: Any, u: Any, frame: Airframe, theta: Sequence[Any]) -> Any:
    """dx/dt of the family at theta (15 scalars: floats, torch scalars or CasADi symbols).

    Args:
        x: state, (..., 13) NumPy/torch or (13, 1) CasADi.
        u: rotor thrust commands in N, (..., 4) or (4, 1).
        theta: :data:`THETA_NAMES` in order (module doc: units).
    Returns:
        dx/dt with the shape of ``x`` broadcast against ``u``; equal to ``nominal_ode`` at
        :data:`NOMINAL_THETA` (float terms that are exactly 0 or 1 are left out).
    """
    n = theta.shape[0] if type(theta).__module__.startswith("casadi") else len(theta)
    th = [theta[i] for i in range(n)]
    if len(th) != NTHETA:
        raise ConfigError("theta", len(th), f"{NTHETA} parameters {THETA_NAMES}")
    a, eff, k1, k2, wind, s_j = th[0], th[1:5], th[5:8], th[8:11], th[11:14], th[14]
    us = split(u, NU)
    thrusts = []
    for i in range(NU):
        c = a * eff[i]
        thrusts.append(us[i] if _is_float(c) and c == 1.0 else c * us[i])
    xs = split(x, 13)
    zero = 0.0 * us[0]
    drag = [zero, zero, zero]
    if not all(_is_float(k) and k == 0.0 for k in (*k1, *k2)):
        vrel = [xs[7 + i] if _is_float(wind[i]) and wind[i] == 0.0 else xs[7 + i] - wind[i]
                for i in range(3)]
        vb = quat_rotate_inverse(xs[3:7], vrel)
        for i in range(3):
            d = zero
            if not (_is_float(k1[i]) and k1[i] == 0.0):
                d = d + k1[i] * vb[i]
            if not (_is_float(k2[i]) and k2[i] == 0.0):
                d = d + k2[i] * vb[i] * (vb[i] * vb[i] + ABS_EPS) ** 0.5
            drag[i] = -d
    t0, t1, t2, t3 = thrusts
    force_body = (drag[0], drag[1], (t0 + t1 + t2 + t3) + drag[2])
    torque = body_torque(thrusts, frame)
    if not (_is_float(s_j) and s_j == 1.0):
        torque = [tq / s_j for tq in torque]
    like = x if not (type(u).__module__.startswith("casadi")
                     and not type(x).__module__.startswith("casadi")) else u
    return rigid_body_derivative(x, force_body, (zero, zero, zero), torque, frame, like=like)


def _vec(name: str, value, n: int) -> tuple[float, ...]:
    try:
        items = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"PhysicsParams.{name}", value, f"{n} finite numbers") from None
    if len(items) != n or not all(math.isfinite(v) for v in items):
        raise ConfigError(f"PhysicsParams.{name}", value, f"{n} finite numbers")
    return items


@dataclass(frozen=True)
class PhysicsParams:
    """theta as named physical values (module doc: units, gauge); validated finite.

    ``check_bounds(frame)`` refuses values outside :func:`theta_bounds`.
    """

    thrust_scale: float = 1.0
    efficiency: tuple = (1.0, 1.0, 1.0, 1.0)
    drag_linear: tuple = (0.0, 0.0, 0.0)
    drag_quadratic: tuple = (0.0, 0.0, 0.0)
    wind: tuple = (0.0, 0.0, 0.0)
    inertia_scale: float = 1.0

    def __post_init__(self) -> None:
        for name in ("thrust_scale", "inertia_scale"):
            v = getattr(self, name)
            if isinstance(v, bool) or not _is_float(v) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"PhysicsParams.{name}", v, "a finite number > 0")
            object.__setattr__(self, name, float(v))
        for name, n in (("efficiency", 4), ("drag_linear", 3), ("drag_quadratic", 3),
                        ("wind", 3)):
            object.__setattr__(self, name, _vec(name, getattr(self, name), n))

    def vector(self) -> np.ndarray:
        """theta (15,) in :data:`THETA_NAMES` order."""
        return np.array([self.thrust_scale, *self.efficiency, *self.drag_linear,
                         *self.drag_quadratic, *self.wind, self.inertia_scale])

    @classmethod
    def from_vector(cls, theta) -> "PhysicsParams":
        t = np.asarray(theta, dtype=np.float64).reshape(-1)
        if t.shape != (NTHETA,):
            raise ConfigError("theta", t.shape, f"({NTHETA},): {THETA_NAMES}")
        return cls(float(t[0]), tuple(t[1:5]), tuple(t[5:8]), tuple(t[8:11]), tuple(t[11:14]),
                   float(t[14]))

    @classmethod
    def from_physical(cls, mass_scale: float = 1.0, inertia_scale: float = 1.0,
                      efficiency: Sequence[float] = (1.0, 1.0, 1.0, 1.0),
                      drag_linear: Sequence[float] = (0.0, 0.0, 0.0),
                      drag_quadratic: Sequence[float] = (0.0, 0.0, 0.0),
                      wind: Sequence[float] = (0.0, 0.0, 0.0)) -> "PhysicsParams":
        """The theta a vehicle of ``mass_scale`` x the airframe's mass, absolute motor
        efficiencies, drag (N/(m/s), N/(m/s)^2), wind (m/s) and ``inertia_scale`` x its
        inertia flies as (the gauge of the module doc)."""
        eff = np.asarray(efficiency, dtype=np.float64)
        mean = float(eff.mean())
        return cls(mean / mass_scale, tuple(eff / mean),
                   tuple(np.asarray(drag_linear, dtype=np.float64) / mass_scale),
                   tuple(np.asarray(drag_quadratic, dtype=np.float64) / mass_scale),
                   tuple(wind), inertia_scale / mass_scale)

    @property
    def is_nominal(self) -> bool:
        return bool(np.array_equal(self.vector(), NOMINAL_THETA))

    def check_bounds(self, frame: Airframe) -> "PhysicsParams":
        lo, hi = theta_bounds(frame)
        for name, v, a, b in zip(THETA_NAMES, self.vector(), lo, hi):
            if not a <= v <= b:
                raise ConfigError(f"PhysicsParams.{name}", v, f"a value in [{a:g}, {b:g}]")
        return self

    def ode(self, x: Any, u: Any, frame: Airframe) -> Any:
        """:func:`family_ode` at these parameters (floats: compiled into CasADi as constants)."""
        return family_ode(x, u, frame, [float(v) for v in self.vector()])

    def to_dict(self) -> dict:
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> "PhysicsParams":
        if not isinstance(d, dict):
            raise ConfigError("physics", d, "a mapping of PhysicsParams fields")
        known = set(cls.__dataclass_fields__)
        bad = sorted(set(d) - known)
        if bad:
            raise ConfigError(f"PhysicsParams.{bad[0]}", d[bad[0]], f"one of {sorted(known)}")
        return cls(**d)

    def table(self) -> str:
        """Every entry as ``name=value unit (nominal value)``, comma-separated (the CLI's
        print after training), e.g. ``thrust_scale=0.9731 (nominal 1), ..., k1x=0.0412
        N/(m/s) (nominal 0)``; ratios ("-") carry no unit."""
        return ", ".join(
            f"{n}={v:.4g}{'' if unit == '-' else ' ' + unit} (nominal {nom:g})"
            for n, v, unit, nom in zip(THETA_NAMES, self.vector(), THETA_UNITS, NOMINAL_THETA))


__all__ = ["THETA_NAMES", "THETA_UNITS", "NTHETA", "NOMINAL_THETA", "BOUNDS", "ABS_EPS", "theta_bounds",
           "family_ode", "PhysicsParams"]
