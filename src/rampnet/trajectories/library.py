"""Circle, lemniscate and seeded random references with a smooth speed profile.

Every path is a closed Fourier curve p(theta) = c + sum_n A_n cos(n theta) + B_n sin(n theta)
(circle: n = 1; Gerono lemniscate: n = 1, 2; random: n = 1..4 with seeded coefficients), so its
theta-derivatives up to order 4 are exact.  The phase is theta(t) = s(t) / L, where s(t) is the
"arc length" of the speed profile (ds/dt = speed profile) and L = max_theta |dp/dtheta|, so the
peak speed over the path equals the profile's cruise speed exactly (for the circle, s is the
true arc length).  Time derivatives up to snap follow by Faa di Bruno's formula.
"""
from __future__ import annotations

import inspect
import math
import re
from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.polynomial import Polynomial

from rampnet.errors import ConfigError, ShapeError
from rampnet.importspec import call_user, load_object
from rampnet.quadrotor.params import Airframe
from rampnet.trajectories.base import ReferenceSample, Trajectory
from rampnet.trajectories.flatness import ATTITUDES, flat_to_reference, tilt_yaw_rate

#: Attitude convention used unless one is given (see ``flatness.ATTITUDES``).
DEFAULT_ATTITUDE = "free"
#: Hold at rest after the ramp-down, s.
HOLD_TIME = 1.0
#: Minimum hover height accepted, m.
MIN_HEIGHT = 0.2
#: Default ramp time is max(MIN_RAMP_TIME, speed / RAMP_ACCEL).
MIN_RAMP_TIME = 2.0
RAMP_ACCEL = 1.0  # m/s^2 (mean tangential acceleration of the ramp; peak is 35/16 of it)
#: Default cruise time is one lap at cruise speed, clipped to [CRUISE_MIN, CRUISE_MAX] s.
CRUISE_MIN, CRUISE_MAX = 10.0, 15.0

# 7th-order smoothstep S(x) = 35x^4 - 84x^5 + 70x^6 - 20x^7: S', S'', S''' vanish at x = 0, 1, so
# speed, tangential acceleration, jerk and snap are continuous (the feed-forward thrusts too).
_S = Polynomial([0, 0, 0, 0, 35, -84, 70, -20])
_S_INT = _S.integ()  # int_0^x S, = 1/2 at x = 1
_S_D = [_S.deriv(k) for k in (1, 2, 3)]


# ----------------------------------------------------------------------------------- validation
def _number(field: str, value, minimum: float = 0.0, strict: bool = True) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if ok:
        value = float(value)
        ok = math.isfinite(value) and (value > minimum if strict else value >= minimum)
    if not ok:
        op = ">" if strict else ">="
        raise ConfigError(field, value, f"a finite number {op} {minimum:g}")
    return value


def _attitude(value) -> str:
    if value not in ATTITUDES:
        raise ConfigError("attitude", value, f"one of {', '.join(map(repr, ATTITUDES))}")
    return value


# ---------------------------------------------------------------------------------- speed profile
@dataclass(frozen=True)
class SpeedProfile:
    """Speed along the path: ramp 0 -> speed, cruise, ramp speed -> 0, hold (all in s, m/s)."""

    speed: float
    ramp_time: float
    cruise_time: float
    hold_time: float = HOLD_TIME

    @property
    def duration(self) -> float:
        return 2 * self.ramp_time + self.cruise_time + self.hold_time

    def arc(self, t: np.ndarray) -> np.ndarray:
        """(5, K): s(t) and its time derivatives 1..4 (m, m/s, m/s^2, m/s^3, m/s^4)."""
        v, tr = self.speed, self.ramp_time
        t1, t2 = tr, tr + self.cruise_time
        t3 = t2 + tr
        out = np.zeros((5,) + t.shape)
        up = t < t1
        cr = (t >= t1) & (t < t2)
        dn = (t >= t2) & (t < t3)
        hd = t >= t3
        s_t1 = 0.5 * v * tr
        s_t2 = s_t1 + v * self.cruise_time
        x = t[up] / tr
        out[0, up] = v * tr * _S_INT(x)
        out[1, up] = v * _S(x)
        for k in range(3):
            out[2 + k, up] = v / tr ** (k + 1) * _S_D[k](x)
        out[0, cr] = s_t1 + v * (t[cr] - t1)
        out[1, cr] = v
        x = (t[dn] - t2) / tr
        out[0, dn] = s_t2 + v * tr * (x - _S_INT(x))
        out[1, dn] = v * (1.0 - _S(x))
        for k in range(3):
            out[2 + k, dn] = -v / tr ** (k + 1) * _S_D[k](x)
        out[0, hd] = s_t2 + s_t1
        return out


