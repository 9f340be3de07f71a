"""Reference trajectories: circle, lemniscate, ellipse, seeded random, with full flatness references.

Open registry: :func:`register_trajectory` adds your own (e.g. a :class:`PathTrajectory` with
:func:`speed_profile`, the built-ins' ramp/cruise rules); :func:`make_trajectory` also takes an
import spec ``"module:Class"``.

Shapes, units, frames (the conventions of docs/architecture.md):
  * time t in s; ``Trajectory.sample(t, airframe)`` takes a scalar or (K,) and clips t to
    [0, duration]; it returns a :class:`ReferenceSample` with
    t (K,), p (K, 3) m, v (K, 3) m/s, a (K, 3) m/s^2 (world frame, z up, gravity excluded),
    q (K, 4) unit quaternion [w, x, y, z] body->world (w >= 0), w (K, 3) body rates rad/s,
    u (K, 4) feed-forward rotor thrusts T0..T3 in N; ``state()`` gives (K, 13) [p, q, v, w].
  * Exactness: derivatives of p come analytically (Fourier path x speed profile, Faa di Bruno),
    attitude, rates and thrusts by differential flatness (:mod:`.flatness`), so
    ``nominal_ode(ref.state(), ref.u, airframe)`` returns exactly (v, dq/dt, a, dw/dt) of the
    reference: u is the feed-forward of paper Eq. (8) with its Eq. (8c) mixer.
  * Timeline: at rest in hover at ``sample(0).p`` (height ``height``) -> smooth ramp-up of the
    speed over ``ramp_time`` (7th-order smoothstep: speed, acceleration, jerk and snap
    continuous) -> cruise at ``speed`` -> symmetric ramp-down -> 1 s hold at rest.
    ``metric_start`` = end of the ramp-up; ``duration`` = total.  Defaults:
    ramp_time = max(2 s, speed / (1 m/s^2)); cruise = one lap at cruise speed clipped to
    [10, 15] s (circle r=3 m at 1 m/s: 2 + 15 + 2 + 1 = 20 s).
  * Yaw (``attitude``, :data:`ATTITUDES`): ``"yaw"`` (default) holds the ZYX yaw angle at 0;
    ``"twist"`` uses the tilt-only rotation (no twist about z; no yaw torque on a circle at
    constant speed); ``"free"`` keeps the body z rate at 0 (no yaw torque ever; the heading
    drifts by 2 pi (1 - cos tilt) per lap).  Eq. (8c) makes yaw torque cost k_drag = 8.06e-5
    N m per N of thrust difference, so holding yaw 0 needs large rotor-thrust differences at
    speed: see ``check_feasibility`` (its rotor range) before choosing.
  * :func:`check_feasibility` / :func:`require_feasible` flag references the airframe cannot
    fly (specific thrust beyond 4 T_max / m or a rotor outside [0, T_max]) before flying.
"""
from rampnet.trajectories.base import ReferenceSample, Trajectory
from rampnet.trajectories.feasibility import Feasibility, check_feasibility, require_feasible
from rampnet.quadrotor.dynamics import mixer_matrix
from rampnet.trajectories.flatness import ATTITUDES, flat_to_reference
from rampnet.trajectories.library import (
    TRAJECTORIES,
    Circle,
    Ellipse,
    FourierPath,
    Lemniscate,
    PathTrajectory,
    RandomTrajectory,
    SpeedProfile,
    circle,
    default_cruise_time,
    default_ramp_time,
    ellipse,
    lemniscate,
    make_trajectory,
    random_trajectory,
    register_trajectory,
    speed_profile,
    trajectory_factory,
    trajectory_names,
    trajectory_parameters,
    unregister_trajectory,
)

__all__ = [
    "ReferenceSample", "Trajectory", "Feasibility", "check_feasibility", "require_feasible",
    "ATTITUDES", "flat_to_reference", "mixer_matrix", "TRAJECTORIES", "Circle", "Ellipse", "Lemniscate",
    "RandomTrajectory", "PathTrajectory", "FourierPath", "SpeedProfile", "circle", "lemniscate",
    "random_trajectory", "ellipse", "make_trajectory", "register_trajectory",
    "unregister_trajectory", "trajectory_names", "trajectory_factory", "trajectory_parameters",
    "speed_profile", "default_ramp_time", "default_cruise_time",
]
