"""Issue 31 item 1: PX4 ULog import (``rampnet import --ulog``, rampnet.learning.ulog_import).

The frame conversions are checked against scipy's rotations and PX4's own control-allocation
formula; the shared PX4 logs (tests/data/px4, BSD-3 from pyulog) import or are refused; a
simulated flight written as a ULog by pyulog's writer imports back to the simulated dataset.
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog
from scipy.spatial.transform import Rotation

from rampnet.cli import main
from rampnet.errors import ConfigError
from rampnet.learning.dataset import TransitionDataset
from rampnet.learning.ulog_import import (frd_to_flu, import_ulog, ned_to_ours,
                                          px4_to_ours_quat, read_ulog, rotor_setup)
from rampnet.quadrotor.params import Airframe, hummingbird

DATA = Path(__file__).resolve().parent / "data" / "px4"
SITL = DATA / "sitl-takeoff-land.ulg"
GROUND = DATA / "ground-old-topics.ulg"
VTOL = DATA / "vtol-sparse.ulg"
#: mass from the log's hover_thrust_estimate (0.4754): 4 CT u^2 / g = 4 * 6.5 * 0.4754^2 / 9.81
SITL_TOML = 'name = "px4-sitl-iris"\nmass = 0.6\ninertia = [0.005, 0.005, 0.009]\n'


def _sitl_airframe(tmp_path) -> Path:
    path = tmp_path / "sitl.toml"
    path.write_text(SITL_TOML)
    return path


# ------------------------------------------------------------------ frames
def test_quaternion_conversion_keeps_every_world_vector():
    """A body vector b (FRD) rotated by PX4's attitude into NED, then mapped to our world
    axes, is the same vector as b in FLU rotated by the converted attitude (scipy's
    rotations, not ours, on both sides)."""
    rng = np.random.default_rng(0)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    b = rng.normal(size=(200, 3))
    world_ned = Rotation.from_quat(q[:, [1, 2, 3, 0]]).apply(b)  # scipy: [x, y, z, w]
    ours = px4_to_ours_quat(q)
    np.testing.assert_allclose(np.linalg.norm(ours, axis=1), 1.0, atol=1e-12)
    world_ours = Rotation.from_quat(ours[:, [1, 2, 3, 0]]).apply(frd_to_flu(b))
    np.testing.assert_allclose(world_ours, ned_to_ours(world_ned), atol=1e-12)
    # level, nose north in PX4 (identity) = nose along our +y (north), z up
    level = px4_to_ours_quat(np.array([[1.0, 0, 0, 0]]))
    np.testing.assert_allclose(Rotation.from_quat(level[:, [1, 2, 3, 0]]).apply([1, 0, 0]),
                               [[0, 1, 0]], atol=1e-15)
    # each map is its own inverse (the writer below uses them backwards)
    np.testing.assert_allclose(px4_to_ours_quat(ours), q, atol=1e-15)
    np.testing.assert_array_equal(ned_to_ours(ned_to_ours(b)), b)


def test_rotor_parameters_give_px4s_torques():
    """The airframe built from the SITL log's CA_ROTOR parameters makes, from any rotor
    thrusts, the torque PX4's control allocation says they make: per rotor
    ``T (r x a - KM a)`` in FRD with a = (0, 0, -1) (ActuatorEffectivenessRotors), here
    turned into FLU."""
    params = ULog(str(SITL)).initial_parameters
    frame = rotor_setup(params, hummingbird(), SITL).airframe
    a = np.array([0.0, 0.0, -1.0])
    rng = np.random.default_rng(1)
    for _ in range(5):
        thrust = rng.uniform(0.5, 6.0, 4)
        tau_frd = sum(thrust[i] * (np.cross([params[f"CA_ROTOR{i}_PX"], params[f"CA_ROTOR{i}_PY"],
                                             0.0], a) - params[f"CA_ROTOR{i}_KM"] * a)
                      for i in range(4))
        np.testing.assert_allclose(frame.mixer[1:] @ thrust, frd_to_flu(tau_frd), rtol=1e-6)
        assert frame.mixer[0] @ thrust == pytest.approx(thrust.sum())
    np.testing.assert_allclose(frame.max_thrusts, [params[f"CA_ROTOR{i}_CT"] for i in range(4)])


# ------------------------------------------------------------------ the shared logs
def test_sitl_log_imports_its_airborne_part(tmp_path, capsys):
    out = tmp_path / "D.npz"
    code = main(["import", "--ulog", str(SITL), "--dt", "0.1", "--airframe",
                 str(_sitl_airframe(tmp_path)), "--velocity", "positions", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    d = TransitionDataset.load(out)
    flight = d.flights[0]
    # README of the logs: landed = 0 from 16.7 s to 28.1 s
    t0, t1 = flight["log_time_s"]
    assert 16.6 < t0 < 16.9 and 27.9 < t1 < 28.2
    assert len(d) == int((t1 - t0) / 0.1 + 1e-9)
    # the climb to about 2.2 m, z up
    assert 2.0 < d.x[:, 2].max() < 2.4 and d.x[0, 2] < 0.2
    # the rotors from CA_ROTOR*: thrust = CT u^2 of actuator_motors at a grid time the
    # motors were sampled on (10 Hz, 0.1 s grid): compare with the raw topic
    ulog = ULog(str(SITL))
    motors = ulog.get_dataset("actuator_motors").data
    ts = (motors["timestamp_sample"].astype(np.int64) - ulog.start_timestamp) * 1e-6
    c = np.stack([motors[f"control[{i}]"] for i in range(4)], axis=1).astype(np.float64)
    assert d.airframe.max_thrusts.tolist() == [6.5] * 4
    grid = t0 + 0.1 * np.arange(len(d))
    j = np.searchsorted(ts, grid, side="right") - 1
    same = np.abs(ts[j] - grid) < 1e-9  # a motor sample exactly on the step's start
    assert not same.any() or np.allclose(d.u[same], 6.5 * c[j[same]] ** 2)
    # the step mean of the held samples, computed here by brute force
    k = len(d) // 2
    fine = np.linspace(grid[k], grid[k] + 0.1, 20001)[:-1]
    held = 6.5 * c[np.searchsorted(ts, fine, side="right") - 1] ** 2
    np.testing.assert_allclose(d.u[k], held.mean(axis=0), rtol=2e-4)
    # the vertical impulse: CT u^2 with the hover estimator's mass holds the flight up, off
    # the ground (PX4's land detector says airborne at spool-up: rows 0-21 sit at z = 0.04 m,
    # the ground holding part of the weight; it lands at row ~105)
    a, b = 22, 105
    r33 = 1 - 2 * (d.x[a:b, 4] ** 2 + d.x[a:b, 5] ** 2)
    need = 0.6 * (d.x_next[b - 1, 9] - d.x[a, 9] + 9.81 * 0.1 * (b - a))
    assert float(np.sum(r33 * d.u[a:b].sum(axis=1)) * 0.1) == pytest.approx(need, rel=0.05)


def test_sitl_log_quick_training_runs(tmp_path, capsys):
    out = tmp_path / "D.npz"
    assert main(["import", "--ulog", str(SITL), "--dt", "0.1", "--airframe",
                 str(_sitl_airframe(tmp_path)), "--velocity", "positions", "--out",
                 str(out)]) == 0
    model = tmp_path / "gp.safetensors"
    assert main(["train", "gp", "--data", str(out), "--out", str(model), "--preset",
                 "quick"]) == 0, capsys.readouterr().err
    assert model.exists()


def _refusal(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    line = [e for e in err if "error:" in e]
    assert len(line) == 1, err
    return line[0]


def test_ground_log_is_refused_no_airborne_part(tmp_path, capsys):
    msg = _refusal(capsys, ["import", "--ulog", str(GROUND), "--dt", "0.1", "--airframe",
                            str(_sitl_airframe(tmp_path)), "--out", str(tmp_path / "D.npz")])
    assert "ground-old-topics.ulg" in msg and "no airborne part" in msg and "never armed" in msg
    assert not (tmp_path / "D.npz").exists()


def test_vtol_log_is_refused_not_a_quadrotor_and_sparse(tmp_path, capsys):
    frame = str(_sitl_airframe(tmp_path))
    msg = _refusal(capsys, ["import", "--ulog", str(VTOL), "--dt", "0.05", "--airframe", frame,
                            "--out", str(tmp_path / "D.npz")])
    assert "vtol-sparse.ulg" in msg and "MAV_TYPE 22" in msg and "standard VTOL" in msg
    assert "too sparse" in msg and "actuator_outputs" in msg
    # at a step its 10 Hz outputs resolve, the vehicle type alone refuses it
    msg = _refusal(capsys, ["import", "--ulog", str(VTOL), "--dt", "0.2", "--airframe", frame,
                            "--out", str(tmp_path / "D.npz")])
    assert "MAV_TYPE 22" in msg and "too sparse" not in msg


def test_sitl_log_refusals_name_the_cause(tmp_path, capsys):
    frame = str(_sitl_airframe(tmp_path))
    out = str(tmp_path / "D.npz")
    msg = _refusal(capsys, ["import", "--ulog", str(SITL), "--dt", "0.05", "--airframe", frame,
                            "--out", out])
    assert "too sparse for the step --dt 0.05 s" in msg and "actuator_motors" in msg
    assert "--dt >= 0.1" in msg
    msg = _refusal(capsys, ["import", "--ulog", str(SITL), "--dt", "0.1", "--out", out])
    assert "--airframe" in msg and "mass and inertia" in msg
    msg = _refusal(capsys, ["import", "--ulog", str(SITL), "--dt", "0.1", "--airframe", frame,
                            "--window", "0,15", "--out", out])
    assert "never airborne in --window 0,15 s" in msg
    msg = _refusal(capsys, ["import", "--ulog", str(SITL), "--dt", "0.1", "--airframe", frame,
                            "--window", "5,1", "--out", out])
    assert "--window" in msg
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(b"not a ulog at all" * 10)
    msg = _refusal(capsys, ["import", "--ulog", str(bad), "--dt", "0.1", "--airframe", frame,
                            "--out", out])
    assert "readable PX4 ULog" in msg


def test_window_cuts_the_flight(tmp_path):
    frame = Airframe(name="sitl", mass=0.6, inertia=(0.005, 0.005, 0.009))
    read = read_ulog(SITL, 0.1, frame, window=(20.0, 24.0), velocity="positions")
    (table,) = read.tables
    assert table.t[0] == pytest.approx(20.0) and 23.9 < table.t[-1] <= 24.0


def test_airframe_values_that_disagree_with_the_log_are_warned(tmp_path, caplog):
    path = tmp_path / "wrong.toml"
    path.write_text(SITL_TOML + "max_thrust = 9.0\n")
    with caplog.at_level(logging.WARNING):
        assert main(["import", "--ulog", str(SITL), "--dt", "0.1", "--airframe", str(path),
                     "--velocity", "positions", "--out", str(tmp_path / "D.npz")]) == 0
    said = [r.getMessage() for r in caplog.records if "CA_ROTOR" in r.getMessage()]
    assert len(said) == 1 and "rotor_max_thrust" in said[0] and "9.0" in said[0]
    assert TransitionDataset.load(tmp_path / "D.npz").airframe.max_thrusts.tolist() == [6.5] * 4
    # a file that gives no rotor values is not warned about the log's
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        assert main(["import", "--ulog", str(SITL), "--dt", "0.1", "--airframe",
                     str(_sitl_airframe(tmp_path)), "--velocity", "positions", "--out",
                     str(tmp_path / "D.npz")]) == 0
    assert not [r for r in caplog.records if "CA_ROTOR" in r.getMessage()]


# ------------------------------------------------------------------ a simulated flight as ULog
def _format(name: str, fields: list[tuple[str, int, str]]) -> ULog.MessageFormat:
    text = name + ":" + "".join(f"{t}{f'[{n}]' if n else ''} {f};" for t, n, f in fields)
    return ULog.MessageFormat(text.encode(), None)


def write_ulog(path: Path, topics: dict, params: dict) -> Path:
    """A ULog file by pyulog's writer: ``topics`` maps a name to ``(fields, data)`` with
    fields ``[(type, array size, name)]`` (``timestamp`` first) and data ``{flat field name:
    array}``; ``params`` the initial parameters (int -> int32, float -> float32)."""
    ulog = ULog(None)
    ulog._file_version = 1
    ulog._msg_info_dict = {"sys_name": "rampnet-test", "ver_hw": "SIM"}
    ulog._msg_info_dict_types = {k: f"char[{len(v)}]" for k, v in ulog._msg_info_dict.items()}
    ulog._initial_parameters = dict(params)
    for msg_id, (name, (fields, data)) in enumerate(topics.items()):
        ulog._message_formats[name] = _format(name, fields)
        item = ULog.Data.__new__(ULog.Data)
        item.multi_id, item.msg_id, item.name, item.timestamp_idx = 0, msg_id, name, 0
        item.field_data = [ULog._FieldData(f"{f}[{i}]" if n else f, t)
                           for t, n, f in fields for i in range(max(n, 1))]
        item.data = {fd.field_name: np.asarray(data[fd.field_name]) for fd in item.field_data}
        ulog._data_list.append(item)
    last = max(int(d.data["timestamp"][-1]) for d in ulog._data_list)
    ulog._last_timestamp = last
    ulog.write_ulog(str(path))
    return path


def _rows_of(d: TransitionDataset) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A one-flight dataset's rows as a log has them: times (K + 1,) s, states (K + 1, 13),
    thrusts (K + 1, 4) N (the last held)."""
    return (d.dt * np.arange(len(d) + 1), np.vstack([d.x, d.x_next[-1:]]),
            np.vstack([d.u, d.u[-1:]]))


