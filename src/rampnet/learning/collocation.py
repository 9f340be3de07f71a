"""Collocation set P: points ``(t, x0, u)`` where the physics residual is enforced.

How points are drawn:
  * ``t ~ U[0, T]`` and 16 further coordinates come from one scrambled quasi-random design in
    [0, 1)^17 (scipy.stats.qmc LatinHypercube by default, every 1-D margin stratified for any n;
    or Sobol, drawn as the next power of two and truncated);
  * the coordinates map affinely onto per-component boxes (:class:`StateRanges`): position
    (3), attitude as a rotation vector (3, rad), velocity (3), body rates (3) and thrusts (4);
  * the attitude box is small-angle: rotation vectors (log map, sign chosen so qw >= 0) of the
    data's quaternions give per-axis min/max; a point's rotation vector maps back to a unit
    quaternion by the exponential map (normalised again to 1 ulp);
  * :func:`ranges_from_dataset` takes min/max of D per component and widens them by
    ``margin`` x range plus a small absolute floor per group, so P covers D and a little
    beyond it (the MPC explores near the data); thrusts are clipped to [0, T_max].
Without data (physics-only training) :func:`default_ranges` gives a hover envelope.

The flight envelope (:class:`Envelope`, :func:`sample_envelope`): every state and input the
MPC may be asked to predict, not only D's box: positions anywhere in the flight volume,
velocities up to the fastest reference the airframe flies, any heading with tilts up to the
largest one the rotors can hold level (cos(tilt) = m g / T_max), body rates up to a bound, and
each rotor thrust in [0, T_max]. :func:`sample_mixture` draws a share of P from D's box (dense
where the data are) and the rest over the envelope, so the physics loss speaks everywhere the
controller flies (docs/pinn.md measures the shares).
"""
from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass

import numpy as np
from scipy.stats import qmc

from rampnet.errors import ConfigError
from rampnet.learning.dataset import TransitionDataset
from rampnet.quadrotor.dynamics import NU, NX
from rampnet.quadrotor.params import Airframe
from rampnet.quadrotor.quaternion import quat_to_rotvec, rotvec_to_quat

_GROUPS = ("p", "r", "v", "w", "u")
# absolute widening added to each side on top of margin * range (m, rad, m/s, rad/s, N)
_FLOOR = {"p": 0.1, "r": 0.05, "v": 0.1, "w": 0.1, "u": 0.1}


