"""Calibration of the open plant quantities (rampnet.experiments.calibrate), the rotor-speed
thrust-noise reading and the shared oracle (rampnet.control.oracle)."""
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from rampnet.control.oracle import (
    OracleReference,
    oracle_drag_force,
    oracle_reference,
)
from rampnet.errors import ConfigError
from rampnet.experiments.store import SweepLock, SweepLocked
from rampnet.experiments.calibrate import (
    PAPER_SETTING,
    SPACE,
    CalibrationConfig,
    calibrate,
    distance,
    evaluate,
    setting_disturbances,
)
from rampnet.quadrotor import hover_input, hummingbird
from rampnet.sim import Disturbances, Plant, plant_ode
from rampnet.trajectories import make_trajectory

AF = hummingbird()


def tiny_space(**axes):
    space = {k: [PAPER_SETTING[k]] for k in SPACE}
    space.update(axes)
    return space


# ---------------------------------------------------------------- thrust-noise reading
def test_rotor_speed_noise_matches_its_analytic_thrust_moments():
    """n ~ N(0, s^2) rad/s on omega = sqrt(T / c): T' = c (omega + n)^2 has mean T + c s^2 and
    variance c^2 (4 omega^2 s^2 + 2 s^4) (far from omega = 0, no clipping)."""
    s = 10.0
    plant = Plant(AF, Disturbances(thrust_noise_std=s, thrust_noise_reading="rotor-speed"),
                  sim_rate=500.0, seed=5)
    u = hover_input(AF)
    samples = np.empty((5000, 4))
    for k in range(samples.shape[0]):
        plant.step(u, 0.002)
        samples[k] = plant.thrust
    c = AF.rotor_constant
    omega = math.sqrt(u[0] / c)
    mean, std = u[0] + c * s * s, c * math.sqrt(4 * omega**2 * s**2 + 2 * s**4)
    n = samples.size
    assert abs(samples.mean() - mean) < 4 * std / math.sqrt(n)
    assert samples.std() == pytest.approx(std, rel=0.03)
    # 1 rad/s at hover is ~ 2 sqrt(c T) = 0.0078 N: the paper's "1" read this way is tiny
    assert 2 * math.sqrt(c * u[0]) == pytest.approx(0.0078, abs=2e-4)


def test_bad_thrust_noise_reading_is_refused():
    with pytest.raises(ConfigError, match="thrust_noise_reading"):
        Disturbances(thrust_noise_std=1.0, thrust_noise_reading="rpm")


# ---------------------------------------------------------------- the oracle
def reference(name="circle", speed=5.0):
    traj = make_trajectory(name, speed=speed, radius=3.0, height=1.0)
    return traj, traj.sample(np.linspace(traj.metric_start, traj.duration - 2, 50), AF)


def test_oracle_reference_without_disturbances_is_the_flatness_reference():
    traj, ref = reference()
    got = oracle_reference(traj, ref.t, AF, Disturbances())
    np.testing.assert_allclose(got.q, ref.q, atol=1e-12)
    np.testing.assert_allclose(got.w, ref.w, atol=1e-12)
    np.testing.assert_allclose(got.u, ref.u, atol=1e-12)
    np.testing.assert_array_equal(got.p, ref.p)


@pytest.mark.parametrize("preset", ["paper-deterministic", "paper-mismatch"])
def test_oracle_reference_is_flown_by_the_plant(preset):
    """On plant_ode (the plant's own equations) the oracle reference state and thrusts give the
    reference acceleration, and dq/dt, dw/dt (roll, pitch) equal the time derivatives of the
    oracle reference itself (central differences at +-1 ms); the nominal reference does not."""
    dist = Disturbances.preset(preset).deterministic()
    traj, ref = reference(speed=5.0)
    got = oracle_reference(traj, ref.t, AF, dist)
    x = got.state()
    dx = plant_ode(x, got.u, AF, dist)
    np.testing.assert_allclose(dx[:, 7:10], ref.a, atol=1e-5)  # fixed point, 4 iterations
    h = 1e-3
    both = oracle_reference(traj, np.concatenate([ref.t + h, ref.t - h]), AF, dist)
    n = len(ref.t)
    later, earlier = (replace(both, **{f: getattr(both, f)[sl] for f in ("q", "w")})
                      for sl in (slice(0, n), slice(n, None)))
    np.testing.assert_allclose(dx[:, 3:7], (later.q - earlier.q) / (2 * h), atol=1e-4)
    # angular acceleration to ~0.5 % (the heading table is a cubic between 10 ms nodes), and to
    # ~3 % at the ramp's end (t[0]), where the speed profile's fifth derivative jumps
    fd = (later.w - earlier.w) / (2 * h)
    np.testing.assert_allclose(dx[1:, 10:13], fd[1:], atol=1e-2)
    np.testing.assert_allclose(dx[0, 10:13], fd[0], atol=5e-2)
    plain = plant_ode(ref.state(), ref.u, AF, dist)
    assert np.abs(plain[:, 7:10] - ref.a).max() > 0.5
    def b3(q):
        w, qx, qy, qz = q.T
        return np.stack([2 * (qx * qz + w * qy), 2 * (qy * qz - w * qx), 1 - 2 * (qx**2 + qy**2)], 1)

    tilt = np.degrees(np.arccos(np.clip(np.einsum("ki,ki->k", b3(got.q), b3(ref.q)), -1, 1)))
    assert 0.5 < tilt.max() < 20.0  # the drag needs a few degrees more tilt at 5 m/s


