"""The methods table as data (issue 33): every row names its model, trainer and config; a new
method is one row that the generic functions (train, load, controller) read without other
edits; a sweep's train task runs its stored config as a value; the ansatz and the oracle are
values, not strings tested in the code."""
from __future__ import annotations

import ast
import dataclasses
import json
import sys
import types
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

from rampnet import registry
from rampnet.errors import ConfigError
from rampnet.quadrotor.params import hummingbird

SRC = Path(__file__).resolve().parents[1] / "src" / "rampnet"


# ------------------------------------------------------------------ the rows
@pytest.mark.parametrize("name", registry.CONTROLLERS)
def test_every_row_names_objects_below_the_registry(name):
    """What a row names resolves, from a floor below the registry (models, learning,
    control: import-linter cannot see a name in a string, so this test does), and a learned
    row's config round-trips every preset through to_dict/from_dict exactly."""
    row = registry.METHODS[name]
    for where in (row.model, row.trainer, row.config):
        if where is None:
            continue
        module = where.partition(":")[0]
        assert module.split(".")[1] in ("models", "learning", "control"), where
        assert registry.named(where) is not None
    if row.kind is None:
        return
    cls, presets = registry.train_config(row.kind)
    assert cls is registry.named(row.config)
    for preset in presets:
        cfg = registry.resolve_train_config(row.kind, preset)
        stored = json.loads(json.dumps(cfg.to_dict()))  # as a sweep's task file keeps it
        back = cls.from_dict(stored)
        assert back == cfg and type(back) is cls and back.to_dict() == stored
    assert isinstance(cls.all_rows(1000, 1.0), dict)
    with pytest.raises(ConfigError, match="no_such_field"):
        cls.from_dict({**cfg.to_dict(), "no_such_field": 1})


def test_the_budget_all_reads_each_config_class():
    """``--budget all`` asks the config class: the PINNs' fewest |P| + |D| that hold every
    row, KNODE's n_data, nothing for the GP (it bins every row already)."""
    from rampnet.learning.train_configs import GpConfig, KnodeTrainConfig, TrainConfig

    for rows, r in ((1200, 1.0), (999, 0.5), (17, 3.0)):  # >= TRAIN_DATA_MIN rows
        n = TrainConfig.all_rows(rows, r)["n_points"]
        # |D| = round(n r / (1 + r)) holds every row, and one point less would not
        assert TrainConfig.preset("quick", n_points=n, data_ratio=r).n_data >= rows
        assert TrainConfig.preset("quick", n_points=n - 1, data_ratio=r).n_data < rows
    assert KnodeTrainConfig.all_rows(321, None) == {"n_data": 321}
    assert GpConfig.all_rows(321, None) == {}


# ------------------------------------------------------------------ a fourth method
_TOY_FORMAT = "rampnet.toy/1"


def _toy_module():
    """A learned method of no physics: the nominal model in a file of its own kind."""
    from rampnet.learning.trained import Trained, judged, record_data_use
    from rampnet.models.nominal import NominalModel
    from rampnet.safefile import load_model_file, save_model_file

    class ToyModel(NominalModel):
        def __init__(self, airframe, dt, header=None):
            super().__init__(airframe, dt)
            self.header = header or {}

        def save(self, path):
            return save_model_file(path, _TOY_FORMAT, {"w": np.zeros(1)}, self.airframe,
                                   self.dt, {"kind": "toy"},
                                   training=self.header.get("training"))

        @classmethod
        def load(cls, path, airframe, dt):
            _, header = load_model_file(path, _TOY_FORMAT, airframe=airframe, T=dt)
            return cls(airframe, dt, header)

    @dataclass(frozen=True)
    class ToyConfig:
        PRESETS: ClassVar[dict] = {"paper": {}, "quick": {"scale": 2.0}}
        scale: float = 1.0
        val_fraction: float = 0.2
        seed: int = 0
        progress: bool = True

        @classmethod
        def from_budget(cls, name, n_points, data_ratio, /, **fields):
            return cls(**{**cls.PRESETS[name], **fields})

        @staticmethod
        def all_rows(rows, data_ratio):
            return {}

        def to_dict(self):
            return dataclasses.asdict(self)

        @classmethod
        def from_dict(cls, d):
            return cls(**d)

    def train_to_file(cfg, data, airframe, out):
        model = ToyModel(airframe, data.dt)
        record_data_use(model, cfg, data)
        path = model.save(out)
        return judged(Trained("toy", Path(path), {"scale": cfg.scale}, "toy: fitted"), model,
                      data, cfg.val_fraction, cfg.seed)

    mod = types.ModuleType("rampnet_toy_method")
    mod.ToyModel, mod.ToyConfig, mod.train_to_file = ToyModel, ToyConfig, train_to_file
    return mod


