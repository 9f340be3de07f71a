"""Can the airframe fly a reference?  Checked on the feed-forward thrusts, before flying."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rampnet.errors import ConfigError, InfeasibleReferenceError
from rampnet.quadrotor.params import Airframe
from rampnet.trajectories.base import Trajectory


@dataclass(frozen=True)
class Feasibility:
    """Outcome of :func:`check_feasibility`.

    Attributes:
        feasible: every feed-forward rotor thrust lies in [0, T_max] (this implies
            peak_accel_needed <= accel_available).
        peak_accel_needed: max over time of |a_ref + g e_z|, the specific thrust needed, m/s^2.
        accel_available: 4 T_max / m, m/s^2.
        min_rotor_thrust: min over time and rotors of the feed-forward thrust, N.
        max_rotor_thrust: max over time and rotors, N.
        message: human-readable verdict naming the numbers.
    """

    feasible: bool
    peak_accel_needed: float
    accel_available: float
    min_rotor_thrust: float
    max_rotor_thrust: float
    message: str


def check_feasibility(traj: Trajectory, airframe: Airframe, dt: float = 0.01) -> Feasibility:
    """Sample ``traj`` every ``dt`` s (endpoint included) and compare needs with the rotors."""
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not np.isfinite(dt) or dt <= 0:
        raise ConfigError("dt", dt, "a finite number > 0 (s)")
    ref = traj.sample(traj.times(float(dt)), airframe)
    g = airframe.gravity
    spec = ref.a + np.array([0.0, 0.0, g])
    needed_all = np.linalg.norm(spec, axis=-1)
    k = int(np.argmax(needed_all))
    needed = float(needed_all[k])
    path_acc = float(np.linalg.norm(ref.a, axis=-1).max())
    tmaxs = airframe.max_thrusts
    tmax = float(tmaxs.max())
    available = float(tmaxs.sum()) / airframe.mass
    umin, umax = float(ref.u.min()), float(ref.u.max())
    accel_ok = needed <= available
    rotors_ok = umin >= 0.0 and bool((ref.u <= tmaxs).all())
    supply = (f"4 x {tmax:.2f} N" if np.all(tmaxs == tmax)
              else "(" + " + ".join(f"{t:.2f}" for t in tmaxs) + ") N")
    label = getattr(traj, "label", traj.name)
    frame = airframe.name[:1].upper() + airframe.name[1:]
    head = (f"{label} needs {needed:.1f} m/s^2 of specific thrust at t = {ref.t[k]:.2f} s "
            f"(peak path acceleration {path_acc:.1f} m/s^2); the {frame} provides "
            f"{available:.1f} m/s^2 ({supply} / {airframe.mass:.3f} kg)")
    rotors = (f"feed-forward rotor thrusts span [{umin:.2f}, {umax:.2f}] N, allowed "
              f"[0, {tmax:.2f}] N" + ("" if np.all(tmaxs == tmax) else " (per rotor "
                                            + ", ".join(f"{t:.2f}" for t in tmaxs) + ")"))
    if accel_ok and rotors_ok:
        message = f"feasible: {head}; {rotors}"
    elif not accel_ok:
        message = f"infeasible: {head}; {rotors}. Lower the speed or enlarge the radius"
    else:
        message = (f"infeasible: {head}, but {rotors}: the attitude motion needs more torque than "
                   f"the rotors give (try a longer ramp_time or attitude='free')")
    return Feasibility(bool(accel_ok and rotors_ok), needed, available, umin, umax, message)


def require_feasible(traj: Trajectory, airframe: Airframe) -> None:
    """Raise :class:`~rampnet.errors.InfeasibleReferenceError` if ``traj`` cannot be flown."""
    result = check_feasibility(traj, airframe)
    if not result.feasible:
        raise InfeasibleReferenceError(result.message)