def default_ramp_time(speed: float) -> float:
    """The default ramp time, s: ``max(MIN_RAMP_TIME, speed / RAMP_ACCEL)`` (2 s up to 2 m/s)."""
    return max(MIN_RAMP_TIME, _number("speed", speed) / RAMP_ACCEL)


def default_cruise_time(lap_time: float) -> float:
    """The default cruise time, s: one lap (``lap_time`` s at cruise speed) clipped to
    [CRUISE_MIN, CRUISE_MAX] = [10, 15] s."""
    return min(max(_number("lap_time", lap_time), CRUISE_MIN), CRUISE_MAX)


def _ramp(speed: float, ramp_time) -> float:
    if ramp_time is None:
        return default_ramp_time(speed)
    return _number("ramp_time", ramp_time)


def speed_profile(speed: float, lap_time: float, ramp_time: float | None = None,
                  duration: float | None = None) -> SpeedProfile:
    """The rules every built-in reference uses, for your own trajectory too.

    Args:
        speed: cruise (peak) speed, m/s.
        lap_time: time of one lap of the path at ``speed``, s (sets the default cruise).
        ramp_time: s; None -> :func:`default_ramp_time` (``max(2 s, speed / 1 m/s^2)``).
        duration: total flight time, s; None -> 2 ramps + :func:`default_cruise_time` + the
            1 s hold; given, it must be at least 2 ramps + the hold (ConfigError otherwise).
    """
    speed = _number("speed", speed)
    ramp = _ramp(speed, ramp_time)
    if duration is None:
        cruise = default_cruise_time(lap_time)
    else:
        duration = _number("duration", duration)
        least = 2 * ramp + HOLD_TIME
        if duration < least - 1e-12:
            raise ConfigError(
                "duration", duration,
                f"a finite number >= 2 * ramp_time + hold = 2 * {ramp:g} + {HOLD_TIME:g} "
                f"= {least:g} s",
            )
        cruise = max(duration - least, 0.0)
    return SpeedProfile(speed=speed, ramp_time=ramp, cruise_time=cruise)


# ------------------------------------------------------------------------------------ Fourier path
@dataclass(frozen=True, eq=False)
class FourierPath:
    """p(theta) = offset + sum_n A[n] cos(f[n] theta) + B[n] sin(f[n] theta), A, B (N, 3) in m."""

    offset: np.ndarray
    freqs: np.ndarray
    A: np.ndarray
    B: np.ndarray

    def derivatives(self, theta: np.ndarray, order: int = 4) -> np.ndarray:
        """(order + 1, K, 3): d^k p / d theta^k for k = 0..order."""
        nt = np.outer(theta, self.freqs)
        c, s = np.cos(nt), np.sin(nt)
        # d^k/dth^k cos(n th) = n^k (cos, -sin, -cos, sin)[k % 4]; sin: (sin, cos, -sin, -cos)
        cos_terms = (c, -s, -c, s)
        sin_terms = (s, c, -s, -c)
        out = np.empty((order + 1, theta.shape[0], 3))
        for k in range(order + 1):
            nk = self.freqs ** k
            out[k] = (cos_terms[k % 4] * nk) @ self.A + (sin_terms[k % 4] * nk) @ self.B
        out[0] += self.offset
        return out

    def shifted(self, phi: float) -> "FourierPath":
        """The same curve with theta -> theta + phi."""
        cp, sp = np.cos(self.freqs * phi)[:, None], np.sin(self.freqs * phi)[:, None]
        return FourierPath(self.offset, self.freqs, self.A * cp + self.B * sp,
                           self.B * cp - self.A * sp)