def test_a_fourth_method_is_one_row(tmp_path, monkeypatch):
    """A learned method registered as one row (its model, trainer and config in a module of
    its own) is trained, loaded and flown by the registry's generic functions unchanged."""
    from rampnet.control.mpc import MpcController
    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.trajectories import circle

    mod = _toy_module()
    monkeypatch.setitem(sys.modules, "rampnet_toy_method", mod)
    row = registry.Method("toy-mpc", "Toy", "tab:cyan", kind="toy", suffix=".toy",
                          model="rampnet_toy_method:ToyModel",
                          trainer="rampnet_toy_method:train_to_file",
                          config="rampnet_toy_method:ToyConfig")
    monkeypatch.setitem(registry.METHODS, row.name, row)
    af = hummingbird()
    data = synthetic_dataset(200, 0.05, af, seed=2).save(tmp_path / "d.npz")
    assert registry.train_config("toy") == (mod.ToyConfig, mod.ToyConfig.PRESETS)
    assert registry.resolve_train_config("toy", "quick", seed=4) == mod.ToyConfig(2.0, seed=4)
    trained = registry.train("toy", data, tmp_path / "m.toy", preset="quick", progress=False)
    assert trained.summary["scale"] == 2.0 and trained.summary["data_use"]["rows"] == 200
    assert trained.summary["worse_than_nominal"] is False  # it is the nominal model
    kind, model = registry.load_model(trained.path, af, 0.05)
    assert kind == "toy" and isinstance(model, mod.ToyModel)
    assert model.header["training"]["data_use"] == trained.summary["data_use"]
    ctrl = registry.make_controller("toy-mpc", af, circle(radius=3.0, speed=1.0),
                                    model_file=trained.path)
    assert isinstance(ctrl, MpcController) and isinstance(ctrl.model, mod.ToyModel)
    with pytest.raises(ConfigError, match="TOY model file"):
        registry.make_model("toy-mpc", af, 0.05)


# ------------------------------------------------------------------ the sweep's value
def test_a_train_task_runs_its_stored_config_exactly(tmp_path, monkeypatch):
    """A sweep's train task hands its trainer the stored config rebuilt by the kind's class
    (from_dict), not the paper preset plus overrides: a value with fields the paper preset
    does not set (and of the identified PINN's own class) arrives exactly as stored."""
    from rampnet.experiments import sweep as sweep_mod
    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.learning.train_configs import IdTrainConfig
    from rampnet.models.ansatz import Ansatz

    data = sweep_mod.collect_task(seed=0, radii=(3.0,), speeds=(1.0,))
    task = sweep_mod.train_task("pinn-id", data, "quick", seed=3, ansatz="taylor",
                                id_prior=0.01, w_physics=0.5, hidden=(8, 8))
    stored = task.params["config"]
    assert stored["ansatz"] == "taylor" and type(stored["ansatz"]) is str  # the key's form
    assert stored != IdTrainConfig.preset("paper").to_dict()
    path = sweep_mod.data_path(tmp_path, data.key)
    path.parent.mkdir(parents=True)
    synthetic_dataset(100, 0.05, hummingbird(), seed=1).save(path)
    got = []

    def fake(cfg, data, airframe, out):
        got.append(cfg)
        Path(out).write_bytes(b"model")
        return registry.Trained("pinn-id", Path(out), {"stopped_reason": "converged"}, "ok")

    mod = types.ModuleType("rampnet_recording_trainer")
    mod.train_to_file = fake
    monkeypatch.setitem(sys.modules, "rampnet_recording_trainer", mod)
    row = registry.METHODS["ramp-net-id"]
    monkeypatch.setitem(registry.METHODS, row.name, dataclasses.replace(
        row, trainer="rampnet_recording_trainer:train_to_file"))
    monkeypatch.delenv("RAMPNET_TRAIN_MODEL", raising=False)
    result = sweep_mod._run_train(task, tmp_path)
    assert result["status"] == "ok", result
    (cfg,) = got
    assert type(cfg) is IdTrainConfig and cfg.to_dict() == stored
    assert cfg.ansatz is Ansatz.TAYLOR and cfg.hidden == (8, 8) and cfg.progress is False


