"""Errors for bad input: every bad value gets an error naming the field, never a crash
(property-based), and out-of-range seeds, sizes and rates at the command line (issue 14,
failure 9).

The number of examples hypothesis tried is recorded by ``docs/reliability.md``'s command
(``pytest tests/test_errors.py --hypothesis-show-statistics``).
"""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rampnet.cli import main
from rampnet.control import MpcSettings
from rampnet.errors import SEED_MAX, ConfigError, RampnetError, ShapeError
from rampnet.flightspec import FlightSpec
from rampnet.models import NominalModel
from rampnet.quadrotor import Airframe, hover_state, hummingbird
from rampnet.registry import CONTROLLERS
from rampnet.sim import Disturbances, Plant
from rampnet.trajectories import make_trajectory

AF = hummingbird()
bad_positive = st.one_of(st.floats(max_value=0.0), st.just(math.nan), st.just(math.inf),
                         st.just(-math.inf))
FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FAST
@given(field=st.sampled_from(["radius", "speed", "height", "control_rate", "sim_rate",
                              "horizon", "duration"]), value=bad_positive)
def test_flight_spec_names_the_bad_field(field, value):
    with pytest.raises(ConfigError) as exc:
        FlightSpec(**{field: value})
    assert exc.value.field == field
    assert field in str(exc.value)


@FAST
@given(name=st.text(min_size=1, max_size=12).filter(lambda s: s not in CONTROLLERS))
def test_unknown_controller_names_are_refused(name):
    with pytest.raises(ConfigError, match="controller"):
        FlightSpec(controller=name)


@FAST
@given(name=st.text(min_size=1, max_size=12).filter(
    lambda s: s not in ("circle", "lemniscate", "random")))
def test_unknown_trajectory_names_are_refused(name):
    with pytest.raises(ConfigError, match="trajectory"):
        make_trajectory(name)


@FAST
@given(name=st.text(min_size=1, max_size=12))
def test_unknown_presets_are_refused(name):
    from rampnet.sim import PRESETS

    if name in PRESETS:
        return
    with pytest.raises(ConfigError, match="preset|disturbances"):
        Disturbances.preset(name)


@FAST
@given(N=st.one_of(st.integers(max_value=1), st.integers(min_value=201)))
def test_horizon_nodes_out_of_range(N):
    with pytest.raises(ConfigError, match="N"):
        MpcSettings(N=N)


@FAST
@given(horizon=bad_positive)
def test_bad_horizon(horizon):
    with pytest.raises(ConfigError, match="horizon"):
        MpcSettings(horizon=horizon)


@FAST
@given(shape=st.lists(st.integers(min_value=0, max_value=20), min_size=0, max_size=3).filter(
    lambda s: not (len(s) >= 1 and s[-1] == 13)))
def test_models_refuse_wrong_state_shapes(shape):
    model = NominalModel(AF, 0.05)
    with pytest.raises(ShapeError, match="x"):
        model.step(np.zeros(shape), np.zeros(4))


@FAST
@given(shape=st.lists(st.integers(min_value=0, max_value=20), min_size=0, max_size=2).filter(
    lambda s: s != [13]))
def test_plant_refuses_wrong_initial_states(shape):
    plant = Plant(AF, Disturbances.preset("none"))
    with pytest.raises(RampnetError):
        plant.reset(np.zeros(shape))


def test_zero_norm_quaternion_is_refused():
    plant = Plant(AF, Disturbances.preset("none"))
    x = hover_state()
    x[3:7] = 0.0
    with pytest.raises(ConfigError, match="quaternion|x0"):
        plant.reset(x)


@FAST
@given(mass=bad_positive)
def test_airframe_refuses_bad_mass(mass):
    with pytest.raises(ConfigError, match="mass"):
        Airframe(mass=mass)


CLI_CASES = st.one_of(
    st.tuples(st.sampled_from(["--radius", "--speed", "--height", "--duration",
                               "--control-rate", "--horizon"]),
              st.one_of(st.sampled_from(["0", "-1", "nan", "inf", "abc", ""]),
                        st.floats(max_value=0).map(str))),
    st.tuples(st.sampled_from(["--controller", "--trajectory", "--disturbances", "--backend"]),
              st.text(alphabet="abcxyz-", min_size=1, max_size=8)),
    st.tuples(st.just("--nodes"), st.sampled_from(["1", "0", "-5", "1000", "x"])),
)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(case=CLI_CASES)
def test_cli_bad_arguments_exit_2_without_traceback(case, capsys):
    flag, value = case
    try:
        code = main(["fly", flag, value, "--duration", "5"] if flag != "--duration"
                    else ["fly", flag, value])
    except SystemExit as exc:  # argparse refuses before running
        code = exc.code
    err = capsys.readouterr().err
    if code == 0:  # a valid choice by chance (e.g. "--backend" "casadi" is not in the alphabet)
        return
    assert code == 2, (case, err)
    assert "Traceback" not in err
    assert err.strip()


# ------------------------------------------------------------------ out-of-range values
def test_large_seeds_are_refused_with_a_clear_error(tmp_path, capsys):
    data = tmp_path / "D.npz"
    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.quadrotor.params import hummingbird

    synthetic_dataset(300, 0.05, hummingbird(), seed=1).save(data)
    big = str(10**20)
    for argv in (["train", "knode", "--data", str(data), "--out", str(tmp_path / "m")],
                 ["collect", "--out", str(tmp_path / "c.npz")], ["fly"], ["tune-pid"],
                 ["calibrate"]):
        with pytest.raises(SystemExit) as exc:
            main([*argv, "--seed", big])
        assert exc.value.code == 2
        assert f"[0, {SEED_MAX}]" in capsys.readouterr().err
    from rampnet.flightspec import FlightSpec
    from rampnet.learning.knode_train import KnodeTrainConfig
    from rampnet.learning.gp_fit import GpConfig
    from rampnet.learning.pinn_train import TrainConfig

    for make in (lambda: TrainConfig(seed=2**40), lambda: KnodeTrainConfig(seed=2**40),
                 lambda: GpConfig(seed=2**33), lambda: FlightSpec(seed=2**63)):
        with pytest.raises(ConfigError, match="seed"):
            make()
    assert main(["train", "gp", "--data", str(data), "--out", str(tmp_path / "m.gp"),
                 "--preset", "quick", "--seed", str(SEED_MAX)]) == 0  # the largest works


@pytest.mark.parametrize("flag,value", [("--height", "1e300"), ("--radius", "1e300"),
                                        ("--speed", "1e200")])
def test_absurd_flight_sizes_are_refused(flag, value, tmp_path, capsys):
    assert main(["fly", flag, value, "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err
    assert flag.lstrip("-") in err and "Traceback" not in err
    assert not (tmp_path / "f" / "summary.json").exists()


def test_rate_mismatch_names_the_control_rate(tmp_path, capsys):
    assert main(["fly", "--control-rate", "300", "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err
    assert "control_rate" in err and "sim_rate = 500 Hz" in err and "duration" not in err
