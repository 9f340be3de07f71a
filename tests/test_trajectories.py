"""Trajectories: flatness references checked against the nominal ODE, finite differences,
analytic circle geometry and the airframe's thrust limits."""
from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

from rampnet.errors import ConfigError, InfeasibleReferenceError
from rampnet.quadrotor.dynamics import body_torque, nominal_ode
from rampnet.quadrotor.params import hummingbird
from rampnet.trajectories import (
    ATTITUDES,
    TRAJECTORIES,
    check_feasibility,
    circle,
    lemniscate,
    make_trajectory,
    mixer_matrix,
    random_trajectory,
    require_feasible,
)

AF = hummingbird()
G = AF.gravity


def _trajs(attitude: str = "yaw", speed: float = 2.0):
    return [
        circle(radius=3.0, speed=speed, attitude=attitude),
        lemniscate(radius=2.5, speed=speed, height=1.5, attitude=attitude),
        random_trajectory(seed=7, speed=speed, attitude=attitude),
    ]


def _cruise_times(traj, n=400):
    t0 = traj.metric_start
    return np.linspace(t0, t0 + traj.profile.cruise_time, n)


def _yaw_zyx(q):
    w, x, y, z = q.T
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


# ------------------------------------------------------------------- 1. flatness vs nominal ODE
@pytest.mark.parametrize("attitude", ATTITUDES)
def test_flatness_reference_is_a_solution_of_the_nominal_ode(attitude):
    for traj in _trajs(attitude):
        t = np.linspace(0.05, traj.duration - 0.05, 301)
        ref = traj.sample(t, AF)
        f = nominal_ode(ref.state(), ref.u, AF)
        np.testing.assert_allclose(f[:, 0:3], ref.v, atol=1e-12)
        np.testing.assert_allclose(f[:, 7:10], ref.a, atol=1e-8)
        np.testing.assert_allclose(np.linalg.norm(ref.q, axis=1), 1.0, atol=1e-12)
        eps = 1e-5
        rp, rm = traj.sample(t + eps, AF), traj.sample(t - eps, AF)
        dq_fd = (rp.q - rm.q) / (2 * eps)
        dw_fd = (rp.w - rm.w) / (2 * eps)
        np.testing.assert_allclose(f[:, 3:7], dq_fd, atol=1e-5)
        np.testing.assert_allclose(f[:, 10:13], dw_fd, atol=1e-5 * max(1.0, np.abs(dw_fd).max()))
        assert np.abs(ref.w).max() > 1e-2  # non-trivial attitude motion was checked


def test_attitude_conventions():
    t = np.linspace(0.0, 20.0, 500)
    for traj in _trajs("yaw"):
        assert np.abs(_yaw_zyx(traj.sample(t, AF).q)).max() < 1e-12
    for traj in _trajs("twist"):
        assert np.abs(traj.sample(t, AF).q[:, 3]).max() < 1e-12  # tilt axis horizontal
    for traj in _trajs("free"):
        ref = traj.sample(t, AF)
        assert np.abs(ref.w[:, 2]).max() < 1e-12
        yaw_torque = (mixer_matrix(AF) @ ref.u.T)[3]
        assert np.abs(yaw_torque).max() < 1e-15


def test_twist_circle_cruise_matches_analytic_tilt_and_yaw_rate():
    r, v = 3.0, 5.0
    traj = circle(radius=r, speed=v, attitude="twist")
    ref = traj.sample(_cruise_times(traj), AF)
    tilt = math.atan2(v * v / r, G)
    np.testing.assert_allclose(2 * np.arccos(ref.q[:, 0]), tilt, atol=1e-9)
    np.testing.assert_allclose(ref.w[:, 2], (v / r) * (math.cos(tilt) - 1.0), atol=1e-9)
    # zero yaw acceleration: no yaw torque on a circle at constant speed
    np.testing.assert_allclose((mixer_matrix(AF) @ ref.u.T)[3], 0.0, atol=1e-12)