def test_a_config_value_is_the_whole_config(tmp_path):
    """registry.train with a config value refuses settings beside it (they would be lost)
    and a value of another kind's class."""
    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.learning.train_configs import IdTrainConfig, TrainConfig

    data = synthetic_dataset(50, 0.05, hummingbird(), seed=1).save(tmp_path / "d.npz")
    value = TrainConfig.preset("quick")
    for extra in ({"seed": 2}, {"preset": "quick"}, {"budget": "all"}, {"sigma": 0.0}):
        with pytest.raises(ConfigError, match="left out"):
            registry.train("pinn", data, tmp_path / "m.pinn", config=value, **extra)
    with pytest.raises(ConfigError, match="TrainConfig"):
        registry.train("pinn-id", data, tmp_path / "m.pinnid", config=value)
    with pytest.raises(ConfigError, match="IdTrainConfig"):
        registry.train("pinn", data, tmp_path / "m.pinn", config=IdTrainConfig.preset("quick"))


# ------------------------------------------------------------------ values, not strings
def test_the_ansatz_is_a_value_written_as_its_name():
    from rampnet.learning.train_configs import TrainConfig
    from rampnet.models.ansatz import Ansatz

    assert [str(a) for a in Ansatz] == ["nominal", "taylor", "increment"]
    assert Ansatz.parse("taylor") is Ansatz.TAYLOR and Ansatz.parse(Ansatz.NOMINAL) is Ansatz.NOMINAL
    assert [a.has_base for a in Ansatz] == [True, True, False]
    with pytest.raises(ConfigError, match="'nominal' or 'taylor' or 'increment'"):
        Ansatz.parse("quadratic")
    cfg = TrainConfig(ansatz="increment")
    assert cfg.ansatz is Ansatz.INCREMENT
    # the stored form is the plain name: JSON, the sweep key and from_dict see a str
    assert type(cfg.to_dict()["ansatz"]) is str
    assert json.dumps(cfg.to_dict(), sort_keys=True) == json.dumps(
        {**cfg.to_dict(), "ansatz": "increment"}, sort_keys=True)
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ConfigError, match="TrainConfig.ansatz"):
        TrainConfig(ansatz="quadratic")


def test_an_old_model_file_without_an_ansatz_loads_as_the_increment(tmp_path):
    """Model files written before the "taylor" ansatz have none in their architecture: they
    load as the increment ansatz, and a file's architecture keeps the name as a string."""
    import torch

    from rampnet.models.ansatz import Ansatz
    from rampnet.models.pinn_net import PinnNet, load_pinn, save_pinn
    from rampnet.safefile import header_of, load_model_file, save_model_file

    af = hummingbird()
    net = PinnNet(0.05, (4,), ansatz="increment", airframe=af)
    path = save_pinn(tmp_path / "new.pinn", net, af)
    assert header_of(path)["architecture"]["ansatz"] == "increment"
    arrays, header = load_model_file(path, header_of(path)["format"])
    arch = {k: v for k, v in header["architecture"].items() if k not in ("ansatz", "flow_map")}
    old = save_model_file(tmp_path / "old.pinn", header["format"], arrays, af, 0.05,
                          architecture=arch)
    back, _ = load_pinn(old)
    assert back.ansatz is Ansatz.INCREMENT
    x = torch.zeros(1, 13, dtype=torch.float64)
    x[0, 3] = 1.0
    u = torch.full((1, 4), af.hover_thrust, dtype=torch.float64)
    t = torch.full((1,), 0.05, dtype=torch.float64)
    assert torch.equal(back(t, x, u), net.to(torch.float64)(t, x, u))