def flight_as_ulog(path: Path, t: np.ndarray, x: np.ndarray, u: np.ndarray, airframe: Airframe,
                   start_us: int = 1_000_000, ftype: str = "double",
                   airborne_from_s: float = -0.5) -> Path:
    """A flight (times s, states (K, 13) ours, thrusts (K, 4) N) as a current-PX4 log: NED /
    FRD topics at the flight's rate, actuator_motors = sqrt(T / CT), CA_ROTOR parameters of
    ``airframe``, armed and airborne from ``airborne_from_s`` after the first sample."""
    stamp = start_us + np.round(t * 1e6).astype(np.uint64)
    event = np.array([int(stamp[0]) + int(round(airborne_from_s * 1e6))], np.uint64)
    p, v = ned_to_ours(x[:, 0:3]), ned_to_ours(x[:, 7:10])  # each its own inverse
    q = px4_to_ours_quat(x[:, 3:7])
    w = frd_to_flu(x[:, 10:13])
    ct = airframe.max_thrusts
    c = np.sqrt(u / ct)
    ts = [("uint64_t", 0, "timestamp")]
    topics = {
        "vehicle_local_position": (ts + [(ftype, 0, k) for k in ("x", "y", "z", "vx", "vy", "vz")],
                                   {"timestamp": stamp, "x": p[:, 0], "y": p[:, 1], "z": p[:, 2],
                                    "vx": v[:, 0], "vy": v[:, 1], "vz": v[:, 2]}),
        "vehicle_attitude": (ts + [(ftype, 4, "q")], {"timestamp": stamp, **{
            f"q[{i}]": q[:, i] for i in range(4)}}),
        "vehicle_angular_velocity": (ts + [(ftype, 3, "xyz")], {"timestamp": stamp, **{
            f"xyz[{i}]": w[:, i] for i in range(3)}}),
        "actuator_motors": (ts + [(ftype, 4, "control")], {"timestamp": stamp, **{
            f"control[{i}]": c[:, i] for i in range(4)}}),
        "vehicle_status": (ts + [("uint8_t", 0, "arming_state")],
                           {"timestamp": event, "arming_state": np.array([2], np.uint8)}),
        "vehicle_land_detected": (ts + [("uint8_t", 0, "landed")],
                                  {"timestamp": event, "landed": np.array([0], np.uint8)}),
    }
    params = {"MAV_TYPE": 2, "CA_ROTOR_COUNT": 4}
    for i, ((px, py), spin) in enumerate(zip(airframe.rotor_positions, airframe.rotor_spin)):
        params.update({f"CA_ROTOR{i}_PX": float(px), f"CA_ROTOR{i}_PY": float(-py),
                       f"CA_ROTOR{i}_KM": float(spin * airframe.k_drag),
                       f"CA_ROTOR{i}_CT": float(ct[i])})
    return write_ulog(path, topics, params)


