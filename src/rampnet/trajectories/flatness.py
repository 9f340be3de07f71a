"""Differential flatness of the Eq. (8) quadrotor: full reference from p(t) and its derivatives.

Inputs are the flat outputs p (world, m), its derivatives v, a, jerk, snap (K, 3) and yaw held at
0.  Outputs attitude q ([w, x, y, z], body->world), body rates w (rad/s), and feed-forward rotor
thrusts u (N) that make ``nominal_ode(state, u)`` reproduce a and the attitude motion exactly.

Steps (all exact, float64, vectorised over K samples):
  1. specific thrust vector t = a + g e_z, collective thrust F = m |t|, z_b = t / |t|;
  2. rotation R = [x_b y_b z_b] for the chosen attitude convention (see :data:`ATTITUDES`);
     R, dR/dt and d2R/dt2 are carried as order-2 jets (value, 1st and 2nd time derivative),
     seeded by (t, jerk, snap), so no closed-form body-rate formula has to be trusted;
  3. [w]x = R^T dR/dt and [dw/dt]x = skew(R^T d2R/dt2) (R'^T R' is symmetric);
  4. body torque tau = J dw/dt + w x J w (the Euler equation of ``rigid_body_derivative``);
  5. rotor thrusts u = M^{-1} [F; tau], M the airframe's mixer (:attr:`rampnet.quadrotor.
     Airframe.mixer`, defined in one place; Eq. (8c) for the Hummingbird).
"""
from __future__ import annotations

import numpy as np

from rampnet.errors import ConfigError
from rampnet.quadrotor.dynamics import mixer_matrix
from rampnet.quadrotor.params import Airframe
from rampnet.quadrotor.quaternion import rotation_to_quaternion

#: Attitude conventions for "yaw held at 0":
#:  * ``"yaw"``: ZYX (aerospace) yaw angle psi = 0 at all times: x_b stays in the world x-z plane
#:    (Faessler et al. construction, x_b = normalize(e_y x z_b)).
#:  * ``"twist"``: zero twist, the body is the minimal ("tilt-only") rotation taking e_z to z_b,
#:    R = I + [k]x + [k]x^2 / (1 + c) with k = e_z x z_b, c = z_b . e_z.  Its ZYX yaw is only
#:    approximately 0, but on a circle at constant speed its yaw acceleration is 0, so it needs
#:    no yaw torque (which Eq. (8c) makes very expensive: k_drag = 8.06e-5 N m per N).
#:  * ``"free"``: heading left free so that the body z rate is 0 at all times (chi integrated
#:    from the tilt-only frame's z rate): no yaw torque at all (tau_z = 0 for Jx = Jy); the
#:    heading drifts by the geometric phase of the tilt (2 pi (1 - cos tilt) per circle lap).
ATTITUDES = ("yaw", "twist", "free")


class _Jet:
    """Value and first two time derivatives of an array: d[0] = f, d[1] = f', d[2] = f''."""

    __slots__ = ("d0", "d1", "d2")

    def __init__(self, d0, d1, d2):
        self.d0, self.d1, self.d2 = d0, d1, d2

    def __add__(self, o):
        if isinstance(o, _Jet):
            return _Jet(self.d0 + o.d0, self.d1 + o.d1, self.d2 + o.d2)
        return _Jet(self.d0 + o, self.d1, self.d2)

    __radd__ = __add__

    def __neg__(self):
        return _Jet(-self.d0, -self.d1, -self.d2)

    def __sub__(self, o):
        return self + (-o)

    def __rsub__(self, o):
        return (-self) + o

    def __mul__(self, o):
        if isinstance(o, _Jet):
            return _Jet(
                self.d0 * o.d0,
                self.d1 * o.d0 + self.d0 * o.d1,
                self.d2 * o.d0 + 2.0 * self.d1 * o.d1 + self.d0 * o.d2,
            )
        return _Jet(self.d0 * o, self.d1 * o, self.d2 * o)

    __rmul__ = __mul__

    def reciprocal(self):
        h0 = 1.0 / self.d0
        h1 = -self.d1 * h0 * h0
        h2 = (2.0 * self.d1 * self.d1 - self.d0 * self.d2) * h0 * h0 * h0
        return _Jet(h0, h1, h2)

    def __truediv__(self, o):
        if isinstance(o, _Jet):
            return self * o.reciprocal()
        return self * (1.0 / o)

    def cos(self):
        c, s = np.cos(self.d0), np.sin(self.d0)
        return _Jet(c, -s * self.d1, -c * self.d1 * self.d1 - s * self.d2)

    def sin(self):
        c, s = np.cos(self.d0), np.sin(self.d0)
        return _Jet(s, c * self.d1, -s * self.d1 * self.d1 + c * self.d2)

    def sqrt(self):
        h0 = np.sqrt(self.d0)
        h1 = self.d1 / (2.0 * h0)
        h2 = (self.d2 - 2.0 * h1 * h1) / (2.0 * h0)
        return _Jet(h0, h1, h2)


def _cross(a: list, b: list) -> list:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _normalize(v: list) -> list:
    inv = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().reciprocal()
    return [c * inv for c in v]