def test_free_heading_drifts_by_the_analytic_geometric_phase():
    r, v = 3.0, 5.0
    traj = circle(radius=r, speed=v, attitude="free")
    t = _cruise_times(traj, 2)
    tilt = math.atan2(v * v / r, G)
    chi = traj.heading(t, G)
    # w_z = 0: the heading turns against the tilt-only frame's z rate (v/r)(cos(tilt) - 1)
    expected = (v / r) * (1.0 - math.cos(tilt)) * (t[1] - t[0])
    assert chi[1] - chi[0] == pytest.approx(expected, rel=1e-10)
    ref = traj.sample(t, AF)
    np.testing.assert_allclose(2 * np.arccos(np.abs(ref.q[:, 0])) >= tilt - 1e-9, True)


def test_mixer_matrix_matches_eq_8c():
    u = np.array([1.3, 0.4, 2.2, 0.9])
    m = mixer_matrix(AF)
    np.testing.assert_allclose(m @ u, [u.sum(), *body_torque(list(u), AF)], rtol=1e-14)
    # written out from paper Eq. (8c): L(-T0-T1+T2+T3), L(-T0+T1+T2-T3), k(-T0+T1-T2+T3)
    L, k = 0.17, 8.06428e-05
    np.testing.assert_allclose(m[1:], [[-L, -L, L, L], [-L, L, L, -L], [-k, k, -k, k]])


# ----------------------------------------------------------------- 2. derivatives vs finite diff
def test_velocity_and_acceleration_equal_finite_differences():
    for traj in _trajs():
        t = np.linspace(0.01, traj.duration - 0.01, 500)
        eps = 1e-4
        ref, rp, rm = (traj.sample(x, AF) for x in (t, t + eps, t - eps))
        np.testing.assert_allclose((rp.p - rm.p) / (2 * eps), ref.v, atol=1e-7)
        np.testing.assert_allclose((rp.v - rm.v) / (2 * eps), ref.a, atol=1e-7)


# ----------------------------------------------------------------------------- 3. circle shape
@pytest.mark.parametrize("radius,speed", [(3.0, 1.0), (4.0, 1.75), (3.0, 5.0)])
def test_circle_cruise_geometry(radius, speed):
    traj = circle(radius=radius, speed=speed, height=1.2)
    ref = traj.sample(_cruise_times(traj), AF)
    centre = np.array([0.0, 0.0, 1.2])
    np.testing.assert_allclose(np.linalg.norm(ref.p - centre, axis=1), radius, rtol=1e-12)
    np.testing.assert_allclose(ref.p[:, 2], 1.2, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(ref.v, axis=1), speed, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(ref.a, axis=1), speed**2 / radius, rtol=1e-10)
    np.testing.assert_allclose(traj.sample(0.0, AF).p[0], [radius, 0.0, 1.2], atol=1e-15)


def test_lemniscate_shape_and_peak_speed():
    r, v = 3.0, 1.75
    traj = lemniscate(radius=r, speed=v)
    ref = traj.sample(np.linspace(0, traj.duration, 20001), AF)
    assert np.abs(ref.p[:, 0]).max() == pytest.approx(r, rel=1e-6)  # half width
    assert np.abs(ref.p[:, 1]).max() == pytest.approx(r / 2, rel=1e-6)
    # lemniscate of Gerono, implicit form r^2 y^2 = x^2 (r^2 - x^2)
    x, y = ref.p[:, 0], ref.p[:, 1]
    np.testing.assert_allclose(r**2 * y**2, x**2 * (r**2 - x**2), atol=1e-12)
    cr = traj.sample(_cruise_times(traj, 5001), AF)
    speed = np.linalg.norm(cr.v, axis=1)
    assert speed.max() == pytest.approx(v, rel=1e-3)
    # |dp/dth|^2 = r^2 (c + (2c - 1)^2), c = cos^2 th: 2 r^2 at the crossing, min 7/16 r^2
    assert speed.min() == pytest.approx(v * math.sqrt(7 / 32), rel=1e-3)