@pytest.fixture(scope="module")
def simulated():
    from rampnet.collect import CollectConfig, collect

    return collect(CollectConfig(radii=(3.0,), speeds=(1.75,)))


def test_simulated_flight_round_trips_through_a_ulog(simulated, tmp_path):
    """collect's flight (MPC at 20 Hz, T = 0.05 s) written as a ULog with every topic at
    20 Hz and imported on the same 0.05 s grid: no interpolation happens (every grid time is
    a sample time, to 1e-15 s), so the dataset comes back to float64 rounding of the frame
    maps (sums of two products by 1/sqrt(2)) and of thrust = CT (sqrt(T / CT))^2, ~1e-15
    relative; 1e-9 leaves room for the microsecond timestamps (grid times within 1e-15 s of
    them) and for nothing else."""
    d = simulated
    af = d.airframe
    t, x, u = _rows_of(d)
    path = flight_as_ulog(tmp_path / "sim.ulg", t, x, u, af)
    back, frame = import_ulog(path, d.dt, af)
    assert frame == af  # CA_ROTOR (float32) agree with the airframe: its exact values kept
    assert len(back) == len(d)
    for name in ("x", "u", "x_next"):
        np.testing.assert_allclose(getattr(back, name), getattr(d, name), rtol=0, atol=1e-9)
    # the same through the CLI, with the airframe as a file
    from rampnet.quadrotor import save_airframe

    out = tmp_path / "D.npz"
    assert main(["import", "--ulog", str(path), "--dt", str(d.dt), "--airframe",
                 str(save_airframe(af, tmp_path / "af.json")), "--out", str(out)]) == 0
    loaded = TransitionDataset.load(out)
    np.testing.assert_allclose(loaded.x_next, d.x_next, rtol=0, atol=1e-9)


