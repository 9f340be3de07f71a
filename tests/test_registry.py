"""The one table of methods (rampnet.registry) and the places that read it."""
from __future__ import annotations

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
        assert (m.kind is None) == (m.suffix is None) == (m.train is None) == (m.config is None)
        assert (m.make_model is None) == (name == "pid")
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
