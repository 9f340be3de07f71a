"""The one epoch loop of the PINN, identified-PINN and KNODE trainers (paper Fig. 4 compares
their times): :func:`run_epochs`.

An *epoch* is one L-BFGS iteration (one search direction and its strong-Wolfe line search, at
most ``MAX_EVAL`` loss evaluations) or one Adam step (with :class:`Minibatches`: one pass of
Adam steps over the minibatches, :func:`minibatch_epoch`). :class:`CachedClosure` avoids
re-evaluating the loss at a point already evaluated by the line search (torch's L-BFGS
re-evaluates the accepted point at the start of each ``step``). :class:`BestWeights` keeps the
best validation epoch's weights, :func:`stop_reason` (the one stop rule: a non-finite training
or validation loss ends as ``non_finite``) decides when to stop and
:class:`StopFlag` turns SIGINT/SIGTERM into a stop after the current epoch, and
:func:`check_complete` refuses a result that did not end by its stop rule (an interrupted
training is never saved under the asked name nor reported as done). :func:`still_improving`
and :func:`overfit_note` read a finished run's history for the closing line's warnings.
"""
from __future__ import annotations

import math
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import torch

from rampnet.errors import NORMAL_STOPS, STILL_IMPROVING_TAIL, TrainingIncomplete
from rampnet.learning.train_configs import MAX_EVAL
from rampnet.progress import progress



@dataclass(kw_only=True)
class TrainingRun:
    """How one training went, the part every trainer's result shares: the settings, the
    per-epoch ``history``, the best validation epoch (its weights are the result's), why it
    stopped, and its size and cost (``wall_s`` seconds, ``loss_evals`` loss evaluations).

    ``best_val`` is in the unit ``val_unit`` says; ``val_nominal`` is the nominal model's
    value of the same validation loss on the same ``n_val`` validation samples (None where it
    does not apply, e.g. a physics-only PINN validated on collocation points)."""

    config: object
    history: dict
    best_epoch: int
    best_val: float
    stopped_reason: str
    epochs_run: int
    wall_s: float
    n_data: int
    n_val: int = 0
    val_nominal: float | None = None
    val_unit: str = ""
    loss_evals: int = 0
    extra: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """The numbers a results row keeps."""
        return {"best_epoch": self.best_epoch, "best_val": self.best_val,
                "val_nominal": self.val_nominal, "val_unit": self.val_unit,
                "stopped_reason": self.stopped_reason, "epochs_run": self.epochs_run,
                "wall_s": self.wall_s, "n_data": self.n_data, "n_val": self.n_val,
                "loss_evals": self.loss_evals}


def flat_params(params: list[torch.Tensor]) -> torch.Tensor:
    """All parameters as one detached 1-D tensor (the cache key of a point)."""
    return torch.cat([p.detach().reshape(-1) for p in params])


class CachedClosure:
    """``closure()`` for torch optimisers: ``evaluate() -> (loss, aux)`` once per point.

    ``loss`` is a scalar tensor to back-propagate; ``aux`` any extra result of the
    evaluation (e.g. the loss terms), kept in :attr:`aux` after each call. The last three
    points are cached with their gradients; :meth:`clear` forgets them (the loss changed).
    """

    def __init__(self, params: list[torch.Tensor], evaluate: Callable[[], tuple]) -> None:
        self.params = params
        self.evaluate = evaluate
        self.cache: list = []
        self.evals = 0
        self.aux = None

    def __call__(self) -> torch.Tensor:
        key = flat_params(self.params)
        for k, loss, grads, aux in self.cache:
            if torch.equal(k, key):
                for p, g in zip(self.params, grads):
                    p.grad = g.clone()
                self.aux = aux
                return loss
        for p in self.params:
            p.grad = None
        loss, aux = self.evaluate()
        loss.backward()
        self.evals += 1
        loss = loss.detach()
        self.cache.append((key, loss, [p.grad.detach().clone() for p in self.params], aux))
        del self.cache[:-3]
        self.aux = aux
        return loss

    def clear(self) -> None:
        self.cache.clear()


