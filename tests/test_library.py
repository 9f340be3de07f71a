"""rampnet as a library (issue 12): own plants, own data, own trajectories, seeds, --set."""
import json
import math
import textwrap
from dataclasses import fields, replace

import numpy as np
import pytest

from rampnet.cli import main
from rampnet.errors import ConfigError, ShapeError
from rampnet.flightlog import FlightLog
from rampnet.flightspec import FlightSpec
from rampnet.integrators import rk4
from rampnet.collect import CollectConfig, ExcitedController, collect
from rampnet.learning.dataset import (
    LOG_COLUMNS,
    TransitionDataset,
    read_log_csv,
    synthetic_dataset,
    write_log_csv,
)
from rampnet.presets import parse_field
from rampnet.quadrotor.dynamics import nominal_ode
from rampnet.quadrotor.params import hummingbird
from rampnet.sim import Disturbances, Plant, PlantProtocol
from rampnet.trajectories import (
    Circle,
    SpeedProfile,
    make_trajectory,
    register_trajectory,
    speed_profile,
    trajectory_names,
    unregister_trajectory,
)

AF = hummingbird()
T = 0.05
#: one short training flight (circle r = 3 m at 1.75 m/s: 15.77 s = 315 steps of T, 314
#: transitions)
SMALL = dict(radii=(3.0,), speeds=(1.75,))


# ------------------------------------------------------------------ 1. the plant protocol
class _Hold:
    """Calls the wrapped controller every ``every``-th call and holds its command between."""

    def __init__(self, controller, every):
        self.controller, self.every, self.k, self.u = controller, every, 0, None

    def reset(self):
        self.controller.reset()
        self.k = 0

    @property
    def last_fallback(self):
        return self.controller.last_fallback

    def __call__(self, t, x):
        if self.k % self.every == 0:
            self.u = self.controller(t, x)
        self.k += 1
        return self.u


class _DragPlant:
    """A user's own plant: Eq. (8) plus linear drag -c v, RK4 with 25 substeps per 0.05 s."""

    def __init__(self, c=0.4):
        self.airframe, self.c, self.x = AF, c, None

    def f(self, x, u):
        d = nominal_ode(x, u, self.airframe)
        d[..., 7:10] -= self.c * x[..., 7:10]
        return d

    def reset(self, x0):
        self.x = np.array(x0, dtype=float)

    def step(self, u, duration):
        n = int(round(duration * 500))
        self.x = rk4(self.f, self.x, np.clip(u, 0, AF.max_thrust), duration, n)
        return self.x.copy()


def test_plant_protocol_is_what_fly_needs():
    assert isinstance(Plant(AF, Disturbances()), PlantProtocol)
    assert isinstance(_DragPlant(), PlantProtocol)

    class NoStep:
        airframe, x = AF, np.zeros(13)

        def reset(self, x0):
            pass

    assert not isinstance(NoStep(), PlantProtocol)
    with pytest.raises(ConfigError, match="PlantProtocol"):
        collect(CollectConfig(**SMALL), plant_factory=lambda seed: NoStep())


PLANT_MODULE = '''
import numpy as np
from rampnet.integrators import rk4
from rampnet.quadrotor import hummingbird, nominal_ode


class DragPlant:
    def __init__(self, seed):
        self.airframe, self.seed, self.x = hummingbird(), seed, None

    def f(self, x, u):
        d = nominal_ode(x, u, self.airframe)
        d[..., 7:10] -= 0.4 * x[..., 7:10]
        return d

    def reset(self, x0):
        self.x = np.array(x0, dtype=float)

    def step(self, u, duration):
        self.x = rk4(self.f, self.x, u, duration, int(round(duration * 500)))
        return self.x.copy()


def make_plant(seed):
    return DragPlant(seed)
'''