def _compose(dp: np.ndarray, th: np.ndarray) -> np.ndarray:
    """Faa di Bruno: time derivatives 0..4 of p(theta(t)) from dp (5, K, 3), th (5, K)."""
    t1, t2, t3, t4 = (th[k][:, None] for k in (1, 2, 3, 4))
    p0, p1, p2, p3, p4 = dp
    return np.stack([
        p0,
        p1 * t1,
        p2 * t1**2 + p1 * t2,
        p3 * t1**3 + 3 * p2 * t1 * t2 + p1 * t3,
        p4 * t1**4 + 6 * p3 * t1**2 * t2 + p2 * (3 * t2**2 + 4 * t1 * t3) + p1 * t4,
    ])


class PathTrajectory(Trajectory):
    """A Fourier path flown with a :class:`SpeedProfile`; phase theta = s(t) / phase_length."""

    def __init__(self, name: str, path: FourierPath, phase_length: float,
                 profile: SpeedProfile, attitude: str = DEFAULT_ATTITUDE) -> None:
        self.name = name
        self.path = path
        self.phase_length = float(phase_length)
        self.profile = profile
        self.attitude = _attitude(attitude)
        self.duration = profile.duration
        self.metric_start = profile.ramp_time
        self.max_speed = profile.speed

    def flat_outputs(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Clipped times (K,) and (5, K, 3): position and its derivatives up to snap."""
        t = np.asarray(t, dtype=np.float64)
        if t.ndim > 1:
            raise ShapeError("t", t.shape, "a scalar or (K,)")
        t = np.atleast_1d(t)
        if not np.isfinite(t).all():
            raise ConfigError("t", t[~np.isfinite(t)][0], "finite times in s")
        t = np.clip(t, 0.0, self.duration)
        theta = self.profile.arc(t) / self.phase_length
        return t, _compose(self.path.derivatives(theta[0]), theta)

    # heading table of attitude="free": chi(t) = -int_0^t w_z,tilt, on nodes HEADING_STEP apart,
    # integrated by 8-point Gauss-Legendre per interval and read back by quintic Hermite
    # interpolation from (chi, chi', chi'') at both nodes (error ~ 1e-13 rad).
    HEADING_STEP = 0.02
    _GL = np.polynomial.legendre.leggauss(8)

    def _heading_nodes(self, g: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        cache = self.__dict__.setdefault("_heading_cache", {})
        if g not in cache:
            n = max(1, math.ceil(self.duration / self.HEADING_STEP))
            h = self.duration / n
            nodes = np.arange(n + 1) * h
            x, wts = self._GL
            quad_t = (nodes[:-1, None] + 0.5 * h * (x + 1.0)).ravel()
            _, d = self.flat_outputs(quad_t)
            rate, _ = tilt_yaw_rate(d[2], d[3], d[4], g)
            steps = -(rate.reshape(n, -1) @ wts) * 0.5 * h
            chi = np.concatenate([[0.0], np.cumsum(steps)])
            _, d = self.flat_outputs(nodes)
            rate, acc = tilt_yaw_rate(d[2], d[3], d[4], g)
            cache[g] = (chi, -rate, -acc, h)
        return cache[g]

    def heading(self, t: np.ndarray, g: float) -> np.ndarray:
        """attitude="free": angle chi(t) (rad) about z_b relative to the tilt-only frame."""
        chi, d1, d2, h = self._heading_nodes(g)
        i = np.clip(np.floor(t / h).astype(int), 0, chi.shape[0] - 2)
        s = t / h - i
        s2, s3 = s * s, s * s * s
        s4, s5 = s3 * s, s3 * s2
        h0 = 1 - 10 * s3 + 15 * s4 - 6 * s5
        h1 = s - 6 * s3 + 8 * s4 - 3 * s5
        h2 = 0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5
        h3 = 0.5 * s3 - s4 + 0.5 * s5
        h4 = -4 * s3 + 7 * s4 - 3 * s5
        h5 = 10 * s3 - 15 * s4 + 6 * s5
        return (chi[i] * h0 + h * d1[i] * h1 + h * h * d2[i] * h2
                + h * h * d2[i + 1] * h3 + h * d1[i + 1] * h4 + chi[i + 1] * h5)

    def sample(self, t: np.ndarray | float, airframe: Airframe) -> ReferenceSample:
        t, d = self.flat_outputs(t)
        heading = self.heading(t, airframe.gravity) if self.attitude == "free" else None
        q, w, u = flat_to_reference(d[2], d[3], d[4], airframe, self.attitude, heading)
        return ReferenceSample(t=t, p=d[0], v=d[1], a=d[2], q=q, w=w, u=u)

    def _common(self) -> dict:
        return {"duration": self.duration, "ramp_time": self.profile.ramp_time,
                "attitude": self.attitude}


class Circle(PathTrajectory):
    """Circle of ``radius`` about (0, 0, height), counter-clockwise, starting at (radius, 0, h)."""

    def __init__(self, radius: float = 3.0, speed: float = 1.0, height: float = 1.0,
                 duration: float | None = None, ramp_time: float | None = None,
                 attitude: str = DEFAULT_ATTITUDE) -> None:
        self.radius = _number("radius", radius)
        speed = _number("speed", speed)
        self.height = _number("height", height, MIN_HEIGHT, strict=False)
        path = FourierPath(np.array([0.0, 0.0, self.height]), np.array([1.0]),
                           np.array([[self.radius, 0.0, 0.0]]), np.array([[0.0, self.radius, 0.0]]))
        profile = speed_profile(speed, 2 * math.pi * self.radius / speed, ramp_time, duration)
        super().__init__("circle", path, self.radius, profile, attitude)

    @property
    def centre(self) -> np.ndarray:
        return np.array([0.0, 0.0, self.height])

    @property
    def label(self) -> str:
        return f"circle r={self.radius:g} m at {self.max_speed:g} m/s"

    def to_dict(self) -> dict:
        return {"name": self.name, "radius": self.radius, "speed": self.max_speed,
                "height": self.height, **self._common()}


class Lemniscate(PathTrajectory):
    """Gerono figure-eight x = r sin(th), y = (r/2) sin(2 th), z = h, starting at its centre.

    ``radius`` is the half width (x in [-r, r], y in [-r/2, r/2]).  The speed is largest (equal
    to ``speed``) at the crossing, ``speed``/sqrt(2) at the two tips and smallest,
    ``speed`` sqrt(7/32) = 0.468 ``speed``, where cos^2(th) = 3/8.
    """

    def __init__(self, radius: float = 3.0, speed: float = 1.0, height: float = 1.0,
                 duration: float | None = None, ramp_time: float | None = None,
                 attitude: str = DEFAULT_ATTITUDE) -> None:
        self.radius = _number("radius", radius)
        speed = _number("speed", speed)
        self.height = _number("height", height, MIN_HEIGHT, strict=False)
        r = self.radius
        path = FourierPath(np.array([0.0, 0.0, self.height]), np.array([1.0, 2.0]),
                           np.zeros((2, 3)), np.array([[r, 0.0, 0.0], [0.0, r / 2, 0.0]]))
        length = math.sqrt(2.0) * r  # max |dp/dth|^2 = r^2 cos^2 th + r^2 cos^2 2th = 2 r^2
        profile = speed_profile(speed, 2 * math.pi * length / speed, ramp_time, duration)
        super().__init__("lemniscate", path, length, profile, attitude)

    @property
    def label(self) -> str:
        return f"lemniscate r={self.radius:g} m at {self.max_speed:g} m/s"

    def to_dict(self) -> dict:
        return {"name": self.name, "radius": self.radius, "speed": self.max_speed,
                "height": self.height, **self._common()}


class Ellipse(PathTrajectory):
    """Ellipse about (cx, cy, height), semi-axes ``radius`` (x) and ``aspect * radius`` (y),
    counter-clockwise from (cx + radius, cy, h). Peak speed ``speed`` (at the ends of the minor
    axis). A shape and a centre that dataset D (circles about the origin) never flies."""

    def __init__(self, radius: float = 3.0, speed: float = 1.0, height: float = 1.0,
                 aspect: float = 0.5, centre: tuple = (0.0, 0.0),
                 duration: float | None = None, ramp_time: float | None = None,
                 attitude: str = DEFAULT_ATTITUDE) -> None:
        self.radius = _number("radius", radius)
        speed = _number("speed", speed)
        self.height = _number("height", height, MIN_HEIGHT, strict=False)
        self.aspect = _number("aspect", aspect)
        if self.aspect > 1.0:
            raise ConfigError("aspect", aspect, "a ratio of the semi-axes in (0, 1]")
        try:
            cx, cy = (float(c) for c in centre)
        except (TypeError, ValueError):
            raise ConfigError("centre", centre, "two numbers (x, y) in m") from None
        if not (math.isfinite(cx) and math.isfinite(cy) and abs(cx) <= 1e4 and abs(cy) <= 1e4):
            raise ConfigError("centre", centre, "two finite numbers within +-1e4 m")
        self.centre_xy = (cx, cy)
        r, b = self.radius, self.aspect * self.radius
        path = FourierPath(np.array([cx, cy, self.height]), np.array([1.0]),
                           np.array([[r, 0.0, 0.0]]), np.array([[0.0, b, 0.0]]))
        length = r  # max |dp/dth| = max(r, b) = r
        profile = speed_profile(speed, 2 * math.pi * length / speed, ramp_time, duration)
        super().__init__("ellipse", path, length, profile, attitude)

    @property
    def label(self) -> str:
        return (f"ellipse {self.radius:g} x {self.aspect * self.radius:g} m about "
                f"({self.centre_xy[0]:g}, {self.centre_xy[1]:g}) at {self.max_speed:g} m/s")

    def to_dict(self) -> dict:
        return {"name": self.name, "radius": self.radius, "aspect": self.aspect,
                "centre": list(self.centre_xy), "speed": self.max_speed,
                "height": self.height, **self._common()}


class RandomTrajectory(PathTrajectory):
    """Seeded smooth closed random curve (4 harmonics, amplitudes ~ 1/n^2).

    x and y span exactly [-radius, radius] over a full loop; z stays in
    [height - z_amplitude, height + z_amplitude] and starts at ``height``.  The phase is shifted
    so that the point of largest |dp/dtheta| is reached when the ramp-up ends: the peak speed of
    the cruise is ``speed`` whatever the duration.
    """

    HARMONICS = 4
    _GRID = 8192

    def __init__(self, seed: int = 0, speed: float = 1.0, height: float = 1.0,
                 radius: float = 3.0, duration: float | None = None,
                 ramp_time: float | None = None, z_amplitude: float | None = None,
                 attitude: str = DEFAULT_ATTITUDE) -> None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError("seed", seed, "an integer >= 0")
        self.seed = int(seed)
        speed = _number("speed", speed)
        self.height = _number("height", height, MIN_HEIGHT, strict=False)
        self.radius = _number("radius", radius)
        zmax = self.height - 0.1
        if z_amplitude is None:
            z_amplitude = min(0.25, zmax)
        z_amplitude = _number("z_amplitude", z_amplitude, strict=False)
        if z_amplitude > zmax + 1e-12:
            raise ConfigError("z_amplitude", z_amplitude,
                              f"a number in [0, height - 0.1] = [0, {zmax:g}] m")
        self.z_amplitude = z_amplitude

        rng = np.random.default_rng(self.seed)
        n = np.arange(1, self.HARMONICS + 1, dtype=np.float64)
        a = rng.standard_normal((self.HARMONICS, 3)) / n[:, None] ** 2
        b = rng.standard_normal((self.HARMONICS, 3)) / n[:, None] ** 2
        grid = np.linspace(0.0, 2 * math.pi, self._GRID, endpoint=False)
        pts = FourierPath(np.zeros(3), n, a, b).derivatives(grid, order=0)[0]
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        # x, y fill [-radius, radius]; z - z(0) spans at most z_amplitude either way.
        scale = np.array([self.radius, self.radius, 0.5 * z_amplitude]) / ((hi - lo) / 2)
        path = FourierPath(np.zeros(3), n, a * scale, b * scale)
        speed_th = np.linalg.norm(path.derivatives(grid, order=1)[1], axis=-1)
        length = float(speed_th.max())  # L = max |dp/dth|, invariant to a phase shift
        ramp = _ramp(speed, ramp_time)
        # shift the phase so that the peak of |dp/dth| is reached exactly when the ramp ends
        phi = float(grid[np.argmax(speed_th)]) - 0.5 * speed * ramp / length
        path = path.shifted(phi)
        start = path.derivatives(np.zeros(1), order=0)[0, 0]
        offset = np.array([-(hi[0] + lo[0]) / 2 * scale[0], -(hi[1] + lo[1]) / 2 * scale[1],
                           self.height - start[2]])
        path = FourierPath(offset, n, path.A, path.B)
        profile = speed_profile(speed, 2 * math.pi * length / speed, ramp, duration)
        super().__init__("random", path, length, profile, attitude)

    @property
    def label(self) -> str:
        return (f"random (seed {self.seed}) within +/-{self.radius:g} m at "
                f"{self.max_speed:g} m/s")

    def to_dict(self) -> dict:
        return {"name": self.name, "seed": self.seed, "speed": self.max_speed,
                "height": self.height, "radius": self.radius,
                "z_amplitude": self.z_amplitude, **self._common()}


# -------------------------------------------------------------------------------------- registry
def circle(radius: float = 3.0, speed: float = 1.0, height: float = 1.0,
           duration: float | None = None, ramp_time: float | None = None,
           attitude: str = DEFAULT_ATTITUDE) -> Trajectory:
    """Circle of ``radius`` m about (0, 0, height) at peak speed ``speed`` m/s (:class:`Circle`)."""
    return Circle(radius, speed, height, duration, ramp_time, attitude)


def lemniscate(radius: float = 3.0, speed: float = 1.0, height: float = 1.0,
               duration: float | None = None, ramp_time: float | None = None,
               attitude: str = DEFAULT_ATTITUDE) -> Trajectory:
    """Gerono figure-eight, half width ``radius`` m, peak speed ``speed`` (:class:`Lemniscate`)."""
    return Lemniscate(radius, speed, height, duration, ramp_time, attitude)


def random_trajectory(seed: int = 0, speed: float = 1.0, height: float = 1.0,
                      radius: float = 3.0, duration: float | None = None,
                      ramp_time: float | None = None, z_amplitude: float | None = None,
                      attitude: str = DEFAULT_ATTITUDE) -> Trajectory:
    """Seeded smooth random closed curve within +/- ``radius`` m (:class:`RandomTrajectory`)."""
    return RandomTrajectory(seed, speed, height, radius, duration, ramp_time, z_amplitude, attitude)


def ellipse(radius: float = 3.0, speed: float = 1.0, height: float = 1.0, aspect: float = 0.5,
            centre: tuple = (0.0, 0.0), duration: float | None = None,
            ramp_time: float | None = None, attitude: str = DEFAULT_ATTITUDE) -> Trajectory:
    """Ellipse, semi-axes ``radius`` and ``aspect * radius`` m, about ``centre`` (:class:`Ellipse`)."""
    return Ellipse(radius, speed, height, aspect, centre, duration, ramp_time, attitude)


_REGISTRY: dict[str, Callable[..., Trajectory]] = {
    "circle": circle, "lemniscate": lemniscate, "random": random_trajectory, "ellipse": ellipse}
#: the built-in trajectories (:func:`trajectory_names` also lists the registered ones)
TRAJECTORIES: tuple[str, ...] = tuple(_REGISTRY)
_BUILTIN = frozenset(_REGISTRY)
_NAME = re.compile(r"^[A-Za-z][\w.-]*$")


def register_trajectory(name: str, factory: Callable[..., Trajectory], *,
                        replace: bool = False) -> None:
    """Make ``factory`` (a :class:`Trajectory` subclass or a function returning one) known as
    ``name`` to :func:`make_trajectory`, ``FlightSpec`` and ``rampnet fly`` in this process.

    ``FlightSpec.build_trajectory`` calls it with keyword arguments ``speed`` (m/s),
    ``height`` (m), ``radius`` (m) and ``duration`` (s or None) - those of its parameters it
    has (a parameter it lacks may not be set away from its default, see there) -, ``seed``
    when it has one (the reference's seed), and the spec's ``trajectory_params``. For sweeps
    run in other processes, name it by its import spec (``"mymod:MyTrajectory"``) instead:
    each process imports it itself. Built-in names cannot be replaced; another registered
    name only with ``replace=True``.
    """
    if not (isinstance(name, str) and _NAME.match(name)):
        raise ConfigError("name", name, "a name of letters, digits, '_', '-', '.' starting "
                                        "with a letter (no ':', which marks an import spec)")
    if not callable(factory):
        raise ConfigError("factory", factory, "a Trajectory subclass or a function returning "
                                              "a Trajectory")
    if name in _BUILTIN or (name in _REGISTRY and not replace):
        raise ConfigError("name", name, "a name not yet registered (built-ins: "
                          f"{', '.join(TRAJECTORIES)}; replace=True for your own)")
    _REGISTRY[name] = factory


def unregister_trajectory(name: str) -> None:
    """Forget a trajectory registered with :func:`register_trajectory`."""
    if name in _BUILTIN or name not in _REGISTRY:
        raise ConfigError("name", name, "a name registered with register_trajectory")
    del _REGISTRY[name]


def trajectory_names() -> tuple[str, ...]:
    """Every name :func:`make_trajectory` knows now: built-ins, then registered ones."""
    return tuple(_REGISTRY)


def trajectory_factory(name: str) -> Callable[..., Trajectory]:
    """The factory behind ``name``: a registered name or an import spec ``"module:attr"``."""
    if name in _REGISTRY:
        return _REGISTRY[name]
    if isinstance(name, str) and ":" in name:  # an import spec (load_object checks its form)
        factory = load_object(name, "trajectory")
        if not callable(factory):
            raise ConfigError("trajectory", name, "a Trajectory subclass or a function")
        return factory
    raise ConfigError("trajectory.name", name,
                      f"one of {', '.join(map(repr, trajectory_names()))} or an import spec "
                      "'module:Class' / 'module:function'")


def trajectory_parameters(name: str) -> tuple[list[str], bool]:
    """(named parameters, accepts ``**kwargs``) of the factory behind ``name``."""
    sig = inspect.signature(trajectory_factory(name))
    named = [p.name for p in sig.parameters.values()
             if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    return named, any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values())


def make_trajectory(name: str, **params) -> Trajectory:
    """Build trajectory ``name`` from keyword parameters.

    ``name``: a built-in (:data:`TRAJECTORIES`), a name given to :func:`register_trajectory`,
    or an import spec ``"module:Class"`` / ``"module:function"`` (imported, never evaluated).
    A parameter the factory does not take is refused (ConfigError naming it), and so is a
    result that is not a :class:`Trajectory`.
    """
    factory = trajectory_factory(name)
    allowed, any_kw = trajectory_parameters(name)
    for key, value in params.items():
        if key not in allowed and not any_kw:
            raise ConfigError(f"trajectory.{key}", value,
                              f"a parameter of {name!r}: one of {', '.join(allowed)}")
    if isinstance(name, str) and ":" in name:  # a user's factory: its errors are theirs
        trajectory = call_user(factory, name, "trajectory", **params)
    else:
        trajectory = factory(**params)
    if not isinstance(trajectory, Trajectory):
        raise ConfigError("trajectory", name, "a factory that returns a rampnet.trajectories."
                          f"Trajectory (got {type(trajectory).__name__})")
    return trajectory
