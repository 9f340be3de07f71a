"""The one table of methods: every controller, its learned-model kind, file suffix, label, and
the model, trainer, config and controller builder it names. The CLI, the sweeps, the paper's
grids and the report read it; the generic functions below (:func:`train`, :func:`load_model`,
:func:`make_model`, :func:`make_controller`) read only a method's row, never its name.

Adding a learned method is one :class:`Method` row here, its model (``models/``) and its
trainer (``learning/``, a ``train_to_file`` ending in :mod:`rampnet.learning.trained`); see
docs/architecture.md. The runtime packages (``models/``, ``control/``, ``sim/``, ...) never
import this module.
"""
from __future__ import annotations

import importlib
import logging
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

from rampnet.errors import ConfigError
from rampnet.learning.trained import (BUDGETS, Trained, budget_fields, data_use, data_use_line,
                                      held_out, resolve_motor_time_constant, training_data)
from rampnet.quadrotor.params import Airframe

log = logging.getLogger(__name__)


def named(where: str):
    """The object ``"package.module:attribute"`` names, its module imported now (a row names
    its model, trainer and config so that reading the table imports none of them).

    The modules a row may name sit below this one (``learning/``, ``models/``, ``control/``:
    tests/test_registry.py checks the layering of every name in the table)."""
    module, _, attr = where.partition(":")
    return getattr(importlib.import_module(module), attr)


# ------------------------------------------------------------------ models without a file
def _nominal(airframe, dt, oracle):
    from rampnet.models.nominal import NominalModel

    return NominalModel(airframe, dt)


def _ideal(airframe, dt, oracle):
    """The plant's deterministic part as ``oracle`` knows it (None: no oracle, the
    disturbance-free plant, i.e. the nominal model)."""
    from rampnet.models.ideal import IdealModel
    from rampnet.sim import Disturbances

    return IdealModel(airframe, dt, Disturbances() if oracle is None else oracle)


# ------------------------------------------------------------------ controllers
def _mpc(method: "Method", airframe: Airframe, trajectory, settings, model_file, oracle, *,
         oracle_feedforward: bool = True, **kwargs):
    """An :class:`rampnet.control.MpcController` over ``method``'s model. An oracle method's
    MPC carries the plant's rotor lag as its oracle knows it; one with ``oracle_reference``
    tracks the oracle's reference (:class:`rampnet.control.oracle.OracleReference`) unless
    ``oracle_feedforward=False``; a model learned behind a rotor lag flies with that lag."""
    # lazy: the table is read by light modules (sweep, report) that fly nothing
    from rampnet.control.mpc import MpcController
    from rampnet.control.settings import MpcSettings

    settings = settings or MpcSettings()
    if method.oracle and oracle is not None:
        # the oracle knows the plant's rotor lag too: its model carries the thrusts as states
        tau = oracle.motor_time_constant or airframe.motor_time_constant
        if tau != settings.motor_time_constant:
            settings = replace(settings, motor_time_constant=tau)
    # Ideal MPC's oracle also shapes its reference (docs/deviations.md, "What the oracle
    # knows"); oracle_feedforward=False keeps the nominal flatness reference
    if oracle_feedforward and method.oracle_reference and oracle is not None:
        from rampnet.control.oracle import OracleReference

        trajectory = OracleReference(trajectory, oracle)
    trained_tau = motor_time_constant_of(model_file)
    if model_file is not None and trained_tau != settings.motor_time_constant:
        if trained_tau > 0 and settings.motor_time_constant == 0:
            # a model learned behind a lag flies with the same lag as its actuator state
            settings = replace(settings, motor_time_constant=trained_tau)
        else:
            raise ConfigError("motor_time_constant", settings.motor_time_constant,
                              f"{trained_tau:g} s, the rotor lag model {model_file} was "
                              "trained behind (a model of the commands flies without one)")
    model = _model(method, airframe, settings.dt, model_file, oracle)
    controller = MpcController(model, trajectory, settings, **kwargs)
    controller.name = method.name
    return controller


