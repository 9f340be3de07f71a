"""What a training produced and how it is judged, the same for every trainer: the
:class:`Trained` value (model file, summary, closing line, curves), the model file's training
record (data use, convergence), the verdict against the nominal model, and the data budget
(``rampnet train --budget``). Each trainer module's ``train_to_file`` ends here; the methods
table (:mod:`rampnet.registry`) names those functions.

Light (no torch at import): the trainers' heavy parts are imported where they run.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

from rampnet.errors import ConfigError

log = logging.getLogger(__name__)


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
                share = percent(best, nominal)
                text += f" (nominal {nominal:.3e}" + (f", {share})" if share != "n/a" else ")")
        rmse, nominal_rmse = s.get("val_rmse"), s.get("nominal_val_rmse")
        if isinstance(rmse, list) and isinstance(nominal_rmse, list):  # the GP's, per axis
            text += (f", val residual RMSE {'/'.join(f'{v:.3g}' for v in rmse)} m/s^2 on "
                     f"{s.get('n_val', '?')} (nominal {'/'.join(f'{v:.3g}' for v in nominal_rmse)})")
        if isinstance(wall, (int, float)):
            text += f", {wall:.1f} s"
        return text + ")"


def percent(mine: float, nominal: float) -> str:
    """``mine`` as a share of ``nominal`` ("38 %"; "n/a" where nominal is 0 or not finite)."""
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
    return (text + f" (nominal {nominal:.3e}, {percent(result.best_val, nominal)} of nominal"
            + (f"; {unit})" if unit else ")"))


def _epochs_line(kind: str, result, final: str) -> str:
    return (f"{kind}: trained in {result.wall_s:.1f} s, {result.epochs_run} epochs "
            f"({result.stopped_reason}) on {result.n_data} transitions; {final}; "
            + _val_phrase(result))


def record_data_use(model, cfg, data) -> None:
    """The model file's training record says how much of the dataset was fitted, the
    rotor lag its inputs were taken through (``header["training"]["actuator"]``, see
    :func:`rampnet.learning.actuator_data.lagged_transitions`; absent: none) and the thrust
    map of an import (``training.thrust_map``: a flight of the model checks its limits,
    :func:`rampnet.learning.thrust_map.limits_note`)."""
    training = model.header.setdefault("training", {})
    training["data_use"] = data_use(cfg, data)
    for key in ("actuator", "thrust_map"):
        if (data.meta or {}).get(key) is not None:
            training[key] = data.meta[key]


def epochs_summary(result) -> dict:
    return {"wall_s": result.wall_s, "epochs_run": result.epochs_run,
            "stopped_reason": result.stopped_reason, "best_val": result.best_val,
            "best_epoch": result.best_epoch, "val_nominal": result.val_nominal,
            "val_unit": result.val_unit, "n_data": result.n_data, "n_val": result.n_val}


def record_convergence(model, result) -> str | None:
    """A training that ended at max_epochs while still improving says so in the model file
    (``training.still_improving``); returns the message (None when it converged)."""
    from rampnet.learning.loop import still_improving

    note = still_improving(result)
    model.header.setdefault("training", {})["still_improving"] = note
    return note


def said_unconverged(trained: Trained, note: str | None) -> Trained:
    """``trained`` with a training's not-converged ``note`` in its summary, its line and the
    log (a warning)."""
    trained.summary["still_improving"] = note is not None
    if note is not None:
        trained.summary["convergence"] = note
        log.warning("the %s training %s", trained.kind, note)
        trained.line = f"WARNING: not converged (still improving at max_epochs); {trained.line}"
    return trained


def said_overfit(trained: Trained, result) -> Trained:
    """``trained`` with the overfitting hint (:func:`rampnet.learning.loop.overfit_note`) in
    its summary (``overfit_rise``: the last epoch's validation loss over the best, minus 1),
    its line and the log (a warning) when the validation loss rose > 40 % after its best."""
    from rampnet.learning.loop import overfit_note, overfit_rise

    rise = overfit_rise(result)
    trained.summary["overfit_rise"] = rise
    note = overfit_note(result)
    if note is not None:
        log.warning("the %s training: %s", trained.kind, note)
        trained.line = (f"WARNING: overfitting (validation loss {100 * rise:.0f} % above its "
                        f"best at the end); {trained.line}")
    return trained



def epochs_trained(kind: str, cfg, data, result, model, out: Path, curves: dict,
                   final: str, line_extra: str = "") -> Trained:
    """The saved, judged :class:`Trained` of an epoch-loop training (PINN, identified PINN,
    KNODE): its data use and convergence recorded in the model file, saved by
    :func:`save_complete`, said unconverged or overfitting where it is, then :func:`judged`.
    ``final``: the closing loss phrase; ``curves``: per-epoch losses by term."""
    record_data_use(model, cfg, data)
    note = record_convergence(model, result)
    path = save_complete(kind, result, model, out)
    trained = Trained(kind, Path(path), epochs_summary(result),
                      _epochs_line(kind, result, final) + line_extra, curves)
    return judged(said_overfit(said_unconverged(trained, note), result), model, data,
                  cfg.val_fraction, cfg.seed)


#: how much of a dataset a training uses (``rampnet train --budget``)
BUDGETS = ("auto", "paper", "all")


def is_imported(data) -> bool:
    """A dataset from a flight log (``rampnet import``), not collected by rampnet's sweeps."""
    # TransitionDataset.from_log's mark, on the dataset or on every flight of a concatenation
    flights = getattr(data, "flights", None) or []
    return (data.meta or {}).get("source") == "log" or (
        bool(flights) and all((f or {}).get("source") == "log" for f in flights))


def held_out(cfg, data) -> int:
    """The validation rows the trainers hold out of ``data`` under ``cfg`` (its
    ``val_fraction`` and ``seed``): the size of the very split they draw
    (:meth:`~rampnet.learning.dataset.TransitionDataset.split`, whole blocks, so not always
    ``round(val_fraction * rows)``)."""
    fraction = float(getattr(cfg, "val_fraction", 0.0))
    if fraction <= 0:
        return 0
    return len(data.split(fraction, getattr(cfg, "seed", 0))[1])


def data_use(cfg, data) -> dict:
    """How many of ``data``'s transitions a training with ``cfg`` fits: the rows, the held-out
    validation share, the cap (``n_data``: a PINN's |D| = n_points r / (1 + r), KNODE's own;
    the GP bins every training row and keeps its support points)."""
    rows = len(data)
    val = held_out(cfg, data)
    cap = getattr(cfg, "n_data", None)  # 0 for a physics-only PINN (TrainConfig.n_data)
    used = rows - val if cap is None else min(int(cap), rows - val)
    return {"rows": rows, "validation": val, "used": used,
            "cap": None if cap is None else int(cap)}


def data_use_line(kind: str, use: dict, budget: str) -> str:
    line = (f"{kind}: fits {use['used']} of the dataset's {use['rows']} transitions "
            f"({use['validation']} held out for validation")
    if use["cap"] is not None and use["used"] < use["rows"] - use["validation"]:
        line += (f"; capped at n_data = {use['cap']} by the {budget} budget: --budget all "
                 "or --set n_points=... uses more")
    return line + ")"


def budget_fields(config_cls, budget: str, data, n_points, data_ratio, fields: dict,
                  train_rows: int | None = None) -> dict:
    """Field values of ``config_cls`` that make a training use every training transition
    (``budget`` "all", or "auto" on an imported dataset), unless its size was given
    explicitly: |D| = the ``train_rows`` left beside the validation split (default: every
    row), as the config class reads it (its ``all_rows``)."""
    if budget not in BUDGETS:
        raise ConfigError("budget", budget, " or ".join(map(repr, BUDGETS)))
    if budget == "paper" or (budget == "auto" and not is_imported(data)):
        return {}
    if n_points is not None or "n_points" in fields or "n_data" in fields:
        return {}
    rows = len(data) if train_rows is None else int(train_rows)
    return config_cls.all_rows(rows, fields.get("data_ratio", data_ratio))


def save_complete(kind: str, result, model, out: Path) -> Path:
    """Save ``model`` to ``out`` if its training ended by its stop rule; else its best
    weights go to ``NAME.partial.SUFFIX`` and TrainingIncomplete is raised."""
    from rampnet.learning.loop import check_complete, partial_path

    check_complete(kind, result, lambda: model.save(partial_path(out)))
    path = model.save(out)
    partial_path(out).unlink(missing_ok=True)  # a finished run replaces an old partial
    return path


def judged(trained: Trained, model, data, val_fraction: float, seed: int) -> Trained:
    """``trained`` with the verdict against the nominal model on the validation split in its
    summary; a model worse than nominal is said loudly (log and line)."""
    from rampnet.learning.validate import versus_nominal

    cmp = versus_nominal(model, data, val_fraction, seed)
    trained.summary.update(cmp)
    use = (model.header.get("training") or {}).get("data_use")
    if use is not None:
        trained.summary["data_use"] = use
    if cmp["worse_than_nominal"]:
        ratios = ", ".join(f"{g} x{cmp[f'val_rmse_ratio_{g}']:.3g}" for g in "pqvw")
        log.warning(
            "the trained %s model is WORSE than the nominal model on the validation split "
            "(one-step RMSE over nominal's: %s); check the data and settings", trained.kind,
            ratios)
        trained.line = f"WARNING: worse than the nominal model on validation; {trained.line}"
    return trained


# ------------------------------------------------------------------ the data a training reads
def training_data(data_path, checks=None, motor_time_constant: float | str = 0.0):
    """The dataset file ``data_path`` as a training reads it: its content validated
    (:func:`rampnet.learning.validate.validate_dataset` under ``checks``, default the
    settings it was imported with, else the default profile; rows past a row limit dropped,
    counted and warned), then taken through the rotor lag ``motor_time_constant`` (see
    :func:`resolve_motor_time_constant`; recorded in ``meta["actuator"]``)."""
    import numpy as np

    from rampnet.learning.check_profiles import rules_of_dataset
    from rampnet.learning.dataset import TransitionDataset
    from rampnet.learning.validate import validate_dataset

    data = TransitionDataset.load(data_path)
    airframe = data.airframe
    if checks is None:
        checks, words = rules_of_dataset(data)
        if words != "default":
            log.info("dataset %s: data checks %s (as imported)", data_path, words)
    seen = validate_dataset(data, airframe, checks, source=f"dataset {data_path}")
    if not seen["keep"].all():
        data = data.take(np.flatnonzero(seen["keep"]), "rows past the data checks' limits "
                                                       "dropped before training")
    tau, identified = resolve_motor_time_constant(motor_time_constant, data)
    if tau == 0.0 and airframe.motor_time_constant > 0:
        log.warning(
            "dataset %s: its airframe's rotors lag %g ms, and this model learns the commands "
            "without it (on a 30 ms lag such maps tracked 2-3x worse than nominal MPC, behind "
            "the lag 5-8x better: docs/actuator.md); --motor-time-constant airframe learns "
            "behind it", data_path, 1e3 * airframe.motor_time_constant)
    if tau > 0.0:
        from rampnet.learning.actuator_data import lagged_transitions

        data = lagged_transitions(data, tau)
        if identified is not None:
            data.meta["actuator"]["identified"] = identified
    return data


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