def make_optimizer(name: str, params: list[torch.Tensor], lr: float, history_size: int = 100,
                   max_eval: int = MAX_EVAL) -> torch.optim.Optimizer:
    """``"lbfgs"`` (one iteration per step, strong Wolfe) or ``"adam"`` over ``params``."""
    if name == "lbfgs":
        return torch.optim.LBFGS(params, lr=lr, max_iter=1, max_eval=max_eval,
                                 history_size=history_size, tolerance_grad=0.0,
                                 tolerance_change=0.0, line_search_fn="strong_wolfe")
    return torch.optim.Adam(params, lr=lr)


class Minibatches:
    """Shuffled minibatches over a training set's parts (e.g. the collocation points P and
    the transitions D, of ``sizes`` rows each; a part of 0 rows has none): every
    :meth:`epoch` draws a new permutation of each part (one seeded generator of its own, so
    no other random stream moves) and cuts each into :attr:`n_batches` nearly equal chunks;
    batch i holds chunk i of every part, so each batch keeps the parts' ratio.

    ``n_batches = ceil(sum(sizes) / batch_size)``, at most the smallest non-empty part (every
    batch holds a row of every part). One batch (``batch_size >= sum(sizes)``) is the full
    batch itself, unpermuted: :meth:`epoch` gives ``[None]`` and the training is the
    full-batch one exactly."""

    def __init__(self, sizes: tuple[int, ...], batch_size: int, seed: int) -> None:
        self.sizes = tuple(int(n) for n in sizes)
        parts = [n for n in self.sizes if n > 0]
        if not parts or batch_size < 1:
            raise ValueError(f"Minibatches: sizes {self.sizes}, batch_size {batch_size}")
        self.n_batches = max(1, min(math.ceil(sum(parts) / int(batch_size)), min(parts)))
        self.gen = torch.Generator().manual_seed(int(seed))

    def epoch(self) -> list:
        """This epoch's batches: tuples of index tensors (one per part, None for an empty
        part), or ``[None]`` (the full batch) when there is one batch."""
        if self.n_batches == 1:
            return [None]
        chunks = [torch.tensor_split(torch.randperm(n, generator=self.gen), self.n_batches)
                  if n else (None,) * self.n_batches for n in self.sizes]
        return list(zip(*chunks))


def _batch_rows(batch) -> int:
    return sum(int(i.numel()) for i in batch if i is not None)


def minibatch_epoch(opt: torch.optim.Optimizer, closure: CachedClosure, batches: Minibatches,
                    select: Callable[[object], None]) -> torch.Tensor:
    """One pass of ``opt`` (Adam) over this epoch's ``batches``: ``select(batch)`` points
    the loss at a batch, then one step on it; ``select(None)`` restores the full batch.
    Returns the epoch's training loss, the row-weighted mean of the batches' losses (each
    before its step, as full-batch Adam reports); ``closure.aux``, when a tuple of numbers,
    becomes the same mean of the batches' ``aux``."""
    total, rows, auxes = 0.0, 0, []
    try:
        for batch in batches.epoch():
            select(batch)
            closure.clear()  # the same parameters on another batch are another loss
            opt.zero_grad(set_to_none=True)
            loss = closure()
            opt.step()
            n = _batch_rows(batch) if batch is not None else 1
            total, rows = total + float(loss) * n, rows + n
            auxes.append((n, closure.aux))
    finally:
        select(None)
        closure.clear()
    if all(isinstance(a, tuple) for _, a in auxes):
        closure.aux = tuple(sum(n * float(a[k]) for n, a in auxes) / rows
                            for k in range(len(auxes[0][1])))
    return torch.tensor(total / rows)


def optimizer_step(name: str, opt: torch.optim.Optimizer, closure: CachedClosure,
                   batches: Minibatches | None = None,
                   select: Callable[[object], None] | None = None
                   ) -> tuple[torch.Tensor, bool]:
    """One epoch of optimiser ``name``; returns (loss at the new point, converged).

    L-BFGS has converged when its step left the parameters unchanged; Adam never "converges".
    With ``batches`` of more than one batch (Adam only), the epoch is one pass over them
    (:func:`minibatch_epoch`).
    """
    if batches is not None and batches.n_batches > 1:
        if name != "adam" or select is None:
            raise ValueError(f"minibatches need optimizer 'adam' and a select, got {name!r}")
        return minibatch_epoch(opt, closure, batches, select), False
    if name == "lbfgs":
        before = flat_params(closure.params)
        opt.step(closure)
        loss = closure()  # the new point: usually a cache hit
        return loss, torch.equal(before, flat_params(closure.params))
    opt.zero_grad(set_to_none=True)
    loss = closure()
    opt.step()
    return loss, False