def _string_comparisons(tree: ast.AST, names: set[str]):
    """(line, name) of every ``==``/``!=``/``in``/``not in`` with a string constant among
    ``names`` on either side (a tuple or list of such constants counts)."""
    for node in ast.walk(tree):
        if not isinstance(node, ast.Compare):
            continue
        if not any(isinstance(op, (ast.Eq, ast.NotEq, ast.In, ast.NotIn)) for op in node.ops):
            continue
        for side in (node.left, *node.comparators):
            items = side.elts if isinstance(side, (ast.Tuple, ast.List, ast.Set)) else [side]
            for item in items:
                if isinstance(item, ast.Constant) and item.value in names:
                    yield node.lineno, item.value


#: the paper's experiments pick their methods by name (which to compare with the paper's
#: tables, which is the baseline): grid data of each figure, not a method's behaviour
_EXPERIMENT_DEFINITIONS = ("experiments/catalog/", "experiments/calibrate.py")


def test_no_module_branches_on_a_method_name_or_an_ansatz_name():
    """Outside the methods table, no source compares with a controller name, a model kind or
    an ansatz name (a row's field, or an Ansatz member, says what differs)."""
    from rampnet.models.ansatz import ANSATZES

    methods = set(registry.CONTROLLERS) | set(registry.KINDS)
    found = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        if rel == "registry.py" or rel.startswith(_EXPERIMENT_DEFINITIONS):
            continue
        tree = ast.parse(path.read_text(), rel)
        found += [f"{rel}:{line}: {name!r}" for line, name in _string_comparisons(tree, methods)]
        found += [f"{rel}:{line}: ansatz {name!r}"
                  for line, name in _string_comparisons(tree, set(ANSATZES))]
    assert not found, "\n".join(found)


def test_the_scan_finds_a_branch_on_a_name():
    """The scan above can fail: it sees the branches this issue removed."""
    tree = ast.parse('if controller == "pid" or kind in ("pinn", "pinn-id"):\n    pass\n'
                     'a = "taylor" != ansatz\n')
    assert sorted(_string_comparisons(tree, {"pid", "pinn", "pinn-id"})) == [
        (1, "pid"), (1, "pinn"), (1, "pinn-id")]
    assert list(_string_comparisons(tree, {"taylor"})) == [(3, "taylor")]


@pytest.mark.parametrize("feedforward", [True, False])
def test_a_flight_spec_tells_the_oracle_methods_what_they_know(feedforward):
    """FlightSpec passes its plant as ``oracle=`` to every controller; the rows' builders read
    ``oracle_feedforward``: off, the PID flies without an oracle and Ideal MPC keeps the
    nominal flatness reference (its model still knows the plant)."""
    from rampnet.control.oracle import OracleReference
    from rampnet.flightspec import FlightSpec

    common = dict(trajectory="circle", disturbances="paper", duration=6.0,
                  oracle_feedforward=feedforward)
    pid = FlightSpec(controller="pid", **common).build().controller
    assert (pid.oracle is not None) == feedforward
    ideal = FlightSpec(controller="ideal-mpc", **common).build().controller
    assert isinstance(ideal.trajectory, OracleReference) == feedforward
    assert type(ideal.model).__name__ == "IdealModel"
    nominal = FlightSpec(controller="nominal-mpc", **common).build().controller
    assert not isinstance(nominal.trajectory, OracleReference)