@dataclass(frozen=True)
class StateRanges:
    """Per-component boxes (lo, hi) for p (3), rotation vector r (3), v (3), w (3), u (4)."""

    p: tuple
    r: tuple
    v: tuple
    w: tuple
    u: tuple

    def __post_init__(self) -> None:
        sizes = {"p": 3, "r": 3, "v": 3, "w": 3, "u": 4}
        for g in _GROUPS:
            lo, hi = (np.asarray(a, dtype=np.float64) for a in getattr(self, g))
            if lo.shape != (sizes[g],) or hi.shape != (sizes[g],):
                raise ConfigError(f"StateRanges.{g}", getattr(self, g),
                                  f"a pair (lo, hi) of {sizes[g]} numbers each")
            if not (np.isfinite(lo).all() and np.isfinite(hi).all() and (hi >= lo).all()):
                raise ConfigError(f"StateRanges.{g}", getattr(self, g), "finite lo <= hi")
            object.__setattr__(self, g, (tuple(map(float, lo)), tuple(map(float, hi))))
        if max(abs(v) for pair in self.r for v in pair) > np.pi:
            raise ConfigError("StateRanges.r", self.r, "rotation vectors within [-pi, pi] rad")

    def lo_hi(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.concatenate([getattr(self, g)[0] for g in _GROUPS])
        hi = np.concatenate([getattr(self, g)[1] for g in _GROUPS])
        return lo, hi

    def to_dict(self) -> dict:
        return {k: [list(v[0]), list(v[1])] for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "StateRanges":
        return cls(**{g: (tuple(d[g][0]), tuple(d[g][1])) for g in _GROUPS})


def default_ranges(airframe: Airframe) -> StateRanges:
    """A hover envelope for training without data: |p_xy| <= 5 m, z in [0, 3] m, tilt and
    yaw within 0.5 rad, |v| <= 3 m/s, |w| <= 2 rad/s, thrusts 0.5..1.5 x hover (within T_max)."""
    th = airframe.hover_thrusts
    u_lo, u_hi = np.maximum(0.0, 0.5 * th), np.minimum(airframe.max_thrusts, 1.5 * th)
    return StateRanges(p=((-5, -5, 0), (5, 5, 3)), r=((-0.5,) * 3, (0.5,) * 3),
                       v=((-3,) * 3, (3,) * 3), w=((-2,) * 3, (2,) * 3),
                       u=(tuple(map(float, u_lo)), tuple(map(float, u_hi))))


def ranges_from_dataset(ds: TransitionDataset, margin: float = 0.1) -> StateRanges:
    """Boxes covering the data's x_k (and x_{k+1}) and u_k, widened by ``margin`` x range."""
    if not (0 <= margin <= 10):
        raise ConfigError("margin", margin, "a number in [0, 10]")
    if len(ds) == 0:
        raise ConfigError("dataset", "empty", "at least one transition")
    xs = np.concatenate([ds.x, ds.x_next])
    cols = {"p": xs[:, 0:3], "r": quat_to_rotvec(xs[:, 3:7]), "v": xs[:, 7:10],
            "w": xs[:, 10:13], "u": ds.u}
    out = {}
    for g in _GROUPS:
        lo, hi = cols[g].min(axis=0), cols[g].max(axis=0)
        pad = margin * (hi - lo) + _FLOOR[g]
        lo, hi = lo - pad, hi + pad
        if g == "r":
            lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
        if g == "u":
            lo = np.maximum(lo, 0.0)
            hi = np.minimum(hi, ds.airframe.max_thrusts)
        out[g] = (tuple(lo), tuple(hi))
    return StateRanges(**out)


@dataclass
class CollocationSet:
    """Collocation points: ``t`` (n,), ``x0`` (n, 13), ``u`` (n, 4)."""

    t: np.ndarray
    x0: np.ndarray
    u: np.ndarray

    def __len__(self) -> int:
        return self.t.shape[0]


def sample_collocation(n: int, T: float, ranges: StateRanges, seed: int = 0,
                       method: str = "lhs") -> CollocationSet:
    """``n`` collocation points with t in [0, T] over ``ranges`` (see the module docstring)."""
    if int(n) != n or n < 0:
        raise ConfigError("n", n, "an integer >= 0")
    if not (np.isfinite(T) and T > 0):
        raise ConfigError("T", T, "a finite step > 0 s")
    n = int(n)
    d = 1 + 3 + 3 + 3 + 3 + NU
    if n == 0:
        return CollocationSet(np.zeros(0), np.zeros((0, NX)), np.zeros((0, NU)))
    if method == "lhs":
        s = qmc.LatinHypercube(d=d, seed=seed).random(n)
    elif method == "sobol":
        m = int(np.ceil(np.log2(max(n, 2))))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            s = qmc.Sobol(d=d, scramble=True, seed=seed).random_base2(m)[:n]
    else:
        raise ConfigError("method", method, "'lhs' or 'sobol'")
    lo, hi = ranges.lo_hi()
    t = T * s[:, 0]
    z = lo + (hi - lo) * s[:, 1:]
    x0 = np.empty((n, NX))
    x0[:, 0:3] = z[:, 0:3]
    x0[:, 3:7] = rotvec_to_quat(z[:, 3:6])
    x0[:, 7:10] = z[:, 6:9]
    x0[:, 10:13] = z[:, 9:12]
    return CollocationSet(t, x0, z[:, 12:16].copy())


@dataclass(frozen=True)
class Envelope:
    """The flight envelope of the physics loss (units: m, m/s, rad, rad/s; frames: world p, v,
    body w). ``tilt=None`` takes the largest level-flight tilt, acos(m g / T_max)."""

    speed: float = 10.0
    rate: float = 5.0
    tilt: float | None = None
    xy: float = 10.0
    z: tuple = (0.0, 5.0)

    def __post_init__(self) -> None:
        for name, hi in (("speed", 100.0), ("rate", 50.0), ("xy", 1e4)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and 0 < v <= hi):
                raise ConfigError(f"Envelope.{name}", v, f"a number in (0, {hi}]")
        if self.tilt is not None and not (0 < self.tilt <= np.pi / 2):
            raise ConfigError("Envelope.tilt", self.tilt, "None or a tilt in (0, pi/2] rad")
        lo, hi = (float(a) for a in self.z)
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ConfigError("Envelope.z", self.z, "(lo, hi) heights with lo < hi")

    def max_tilt(self, airframe: Airframe) -> float:
        if self.tilt is not None:
            return float(self.tilt)
        return float(np.arccos(min(1.0, float(np.max(airframe.hover_thrusts / airframe.max_thrusts)))))


def sample_envelope(n: int, T: float, envelope: Envelope, airframe: Airframe, seed: int = 0
                    ) -> CollocationSet:
    """``n`` points (t, x0, u) uniform over the flight envelope (a Latin hypercube over
    t, p, heading, tilt (2), v, w, u); the attitude is the heading about world z times a
    tilt rotation about a horizontal body axis (both components within +-max tilt)."""
    from scipy.spatial.transform import Rotation

    if int(n) != n or n < 0:
        raise ConfigError("n", n, "an integer >= 0")
    n = int(n)
    if n == 0:
        return CollocationSet(np.zeros(0), np.zeros((0, NX)), np.zeros((0, NU)))
    s = qmc.LatinHypercube(d=1 + 3 + 3 + 3 + 3 + NU, seed=seed).random(n)
    tilt = envelope.max_tilt(airframe)
    t = T * s[:, 0]
    x0 = np.empty((n, NX))
    x0[:, 0:2] = envelope.xy * (2 * s[:, 1:3] - 1)
    x0[:, 2] = envelope.z[0] + (envelope.z[1] - envelope.z[0]) * s[:, 3]
    yaw = np.pi * (2 * s[:, 4] - 1)
    tilt_vec = np.zeros((n, 3))
    tilt_vec[:, :2] = tilt * (2 * s[:, 5:7] - 1)
    rot = Rotation.from_euler("z", yaw[:, None]) * Rotation.from_rotvec(tilt_vec)
    q = rot.as_quat()[:, [3, 0, 1, 2]]  # scipy is [x, y, z, w]; ours [w, x, y, z]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    x0[:, 3:7] = q
    x0[:, 7:10] = envelope.speed * (2 * s[:, 7:10] - 1)
    x0[:, 10:13] = envelope.rate * (2 * s[:, 10:13] - 1)
    u = airframe.max_thrusts * s[:, 13:17]
    return CollocationSet(t, x0, u)


def concat_collocation(parts: list[CollocationSet]) -> CollocationSet:
    return CollocationSet(np.concatenate([p.t for p in parts]),
                          np.concatenate([p.x0 for p in parts]),
                          np.concatenate([p.u for p in parts]))


def sample_mixture(n: int, T: float, ranges: StateRanges, envelope: Envelope | None,
                   envelope_fraction: float, airframe: Airframe, seed: int = 0,
                   method: str = "lhs") -> CollocationSet:
    """``round(envelope_fraction n)`` points over ``envelope``, the rest over ``ranges``."""
    if not (0.0 <= envelope_fraction <= 1.0):
        raise ConfigError("envelope_fraction", envelope_fraction, "a share in [0, 1]")
    n_env = int(round(envelope_fraction * n)) if envelope is not None else 0
    box = sample_collocation(n - n_env, T, ranges, seed, method)
    if n_env == 0:
        return box
    return concat_collocation([box, sample_envelope(n_env, T, envelope, airframe, seed + 1)])