def test_oracle_drag_matches_the_drag_formula():
    """World drag = R (-(k1 vb + k2 vb |vb|)), vb = R^T (v - wind): written out here by hand."""
    dist = Disturbances.preset("paper-deterministic")
    _, ref = reference(speed=7.5)
    x = ref.state()[::7]
    got = oracle_drag_force(x, AF, dist)
    for xi, gi in zip(x, got):
        w, qx, qy, qz = xi[3:7]
        R = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - w * qz), 2 * (qx * qz + w * qy)],
                      [2 * (qx * qy + w * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - w * qx)],
                      [2 * (qx * qz - w * qy), 2 * (qy * qz + w * qx), 1 - 2 * (qx * qx + qy * qy)]])
        vb = R.T @ (xi[7:10] - np.array(dist.wind_mean))
        k1, k2 = np.array(dist.drag_linear), np.array(dist.drag_quadratic)
        np.testing.assert_allclose(gi, R @ (-(k1 * vb + k2 * vb * np.abs(vb))), atol=2e-4)


def test_oracle_reference_keeps_the_trajectory_interface():
    traj, _ = reference()
    wrapped = OracleReference(traj, Disturbances.preset("paper"))
    assert wrapped.duration == traj.duration and wrapped.metric_start == traj.metric_start
    assert wrapped.to_dict() == traj.to_dict()
    np.testing.assert_array_equal(wrapped.sample(1.0, AF).p, traj.sample(1.0, AF).p)


# ---------------------------------------------------------------- the search
def test_paper_setting_is_the_paper_preset():
    got, want = setting_disturbances(PAPER_SETTING), Disturbances.preset("paper")
    for key, value in want.to_dict().items():
        if isinstance(value, str):
            assert got.to_dict()[key] == value, key
        else:
            np.testing.assert_allclose(got.to_dict()[key], value, atol=1e-12, err_msg=key)


def test_distance_is_the_log_ratio_distance():
    target = {"circle": 44.0, "lemniscate": 9.0}
    assert distance({"circle": 45.0, "lemniscate": 10.0}, target, ("circle", "lemniscate")) == 0.0
    ratio = {"circle": 45.0 * math.e, "lemniscate": 10.0 / math.e}
    assert distance(ratio, target, ("circle", "lemniscate")) == pytest.approx(1.0)
    assert math.isnan(distance({"circle": float("nan")}, target, ("circle",)))
    assert math.isnan(distance({"circle": 0.0}, target, ("circle",)))