class BestWeights:
    """The weights of ``module`` at its best (lowest) validation value so far.

    ``min_delta`` (relative, >= 0) is what counts as progress for early stopping:
    :attr:`progress_epoch` is the last epoch whose value fell below ``(1 - min_delta)`` times
    the value at the previous progress epoch (Keras' ``min_delta``, relative). The weights
    kept are always the best seen, however small the gain; with ``min_delta = 0`` the progress
    epoch is the best epoch.
    """

    def __init__(self, module: torch.nn.Module, min_delta: float = 0.0) -> None:
        self.module = module
        self.min_delta = float(min_delta)
        self.val = math.inf
        self.epoch = -1
        self.progress_epoch = -1
        self._progress_val = math.inf
        self.state = self._copy()

    def _copy(self) -> dict:
        return {k: t.detach().clone() for k, t in self.module.state_dict().items()}

    def update(self, val: float, epoch: int) -> bool:
        """Keep the weights if ``val`` is finite and better; returns whether it was."""
        if not math.isfinite(val):
            return False
        if self.progress_epoch < 0 or \
                val < self._progress_val - self.min_delta * abs(self._progress_val):
            self._progress_val, self.progress_epoch = val, epoch
        if val < self.val:
            self.val, self.epoch, self.state = val, epoch, self._copy()
            return True
        return False

    def restore(self) -> None:
        """Load the best weights back (a no-op when no epoch improved)."""
        if self.epoch >= 0:
            self.module.load_state_dict(self.state)


def progress_bar(enabled: bool, total: int, desc: str):
    """Epochs on stderr (:func:`rampnet.progress.progress`: a bar on a terminal, else lines
    with counts and an ETA), or None when ``enabled`` is False."""
    return progress(enabled, total, desc, "epoch")