def _pid(method: "Method", airframe: Airframe, trajectory, settings, model_file, oracle, *,
         oracle_feedforward: bool = True, gains=None):
    """The :class:`rampnet.control.pid.PidController` with ``gains`` (a PidGains) or the gains
    file ``model_file`` (default: the committed pid_gains.json), fed ``oracle`` (the paper's
    "oracle of the uncertainties": the plant's mean drag, wind, efficiencies) unless
    ``oracle_feedforward=False``."""
    from rampnet.control.pid import PidController, PidGains

    gains = gains or model_file
    if isinstance(gains, (str, Path)):
        gains = PidGains.load(gains)
    return PidController(airframe, trajectory, gains,
                         oracle=oracle if oracle_feedforward else None)


# ------------------------------------------------------------------ the table
@dataclass(frozen=True)
class Method:
    """One controller of the paper's comparison.

    Attributes:
        name: the controller's name (``--controller``, result rows).
        label, color: how the report names and draws it.
        kind: the learned-model kind (``rampnet train KIND``), None without a model file.
        suffix: file suffix of its model files inside a sweep's ``models/`` folder.
        model: ``"module:Class"`` of its learned model: ``Class.load(file, airframe=, dt=)``.
        trainer: ``"module:function"``, ``(config, data, airframe, out) -> Trained``: train
            with the resolved ``config`` on ``data`` (a TransitionDataset) for ``airframe``
            and save the model to ``out``.
        config: ``"module:Class"`` of the trainer's config (frozen, validated): its
            ``PRESETS``, ``from_budget(preset, n_points, data_ratio, **fields)`` (how the
            method reads the paper's |P| + |D| budget), ``all_rows(rows, data_ratio)`` (the
            fields of ``--budget all``), ``to_dict``/``from_dict`` (a sweep task's stored
            value). ``rampnet train KIND --set field=value`` sets its fields.
        make_model: ``(airframe, dt, oracle) -> DynamicsModel`` of a model without a file
            (nominal, ideal).
        controller: ``(method, airframe, trajectory, settings, model_file, oracle, **kw) ->
            controller``: an MPC over the method's model (default) or the PID.
        oracle: the controller needs to be told what its oracle knows of the plant
            (``oracle=`` a Disturbances; ``oracle=None`` flies it without one, explicitly).
        oracle_reference: its oracle also shapes the reference it tracks (Ideal MPC).
        gains: its ``model_file`` is a gains file (the PID's), not a learned model.
        remark: one line said wherever the method's numbers appear (``fly``'s output, the
            report), for a method whose numbers mean something other than they seem.
        help: what ``--controller``'s help says of it (no hyphenated word: argparse wraps
            at hyphens).
    """

    name: str
    label: str
    color: str
    kind: str | None = None
    suffix: str | None = None
    model: str | None = None
    trainer: str | None = None
    config: str | None = None
    make_model: Callable | None = None
    controller: Callable = _mpc
    oracle: bool = False
    oracle_reference: bool = False
    gains: bool = False
    remark: str | None = None
    help: str | None = None

    @property
    def has_model(self) -> bool:
        """Flies a dynamics model (an MPC; online adaptation adapts it)."""
        return self.make_model is not None or self.model is not None

    @property
    def takes_file(self) -> bool:
        """Reads a file given as ``--model`` (a learned model or the PID's gains)."""
        return self.kind is not None or self.gains

    def config_class(self):
        """The trainer's config dataclass (ConfigError for a method without training)."""
        if self.config is None:
            raise ConfigError("kind", self.name, f"a learned method ({', '.join(kinds())})")
        return named(self.config)


#: the PID's remark: why its numbers are not those of a plain tuned PID
PID_ORACLE_FED = ("oracle-fed: the PID's feed-forward uses the reference's exact flatness "
                  "inputs (acceleration, body rates, rotor thrusts) and the plant's oracle "
                  "(true mass, mean drag with the mean wind, motor efficiencies); without it "
                  "the PID tracks about 12x worse (docs/deviations.md B5, 'PID against MPC')")

_CONFIGS = "rampnet.learning.train_configs"

