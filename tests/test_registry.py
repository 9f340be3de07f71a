"""The one table of methods (rampnet.registry) and the places that read it."""
from __future__ import annotations

import numpy as np
import pytest

from rampnet import registry
from rampnet.errors import ConfigError
from rampnet.quadrotor.params import hummingbird


def test_table_is_consistent():
    paper = ("nominal-mpc", "ideal-mpc", "ramp-net", "knode-mpc", "gp-mpc", "pid")
    assert registry.CONTROLLERS[:len(paper)] == paper  # the paper's six first, in its order
    assert registry.KINDS[:3] == ("pinn", "knode", "gp")
    assert registry.MODEL_OF_CONTROLLER["ramp-net"] == "pinn"
    for name, m in registry.METHODS.items():
        assert m.name == name and m.label and m.color
        assert (m.kind is None) == (m.suffix is None) == (m.trainer is None) \
            == (m.config is None) == (m.model is None)
        assert m.has_model == (m.controller is not registry._pid)
        assert m.takes_file == (m.kind is not None or m.gains)
    assert len(set(registry.MODEL_SUFFIX.values())) == len(registry.KINDS)


def test_readers_use_the_table():
    from rampnet import cli
    from rampnet.experiments import paper, report, sweep

    parser = cli.build_parser()
    with pytest.raises(SystemExit):
        parser.parse_args(["train", "no-such-kind", "--data", "D", "--out", "M"])
    for kind in registry.KINDS:
        assert parser.parse_args(["train", kind, "--data", "D", "--out", "M"]).kind == kind
    assert sweep.MODEL_SUFFIX is registry.MODEL_SUFFIX
    assert paper.MODEL_OF_CONTROLLER is registry.MODEL_OF_CONTROLLER
    assert report.LABEL is registry.LABEL


def test_make_model_by_name_and_refusals():
    from rampnet.models.nominal import NominalModel

    af = hummingbird()
    assert isinstance(registry.make_model("nominal-mpc", af, 0.05), NominalModel)
    with pytest.raises(ConfigError, match="PINN model file"):
        registry.make_model("ramp-net", af, 0.05)
    with pytest.raises(ConfigError, match="MPC controller"):
        registry.make_model("pid", af, 0.05)
    with pytest.raises(ConfigError, match="controller"):
        registry.make_model("no-such", af, 0.05)
    with pytest.raises(ConfigError, match="kind"):
        registry.method_of_kind("no-such")


def test_gp_presets_like_the_other_trainers():
    from rampnet.learning.gp_fit import GpConfig

    assert GpConfig.preset("quick").n_restarts == 0
    assert GpConfig.preset("paper", seed=3) == GpConfig(seed=3)
    with pytest.raises(ConfigError, match="preset"):
        GpConfig.preset("fast")
    with pytest.raises(ConfigError, match="GpConfig"):
        GpConfig.preset("paper", no_such_field=1)


@pytest.mark.parametrize("name", registry.CONTROLLERS)
def test_no_controller_is_built_on_a_silent_default(name):
    """Every controller needs what it cannot work without, or says so: an oracle controller
    (Ideal MPC, PID) without ``oracle=`` raises (``oracle=None`` flies it knowingly
    without one); a learned one without its model file raises; the rest build."""
    from rampnet.sim import Disturbances
    from rampnet.trajectories import circle

    af, traj = hummingbird(), circle(radius=3.0, speed=1.0)
    method = registry.METHODS[name]
    if method.oracle:
        with pytest.raises(ConfigError, match="oracle"):
            registry.make_controller(name, af, traj)
        with pytest.raises(ConfigError):
            registry.make_controller(name, af, traj, oracle="storm")
        with pytest.raises(ConfigError, match="oracle"):  # the old keyword is no oracle
            registry.make_controller(name, af, traj, disturbances=Disturbances.preset("paper"))
        blind = registry.make_controller(name, af, traj, oracle=None)
        told = registry.make_controller(name, af, traj, oracle=Disturbances.preset("paper"))
        x = traj.sample(5.0, af).state()[0]
        if name == "pid":  # the feed-forward of the oracle changes the command
            assert blind.oracle is None and told.oracle is not None
            assert not np.allclose(blind(5.0, x), told(5.0, x))
        else:  # oracle=None: the nominal model; told: the plant's deterministic part
            u = np.full(4, af.hover_thrust)
            nominal = registry.make_model("nominal-mpc", af, 0.05)
            assert np.allclose(blind.model.step(x, u), nominal.step(x, u), atol=1e-12)
            assert not np.allclose(told.model.step(x, u), nominal.step(x, u), atol=1e-9)
    elif method.kind is not None:
        with pytest.raises(ConfigError, match="model file"):
            registry.make_controller(name, af, traj)
    else:
        assert registry.make_controller(name, af, traj) is not None