class StopFlag:
    """SIGINT/SIGTERM -> stop after the current epoch (a second SIGINT interrupts at once)."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self.signum: int | None = None  # the signal that asked to stop (SIGINT: 2)
        self._old: dict = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    self._old[sig] = signal.signal(sig, self._handle)
                except (ValueError, OSError):
                    pass
        return self

    def _handle(self, signum, frame):
        if self.reason is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.reason, self.signum = "interrupted", int(signum)

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


@dataclass(frozen=True)
class Stage:
    """One optimiser's share of a training: up to ``epochs`` epochs of ``optimizer`` (a torch
    optimiser over the closure's parameters), named ``name`` ("lbfgs" or "adam": how
    :func:`optimizer_step` steps it); ``batches`` (Adam only; None: full batch) and
    ``select`` (``batch -> None``: the trainer's loss on that batch) make each epoch one pass
    over minibatches (:func:`minibatch_epoch`)."""

    name: str
    epochs: int
    optimizer: torch.optim.Optimizer
    batches: Minibatches | None = None
    select: Callable[[object], None] | None = None


@dataclass
class LoopEnd:
    """How :func:`run_epochs` ended: ``stopped`` (a :func:`stop_reason`, ``"max_epochs"``
    or ``"interrupted"``), ``epochs`` run, the stopping ``signum`` (None without one) and the
    per-epoch ``history`` (lists, one entry per epoch: ``epoch``, ``optimizer``, the trainer's
    loss terms, ``val``, ``time_s`` since ``t_start``)."""

    stopped: str
    epochs: int
    signum: int | None
    history: dict


def run_epochs(stages: list[Stage], closure: CachedClosure, *, val: Callable[[], float],
               best: BestWeights, patience: int, budget_s: float | None, t_start: float,
               terms: tuple[tuple[str, str], ...] = (("loss", "L"),),
               report: Callable[[float], tuple] | None = None,
               before_epoch: Callable[[int], None] | None = None,
               callback: Callable[[int, dict], None] | None = None,
               bar=None) -> LoopEnd:
    """The epoch loop of every trainer (PINN, identified PINN, KNODE): the stages one after
    another, each epoch one :func:`optimizer_step`, then the validation loss ``val()``, the
    history, :meth:`BestWeights.update` and the one stop rule :func:`stop_reason`, judged on
    the training loss and the validation loss alike (a non-finite one of either ends the run
    as ``"non_finite"``). SIGINT/SIGTERM stop after the current epoch (:class:`StopFlag`).

    Args:
        terms: ``(history key, progress label)`` of the loss terms ``report(loss)`` returns
            (default: the optimised loss itself as ``"loss"``).
        report: ``loss -> tuple of floats`` in ``terms``' order, read after each epoch
            (e.g. the loss with a constant added and its physics and data parts).
        before_epoch: ``epoch -> None``, called before each epoch's step.
        callback: ``(epoch, record) -> None`` after each epoch (that epoch's history row).
        bar: a :func:`progress_bar` (None: silent); closed at the end.
    """
    keys = ["epoch", "optimizer", *(k for k, _ in terms), "val", "time_s"]
    history: dict = {k: [] for k in keys}
    report = report or (lambda loss: (loss,))
    stopped, epoch = "max_epochs", 0
    with StopFlag() as flag:
        try:
            for stage in stages:
                for _ in range(stage.epochs):
                    if before_epoch is not None:
                        before_epoch(epoch)
                    loss, converged = optimizer_step(stage.name, stage.optimizer, closure,
                                                     stage.batches, stage.select)
                    values = report(float(loss))
                    v = float(val())
                    row = (epoch, stage.name, *values, v, time.perf_counter() - t_start)
                    for k, value in zip(keys, row):
                        history[k].append(value)
                    best.update(v, epoch)
                    if bar is not None:
                        bar.update(1)
                        shown = " ".join(f"{label}={x:.3e}" for (_, label), x in
                                         zip(terms, values))
                        bar.set_postfix_str(f"{stage.name} {shown} val={v:.3e} "
                                            f"best={best.val:.3e}@{best.epoch}", refresh=False)
                    if callback is not None:
                        callback(epoch, {k: history[k][-1] for k in keys})
                    reason = stop_reason(float(loss), v, epoch - best.progress_epoch, patience,
                                         time.perf_counter() - t_start, budget_s, converged,
                                         flag.reason)
                    epoch += 1
                    if reason is not None:
                        stopped = reason
                        break
                if stopped != "max_epochs":
                    break
        except KeyboardInterrupt:
            stopped = "interrupted"
            flag.signum = flag.signum or int(signal.SIGINT)
        finally:
            if bar is not None:
                bar.close()
    return LoopEnd(stopped, epoch, flag.signum, history)


def stop_reason(loss: float, val: float, epochs_since_best: int, patience: int,
                elapsed_s: float, budget_s: float | None, converged: bool,
                signal_reason: str | None = None) -> str | None:
    """Why training stops after this epoch (None: go on). Shared by every trainer."""
    if not (math.isfinite(loss) and math.isfinite(val)):
        return "non_finite"
    if signal_reason:
        return signal_reason
    if epochs_since_best >= patience:
        return "early_stopping"
    if budget_s is not None and elapsed_s > budget_s:
        return "time_budget"
    return "converged" if converged else None


def still_improving(result) -> str | None:
    """Why a training that ended at ``max_epochs`` had not converged (None: it had, or it
    ended otherwise): its best validation epoch (``best_epoch``) lies in the last
    :data:`STILL_IMPROVING_TAIL` of its ``epochs_run``; the message gives the validation
    loss's fall over that stretch (``history["val"]``)."""
    n, best = int(result.epochs_run), int(result.best_epoch)
    if result.stopped_reason != "max_epochs" or n < 2 or best < 0:
        return None
    tail = max(1, math.ceil(STILL_IMPROVING_TAIL * n))
    if best < n - tail:
        return None
    val = list((getattr(result, "history", None) or {}).get("val") or [])
    fall = ""
    if len(val) >= tail + 1 and math.isfinite(val[-tail - 1]) and val[-tail - 1] != 0:
        drop = (val[-tail - 1] - float(result.best_val)) / abs(val[-tail - 1])
        fall = f", {100 * drop:.3g} % below its value {tail} epochs before the end"
    return (f"stopped at max_epochs after {n} epochs while still improving: the best "
            f"validation loss came at epoch {best}{fall}; more epochs (--set max_epochs=N) "
            "would likely give a better model")


#: a validation loss this share above its best at the end of training is said as overfitting
OVERFIT_RISE = 0.4


def overfit_rise(result) -> float | None:
    """How far the validation loss of the last epoch lies above the best one, as a share of
    the best (``result``: ``history["val"]``, ``best_epoch``, ``best_val``); None without an
    epoch after a finite, positive best."""
    best, b = float(result.best_val), int(result.best_epoch)
    val = list((getattr(result, "history", None) or {}).get("val") or [])
    after = [v for v in val[b + 1:] if math.isfinite(v)] if b >= 0 else []
    if not after or not (math.isfinite(best) and best > 0):
        return None
    return (after[-1] - best) / best


def overfit_note(result) -> str | None:
    """A warning's text when the validation loss ended more than :data:`OVERFIT_RISE` above
    its best (:func:`overfit_rise`): the training loss kept falling while the validation
    loss rose, a sign of overfitting (the best epoch's weights are kept either way)."""
    rise = overfit_rise(result)
    if rise is None or rise <= OVERFIT_RISE:
        return None
    n = len(result.history["val"])
    return (f"the validation loss rose {100 * rise:.0f} % after its best epoch "
            f"{result.best_epoch} (to {result.history['val'][-1]:.3e} at epoch {n - 1}, from "
            f"{result.best_val:.3e}): the model overfits its training transitions; the best "
            "epoch's weights are kept, and more data, fewer epochs (--set patience=N) or a "
            "smaller network (--set hidden=...) would likely generalise better")


def partial_path(out) -> Path:
    """Where the best weights of an incomplete training go: ``NAME.partial.SUFFIX``."""
    out = Path(out)
    return out.with_name(f"{out.stem}.partial{out.suffix}")


def check_complete(kind: str, result, save: Callable[[], Path]) -> None:
    """Raise :class:`~rampnet.errors.TrainingIncomplete` unless ``result`` (a trainer's
    result: ``stopped_reason``, ``best_epoch``, ``epochs_run``, ``extra["signal"]``) ended by
    its stop rule (:data:`rampnet.errors.NORMAL_STOPS`) with an improving epoch. The best
    weights so far, if any, are first saved by ``save()`` (to :func:`partial_path`)."""
    reason = result.stopped_reason
    if reason in NORMAL_STOPS and result.best_epoch >= 0:
        return
    if reason in NORMAL_STOPS:
        reason = "no_improving_epoch"
    signum = (getattr(result, "extra", None) or {}).get("signal")
    saved = save() if result.best_epoch >= 0 else None
    how = (f"interrupted by {signal.Signals(signum).name}" if reason == "interrupted" and signum
           else {"non_finite": "the loss became non-finite",
                 "no_improving_epoch": "no epoch improved the validation loss (the weights "
                                       "are the untrained initial ones)"}.get(reason, reason))
    raise TrainingIncomplete(
        reason, f"{kind} training did not finish: {how} after {result.epochs_run} epochs"
        + (f"; best weights so far (epoch {result.best_epoch}) saved as {saved}" if saved
           else "; nothing saved"), signum=signum, partial_path=saved)


__all__ = ["MAX_EVAL", "TrainingRun", "CachedClosure", "BestWeights", "StopFlag", "flat_params",
           "make_optimizer", "optimizer_step", "Minibatches", "minibatch_epoch", "progress_bar",
           "stop_reason", "partial_path",
           "STILL_IMPROVING_TAIL", "still_improving", "OVERFIT_RISE", "overfit_rise",
           "overfit_note", "Stage", "LoopEnd", "run_epochs",
           "check_complete"]