def _tilt_frame(a, jerk, snap, g: float, attitude: str) -> tuple[list, list, list]:
    """Jets of the body axes x_b, y_b, z_b (each a list of 3 component jets)."""
    t = [_Jet(a[:, i] + (g if i == 2 else 0.0), jerk[:, i], snap[:, i]) for i in range(3)]
    zb = _normalize(t)
    if attitude == "yaw":
        xb = _normalize([zb[2], 0.0 * zb[0], -zb[0]])  # e_y x z_b = (z_bz, 0, -z_bx)
        yb = _cross(zb, xb)
    else:  # tilt-only: R = I + [k]x + [k]x^2/(1+c), k = e_z x z_b = (-z_by, z_bx, 0)
        zx, zy, zz = zb
        f = (zz + 1.0).reciprocal()
        xb = [1.0 - zx * zx * f, -(zx * zy * f), -zx]
        yb = [-(zx * zy * f), 1.0 - zy * zy * f, -zy]
    return xb, yb, zb


def _rates(cols, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """R (K, 3, 3), body rates w and angular accelerations dw/dt (K, 3) from axis jets."""

    def mat(order: str) -> np.ndarray:
        out = np.empty((k, 3, 3))
        for j, col in enumerate(cols):
            for i, c in enumerate(col):
                out[:, i, j] = np.broadcast_to(getattr(c, order), (k,))
        return out

    r0, r1, r2 = mat("d0"), mat("d1"), mat("d2")
    s1 = np.einsum("kji,kjl->kil", r0, r1)  # R^T R' = [w]x
    s2 = np.einsum("kji,kjl->kil", r0, r2)  # its skew part = [dw/dt]x (R'^T R' is symmetric)

    def vee(s: np.ndarray) -> np.ndarray:
        return 0.5 * np.stack([s[:, 2, 1] - s[:, 1, 2], s[:, 0, 2] - s[:, 2, 0],
                               s[:, 1, 0] - s[:, 0, 1]], axis=-1)

    return r0, vee(s1), vee(s2)


def tilt_yaw_rate(a: np.ndarray, jerk: np.ndarray, snap: np.ndarray, g: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Body z rate (K,) and its derivative (K,) of the tilt-only frame (``attitude="twist"``)."""
    _, w, dw = _rates(_tilt_frame(a, jerk, snap, g, "twist"), a.shape[0])
    return w[:, 2], dw[:, 2]


def flat_to_reference(
    a: np.ndarray, jerk: np.ndarray, snap: np.ndarray, airframe: Airframe,
    attitude: str = "yaw", heading: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Attitude, body rates and rotor thrusts from the flat outputs' derivatives.

    Args:
        a, jerk, snap: (K, 3) world-frame acceleration (m/s^2), jerk (m/s^3), snap (m/s^4).
        airframe: mass, inertia, gravity and the Eq. (8c) mixer.
        attitude: one of :data:`ATTITUDES`.
        heading: ``attitude="free"`` only: (K,) angle chi (rad) of the body about z_b relative to
            the tilt-only frame, chi(t) = -int_0^t w_z,tilt (the caller integrates it); its rate and
            acceleration are taken here from the flat outputs so that w_z = 0 exactly.
    Returns:
        q (K, 4) [w, x, y, z] body->world, w (K, 3) body rates rad/s, u (K, 4) rotor thrusts N.
    """
    if attitude not in ATTITUDES:
        raise ConfigError("attitude", attitude, f"one of {', '.join(map(repr, ATTITUDES))}")
    a = np.asarray(a, dtype=np.float64)
    jerk = np.asarray(jerk, dtype=np.float64)
    snap = np.asarray(snap, dtype=np.float64)
    k, g = a.shape[0], airframe.gravity
    cols = _tilt_frame(a, jerk, snap, g, attitude)
    if attitude == "free":
        if heading is None or np.shape(heading) != (k,):
            raise ConfigError("heading", None if heading is None else np.shape(heading),
                              f"an array of shape ({k},) for attitude='free'")
        _, w_t, dw_t = _rates(cols, k)
        chi = _Jet(np.asarray(heading, dtype=np.float64), -w_t[:, 2], -dw_t[:, 2])
        c, s = chi.cos(), chi.sin()
        xt, yt, zb = cols
        cols = ([c * xt[i] + s * yt[i] for i in range(3)],
                [c * yt[i] - s * xt[i] for i in range(3)], zb)
    r0, w, dw = _rates(cols, k)
    if airframe.principal_axes:
        jdiag = np.asarray(airframe.inertia)
        tau = jdiag * dw + np.cross(w, jdiag * w)
    else:
        jm = airframe.inertia_matrix
        tau = dw @ jm.T + np.cross(w, w @ jm.T)
    collective = airframe.mass * np.linalg.norm(a + np.array([0.0, 0.0, g]), axis=-1)
    rhs = np.concatenate([collective[:, None], tau], axis=-1)
    u = np.linalg.solve(mixer_matrix(airframe), rhs.T).T
    return rotation_to_quaternion(r0), w, u