# -------------------------------------------------------------------------- 4. rest at the ends
@pytest.mark.parametrize("attitude", ATTITUDES)
def test_starts_and_ends_at_rest(attitude):
    for traj in _trajs(attitude):
        ref = traj.sample(np.array([0.0, traj.duration, traj.duration + 5.0, -1.0]), AF)
        np.testing.assert_allclose(ref.v, 0.0, atol=1e-12)
        np.testing.assert_allclose(ref.a, 0.0, atol=1e-12)
        np.testing.assert_allclose(ref.w, 0.0, atol=1e-12)
        np.testing.assert_allclose(ref.u, AF.hover_thrust, rtol=1e-9)
        np.testing.assert_allclose(ref.q[0], [1, 0, 0, 0], atol=1e-15)
        np.testing.assert_allclose(ref.t, [0.0, traj.duration, traj.duration, 0.0])
        np.testing.assert_allclose(ref.p[0, 2], traj.to_dict()["height"], atol=1e-12)
        np.testing.assert_allclose(ref.p[3], ref.p[0])  # clipped below 0


def test_speed_profile_is_smooth_and_timeline_matches():
    traj = circle(speed=1.0)
    assert traj.duration == pytest.approx(20.0)  # 2 + 15 + 2 + 1
    assert traj.metric_start == pytest.approx(2.0)
    assert traj.max_speed == 1.0
    tr = traj.profile.ramp_time
    arc = traj.profile.arc(np.array([tr - 1e-9, tr + 1e-9, 0.5 * tr]))
    np.testing.assert_allclose(arc[1, :2], 1.0, atol=1e-8)
    np.testing.assert_allclose(arc[2:, :2], 0.0, atol=1e-6)  # accel, jerk, snap continuous
    assert arc[1, 2] == pytest.approx(0.5)  # symmetric ramp
    assert circle(speed=5.0).profile.ramp_time == pytest.approx(5.0)


# ----------------------------------------------------------------------------- 5. feasibility
def test_feasibility_fast_circle_is_flagged_with_analytic_numbers():
    traj = circle(radius=3.0, speed=12.5)
    res = check_feasibility(traj, AF)
    expected = math.hypot(12.5**2 / 3.0, 9.81)  # centripetal 52.08 and gravity
    assert not res.feasible
    assert res.peak_accel_needed == pytest.approx(expected, rel=1e-6)
    assert res.accel_available == pytest.approx(4 * 8.54858e-06 * 838.0**2 / 0.716, rel=1e-12)
    assert f"{expected:.1f}" in res.message and "33.5" in res.message
    assert "circle r=3 m at 12.5 m/s" in res.message
    with pytest.raises(InfeasibleReferenceError, match="53.0"):
        require_feasible(traj, AF)


def test_feasibility_slow_circle_is_feasible():
    res = check_feasibility(circle(radius=3.0, speed=1.0), AF)
    assert res.feasible, res.message
    # the ramp dominates: tangential 35/16 * v / ramp_time = 1.094 m/s^2 at mid-ramp (speed v/2)
    mid_ramp = math.sqrt(9.81**2 + (35 / 16 * 1.0 / 2.0) ** 2 + (0.5**2 / 3.0) ** 2)
    assert res.peak_accel_needed == pytest.approx(mid_ramp, rel=1e-4)
    assert 0.0 < res.min_rotor_thrust <= AF.hover_thrust <= res.max_rotor_thrust < AF.max_thrust
    require_feasible(circle(radius=3.0, speed=1.0), AF)


def test_feasibility_flags_rotor_limits_not_only_collective():
    # collective thrust is fine at 5 m/s (8.3 m/s^2), but holding ZYX yaw 0 needs yaw torque
    # that the Eq. (8c) k_drag map only gives with rotor thrusts far outside [0, T_max]
    res = check_feasibility(circle(radius=3.0, speed=5.0, attitude="yaw"), AF)
    assert res.peak_accel_needed < res.accel_available
    assert not res.feasible and res.min_rotor_thrust < 0
    assert "attitude" in res.message
    assert check_feasibility(circle(radius=3.0, speed=5.0, attitude="free"), AF).feasible
    with pytest.raises(ConfigError) as e:
        check_feasibility(circle(), AF, dt=0.0)
    assert e.value.field == "dt"