METHODS: dict[str, Method] = {m.name: m for m in (
    Method("nominal-mpc", "Nominal", "tab:gray", make_model=_nominal),
    Method("ideal-mpc", "Ideal", "black", make_model=_ideal, oracle=True, oracle_reference=True,
           remark="oracle: Ideal MPC's model is the plant's deterministic part (drag, mean "
                  "wind, motor efficiencies, mass), a floor no learned model can beat",
           help="Ideal MPC's model is the plant's deterministic part"),
    Method("ramp-net", "RAMP-Net", "tab:red", kind="pinn", suffix=".pinn",
           model="rampnet.models.pinn:PinnModel",
           trainer="rampnet.learning.pinn_train:train_to_file", config=f"{_CONFIGS}:TrainConfig"),
    Method("knode-mpc", "KNODE-MPC", "tab:blue", kind="knode", suffix=".knode",
           model="rampnet.models.knode:KnodeModel",
           trainer="rampnet.learning.knode_train:train_to_file",
           config=f"{_CONFIGS}:KnodeTrainConfig"),
    Method("gp-mpc", "GP-MPC", "tab:green", kind="gp", suffix=".gp",
           model="rampnet.models.gp:GpModel", trainer="rampnet.learning.gp_fit:train_to_file",
           config=f"{_CONFIGS}:GpConfig"),
    Method("pid", "PID (oracle-fed)", "tab:orange", controller=_pid, oracle=True, gains=True,
           remark=PID_ORACLE_FED,
           help="pid is fed by an oracle: its feed forward uses the reference's exact "
                "flatness inputs and the plant's true mass, mean drag and motor efficiencies "
                "(docs/deviations.md B5)"),
    # not in the paper: RAMP-Net over identified physics (issue 20, docs/pinn.md)
    Method("ramp-net-id", "RAMP-Net (identified)", "tab:purple", kind="pinn-id",
           suffix=".pinnid", model="rampnet.models.pinn_id:IdPinnModel",
           trainer="rampnet.learning.pinn_id_train:train_to_file",
           config=f"{_CONFIGS}:IdTrainConfig"),
)}


#: the controller names, in the paper's order
CONTROLLERS = tuple(METHODS)
#: the learned-model kinds (``rampnet train KIND``)
KINDS = tuple(m.kind for m in METHODS.values() if m.kind)
#: learned-model kind of each controller that needs a model file
MODEL_OF_CONTROLLER = {m.name: m.kind for m in METHODS.values() if m.kind}
#: file suffix of each model kind in a sweep's ``models/`` folder
MODEL_SUFFIX = {m.kind: m.suffix for m in METHODS.values() if m.kind}
LABEL = {m.name: m.label for m in METHODS.values()}
COLOR = {m.name: m.color for m in METHODS.values()}


def kinds() -> tuple[str, ...]:
    """The learned-model kinds of the table as it is now (:data:`KINDS` at import)."""
    return tuple(m.kind for m in METHODS.values() if m.kind)


def controller_help() -> str:
    """``--controller``'s help: what the methods with a ``help`` (the oracle methods) are."""
    return "; ".join(m.help for m in METHODS.values() if m.help)


def remarks(controllers) -> list[str]:
    """``"name: remark"`` of every controller among ``controllers`` that has one (once each,
    in the order given): the lines ``fly`` prints under its table."""
    names = list(dict.fromkeys(controllers))
    return [f"{n}: {METHODS[n].remark}" for n in names if n in METHODS and METHODS[n].remark]


def method(name: str) -> Method:
    """The row of controller ``name`` (ConfigError for another name)."""
    row = METHODS.get(name)
    if row is None:
        raise ConfigError("controller", name, f"one of {', '.join(METHODS)}")
    return row


def method_of_kind(kind: str) -> Method:
    """The method whose learned model is ``kind`` (ConfigError for another kind)."""
    for m in METHODS.values():
        if m.kind is not None and m.kind == kind:
            return m
    raise ConfigError("kind", kind, f"one of {', '.join(kinds())}")


def train_config(kind: str):
    """(config dataclass, presets) of the trainer of model ``kind``."""
    cls = method_of_kind(kind).config_class()
    return cls, cls.PRESETS


def resolve_train_config(kind: str, preset: str = "paper", *, n_points: int | None = None,
                         data_ratio: float | None = None, config: dict | None = None,
                         **fields):
    """The training config of ``kind`` that ``preset``, the budget (``n_points`` = |P| + |D|,
    ``data_ratio`` = |D|/|P|, read by each method its own way: its config's ``from_budget``)
    and field values name: the one value a training runs with, stored in sweep tasks and
    model files. ``config``: fields applied last (``rampnet train --set``)."""
    return method_of_kind(kind).config_class().from_budget(
        preset, n_points, data_ratio, **{**fields, **(config or {})})