def test_float32_topics_as_px4_logs_them_round_trip_to_float32_precision(simulated, tmp_path):
    """PX4 logs float32: the same flight comes back to float32's 6-7 digits (positions of a
    few m: 1e-6 m; thrusts ~2 N: 1e-6 N), not worse (no resampling error added)."""
    d = simulated
    t, x, u = _rows_of(d)
    path = flight_as_ulog(tmp_path / "sim32.ulg", t, x, u, d.airframe, ftype="float")
    back, _ = import_ulog(path, d.dt, d.airframe)
    np.testing.assert_allclose(back.x, d.x, rtol=0, atol=5e-6)
    np.testing.assert_allclose(back.u, d.u, rtol=0, atol=5e-6)


def test_a_coarser_grid_averages_the_motors_and_samples_the_states(simulated, tmp_path):
    """On T = 2 x the log's step the states are the log's every other row (grid = samples)
    and u_k the mean of the two held thrusts of the step."""
    d = simulated
    t, x, u = _rows_of(d)
    path = flight_as_ulog(tmp_path / "sim.ulg", t, x, u, d.airframe)
    (table,) = read_ulog(path, 2 * d.dt, d.airframe).tables  # the grid, before any check
    n = len(table.t) - 1
    np.testing.assert_allclose(table.t - table.t[0], 2 * d.dt * np.arange(n + 1), atol=1e-12)
    np.testing.assert_allclose(table.x, x[0:2 * n + 1:2], atol=1e-9)
    np.testing.assert_allclose(table.inputs[:n], 0.5 * (u[0:2 * n:2] + u[1:2 * n:2]),
                               atol=1e-9)