# --------------------------------------------------------------------------------- 6. random
def test_random_trajectory_seeded_and_peak_speed():
    t = np.linspace(0, 20, 777)
    a = random_trajectory(seed=3, speed=1.5).sample(t, AF)
    b = random_trajectory(seed=3, speed=1.5).sample(t, AF)
    c = random_trajectory(seed=4, speed=1.5).sample(t, AF)
    np.testing.assert_array_equal(a.state(), b.state())
    np.testing.assert_array_equal(a.u, b.u)
    assert np.abs(a.p - c.p).max() > 0.5
    for seed in range(4):
        for duration in (None, 7.5):  # peak reached right after the ramp, even for short flights
            traj = random_trajectory(seed=seed, speed=1.5, radius=2.0, height=1.5,
                                     duration=duration)
            ref = traj.sample(_cruise_times(traj, 4001), AF)
            assert np.linalg.norm(ref.v, axis=1).max() == pytest.approx(1.5, rel=1e-3)
            full = traj.sample(np.linspace(0, traj.duration, 4001), AF)
            assert np.linalg.norm(full.v, axis=1).max() <= 1.5 * (1 + 1e-6)
            assert np.abs(full.p[:, :2]).max() <= 2.0 * (1 + 1e-6)
            assert np.abs(full.p[:, 2] - 1.5).max() <= 0.25 + 1e-9
            assert full.p[0, 2] == pytest.approx(1.5)


# ------------------------------------------------------------------------------ 7. bad input
@pytest.mark.parametrize("build,field", [
    (lambda: circle(radius=0.0), "radius"),
    (lambda: circle(radius=float("nan")), "radius"),
    (lambda: circle(speed=-1.0), "speed"),
    (lambda: lemniscate(speed=float("inf")), "speed"),
    (lambda: circle(height=0.1), "height"),
    (lambda: lemniscate(duration=0.0), "duration"),
    (lambda: circle(duration=4.0), "duration"),  # shorter than 2 ramps + hold
    (lambda: circle(ramp_time=-2.0), "ramp_time"),
    (lambda: circle(radius="3"), "radius"),
    (lambda: circle(attitude="heading"), "attitude"),
    (lambda: random_trajectory(seed=-1), "seed"),
    (lambda: random_trajectory(seed=1.5), "seed"),
    (lambda: random_trajectory(radius=0.0), "radius"),
    (lambda: random_trajectory(height=0.3, z_amplitude=0.5), "z_amplitude"),
    (lambda: make_trajectory("square"), "trajectory.name"),
    (lambda: make_trajectory("circle", radus=3.0), "trajectory.radus"),
    (lambda: circle().sample(np.array([0.0, np.nan]), AF), "t"),
])
def test_bad_input_names_the_field(build, field):
    with pytest.raises(ConfigError) as e:
        build()
    assert e.value.field == field
    assert field in str(e.value)


def test_unknown_name_lists_allowed_names():
    with pytest.raises(ConfigError) as e:
        make_trajectory("square", radius=3.0)
    assert "'square'" in str(e.value)
    assert all(name in str(e.value) for name in TRAJECTORIES)


# ---------------------------------------------------------------------- config and performance
def test_to_dict_round_trip_through_json():
    t = np.linspace(0, 30, 301)
    for traj in _trajs("free") + [random_trajectory(seed=2, speed=0.5, duration=30.0)]:
        d = json.loads(json.dumps(traj.to_dict()))
        assert d["name"] in TRAJECTORIES
        again = make_trajectory(**d)
        assert again.to_dict() == traj.to_dict()
        np.testing.assert_allclose(again.sample(t, AF).state(), traj.sample(t, AF).state(),
                                   rtol=0, atol=1e-12)


@pytest.mark.slow  # a timing: flaky on a loaded 2-core box, so out of the default suite
def test_sampling_2000_points_is_fast():
    for traj in _trajs("yaw") + _trajs("free"):
        t = np.linspace(0, traj.duration, 2000)
        traj.sample(t, AF)  # warm-up (builds the heading table of attitude="free")
        best = min(_timed(traj, t) for _ in range(5))
        assert best < 0.020, f"{traj.label}: {best * 1e3:.1f} ms"


def _timed(traj, t):
    start = time.perf_counter()
    ref = traj.sample(t, AF)
    assert ref.state().shape == (2000, 13) and ref.u.shape == (2000, 4)
    return time.perf_counter() - start
