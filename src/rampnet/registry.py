"""The one table of methods: every controller, its learned-model kind, file suffix, label,
model loader and trainer. The CLI, the sweeps, the paper's grids and the report read it.

Adding a learned method is one :class:`Method` row here, its model (``models/``) and its
trainer (``learning/``); see docs/architecture.md. The runtime packages (``models/``,
``control/``, ``sim/``, ...) never import this module.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from rampnet.errors import ConfigError
from rampnet.quadrotor.params import Airframe


# ------------------------------------------------------------------ models by name
def _nominal(airframe, dt, model_file, disturbances):
    from rampnet.models.nominal import NominalModel

    return NominalModel(airframe, dt)


def _ideal(airframe, dt, model_file, disturbances):
    from rampnet.models.ideal import IdealModel
    from rampnet.sim import Disturbances

    return IdealModel(airframe, dt, Disturbances() if disturbances is None else disturbances)


def _pinn(airframe, dt, model_file, disturbances):
    from rampnet.models.pinn import PinnModel

    return PinnModel.load(model_file, airframe=airframe, dt=dt)


def _pinn_id(airframe, dt, model_file, disturbances):
    from rampnet.models.pinn_id import IdPinnModel

    return IdPinnModel.load(model_file, airframe=airframe, dt=dt)


def _knode(airframe, dt, model_file, disturbances):
    from rampnet.models.knode import KnodeModel

    return KnodeModel.load(model_file, airframe=airframe, dt=dt)


def _gp(airframe, dt, model_file, disturbances):
    from rampnet.models.gp import GpModel

    return GpModel.load(model_file, airframe=airframe, dt=dt)


# ------------------------------------------------------------------ trainers by kind
@dataclass
class Trained:
    """What a training produced (:func:`train`'s return).

    Attributes:
        kind: "pinn", "pinn-id", "knode" or "gp".
        path: the model file written.
        summary: the training's numbers (``wall_s`` in s, ``n_data``, ``n_val``, ``best_val``
            beside ``val_nominal`` in ``val_unit``, or the GP's ``val_rmse`` per axis in m/s^2,
            ``worse_than_nominal``, ...).
        line: the closing line printed by ``rampnet train``.
        curves: per-epoch losses by term (None for the GP).
    """

    kind: str
    path: Path
    summary: dict
    line: str
    curves: dict[str, list[float]] | None = field(default=None)

    def __repr__(self) -> str:
        """One line: kind, file, sample counts, best validation loss beside nominal's, time
        (the loss's meaning is ``summary["val_unit"]``)."""
        s = self.summary or {}
        best, nominal, wall = s.get("best_val"), s.get("val_nominal"), s.get("wall_s")
        text = (f"Trained({self.kind} -> {Path(self.path).name}: {s.get('n_data', '?')} "
                f"transitions")
        if isinstance(best, (int, float)):
            text += f", best val {best:.3e} on {s.get('n_val', '?')}"
            if isinstance(nominal, (int, float)):
                share = _percent(best, nominal)
                text += f" (nominal {nominal:.3e}" + (f", {share})" if share != "n/a" else ")")
        rmse, nominal_rmse = s.get("val_rmse"), s.get("nominal_val_rmse")
        if isinstance(rmse, list) and isinstance(nominal_rmse, list):  # the GP's, per axis
            text += (f", val residual RMSE {'/'.join(f'{v:.3g}' for v in rmse)} m/s^2 on "
                     f"{s.get('n_val', '?')} (nominal {'/'.join(f'{v:.3g}' for v in nominal_rmse)})")
        if isinstance(wall, (int, float)):
            text += f", {wall:.1f} s"
        return text + ")"


def _percent(mine: float, nominal: float) -> str:
    """``mine`` as a share of ``nominal`` ("38 %"; "n/a" where nominal is 0 or not finite)."""
    import math

    if not (math.isfinite(nominal) and nominal > 0 and math.isfinite(mine)):
        return "n/a"
    return f"{100 * mine / nominal:.3g} %"


def _val_phrase(result) -> str:
    """``best val V at epoch B (nominal N, P % of nominal; UNIT)``: the validation loss, the
    nominal model's on the same validation samples, and what both measure."""
    text = f"best val {result.best_val:.3e} at epoch {result.best_epoch}"
    nominal = getattr(result, "val_nominal", None)
    unit = getattr(result, "val_unit", "")
    if nominal is None:
        return text + (f" ({unit})" if unit else "")
    return (text + f" (nominal {nominal:.3e}, {_percent(result.best_val, nominal)} of nominal"
            + (f"; {unit})" if unit else ")"))


def _epochs_line(kind: str, result, final: str) -> str:
    return (f"{kind}: trained in {result.wall_s:.1f} s, {result.epochs_run} epochs "
            f"({result.stopped_reason}) on {result.n_data} transitions; {final}; "
            + _val_phrase(result))


def _record_data_use(model, cfg, data) -> None:
    """The model file's training record says how much of the dataset was fitted, and the
    rotor lag its inputs were taken through (``header["training"]["actuator"]``, see
    :func:`rampnet.learning.actuator_data.lagged_transitions`; absent: none)."""
    training = model.header.setdefault("training", {})
    training["data_use"] = _data_use(cfg, data)
    actuator = (data.meta or {}).get("actuator")
    if actuator is not None:
        training["actuator"] = actuator


def _epochs_summary(result) -> dict:
    return {"wall_s": result.wall_s, "epochs_run": result.epochs_run,
            "stopped_reason": result.stopped_reason, "best_val": result.best_val,
            "best_epoch": result.best_epoch, "val_nominal": result.val_nominal,
            "val_unit": result.val_unit, "n_data": result.n_data, "n_val": result.n_val}


def _record_convergence(model, result) -> str | None:
    """A training that ended at max_epochs while still improving says so in the model file
    (``training.still_improving``); returns the message (None when it converged)."""
    from rampnet.learning.loop import still_improving

    note = still_improving(result)
    model.header.setdefault("training", {})["still_improving"] = note
    return note


def _said_unconverged(trained: Trained, note: str | None) -> Trained:
    """``trained`` with a training's not-converged ``note`` in its summary, its line and the
    log (a warning)."""
    trained.summary["still_improving"] = note is not None
    if note is not None:
        import logging

        trained.summary["convergence"] = note
        logging.getLogger(__name__).warning("the %s training %s", trained.kind, note)
        trained.line = f"WARNING: not converged (still improving at max_epochs); {trained.line}"
    return trained


def _said_overfit(trained: Trained, result) -> Trained:
    """``trained`` with the overfitting hint (:func:`rampnet.learning.loop.overfit_note`) in
    its summary (``overfit_rise``: the last epoch's validation loss over the best, minus 1),
    its line and the log (a warning) when the validation loss rose > 40 % after its best."""
    from rampnet.learning.loop import overfit_note, overfit_rise

    rise = overfit_rise(result)
    trained.summary["overfit_rise"] = rise
    note = overfit_note(result)
    if note is not None:
        import logging

        logging.getLogger(__name__).warning("the %s training: %s", trained.kind, note)
        trained.line = (f"WARNING: overfitting (validation loss {100 * rise:.0f} % above its "
                        f"best at the end); {trained.line}")
    return trained


def _pinn_resolve(preset: str, fields: dict, n_points, data_ratio):
    from rampnet.learning.train_configs import TrainConfig

    sizes = {k: v for k, v in (("n_points", n_points), ("data_ratio", data_ratio))
             if v is not None}
    return TrainConfig.preset(preset, **{**sizes, **fields})


def _pinn_id_resolve(preset: str, fields: dict, n_points, data_ratio):
    from rampnet.learning.train_configs import IdTrainConfig

    sizes = {k: v for k, v in (("n_points", n_points), ("data_ratio", data_ratio))
             if v is not None}
    return IdTrainConfig.preset(preset, **{**sizes, **fields})


def _knode_resolve(preset: str, fields: dict, n_points, data_ratio):
    from rampnet.learning.train_configs import KnodeTrainConfig

    return KnodeTrainConfig.from_budget(preset, n_points, data_ratio, **fields)


def _gp_resolve(preset: str, fields: dict, n_points, data_ratio):
    from rampnet.learning.train_configs import GpConfig

    # the GP selects its own ~20 support points per axis: |P| + |D| does not apply
    return GpConfig.preset(preset, **{k: v for k, v in fields.items()
                                      if k not in ("threads", "progress")})


def _trained_pinn(kind, cfg, data, result, model, out, line_extra: str = "") -> Trained:
    """The saved, judged :class:`Trained` of a PINN-network training (paper or identified)."""
    _record_data_use(model, cfg, data)
    note = _record_convergence(model, result)
    path = _save_complete(kind, result, model, out)
    h = result.history
    curves = {"total": h["loss"], "physics": h["physics"], "data": h["data"], "val": h["val"]}
    final = (f"final loss {h['loss'][-1]:.3e} (physics {h['physics'][-1]:.3e}, "
             f"data {h['data'][-1]:.3e})" if h["loss"] else "no epochs")
    trained = Trained(kind, Path(path), _epochs_summary(result),
                      _epochs_line(kind, result, final) + line_extra, curves)
    return _judged(_said_overfit(_said_unconverged(trained, note), result), model, data,
                   cfg.val_fraction, cfg.seed)


def _train_pinn(cfg, data, airframe, out) -> Trained:
    from rampnet.learning.pinn_train import train_pinn
    from rampnet.models.pinn import PinnModel

    # a run that reads nothing of D but its step is recorded as trained on no dataset
    result = train_pinn(cfg, airframe, data if cfg.reads_data else None, T=data.dt)
    return _trained_pinn("pinn", cfg, data, result, PinnModel.from_training(result, airframe),
                         out)


def _train_pinn_id(cfg, data, airframe, out) -> Trained:
    from rampnet.learning.pinn_id_train import train_pinn_id
    from rampnet.models.pinn_id import IdPinnModel
    from rampnet.quadrotor.idphysics import THETA_NAMES

    result = train_pinn_id(cfg, airframe, data if cfg.reads_data else None, T=data.dt)
    model = IdPinnModel.from_training(result, airframe)
    ident = result.identification
    base = ""
    if "val_error" in ident:  # the identified base alone against nominal, on validation
        base = (f"; its base alone: one-step val error {ident['val_error']:.3e} (nominal "
                f"{ident['val_error_nominal']:.3e}, "
                f"{_percent(ident['val_error'], ident['val_error_nominal'])} of nominal; "
                "mean over the validation transitions of sum_j (e_j / s_j)^2, s_j the std of "
                "the nominal model's one-step error over the fitted transitions)")
    trained = _trained_pinn("pinn-id", cfg, data, result, model, out,
                            f"; identified physics: {result.physics.table()}"
                            + (" (fallback to nominal)" if ident.get("fallback") else "")
                            + base)
    trained.summary["physics"] = result.physics.to_dict()
    trained.summary["identification"] = result.identification
    # flat numbers too: a sweep's results row keeps the scalars of a summary
    trained.summary.update({f"theta_{n}": float(v) for n, v in
                            zip(THETA_NAMES, result.physics.vector())})
    trained.summary["identification_fallback"] = bool(result.identification.get("fallback"))
    return trained


def _train_knode(cfg, data, airframe, out) -> Trained:
    from rampnet.learning.knode_train import train_knode

    result = train_knode(cfg, data, airframe)
    _record_data_use(result.model, cfg, data)
    note = _record_convergence(result.model, result)
    path = _save_complete("knode", result, result.model, out)
    h = result.history
    curves = {"total": h["loss"], "val": h["val"]}
    final = f"final loss {h['loss'][-1]:.3e}" if h["loss"] else "no epochs"
    trained = Trained("knode", Path(path), _epochs_summary(result),
                      _epochs_line("knode", result, final), curves)
    return _judged(_said_overfit(_said_unconverged(trained, note), result), result.model,
                   data, cfg.val_fraction, cfg.seed)


def _fit_gp(cfg, data, airframe, out) -> Trained:
    from rampnet.learning.gp_fit import VAL_UNIT, fit_gp

    result = fit_gp(cfg, data)
    _record_data_use(result.model, cfg, data)
    path = result.model.save(out)

    def fmt(v):
        return "/".join(f"{a:.3f}" for a in v)

    n_support = "/".join(str(len(g.support)) for g in result.model.gps)
    warned = result.model.header["training"].get("warnings", {})
    share = "/".join(_percent(a, b) for a, b in zip(result.val_rmse, result.nominal_val_rmse))
    line = (f"gp: fitted in {result.wall_s:.1f} s on {result.n_data} transitions "
            f"({n_support} support points); val residual RMSE x/y/z {fmt(result.val_rmse)} "
            f"m/s^2 (nominal {fmt(result.nominal_val_rmse)}, {share} of nominal; "
            f"{VAL_UNIT.format(n=result.n_val)})"
            + "".join(f"; {n} scikit-learn {name}s (a hyperparameter at a bound)"
                      for name, n in warned.items()))
    summary = {"wall_s": result.wall_s, "n_data": result.n_data, "n_val": result.n_val,
               "val_unit": VAL_UNIT.format(n=result.n_val),
               "val_rmse": list(map(float, result.val_rmse)),
               "nominal_val_rmse": list(map(float, result.nominal_val_rmse)),
               "stopped_reason": "converged", "warnings": warned}
    return _judged(Trained("gp", Path(path), summary, line), result.model, data,
                   cfg.val_fraction, cfg.seed)


#: how much of a dataset a training uses (``rampnet train --budget``)
BUDGETS = ("auto", "paper", "all")


def _is_imported(data) -> bool:
    """A dataset from a flight log (``rampnet import``), not collected by rampnet's sweeps."""
    # TransitionDataset.from_log's mark, on the dataset or on every flight of a concatenation
    flights = getattr(data, "flights", None) or []
    return (data.meta or {}).get("source") == "log" or (
        bool(flights) and all((f or {}).get("source") == "log" for f in flights))


def _held_out(cfg, data) -> int:
    """The validation rows the trainers hold out of ``data`` under ``cfg`` (its
    ``val_fraction`` and ``seed``): the size of the very split they draw
    (:meth:`~rampnet.learning.dataset.TransitionDataset.split`, whole blocks, so not always
    ``round(val_fraction * rows)``)."""
    fraction = float(getattr(cfg, "val_fraction", 0.0))
    if fraction <= 0:
        return 0
    return len(data.split(fraction, getattr(cfg, "seed", 0))[1])


def _data_use(cfg, data) -> dict:
    """How many of ``data``'s transitions a training with ``cfg`` fits: the rows, the held-out
    validation share, the cap (``n_data``: a PINN's |D| = n_points r / (1 + r), KNODE's own;
    the GP bins every training row and keeps its support points)."""
    rows = len(data)
    val = _held_out(cfg, data)
    cap = getattr(cfg, "n_data", None)  # 0 for a physics-only PINN (TrainConfig.n_data)
    used = rows - val if cap is None else min(int(cap), rows - val)
    return {"rows": rows, "validation": val, "used": used,
            "cap": None if cap is None else int(cap)}


def _data_use_line(kind: str, use: dict, budget: str) -> str:
    line = (f"{kind}: fits {use['used']} of the dataset's {use['rows']} transitions "
            f"({use['validation']} held out for validation")
    if use["cap"] is not None and use["used"] < use["rows"] - use["validation"]:
        line += (f"; capped at n_data = {use['cap']} by the {budget} budget: --budget all "
                 "or --set n_points=... uses more")
    return line + ")"


def _budget_fields(kind: str, budget: str, data, n_points, data_ratio, fields: dict,
                   train_rows: int | None = None) -> dict:
    """Field values that make a training use every training transition (``budget`` "all", or
    "auto" on an imported dataset), unless its size was given explicitly: |D| = the
    ``train_rows`` left beside the validation split (default: every row)."""
    if budget not in BUDGETS:
        raise ConfigError("budget", budget, " or ".join(map(repr, BUDGETS)))
    if budget == "paper" or (budget == "auto" and not _is_imported(data)):
        return {}
    if n_points is not None or "n_points" in fields or "n_data" in fields:
        return {}
    rows = len(data) if train_rows is None else int(train_rows)
    if kind in ("pinn", "pinn-id"):
        r = fields.get("data_ratio", 1.0 if data_ratio is None else data_ratio)
        n = max(2, int(-(-rows * (1.0 + r) // r)))
        # the fewest |P| + |D| whose |D| = round(n r / (1 + r)) still holds every row
        while n > 2 and int(round((n - 1) * r / (1.0 + r))) >= rows:
            n -= 1
        return {"n_points": n}
    if kind == "knode":
        return {"n_data": max(1, rows)}
    return {}


def _save_complete(kind: str, result, model, out: Path) -> Path:
    """Save ``model`` to ``out`` if its training ended by its stop rule; else its best
    weights go to ``NAME.partial.SUFFIX`` and TrainingIncomplete is raised."""
    from rampnet.learning.loop import check_complete, partial_path

    check_complete(kind, result, lambda: model.save(partial_path(out)))
    path = model.save(out)
    partial_path(out).unlink(missing_ok=True)  # a finished run replaces an old partial
    return path


def _judged(trained: Trained, model, data, val_fraction: float, seed: int) -> Trained:
    """``trained`` with the verdict against the nominal model on the validation split in its
    summary; a model worse than nominal is said loudly (log and line)."""
    import logging

    from rampnet.learning.validate import versus_nominal

    cmp = versus_nominal(model, data, val_fraction, seed)
    trained.summary.update(cmp)
    use = (model.header.get("training") or {}).get("data_use")
    if use is not None:
        trained.summary["data_use"] = use
    if cmp["worse_than_nominal"]:
        ratios = ", ".join(f"{g} x{cmp[f'val_rmse_ratio_{g}']:.3g}" for g in "pqvw")
        logging.getLogger(__name__).warning(
            "the trained %s model is WORSE than the nominal model on the validation split "
            "(one-step RMSE over nominal's: %s); check the data and settings", trained.kind,
            ratios)
        trained.line = f"WARNING: worse than the nominal model on validation; {trained.line}"
    return trained


# the configs and resolvers read the light ``train_configs`` (no torch): a sweep's planning and
# ``rampnet train KIND --help`` resolve settings without importing a trainer
def _pinn_config():
    from rampnet.learning.train_configs import PINN_PRESETS, TrainConfig

    return TrainConfig, PINN_PRESETS


def _pinn_id_config():
    from rampnet.learning.train_configs import PINN_ID_PRESETS, IdTrainConfig

    return IdTrainConfig, PINN_ID_PRESETS


def _knode_config():
    from rampnet.learning.train_configs import KNODE_PRESETS, KnodeTrainConfig

    return KnodeTrainConfig, KNODE_PRESETS


def _gp_config():
    from rampnet.learning.train_configs import GP_PRESETS, GpConfig

    return GpConfig, GP_PRESETS


# ------------------------------------------------------------------ the table
@dataclass(frozen=True)
class Method:
    """One controller of the paper's comparison.

    Attributes:
        name: the controller's name (``--controller``, result rows).
        label, color: how the report names and draws it.
        kind: the learned-model kind (``rampnet train KIND``), None without a model file.
        suffix: file suffix of its model files inside a sweep's ``models/`` folder.
        make_model: ``(airframe, dt, model_file, disturbances) -> DynamicsModel`` for an MPC
            controller, None for the PID (it has no model).
        train: ``(config, data, airframe, out) -> Trained`` for a learned method: train
            with the resolved ``config`` on ``data`` (a TransitionDataset) for ``airframe``.
        config: ``() -> (config dataclass, its presets)`` of the trainer (``rampnet train
            KIND --set field=value`` sets that dataclass's fields).
        resolve: ``(preset, fields, n_points, data_ratio) -> config``: the config a preset
            and field values name (``n_points``, ``data_ratio``: the paper's |P| + |D| and
            |D|/|P| budget, each method's reading of it; None = the config's own).
        oracle: the controller needs to be told what its oracle knows of the plant
            (``disturbances=``; ``NO_ORACLE`` to fly it without one, explicitly).
        remark: one line said wherever the method's numbers appear (``fly``'s output, the
            report), for a method whose numbers mean something other than they seem.
    """

    name: str
    label: str
    color: str
    kind: str | None = None
    suffix: str | None = None
    make_model: Callable | None = None
    train: Callable | None = None
    config: Callable | None = None
    oracle: bool = False
    resolve: Callable | None = None
    remark: str | None = None


#: the PID's remark: why its numbers are not those of a plain tuned PID
PID_ORACLE_FED = ("oracle-fed: the PID's feed-forward uses the reference's exact flatness "
                  "inputs (acceleration, body rates, rotor thrusts) and the plant's oracle "
                  "(true mass, mean drag with the mean wind, motor efficiencies); without it "
                  "the PID tracks about 12x worse (docs/deviations.md B5, 'PID against MPC')")


METHODS: dict[str, Method] = {m.name: m for m in (
    Method("nominal-mpc", "Nominal", "tab:gray", make_model=_nominal),
    Method("ideal-mpc", "Ideal", "black", make_model=_ideal, oracle=True,
           remark="oracle: Ideal MPC's model is the plant's deterministic part (drag, mean "
                  "wind, motor efficiencies, mass), a floor no learned model can beat"),
    Method("ramp-net", "RAMP-Net", "tab:red", kind="pinn", suffix=".pinn", make_model=_pinn,
           train=_train_pinn, config=_pinn_config, resolve=_pinn_resolve),
    Method("knode-mpc", "KNODE-MPC", "tab:blue", kind="knode", suffix=".knode",
           make_model=_knode, train=_train_knode, config=_knode_config, resolve=_knode_resolve),
    Method("gp-mpc", "GP-MPC", "tab:green", kind="gp", suffix=".gp", make_model=_gp,
           train=_fit_gp, config=_gp_config, resolve=_gp_resolve),
    Method("pid", "PID (oracle-fed)", "tab:orange", oracle=True, remark=PID_ORACLE_FED),
    # not in the paper: RAMP-Net over identified physics (issue 20, docs/pinn.md)
    Method("ramp-net-id", "RAMP-Net (identified)", "tab:purple", kind="pinn-id",
           suffix=".pinnid", make_model=_pinn_id, train=_train_pinn_id, config=_pinn_id_config,
           resolve=_pinn_id_resolve),
)}

#: ``disturbances=NO_ORACLE``: fly an oracle controller knowing nothing of the plant (Ideal MPC
#: is then the nominal model, the PID has no feed-forward) - said explicitly, never a default
NO_ORACLE = "none"


def _oracle(method: Method, disturbances):
    """What ``method``'s oracle knows: refuses a silent default (None) for an oracle method."""
    if not method.oracle:
        return None if isinstance(disturbances, str) else disturbances
    if disturbances is None:
        raise ConfigError("disturbances", None,
                          f"what the oracle of {method.name!r} knows of the plant: a "
                          "rampnet.sim.Disturbances (e.g. Disturbances.preset('paper')), or "
                          f"disturbances={NO_ORACLE!r} to fly it without an oracle")
    if isinstance(disturbances, str):
        if disturbances != NO_ORACLE:
            raise ConfigError("disturbances", disturbances,
                              f"a rampnet.sim.Disturbances or {NO_ORACLE!r}")
        return None
    return disturbances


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


def controller_help() -> str:
    """``--controller``'s help: what the oracle methods know (no hyphenated word: argparse
    wraps at hyphens)."""
    return ("pid is fed by an oracle: its feed forward uses the reference's exact flatness "
            "inputs and the plant's true mass, mean drag and motor efficiencies "
            "(docs/deviations.md B5); Ideal MPC's model is the plant's deterministic part")


def remarks(controllers) -> list[str]:
    """``"name: remark"`` of every controller among ``controllers`` that has one (once each,
    in the order given): the lines ``fly`` prints under its table."""
    names = list(dict.fromkeys(controllers))
    return [f"{n}: {METHODS[n].remark}" for n in names if n in METHODS and METHODS[n].remark]


def method_of_kind(kind: str) -> Method:
    """The method whose learned model is ``kind`` (ConfigError for another kind)."""
    for m in METHODS.values():
        if m.kind == kind:
            return m
    raise ConfigError("kind", kind, f"one of {', '.join(KINDS)}")


def train_config(kind: str):
    """(config dataclass, presets) of the trainer of model ``kind``."""
    return method_of_kind(kind).config()


def resolve_train_config(kind: str, preset: str = "paper", *, n_points: int | None = None,
                         data_ratio: float | None = None, config: dict | None = None,
                         **fields):
    """The training config of ``kind`` that ``preset``, the budget (``n_points`` = |P| + |D|,
    ``data_ratio`` = |D|/|P|, read by each method its own way) and field values name: the one
    value a training runs with, stored in sweep tasks and model files. ``config``: fields
    applied last (``rampnet train --set``)."""
    return method_of_kind(kind).resolve(preset, {**fields, **(config or {})}, n_points,
                                        data_ratio)


def reads_data(kind: str, preset: str = "paper", **opts) -> bool:
    """Whether training ``kind`` with ``preset`` and ``opts`` reads its dataset beyond the
    step dt (a config's ``reads_data``; True for configs without one). A training that does
    not is the same on every dataset: sweeps key it without the dataset."""
    return bool(getattr(resolve_train_config(kind, preset, **opts), "reads_data", True))


# ------------------------------------------------------------------ controllers
def make_model(name: str, airframe: Airframe, dt: float, model_file: str | Path | None = None,
               disturbances=None):
    """The dynamics model behind MPC controller ``name``.

    ``disturbances`` (a :class:`rampnet.sim.Disturbances`) is what the oracle of
    ``ideal-mpc`` knows of the plant.
    """
    method = METHODS.get(name)
    if method is None:
        raise ConfigError("controller", name, f"one of {', '.join(CONTROLLERS)}")
    if method.make_model is None:
        raise ConfigError("controller", name, "an MPC controller (the PID has no model; use "
                          "make_controller)")
    if method.kind is not None and model_file is None:
        raise ConfigError("model", None, f"a {method.kind.upper()} model file (rampnet train "
                          f"{method.kind} --out FILE)")
    return method.make_model(airframe, dt, model_file, _oracle(method, disturbances))


def make_controller(name: str, airframe: Airframe, trajectory, settings=None,
                    model_file: str | Path | None = None, disturbances=None, **kwargs):
    """Controller ``name`` (see :data:`CONTROLLERS`) tracking ``trajectory``.

    The MPC controllers return an :class:`rampnet.control.MpcController` (``settings``: an
    :class:`rampnet.control.MpcSettings`, default ``MpcSettings()``); ``"pid"`` returns a
    :class:`rampnet.control.pid.PidController` (same ``__call__(t, x)``, ``reset()``,
    ``last_fallback``, ``describe()``) fed the oracle ``disturbances`` and the gains file
    ``model_file`` (or ``gains=PidGains(...)``; default: the committed ``pid_gains.json``).
    ``"ideal-mpc"`` tracks the oracle's reference (:class:`rampnet.control.oracle.
    OracleReference`) unless ``oracle_feedforward=False``.
    """
    # lazy: the table above is read by light modules (sweep, report) that fly nothing
    from rampnet.control.mpc import MpcController
    from rampnet.control.settings import MpcSettings

    if name not in CONTROLLERS:
        raise ConfigError("controller", name, f"one of {', '.join(CONTROLLERS)}")
    oracle = _oracle(METHODS[name], disturbances)
    if name == "pid":
        from rampnet.control.pid import PidController, PidGains

        # ``model_file`` of the PID: a gains JSON (default: the committed pid_gains.json)
        gains = kwargs.pop("gains", None) or model_file
        if isinstance(gains, (str, Path)):
            gains = PidGains.load(gains)
        # the paper's "oracle of the uncertainties": the plant's mean drag, wind, efficiencies
        return PidController(airframe, trajectory, gains, oracle=oracle)
    settings = settings or MpcSettings()
    if METHODS[name].oracle and oracle is not None:
        # the oracle knows the plant's rotor lag too: its model carries the thrusts as states
        tau = oracle.motor_time_constant or airframe.motor_time_constant
        if tau != settings.motor_time_constant:
            from dataclasses import replace

            settings = replace(settings, motor_time_constant=tau)
    # Ideal MPC's oracle also shapes its reference (docs/deviations.md, "What the oracle
    # knows"); oracle_feedforward=False keeps the nominal flatness reference
    if kwargs.pop("oracle_feedforward", True) and name == "ideal-mpc" and oracle is not None:
        from rampnet.control.oracle import OracleReference

        trajectory = OracleReference(trajectory, oracle)
    trained_tau = motor_time_constant_of(model_file)
    if model_file is not None and trained_tau != settings.motor_time_constant:
        if trained_tau > 0 and settings.motor_time_constant == 0:
            from dataclasses import replace

            # a model learned behind a lag flies with the same lag as its actuator state
            settings = replace(settings, motor_time_constant=trained_tau)
        else:
            raise ConfigError("motor_time_constant", settings.motor_time_constant,
                              f"{trained_tau:g} s, the rotor lag model {model_file} was "
                              "trained behind (a model of the commands flies without one)")
    model = make_model(name, airframe, settings.dt, model_file,
                       NO_ORACLE if METHODS[name].oracle and oracle is None else oracle)
    controller = MpcController(model, trajectory, settings, **kwargs)
    controller.name = name
    return controller


# ------------------------------------------------------------------ training
def train(kind: str, data_path: str | Path, out_path: str | Path, *, preset: str = "paper",
          seed: int | None = None, n_points: int | None = None, data_ratio: float | None = None,
          threads: int | None = None, progress: bool = True, config: dict | None = None,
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
            ``n_points``, which the ``n_points`` argument above (|P| + |D|) is not. The sweeps
            pass the whole resolved config here (:func:`resolve_train_config`).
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
    from rampnet.learning.dataset import TransitionDataset
    import logging

    import numpy as np

    from rampnet.learning.check_profiles import rules_of_dataset
    from rampnet.learning.validate import validate_dataset

    method = method_of_kind(kind)
    data = TransitionDataset.load(data_path)
    airframe = data.airframe
    if checks is None:
        checks, words = rules_of_dataset(data)
        if words != "default":
            logging.getLogger(__name__).info("dataset %s: data checks %s (as imported)",
                                             data_path, words)
    seen = validate_dataset(data, airframe, checks, source=f"dataset {data_path}")
    if not seen["keep"].all():
        data = data.take(np.flatnonzero(seen["keep"]), "rows past the data checks' limits "
                                                       "dropped before training")
    tau, identified = resolve_motor_time_constant(motor_time_constant, data)
    if tau == 0.0 and airframe.motor_time_constant > 0:
        import logging

        logging.getLogger(__name__).warning(
            "dataset %s: its airframe's rotors lag %g ms, and this model learns the commands "
            "without it (on a 30 ms lag such maps tracked 2-3x worse than nominal MPC, behind "
            "the lag 5-8x better: docs/actuator.md); --motor-time-constant airframe learns "
            "behind it", data_path, 1e3 * airframe.motor_time_constant)
    if tau > 0.0:
        from rampnet.learning.actuator_data import lagged_transitions

        data = lagged_transitions(data, tau)
        if identified is not None:
            data.meta["actuator"]["identified"] = identified
    fields = {**opts, "progress": progress}
    if seed is not None:
        fields["seed"] = seed
    if threads is not None:
        fields["threads"] = threads
    given = {**fields, **(config or {})}
    plain = resolve_train_config(kind, preset, n_points=n_points, data_ratio=data_ratio,
                                 config=config, **fields)
    sized = _budget_fields(kind, budget, data, n_points, data_ratio, given,
                           len(data) - _held_out(plain, data))
    budget_name = "all" if sized else "paper" if budget == "auto" else budget
    n_points = sized.pop("n_points", n_points)
    cfg = resolve_train_config(kind, preset, n_points=n_points, data_ratio=data_ratio,
                               config=config, **{**fields, **sized})
    use = _data_use(cfg, data)
    if announce is not None:
        announce(_data_use_line(kind, use, budget_name))
    return method.train(cfg, data, airframe, Path(out_path))


def resolve_motor_time_constant(value: float | str, data) -> tuple[float, dict | None]:
    """(tau in s, the identification's record or None) of a training's
    ``motor_time_constant``: a number, ``"airframe"`` or ``"identified"``."""
    if value == "airframe":
        return float(data.airframe.motor_time_constant), None
    if value == "identified":
        from rampnet.learning.actuator_data import identify_motor_time_constant

        found = identify_motor_time_constant(data)
        return found["motor_time_constant"], found
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= 1:
        raise ConfigError("motor_time_constant", value,
                          "a time in [0, 1] s, 'airframe' or 'identified'")
    return float(value), None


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
    if not fmt.startswith("rampnet.") or kind not in KINDS:
        raise ModelFileError(f"model file {model_file}: format {fmt!r} is not a learned model "
                             f"of rampnet ({', '.join(f'rampnet.{k}/N' for k in KINDS)})")
    return kind


def load_model(model_file: str | Path, airframe: Airframe, dt: float):
    """``(kind, DynamicsModel)`` of a model file of any learned kind (pinn, pinn-id, knode,
    gp), loaded for ``airframe`` and step ``dt`` (refused, naming what differs, when it was
    trained for another)."""
    kind = model_kind_of(model_file)
    return kind, method_of_kind(kind).make_model(airframe, dt, model_file, None)


def train_model(kind: str, data_path: str | Path, out_path: str | Path, **opts) -> dict:
    """:func:`train`, returning its summary row (the sweeps' entry point)."""
    return train(kind, data_path, out_path, **opts).summary


__all__ = ["Method", "METHODS", "CONTROLLERS", "KINDS", "MODEL_OF_CONTROLLER", "MODEL_SUFFIX",
           "LABEL", "COLOR", "Trained", "method_of_kind", "train_config", "make_model", "make_controller",
           "train", "train_model", "reads_data", "resolve_train_config", "remarks", "PID_ORACLE_FED",
           "controller_help", "model_kind_of", "load_model"]