def test_read_ulog_refuses_a_non_quadrotor_rotor_count(simulated, tmp_path):
    params = ULog(str(SITL)).initial_parameters
    with pytest.raises(ConfigError, match="CA_ROTOR_COUNT"):
        rotor_setup({**params, "CA_ROTOR_COUNT": 6}, hummingbird(), "x.ulg")


def test_a_log_without_ca_parameters_takes_px4s_mixer_order(simulated, tmp_path, caplog):
    """An older log: PWM actuator_outputs in PX4's quad-X motor order (front-right,
    back-left, front-left, back-right) and no CA_ROTOR parameters. The Hummingbird's rotors
    (front-right, back-right, back-left, front-left) get motors 0, 3, 1, 2; the commands go
    through the fitted thrust map, which finds the simulated thrusts back (scale ~1)."""
    d = simulated
    af = d.airframe
    t, x, u = _rows_of(d)
    path = flight_as_ulog(tmp_path / "sim.ulg", t, x, u, af)
    ulog = ULog(str(path))
    motors = next(m for m in ulog._data_list if m.name == "actuator_motors")
    c = np.stack([motors.data[f"control[{j}]"] for j in range(4)], axis=1)
    order = (0, 3, 1, 2)  # airframe rotor j is PX4 motor order[j]
    pwm = np.empty_like(c)
    pwm[:, list(order)] = 1000.0 + 1000.0 * c
    topics = {}
    for item in ulog._data_list:
        fmt = ulog._message_formats[item.name].fields
        topics[item.name] = (fmt, item.data)
    topics.pop("actuator_motors")
    topics["actuator_outputs"] = ([("uint64_t", 0, "timestamp"), ("float", 4, "output")],
                                  {"timestamp": motors.data["timestamp"],
                                   **{f"output[{m}]": pwm[:, m] for m in range(4)}})
    old = write_ulog(tmp_path / "old.ulg", topics, {"MAV_TYPE": 2, "PWM_MIN": 1000,
                                                    "PWM_MAX": 2000})
    with caplog.at_level(logging.WARNING):
        back, frame = import_ulog(old, d.dt, af)
    assert frame == af and not [r for r in caplog.records if "rotor_spin" in r.getMessage()]
    fit = back.flights[0]["thrust_map"]
    assert fit["scale"] == pytest.approx(1.0, abs=0.05)
    np.testing.assert_allclose(back.u, d.u * fit["scale"], rtol=1e-5)  # float32 PWM
    # any other motor order would put other rotors' thrusts in the columns
    wrong = d.u[:, [1, 2, 3, 0]] * fit["scale"]
    assert np.abs(back.u - wrong).max() > 0.1


