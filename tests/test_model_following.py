"""A flight follows its learned model from Python as from the CLI (issue 33 item 6): the model's
airframe, the N of its step, the rotor lag it learned behind; one rule for comparing steps."""
from dataclasses import replace

import pytest

from rampnet.errors import ConfigError, same_step
from rampnet.flightspec import FlightSpec, run_flight
from rampnet.models.knode import KnodeModel, zero_weights
from rampnet.quadrotor.params import hummingbird

AF = hummingbird()


def test_one_rule_for_steps():
    assert same_step(0.05, 1.0 / 20) and same_step(0.1, 0.30000000000000004 / 3)
    assert not same_step(0.05, 0.0500001) and not same_step(0.05, 0.1)


def test_a_spec_for_a_model_takes_its_vehicle_step_and_lag(tmp_path):
    heavy = replace(AF, name="heavy", mass=1.5 * AF.mass)
    path = KnodeModel(heavy, 0.1, zero_weights(8),
                      header={"training": {"actuator": {"motor_time_constant": 0.02}}}
                      ).save(tmp_path / "k.safetensors")
    spec = FlightSpec.for_model(path, "knode-mpc", horizon=1.0, duration=5.0)
    assert spec.airframe_value == heavy and spec.N == 10
    assert spec.mpc["motor_time_constant"] == 0.02
    with pytest.raises(ConfigError, match="mass"):
        FlightSpec.for_model(path, "knode-mpc", airframe=AF)
    with pytest.raises(ConfigError, match="horizon / N"):
        FlightSpec.for_model(path, "knode-mpc", horizon=1.0, N=20)
    with pytest.raises(ConfigError, match="multiple"):
        FlightSpec.for_model(path, "knode-mpc", horizon=1.05)
    # from Python, a model of another vehicle flies (the Hummingbird default refused it)
    result = run_flight(spec, plot=False)
    assert result.summary["status"] == "ok"
    assert result.log.config["controller_config"]["model"]["actuator"][
        "motor_time_constant"] == 0.02


def test_rampnet_fly_follows_a_model_through_for_model(tmp_path):
    """One way to follow a model: the spec of ``rampnet fly --model M`` is
    FlightSpec.for_model's (airframe, N, the trained lag in the MPC settings), and its
    refusals are named as the options."""
    from rampnet import cli

    heavy = replace(AF, name="heavy", mass=1.5 * AF.mass)
    path = KnodeModel(heavy, 0.1, zero_weights(8),
                      header={"training": {"actuator": {"motor_time_constant": 0.02}}}
                      ).save(tmp_path / "k.safetensors")

    def spec_of(*argv):
        args = cli.build_parser().parse_args(["fly", "--controller", "knode-mpc", "--model",
                                              str(path), "--duration", "5", *argv])
        return cli._flight_spec(args, cli._airframe_of(args))

    assert spec_of() == FlightSpec.for_model(path, "knode-mpc", horizon=1.0, duration=5.0)
    assert spec_of().mpc["motor_time_constant"] == 0.02 and spec_of().N == 10
    with pytest.raises(ConfigError, match="--nodes"):
        spec_of("--nodes", "20")
    with pytest.raises(ConfigError, match="--horizon"):
        spec_of("--horizon", "1.05")


def test_every_step_comparison_goes_through_same_step():
    """The rule, not its examples: no module of src compares two time steps (a ``dt`` or a
    ``T``) by a tolerance of its own (``abs(a - b) > 1e-12 * b`` was written four ways);
    the planted line shows the check can fail."""
    import re
    from pathlib import Path

    own = re.compile(r"abs\(.*\b(dt|T)\b.*\)\s*[<>]=?\s*[\d.]*e-\d+")
    assert own.search("    if abs(getattr(m, 'dt', 1) - data.dt) > 1e-12 * data.dt:")
    src = Path(__file__).resolve().parents[1] / "src" / "rampnet"
    found = [f"{p.relative_to(src)}:{i}: {line.strip()}"
             for p in sorted(src.rglob("*.py")) if p.name != "errors.py"
             for i, line in enumerate(p.read_text().splitlines(), 1) if own.search(line)]
    assert not found, "\n".join(found)