def test_search_recovers_a_known_setting_from_its_own_nominal_row(tmp_path):
    """A setting's own nominal row fed back as the target is found again (distance 0), by the
    grid and by coordinate descent started at the opposite corner; a re-run flies nothing."""
    space = tiny_space(drag_scale=[0.5, 2.0], asymmetry=[0.0, 3.0])
    flights = dict(trajectories=("circle",), speeds=(2.0,), duration=5.0)
    known = {**PAPER_SETTING, "drag_scale": 2.0, "asymmetry": 0.0}
    probe = CalibrationConfig(space=space, start=known, **flights)
    ratio = evaluate(known, probe)["ratio"]
    assert ratio["circle"] > 1.2  # nominal clearly worse than ideal
    target = {"circle": ratio["circle"] - 1.0}
    grid = calibrate(CalibrationConfig(space=space, start=known, target=target, method="grid",
                                       **flights), out=tmp_path)
    assert grid.best["setting"] == {**known, "noise": list(known["noise"])}
    assert grid.best["distance"] == 0.0
    assert grid.line() == (f"calibrate: 4 settings ({grid.flown} flown) in {grid.wall_s:.1f} s; "
                           "chosen distance 0.000; nominal row (paper) circle "
                           f"{grid.best['row']['circle']:.2f} ({target['circle']:g})")
    rows = sorted(r["distance"] for r in grid.evaluations)
    assert len(rows) == 4 and rows[1] > 0.05  # the other settings are told apart
    # coordinate descent is local: started one axis away it walks there; started at the
    # opposite corner it may stop in a local minimum (drag and asymmetry both raise nominal)
    start = {**PAPER_SETTING, "drag_scale": 0.5, "asymmetry": 0.0}
    coord = calibrate(CalibrationConfig(space=space, start=start, target=target, **flights),
                      out=tmp_path)
    assert coord.best["setting"]["drag_scale"] == 2.0
    assert coord.best["setting"]["asymmetry"] == 0.0
    assert coord.best["distance"] == 0.0
    assert coord.flown == 0  # every setting came from evaluations.jsonl
    # the stored evaluations are a checksummed store: an edited row is refused and flown
    # again, a torn last line (a killed run) is cut off, and a second search is locked out
    jsonl = tmp_path / "evaluations.jsonl"
    lines = jsonl.read_text().splitlines()
    edited = json.loads(lines[0])
    edited["distance"] = -1.0  # a number that was not measured
    jsonl.write_text("\n".join([json.dumps(edited), *lines[1:]]) + "\n" + '{"key": "torn')
    again = calibrate(CalibrationConfig(space=space, start=start, target=target, **flights),
                      out=tmp_path)
    assert again.flown == 1 and all(r["distance"] >= 0 for r in again.evaluations)
    assert (tmp_path / "evaluations.jsonl.torn").exists()
    with SweepLock(tmp_path), pytest.raises(SweepLocked):
        calibrate(CalibrationConfig(space=space, start=start, target=target, **flights),
                  out=tmp_path)


@pytest.mark.parametrize("kwargs, field", [
    (dict(space={"noise": [["thrust", 1.0]]}), "space"),
    (dict(space=tiny_space(drag_scale=[-1.0])), "space.drag_scale"),
    (dict(space=tiny_space(drag_scale=[])), "space.drag_scale"),
    (dict(space=tiny_space(noise=[["rpm", 1.0]])), "space.noise"),
    (dict(space=tiny_space(noise=[["thrust", 5.0]])), "space.noise"),
    (dict(space=tiny_space(wind_scale=[float("nan")])), "space.wind_scale"),
    (dict(start={**PAPER_SETTING, "drag_scale": 3.0}), "start.drag_scale"),
    (dict(trajectories=("square",)), "trajectories"),
    (dict(speeds=(0.0,)), "speeds"),
    (dict(target={"random": 1.0}), "target"),
    (dict(target={"random": 1.0, "circle": -2.0, "lemniscate": 1.0}), "target.circle"),
    (dict(method="anneal"), "method"),
    (dict(max_passes=0), "max_passes"),
    (dict(seed=-1), "seed"),
])
def test_bad_calibration_config_is_refused(kwargs, field):
    with pytest.raises(ConfigError) as err:
        CalibrationConfig(**kwargs)
    assert str(err.value).startswith(field) or field in str(err.value)


def test_cli_calibrate_bad_input_exits_2(tmp_path, capsys):
    from rampnet.cli import main

    with pytest.raises(SystemExit) as exc:  # --seed is range-checked by the parser (issue 14)
        main(["calibrate", "--quick", "--seed", "-1", "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert "seed" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", "--method", "anneal"])
    assert exc.value.code == 2


def test_pid_gap_stiff_weights_and_table_ratios():
    from rampnet.control.settings import TABLE_I_Q
    from rampnet.experiments.pid_gap import STIFF_Q, table_markdown

    ratio = np.array(STIFF_Q) / np.array(TABLE_I_Q)
    np.testing.assert_array_equal(ratio, [100] * 3 + [1] * 4 + [100] * 3 + [1] * 3)
    table = {"PID, oracle feed-forward (default)": {"paper": 0.01, "calibrated": 0.002},
             "Ideal MPC": {"paper": 0.05, "calibrated": 0.001}}
    text = table_markdown(table, ("paper", "calibrated"))
    assert "| Ideal MPC | 0.0500 | 5.0 | 0.0010 | 0.5 |" in text


def test_calibrated_preset_is_the_searched_setting():
    """The shipped preset is the setting docs/calibration.md reports as chosen."""
    chosen = {"noise": ["thrust", 0.1], "gust_std": 0.0, "voltage_std": 0.0, "drag_scale": 1.0,
              "wind_scale": 0.0, "asymmetry": 0.0}
    assert Disturbances.preset("calibrated") == setting_disturbances(chosen)