def test_import_never_writes_over_its_ulog(tmp_path, capsys):
    log = tmp_path / "flight.ulg"
    log.write_bytes(SITL.read_bytes())
    msg = _refusal(capsys, ["import", "--ulog", str(log), "--dt", "0.1", "--airframe",
                            str(_sitl_airframe(tmp_path)), "--out", str(log)])
    assert "--ulog" in msg and log.read_bytes() == SITL.read_bytes()
    msg = _refusal(capsys, ["import", "--ulog", str(log), "--csv", str(log), "--dt", "0.1",
                            "--out", str(tmp_path / "D.npz")])
    assert "one kind" in msg


def test_older_topics_are_read_rates_inside_the_attitude_and_pwm_outputs(tmp_path):
    """ground-old-topics.ulg (older PX4): body rates from vehicle_attitude's rollspeed etc.,
    motors from PWM actuator_outputs normalised by the log's PWM_MIN/MAX (1075/1950)."""
    from rampnet.learning.ulog_import import _open, _signals

    ulog = _open(GROUND)
    sig = _signals(ulog, GROUND, dict(ulog.initial_parameters), None)
    assert sig.rates.name == "vehicle_attitude" and sig.rate_keys[0] == "rollspeed"
    assert sig.motors.name == "actuator_outputs" and sig.motor_range == (1075.0, 1950.0)
    # a log without the position topic says what it lacks and what it has
    topics = {"vehicle_attitude": ([("uint64_t", 0, "timestamp"), ("float", 4, "q")],
                                   {"timestamp": np.arange(1, 5, dtype=np.uint64) * 10_000,
                                    **{f"q[{i}]": np.full(4, float(i == 0)) for i in range(4)}})}
    with pytest.raises(ConfigError, match="vehicle_local_position.*it has: vehicle_attitude"):
        read_ulog(write_ulog(tmp_path / "x.ulg", topics, {"MAV_TYPE": 2}), 0.1, hummingbird())