def reads_data(kind: str, preset: str = "paper", **opts) -> bool:
    """Whether training ``kind`` with ``preset`` and ``opts`` reads its dataset beyond the
    step dt (a config's ``reads_data``; True for configs without one). A training that does
    not is the same on every dataset: sweeps key it without the dataset."""
    return bool(getattr(resolve_train_config(kind, preset, **opts), "reads_data", True))


# ------------------------------------------------------------------ models and controllers
class _NotSaid:
    """The default of ``oracle=``: not said (an oracle method refuses it)."""

    def __repr__(self) -> str:
        return "not given"


_NOT_SAID = _NotSaid()


def _oracle_of(row: Method, oracle):
    """What ``row``'s oracle knows (a Disturbances or None); an oracle method refuses a
    silent default, anything but a Disturbances or None is refused."""
    if oracle is _NOT_SAID:
        if row.oracle:
            raise ConfigError("oracle", None,
                              f"what the oracle of {row.name!r} knows of the plant: a "
                              "rampnet.sim.Disturbances (e.g. Disturbances.preset('paper')), "
                              "or oracle=None to fly it without an oracle")
        return None
    from rampnet.sim import Disturbances

    if oracle is not None and not isinstance(oracle, Disturbances):
        raise ConfigError("oracle", oracle, "a rampnet.sim.Disturbances or None")
    return oracle


def _model(row: Method, airframe: Airframe, dt: float, model_file, oracle):
    if not row.has_model:
        raise ConfigError("controller", row.name, "an MPC controller (the PID has no model; "
                          "use make_controller)")
    if row.make_model is not None:
        return row.make_model(airframe, dt, oracle)
    if model_file is None:
        raise ConfigError("model", None, f"a {row.kind.upper()} model file (rampnet train "
                          f"{row.kind} --out FILE)")
    return named(row.model).load(model_file, airframe=airframe, dt=dt)


def make_model(name: str, airframe: Airframe, dt: float, model_file: str | Path | None = None,
               *, oracle=_NOT_SAID):
    """The dynamics model behind MPC controller ``name``.

    ``oracle`` (a :class:`rampnet.sim.Disturbances`, or None for none) is what the oracle of
    ``ideal-mpc`` knows of the plant; an oracle method refuses to be built without it said.
    """
    row = method(name)
    if not row.has_model:
        return _model(row, airframe, dt, model_file, None)  # raises: no model
    return _model(row, airframe, dt, model_file, _oracle_of(row, oracle))


def make_controller(name: str, airframe: Airframe, trajectory, settings=None,
                    model_file: str | Path | None = None, *, oracle=_NOT_SAID, **kwargs):
    """Controller ``name`` (see :data:`CONTROLLERS`) tracking ``trajectory``, built by its
    row's ``controller``.

    The MPC controllers return an :class:`rampnet.control.MpcController` (``settings``: an
    :class:`rampnet.control.MpcSettings`, default ``MpcSettings()``); ``"pid"`` returns a
    :class:`rampnet.control.pid.PidController` (same ``__call__(t, x)``, ``reset()``,
    ``last_fallback``, ``describe()``) fed the oracle and the gains file ``model_file`` (or
    ``gains=PidGains(...)``; default: the committed ``pid_gains.json``). ``oracle``: what an
    oracle method (Ideal MPC, PID) knows of the plant, a :class:`rampnet.sim.Disturbances`,
    or None to fly it knowingly without one; it must be said for those. ``"ideal-mpc"``
    tracks the oracle's reference (:class:`rampnet.control.oracle.OracleReference`) and the
    PID uses its oracle's feed-forward unless ``oracle_feedforward=False``.
    """
    row = method(name)
    return row.controller(row, airframe, trajectory, settings, model_file,
                          _oracle_of(row, oracle), **kwargs)