def test_rampnet_collect_with_a_user_plant(tmp_path, monkeypatch, capsys):
    (tmp_path / "my_plants.py").write_text(PLANT_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "D.npz"
    assert main(["collect", "--plant", "my_plants:make_plant", "--radii", "3", "--speeds",
                 "1.75", "--out", str(out)]) == 0
    data = TransitionDataset.load(out, airframe=AF, dt=T)
    assert len(data) == 314 and data.meta["plant"] == "custom"
    assert data.meta["plant_type"] == "my_plants.DragPlant"
    assert "disturbance_config" not in data.meta  # --disturbances is not what flew
    from my_plants import DragPlant

    # second implementation: the user's own equations, integrated here from each (x_k, u_k)
    np.testing.assert_allclose(data.x_next, rk4(DragPlant(0).f, data.x, data.u, T, 25),
                               rtol=0, atol=1e-9)
    # ... and not the nominal plant's: the drag is visible in the data
    nominal = rk4(lambda x, u: nominal_ode(x, u, AF), data.x, data.u, T, 25)
    assert np.abs(data.x_next[:, 7:10] - nominal[:, 7:10]).max() > 1e-3
    capsys.readouterr()
    assert main(["collect", "--plant", "my_plants:nothing", "--out", str(out)]) == 2
    assert "no attribute 'nothing'" in capsys.readouterr().err


# ------------------------------------------------------------------ 2. bring your own data
def _flight_at_500hz(config: CollectConfig):
    """Flight 0 of ``collect(config)`` rebuilt by hand, logged at 500 Hz (its command held
    for 25 log rows = one step T)."""
    from rampnet.control.mpc import MpcController
    from rampnet.control.settings import MpcSettings
    from rampnet.flight import fly
    from rampnet.models.nominal import NominalModel

    traj = make_trajectory(config.trajectory, radius=config.radii[0], speed=config.speeds[0])
    mpc = MpcController(NominalModel(AF, T), traj, MpcSettings(horizon=1.0, N=20))
    controller = _Hold(ExcitedController(mpc, config.excitation_std, AF.max_thrust,
                                         config.seed), 25)
    plant = Plant(AF, Disturbances.preset(config.disturbances), seed=config.seed + 1000)
    steps = round(traj.duration / T)  # as many steps of T as the flight at 1/T has
    return fly(controller, plant, traj, control_rate=500.0, duration=steps * T)


@pytest.fixture(scope="module")
def log_500hz():
    return _flight_at_500hz(CollectConfig(**SMALL))


def test_from_log_of_a_500hz_flight_equals_collects_transitions(log_500hz, tmp_path):
    log = log_500hz
    assert log.status == "ok" and len(log.t) == 25 * 315
    mine = TransitionDataset.from_log(log.t, log.x, log.u, T, AF)
    theirs = collect(CollectConfig(**SMALL))
    assert len(mine) == len(theirs) == 314
    for name in ("x", "u", "x_next"):
        np.testing.assert_allclose(getattr(mine, name), getattr(theirs, name), rtol=0,
                                   atol=1e-9)
    assert mine.meta["u_spread_within_step_N"] == 0.0
    # the same log through a CSV file and `rampnet import`
    csv = write_log_csv(tmp_path / "log.csv", log.t, log.x, log.u)
    assert csv.read_text().splitlines()[0] == ",".join(LOG_COLUMNS)
    out = tmp_path / "D.npz"
    assert main(["import", "--csv", str(csv), "--dt", "0.05", "--out", str(out)]) == 0
    loaded = TransitionDataset.load(out, airframe=AF, dt=T)
    for name in ("x", "u", "x_next"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(mine, name))


def _log(n=101, step=0.01, seed=0):
    """A synthetic log: distinct rows (row index in px), unit quaternions, hover-ish thrusts
    changing every row."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * step
    x = np.zeros((n, 13))
    x[:, 0] = np.arange(n)
    q = rng.normal(size=(n, 4))
    x[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    x[:, 7:] = rng.normal(size=(n, 6))
    u = rng.uniform(1.0, 2.5, (n, 4))
    return t, x, u


def test_from_log_resamples_a_jittered_clock_and_holds_the_step_s_thrust():
    t, x, u = _log(n=101, step=0.01)  # 1 s at 100 Hz; T = 5 rows
    x[:, 7] = 100.0  # px = row index: moving at 1 row per 0.01 s
    jitter = np.random.default_rng(1).uniform(-4e-4, 4e-4, t.shape)  # 4 % of a step
    jitter[0] = 0.0
    d = TransitionDataset.from_log(t + jitter, x, u, T, AF)
    assert len(d) == 20 and (d.flight == 0).all()
    # states interpolated at the grid times: px within the jitter (0.04 rows) of 5 k
    np.testing.assert_allclose(d.x[:, 0], np.arange(0, 100, 5), atol=0.05)
    np.testing.assert_allclose(d.x_next[:, 0], np.arange(5, 101, 5), atol=0.05)
    # thrusts changing every row: u_k is their time-weighted mean over step k (weights off
    # 1/5 by at most the jitter, 8 % of a row)
    np.testing.assert_allclose(d.u, u[:100].reshape(20, 5, 4).mean(axis=1), atol=0.15)
    # held for 5 rows (a controller at 1/T): exactly the command, whatever the jitter
    held = np.repeat(u[0:101:5], 5, axis=0)[:101]
    d = TransitionDataset.from_log(t + jitter, x, held, T, AF)
    np.testing.assert_array_equal(d.u, u[0:100:5])
    assert d.meta["u_spread_within_step_N"] > 0.1  # the sliver of the next command
    d = TransitionDataset.from_log(t + jitter, x, u, T, AF)
    # the thrusts changed inside each step: said in meta
    assert d.meta["u_spread_within_step_N"] > 0.1


@pytest.mark.parametrize("case, match", [
    ("nan", "NaN/inf at row 7"),
    ("inf_t", "log t"),
    ("backwards", "strictly increasing"),
    ("repeated_time", "strictly increasing"),
    ("gap", "gap of 0.07 s"),
    ("dt_not_multiple", "a multiple of the log's step"),
    ("dt_below_step", "a step >= the log's step"),
    ("dt_zero", "a finite step > 0"),
    ("xyzw_order", r"\|q\|"),
    ("thrust", "rotor thrusts in"),
    ("too_short", "at least one step"),
])
def test_from_log_refuses_malformed_logs_naming_the_rule(case, match):
    t, x, u = _log()
    dt = T
    if case == "nan":
        x[7, 8] = np.nan
    elif case == "inf_t":
        t[3] = np.inf
    elif case == "backwards":
        t[10], t[11] = t[11], t[10]
    elif case == "repeated_time":
        t[11] = t[10]
    elif case == "gap":
        t[50:] += 0.06
    elif case == "dt_not_multiple":
        dt = 0.055
    elif case == "dt_below_step":
        dt = 0.005
    elif case == "dt_zero":
        dt = 0.0
    elif case == "xyzw_order":
        x[:, 3:7] = x[:, 3:7] * 1.01
    elif case == "thrust":
        u[4, 2] = 7.0
    elif case == "too_short":
        t, x, u = t[:3], x[:3], u[:3]
    with pytest.raises(ConfigError, match=match):
        TransitionDataset.from_log(t, x, u, dt, AF)


def test_from_log_refuses_inconsistent_shapes():
    t, x, u = _log()
    with pytest.raises(ShapeError, match="x has shape"):
        TransitionDataset.from_log(t, x[:, :12], u, T, AF)
    with pytest.raises(ShapeError, match="u has shape"):
        TransitionDataset.from_log(t, x, u[:-1], T, AF)
    with pytest.raises(ShapeError, match="t has shape"):
        TransitionDataset.from_log(t[:, None], x, u, T, AF)


def _write(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(map(str, r)) for r in rows)
                    + "\n")
    return path


def test_csv_columns_in_any_order_and_comments(tmp_path):
    t, x, u = _log()
    data = np.column_stack([t, x, u])
    order = list(reversed(range(len(LOG_COLUMNS))))
    path = tmp_path / "log.csv"
    path.write_text("# my logger, 100 Hz\n" + ",".join(LOG_COLUMNS[i] for i in order) + "\n"
                    + "\n".join(",".join(repr(float(v)) for v in row[order]) for row in data) + "\n")
    t2, x2, u2 = read_log_csv(path)
    np.testing.assert_array_equal(t2, t)
    np.testing.assert_array_equal(x2, x)
    np.testing.assert_array_equal(u2, u)


@pytest.mark.parametrize("case, match", [
    ("missing", "missing \\['T3'\\]"),
    ("unknown", "unknown \\['yaw'\\]"),
    ("xyzw_names", "missing \\['qw'\\]"),
    ("not_numbers", "CSV line 4"),
    ("ragged", "18 comma-separated values"),
    ("gap", "gap of"),
    ("nan", "NaN/inf at row"),
    ("wrong_dt", "a multiple of the log's step"),
])
def test_rampnet_import_exits_2_with_one_clear_line(case, match, tmp_path, capsys):
    t, x, u = _log()
    rows = np.column_stack([t, x, u]).tolist()
    header = list(LOG_COLUMNS)
    dt = "0.05"
    if case == "missing":
        header, rows = header[:-1], [r[:-1] for r in rows]
    elif case == "unknown":
        header, rows = header + ["yaw"], [r + [0.0] for r in rows]
    elif case == "xyzw_names":
        header[4] = "q_w"
    elif case == "not_numbers":
        rows[2][5] = "abc"
    elif case == "ragged":
        rows[4] = rows[4][:-2]
    elif case == "gap":
        rows = rows[:40] + rows[50:]
    elif case == "nan":
        rows[9][2] = "nan"
    elif case == "wrong_dt":
        dt = "0.033"
    csv = _write(tmp_path / "log.csv", header, rows)
    code = main(["import", "--csv", str(csv), "--dt", dt, "--out", str(tmp_path / "D.npz")])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "rampnet import: error:" in err
    assert __import__("re").search(match, err), err
    assert not (tmp_path / "D.npz").exists()


@pytest.mark.slow
def test_a_csv_log_imports_trains_and_flies(log_500hz, tmp_path, capsys):
    csv = write_log_csv(tmp_path / "log.csv", log_500hz.t, log_500hz.x, log_500hz.u)
    data = tmp_path / "D.npz"
    assert main(["import", "--csv", str(csv), "--dt", "0.05", "--out", str(data)]) == 0
    model = tmp_path / "gp.safetensors"
    assert main(["train", "gp", "--data", str(data), "--out", str(model),
                 "--preset", "quick"]) == 0
    capsys.readouterr()
    assert main(["fly", "--controller", "gp-mpc", "--model", str(model), "--duration", "8",
                 "--out", str(tmp_path / "fly"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "ok" and summary["rmse"] < 0.5


# ------------------------------------------------------------------ 3. trajectories
USER_MODULE = '''
import math
import numpy as np
from rampnet.trajectories import FourierPath, PathTrajectory, speed_profile


class TiltedCircle(PathTrajectory):
    """A circle of radius r tilted so that z = height + tilt * sin(theta)."""

    def __init__(self, speed=1.0, height=1.0, radius=2.0, duration=None, tilt=0.3):
        self.radius, self.height, self.tilt = radius, height, tilt
        path = FourierPath(np.array([0.0, 0.0, height]), np.array([1.0]),
                           np.array([[radius, 0.0, 0.0]]), np.array([[0.0, radius, tilt]]))
        length = math.hypot(radius, tilt)  # max |dp/dtheta|
        profile = speed_profile(speed, 2 * math.pi * length / speed, duration=duration)
        super().__init__("tilted-circle", path, length, profile)

    def to_dict(self):
        return {"name": self.name, "radius": self.radius, "height": self.height,
                "tilt": self.tilt, "speed": self.max_speed, "duration": self.duration}


def not_a_trajectory(speed=1.0, height=1.0, radius=3.0, duration=None):
    return "a circle"
'''


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    (tmp_path / "my_refs.py").write_text(textwrap.dedent(USER_MODULE))
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "my_refs"


def test_speed_profile_is_the_builtin_rule():
    c = Circle(radius=3.0, speed=1.0)
    assert speed_profile(1.0, 2 * math.pi * 3.0) == c.profile
    assert speed_profile(4.0, 1.0) == SpeedProfile(4.0, ramp_time=4.0, cruise_time=10.0)
    assert speed_profile(1.0, 100.0, ramp_time=3.0, duration=20.0).cruise_time == 13.0
    with pytest.raises(ConfigError, match="duration"):
        speed_profile(1.0, 10.0, duration=4.0)


def test_a_user_trajectory_flies_through_rampnet_fly(user_module, tmp_path, capsys):
    out = tmp_path / "fly"
    code = main(["fly", "--trajectory", f"{user_module}:TiltedCircle", "--radius", "2",
                 "--speed", "1.5", "--duration", "6", "--disturbances", "none",
                 "--out", str(out), "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["status"] == "ok" and summary["rmse"] < 0.05
    log = FlightLog.load(out / "flight.npz")
    # second implementation: the user's class, sampled here, is the reference that was flown
    from my_refs import TiltedCircle

    ref = TiltedCircle(speed=1.5, radius=2.0, duration=6.0).sample(log.t, AF).state()
    np.testing.assert_allclose(log.x_ref, ref, atol=1e-12)
    assert np.ptp(log.x_ref[:, 2]) > 0.2  # it is the tilted one, not a built-in circle


def test_register_trajectory_by_name(user_module, tmp_path, capsys):
    from my_refs import TiltedCircle

    register_trajectory("tilted", TiltedCircle)
    try:
        assert "tilted" in trajectory_names()
        with pytest.raises(ConfigError, match="not yet registered"):
            register_trajectory("tilted", TiltedCircle)
        traj = FlightSpec(trajectory="tilted", radius=2.0, duration=6.0).build_trajectory()
        assert isinstance(traj, TiltedCircle) and traj.radius == 2.0
        assert main(["fly", "--trajectory", "tilted", "--radius", "2", "--duration", "6",
                     "--disturbances", "none", "--out", str(tmp_path), "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["status"] == "ok"
    finally:
        unregister_trajectory("tilted")
    assert "tilted" not in trajectory_names()
    with pytest.raises(ConfigError, match="built-ins"):
        register_trajectory("circle", TiltedCircle)
    with pytest.raises(ConfigError, match="import spec"):
        register_trajectory("a:b", TiltedCircle)


@pytest.mark.parametrize("argv, match", [
    (["--trajectory", "square"], "'circle', 'lemniscate', 'random', 'ellipse' or an import"),
    (["--trajectory", "no_such_module_xyz:Foo"], "an importable module"),
    (["--trajectory", "my_refs:Nope"], "no attribute 'Nope'"),
    (["--trajectory", "my_refs:not_a_trajectory"], "returns a rampnet.trajectories.Trajectory"),
    (["--trajectory", "os.path:join(1)"], "'package.module:attribute'"),
    (["--trajectory", "circle", "--trajectory-seed", "3"], "takes no seed"),
])
def test_bad_trajectories_exit_2(user_module, argv, match, capsys):
    assert main(["fly", *argv, "--duration", "6"]) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err


def test_a_user_trajectory_in_a_sweep(user_module, tmp_path):
    from rampnet.experiments.executors import run_sweep
    from rampnet.experiments.sweep import fly_task

    task = fly_task(controller="nominal-mpc", trajectory=f"{user_module}:TiltedCircle",
                    radius=2.0, speed=1.0, duration=6.0, disturbances="none")
    result = run_sweep([task], tmp_path, workers=0, progress=False)
    rows = [json.loads(line) for line in (tmp_path / "results.jsonl").read_text().splitlines()]
    assert result.statuses == {"ok": 1}
    assert rows[-1]["status"] == "ok" and rows[-1]["rmse"] < 0.05


def test_reproduce_configs_take_a_user_trajectory(user_module):
    from rampnet.experiments.paper import build_plan, make_config

    case = {"name": "mine", "trajectory": f"{user_module}:TiltedCircle", "radius": 2.0,
            "speed": 1.0, "height": 1.0}
    cfg = make_config("quick", "generalization", overrides={"generalization": {
        "regimes": ["paper"], "methods": ["nominal-mpc"], "cases": [case]}})
    flights = [t for t in build_plan(cfg)["generalization"] if t.kind == "fly"]
    assert [t.params["spec"]["trajectory"] for t in flights] == [case["trajectory"]]
    # what the sweep then flies is the user's reference (FlightSpec builds it)
    spec = FlightSpec(**flights[0].params["spec"])
    assert type(spec.build_trajectory()).__name__ == "TiltedCircle"


def test_collect_takes_a_user_trajectory_spec(user_module):
    cfg = CollectConfig(trajectory=f"{user_module}:TiltedCircle", **SMALL)
    assert cfg.trajectory.endswith(":TiltedCircle")
    with pytest.raises(ConfigError, match="takes no seed"):
        CollectConfig(trajectory=f"{user_module}:TiltedCircle", trajectory_seed=2)
    assert "trajectory_seed" not in CollectConfig().to_dict()  # sweep keys unchanged


# ------------------------------------------------------------------ 4. seeds
def test_reference_seed_and_plant_seed_are_independent_in_flightspec():
    def ref(**kw):
        spec = FlightSpec(trajectory="random", duration=6.0, **kw)
        return spec.build_trajectory().sample(np.linspace(0, 6, 50), AF).state()

    np.testing.assert_array_equal(ref(seed=0, trajectory_seed=17), ref(seed=5, trajectory_seed=17))
    np.testing.assert_array_equal(ref(seed=17), ref(seed=0, trajectory_seed=17))  # default
    assert np.abs(ref(seed=0, trajectory_seed=17) - ref(seed=0, trajectory_seed=18)).max() > 0.1
    with pytest.raises(ConfigError, match="trajectory_seed"):
        FlightSpec(trajectory="random", trajectory_seed=-1)


def test_trajectory_seed_on_the_cli(tmp_path, capsys):
    def fly(seed, tseed):
        out = tmp_path / f"{seed}-{tseed}"
        assert main(["fly", "--trajectory", "random", "--speed", "1", "--duration", "6",
                     "--seed", str(seed), "--trajectory-seed", str(tseed), "--out", str(out),
                     "--json"]) == 0
        capsys.readouterr()
        return FlightLog.load(out / "flight.npz")

    a, b = fly(0, 17), fly(1, 17)
    np.testing.assert_array_equal(a.x_ref, b.x_ref)        # one reference ...
    assert np.abs(a.x[:, :3] - b.x[:, :3]).max() > 1e-4    # ... two noise realisations
    assert a.config["spec"]["trajectory_seed"] == 17 and a.config["trajectory_config"]["seed"] == 17
    with pytest.raises(SystemExit) as exc:
        main(["fly", "--trajectory", "random", "--trajectory-seed", "-2"])
    assert exc.value.code == 2


def test_sweep_feasibility_checks_the_reference_that_is_flown():
    from rampnet.experiments.sweep import _feasibility, flight_params

    # the random reference 1002 at 3 m/s vs the plant-seed-0 one: different peak accelerations
    a = _feasibility(flight_params(trajectory="random", speed=3.0, trajectory_seed=1002))
    b = _feasibility(flight_params(trajectory="random", speed=3.0, seed=1002))
    c = _feasibility(flight_params(trajectory="random", speed=3.0))
    assert a.peak_accel_needed == b.peak_accel_needed != c.peak_accel_needed


# ------------------------------------------------------------------ 6. --set
def _configs():
    from rampnet.registry import KINDS, train_config

    return [(kind, *train_config(kind)) for kind in KINDS]


def _as_text(value):
    if value is None:
        return "none"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, tuple):
        return ",".join(map(str, value))
    return str(value)


@pytest.mark.parametrize("kind, cls, presets", _configs())
def test_every_training_field_is_settable_from_text(kind, cls, presets):
    base = cls.preset("quick")
    for f in fields(cls):
        value = getattr(base, f.name)
        parsed = parse_field(cls, f.name, _as_text(value))
        # the config made from the text holds the same value, of the same type (a value
        # type such as the ansatz is parsed by the config itself)
        made = getattr(replace(base, **{f.name: parsed}), f.name)
        assert made == value and type(made) is type(value), f.name
    with pytest.raises(ConfigError, match="one of its fields"):
        parse_field(cls, "no_such_field", "1")


def test_train_help_lists_every_field(capsys):
    for kind, cls, _ in _configs():
        with pytest.raises(SystemExit):
            main(["train", kind, "--help"])
        out = capsys.readouterr().out
        missing = [f.name for f in fields(cls) if f"  {f.name} (" not in out]
        assert not missing, (kind, missing)


@pytest.mark.parametrize("sets, match", [
    (["no_such=1"], "one of its fields"),
    (["max_epochs=ten"], "TrainConfig.max_epochs = 'ten'"),
    (["max_epochs=-1"], "an integer >= 0"),
    (["position_input=maybe"], "true or false"),
    (["mode=everything"], "TrainConfig.mode"),
    (["lr"], "field=value"),
])
def test_bad_set_exits_2_with_one_line(sets, match, tmp_path, capsys):
    data = synthetic_dataset(50, T, AF).save(tmp_path / "D.npz")
    argv = ["train", "pinn", "--data", str(data), "--out", str(tmp_path / "m.safetensors"),
            "--preset", "quick", "--seed", "4"]
    for s in sets:
        argv += ["--set", s]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and match in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "m.safetensors").exists()


def test_set_reaches_the_trainer(tmp_path, capsys):
    from rampnet.models.gp import GpModel
    from rampnet.models.pinn import PinnModel

    data = synthetic_dataset(300, T, AF).save(tmp_path / "D.npz")
    pinn = tmp_path / "p.safetensors"
    assert main(["train", "pinn", "--data", str(data), "--out", str(pinn), "--preset", "quick",
                 "--set", "hidden=8,6", "--set", "position_input=true",
                 "--set", "max_epochs=2", "--set", "n_points=200", "--threads", "1"]) == 0
    net = PinnModel.load(pinn, airframe=AF, dt=T).net
    assert net.hidden == (8, 6) and net.position_input is True
    gp = tmp_path / "g.safetensors"
    assert main(["train", "gp", "--data", str(data), "--out", str(gp), "--preset", "quick",
                 "--set", "n_points=5", "--set", "per_bin=1"]) == 0
    assert all(len(g.support) <= 5 for g in GpModel.load(gp, airframe=AF, dt=T).gps)
    assert main(["train", "gp", "--data", str(data), "--out", str(gp), "--seed", "1",
                 "--set", "seed=2"]) == 2
    assert "--set seed" in capsys.readouterr().err


# ------------------------------------------------------------------ the example
@pytest.mark.slow
def test_example_own_plant_runs(tmp_path):
    """examples/own_plant.py as a user runs it: collect on a user plant, train 3, fly 4."""
    import subprocess
    import sys
    from pathlib import Path

    example = Path(__file__).resolve().parents[1] / "examples" / "own_plant.py"
    run = subprocess.run([sys.executable, str(example), "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=1500)
    assert run.returncode == 0, run.stderr[-2000:]
    rows = {}
    for line in run.stdout.splitlines():
        cells = line.split()
        if len(cells) == 5 and cells[0] in ("nominal-mpc", "ramp-net", "knode-mpc", "gp-mpc"):
            rows[cells[0]] = (float(cells[1]), float(cells[2]), cells[4])
    assert set(rows) == {"nominal-mpc", "ramp-net", "knode-mpc", "gp-mpc"}, run.stdout
    assert all(status == "ok" for _, _, status in rows.values())
    # the user's drag is learned: every learned model beats the nominal one on that plant
    # (measured 14-18 % of nominal's RMSE with the quick presets)
    for name in ("ramp-net", "knode-mpc", "gp-mpc"):
        assert rows[name][1] < 60.0, rows
    assert (tmp_path / "D.npz").exists() and (tmp_path / "pinn.safetensors").exists()


def test_rampnet_reproduce_flies_a_user_trajectory(user_module, tmp_path, capsys):
    overrides = tmp_path / "mine.json"
    overrides.write_text(json.dumps({
        "collect": {"radii": [3.0], "speeds": [1.75]},  # a small D: only the baseline flies
        "generalization": {"regimes": ["paper"], "methods": ["nominal-mpc"], "cases": [
            {"name": "tilted", "trajectory": f"{user_module}:TiltedCircle", "radius": 2.0,
             "speed": 1.0, "duration": 6.0}]}}))
    out = tmp_path / "sweep"
    assert main(["reproduce", "--only", "generalization", "--overrides", str(overrides),
                 "--workers", "0", "--out", str(out)]) == 0
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    flights = [r for r in rows if r.get("kind") == "fly"]
    assert [(r["trajectory"], r["status"]) for r in flights] == [
        (f"{user_module}:TiltedCircle", "ok")]
    assert flights[0]["rmse"] < 0.3  # nominal MPC under the paper's disturbances (~0.11 m)
    capsys.readouterr()
    overrides.write_text("[1, 2]")
    assert main(["reproduce", "--overrides", str(overrides), "--out", str(out)]) == 2
    assert "a JSON object" in capsys.readouterr().err