def test_an_airborne_part_the_topics_do_not_cover_is_refused(simulated, tmp_path):
    """Armed and airborne only after the state topics stop (the log goes on: the vehicle's
    status is logged for 4 s more)."""
    d = simulated
    t, x, u = _rows_of(d)
    path = flight_as_ulog(tmp_path / "late.ulg", t, x, u, d.airframe,
                          airborne_from_s=float(t[-1]) + 1.0)
    ulog = ULog(str(path))
    topics = {item.name: (ulog._message_formats[item.name].fields, item.data)
              for item in ulog._data_list}
    stamp = topics["vehicle_status"][1]["timestamp"]
    topics["vehicle_status"] = (topics["vehicle_status"][0], {
        "timestamp": np.append(stamp, stamp + 4_000_000), "arming_state": np.array([2, 2],
                                                                                   np.uint8)})
    late = write_ulog(tmp_path / "late2.ulg", topics, ulog.initial_parameters)
    with pytest.raises(ConfigError, match="do not cover the airborne part"):
        read_ulog(late, d.dt, d.airframe)


@pytest.mark.parametrize("layout, positions, want", [
    ("x", ((0.17, -0.17), (-0.17, -0.17), (-0.17, 0.17), (0.17, 0.17)), (0, 3, 1, 2)),
    # an H / wide frame (60 deg from the x axis): still one rotor per quadrant
    ("h", ((0.1, 0.2), (0.1, -0.2), (-0.1, -0.2), (-0.1, 0.2)), (2, 0, 3, 1)),
    ("+", ((0.2, 0.0), (0.0, 0.2), (-0.2, 0.0), (0.0, -0.2)), (2, 1, 3, 0)),
])
def test_px4_mixer_order_by_layout(layout, positions, want):
    """Without CA parameters: PX4's quad X motors are front-right, back-left, front-left,
    back-right; quad + right, left, front, back."""
    from rampnet.learning.ulog_import import _mixer_order

    px4_spin = (1, 1, -1, -1)
    spin = tuple(px4_spin[m] for m in want)
    frame = Airframe(name=layout, mass=0.7, rotor_positions=positions, rotor_spin=spin,
                     k_drag=0.016)
    assert _mixer_order(frame, "x.ulg") == want


def test_read_ulogs_joins_the_flights_of_one_vehicle_and_refuses_two(simulated, tmp_path):
    """Several logs: every flight in order (each log's tables as read_ulog reads it alone)
    and the one airframe; logs whose CA_ROTOR parameters give different vehicles refused."""
    from dataclasses import replace

    from rampnet.learning.ulog_import import read_ulogs

    d = simulated
    t, x, u = _rows_of(d)
    a = flight_as_ulog(tmp_path / "a.ulg", t, x, u, d.airframe)
    b = flight_as_ulog(tmp_path / "b.ulg", t, x, u, d.airframe, start_us=5_000_000)
    both = read_ulogs([a, b], d.dt, d.airframe)
    alone = [read_ulog(p, d.dt, d.airframe) for p in (a, b)]
    assert both.airframe == alone[0].airframe == alone[1].airframe
    assert len(both.tables) == sum(len(r.tables) for r in alone) == 2
    for got, want in zip(both.tables, [tb for r in alone for tb in r.tables]):
        np.testing.assert_array_equal(got.x, want.x)
        np.testing.assert_array_equal(got.inputs, want.inputs)
    stronger = replace(d.airframe, rotor_max_thrust=tuple(1.2 * d.airframe.max_thrusts))
    c = flight_as_ulog(tmp_path / "c.ulg", t, x, np.minimum(u, stronger.max_thrusts), stronger)
    with pytest.raises(ConfigError, match="--ulog.*logs of one vehicle"):
        read_ulogs([a, c], d.dt, d.airframe, field="--ulog")