# ------------------------------------------------------------------ training
def train(kind: str, data_path: str | Path, out_path: str | Path, *, preset: str = "paper",
          seed: int | None = None, n_points: int | None = None, data_ratio: float | None = None,
          threads: int | None = None, progress: bool = True, config=None,
          budget: str = "auto", announce=None, motor_time_constant: float | str = 0.0,
          checks=None, **opts) -> Trained:
    """Train model ``kind`` ("pinn", "knode", "gp") on dataset file ``data_path``.

    Used by ``rampnet train`` and by the experiment sweeps, so that a model trained from the
    CLI and one trained inside ``rampnet reproduce`` go through the same code: the dataset's
    content is validated first (:func:`rampnet.learning.validate.validate_dataset`), a
    training that did not end by its stop rule raises TrainingIncomplete (best weights only
    in ``NAME.partial.SUFFIX``), and the summary says whether the model predicts the
    validation split worse than the nominal model.

    Args:
        preset: training preset of that kind ("paper", "quick").
        progress: report the epochs on stderr (a notebook gets tqdm.auto's bar; default True,
            so a training from Python is not silent for minutes); ``config`` may still set it.
        n_points, data_ratio: |P| + |D| and |D|/|P| (paper Fig. 4); KNODE gets the same |D|,
            GP ignores them (it selects ~20 support points per axis).
        opts: further settings of the kind's config (e.g. ``sigma``, ``mode`` for ablations).
        budget: how much of the dataset to fit: ``"paper"`` the config's |D| (``n_points``,
            ``data_ratio``; 2 500 transitions in the paper preset), ``"all"`` every training
            row, ``"auto"`` (default) all of an imported dataset (``rampnet import``) and the
            paper's budget of a collected one. A size given explicitly wins.
        announce: ``line -> None``, told how much of the data the training uses before it
            starts (the CLI prints it; the summary's ``data_use`` records it as well).
        motor_time_constant: the rotor lag (s) the model learns behind: its inputs are the
            steps' mean thrusts through the lag and the MPC that flies it carries the rotor
            thrusts as states (:mod:`rampnet.models.actuator`); ``"airframe"``: the dataset's
            airframe's; ``"identified"``: identified from the dataset
            (:func:`rampnet.learning.actuator_data.identify_motor_time_constant`); 0 (default):
            none, today's flow map of the commands. Recorded in the model file.
        config: fields of the kind's config dataclass (:func:`train_config`), applied after
            everything else (``rampnet train KIND --set FIELD=VALUE``); e.g. the GP's own
            ``n_points``, which the ``n_points`` argument above (|P| + |D|) is not. Or the
            config value itself (an instance of that dataclass, e.g. a sweep task's stored
            value through its ``from_dict``): the training runs exactly it, and ``preset``,
            the sizes, ``seed``, ``threads``, ``budget`` and ``opts`` must be left out
            (and ``progress`` is the value's own).
        checks: the data checks' limits (a :class:`rampnet.learning.validate.DataRules`,
            e.g. :func:`rampnet.learning.check_profiles.rules_for`); default the settings the
            dataset was imported with (its ``meta["checks"]``), else the default profile.
            Rows past a row limit are dropped (counted, warned) before training.

    The model is trained for the airframe the dataset was recorded with (its file says which;
    the model file records it, and flying the model checks it against the vehicle's).

    Returns:
        :class:`Trained`: ``path`` (the model file), ``line`` (the closing line: time, epochs,
        stop reason, sample count, the validation loss beside the nominal model's on the same
        validation transitions and its unit, warnings), ``summary`` (the same as numbers:
        ``best_val``, ``val_nominal``, ``val_unit``, ``n_data``, ``n_val``,
        ``overfit_rise``, ``worse_than_nominal``, ...) and ``curves`` (per-epoch losses for
        the loss plot; None for the GP).
    """
    row = method_of_kind(kind)
    cls = row.config_class()
    given_value = not isinstance(config, dict) and config is not None
    if given_value:
        _check_value(cls, config, preset=preset, seed=seed, n_points=n_points,
                     data_ratio=data_ratio, threads=threads, budget=budget, opts=opts)
    data = training_data(data_path, checks, motor_time_constant)
    if given_value:
        cfg, budget_name = config, "given config's"
    else:
        cfg, budget_name = _sized_config(kind, cls, preset, data, budget, n_points, data_ratio,
                                         config, {**opts, "progress": progress, **(
                                             {} if seed is None else {"seed": seed}), **(
                                             {} if threads is None else {"threads": threads})})
    if announce is not None:
        announce(data_use_line(kind, data_use(cfg, data), budget_name))
    return named(row.trainer)(cfg, data, data.airframe, Path(out_path))


def _check_value(cls, config, *, budget: str, opts: dict, **given) -> None:
    """A config value given to :func:`train` is its kind's, with nothing else to apply."""
    if type(config) is not cls:
        raise ConfigError("config", type(config).__name__,
                          f"a dict of fields or a {cls.__name__} (the kind's config)")
    extra = [k for k, v in given.items() if v is not None and (k, v) != ("preset", "paper")]
    extra += [k for k in opts] + (["budget"] if budget != "auto" else [])
    if extra:
        raise ConfigError(extra[0], given.get(extra[0], opts.get(extra[0], budget)),
                          f"left out beside a {cls.__name__} value (it is the whole config)")


def _sized_config(kind: str, cls, preset: str, data, budget: str, n_points, data_ratio,
                  config: dict | None, fields: dict):
    """(the config a preset, the budget, the sizes and field values name on ``data``, the
    budget's name): ``budget`` "all" (or "auto" on an imported dataset) fits every training
    row unless a size was given (the config class's ``all_rows``)."""
    given = {**fields, **(config or {})}
    plain = resolve_train_config(kind, preset, n_points=n_points, data_ratio=data_ratio,
                                 config=config, **fields)
    sized = budget_fields(cls, budget, data, n_points, data_ratio, given,
                          len(data) - held_out(plain, data))
    budget_name = "all" if sized else "paper" if budget == "auto" else budget
    n_points = sized.pop("n_points", n_points)
    return resolve_train_config(kind, preset, n_points=n_points, data_ratio=data_ratio,
                                config=config, **{**fields, **sized}), budget_name


def motor_time_constant_of(model_file: str | Path | None) -> float:
    """The rotor lag (s) a model file was trained behind (0: none, or no file)."""
    if model_file is None:
        return 0.0
    from rampnet.safefile import header_of, trained_lag

    try:
        return trained_lag(header_of(model_file))
    except Exception:  # noqa: BLE001 - not a model file (e.g. PID gains): loading says why
        return 0.0


def model_kind_of(model_file: str | Path) -> str:
    """The learned-model kind (:data:`KINDS`) of a model file, from its header's ``format``
    (``rampnet.KIND/VERSION``); ModelFileError for a file of no kind rampnet trains."""
    from rampnet.errors import ModelFileError
    from rampnet.safefile import header_of

    fmt = str(header_of(model_file).get("format", ""))
    kind = fmt.split("/", 1)[0].removeprefix("rampnet.")
    if not fmt.startswith("rampnet.") or kind not in kinds():
        raise ModelFileError(f"model file {model_file}: format {fmt!r} is not a learned model "
                             f"of rampnet ({', '.join(f'rampnet.{k}/N' for k in kinds())})")
    return kind


def load_model(model_file: str | Path, airframe: Airframe, dt: float):
    """``(kind, DynamicsModel)`` of a model file of any learned kind (pinn, pinn-id, knode,
    gp), loaded for ``airframe`` and step ``dt`` (refused, naming what differs, when it was
    trained for another)."""
    kind = model_kind_of(model_file)
    return kind, _model(method_of_kind(kind), airframe, dt, model_file, None)


def train_model(kind: str, data_path: str | Path, out_path: str | Path, **opts) -> dict:
    """:func:`train`, returning its summary row (the sweeps' entry point: ``config`` is the
    task's stored config value)."""
    return train(kind, data_path, out_path, **opts).summary


__all__ = ["Method", "METHODS", "CONTROLLERS", "KINDS", "MODEL_OF_CONTROLLER", "MODEL_SUFFIX",
           "LABEL", "COLOR", "BUDGETS", "Trained", "method", "method_of_kind", "kinds",
           "named", "train_config", "make_model", "make_controller", "train", "train_model",
           "reads_data", "resolve_train_config", "remarks", "PID_ORACLE_FED", "controller_help",
           "model_kind_of", "load_model", "motor_time_constant_of",
           "resolve_motor_time_constant"]
