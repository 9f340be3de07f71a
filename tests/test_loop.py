"""The shared optimiser loop (rampnet.learning.loop) against plain torch optimisers."""
from __future__ import annotations

import math
import signal

import numpy as np
import pytest
import torch

from rampnet.learning.loop import (
    BestWeights, CachedClosure, StopFlag, make_optimizer, optimizer_step, stop_reason)


def _problem(seed=0):
    g = torch.Generator().manual_seed(seed)
    A = torch.randn(6, 4, generator=g, dtype=torch.float64)
    b = torch.randn(6, generator=g, dtype=torch.float64)
    w = torch.nn.Parameter(torch.zeros(4, dtype=torch.float64))
    return A, b, w


@pytest.mark.parametrize("name", ["lbfgs", "adam"])
def test_cached_closure_follows_the_plain_torch_optimizer(name):
    A, b, w = _problem()
    calls = []

    def evaluate():
        calls.append(1)
        r = A @ w - b
        return (r * r).sum(), float(r.detach().abs().max())

    closure = CachedClosure([w], evaluate)
    opt = make_optimizer(name, [w], lr=1.0 if name == "lbfgs" else 0.1)
    A2, b2, w2 = _problem()

    plain_calls = []

    def plain():
        plain_calls.append(1)
        opt2.zero_grad()
        r = A2 @ w2 - b2
        loss = (r * r).sum()
        loss.backward()
        return loss

    opt2 = (torch.optim.LBFGS([w2], lr=1.0, max_iter=1, max_eval=25, history_size=100,
                              tolerance_grad=0.0, tolerance_change=0.0,
                              line_search_fn="strong_wolfe")
            if name == "lbfgs" else torch.optim.Adam([w2], lr=0.1))
    for _ in range(20):
        loss, converged = optimizer_step(name, opt, closure)
        opt2.step(plain)
        np.testing.assert_allclose(w.detach().numpy(), w2.detach().numpy(), rtol=1e-12,
                                   atol=1e-14)
        if name == "lbfgs":  # the loss and aux at the new point (Adam: before its step)
            assert closure.aux == pytest.approx(float((A @ w - b).abs().max().detach()))
    assert closure.evals == len(calls)
    if name == "lbfgs":
        # torch re-evaluates the accepted point at the start of each step: a cache hit here
        assert closure.evals < len(plain_calls)
        exact = np.linalg.lstsq(A.numpy(), b.numpy(), rcond=None)[0]
        np.testing.assert_allclose(w.detach().numpy(), exact, atol=1e-6)


def test_best_weights_keep_the_best_epoch():
    net = torch.nn.Linear(2, 1)
    best = BestWeights(net)
    assert not best.update(float("nan"), 0)
    with torch.no_grad():
        net.weight.fill_(1.0)
    assert best.update(0.5, 1)
    with torch.no_grad():
        net.weight.fill_(2.0)
    assert not best.update(0.7, 2)
    best.restore()
    assert torch.all(net.weight == 1.0) and best.epoch == 1 and best.val == 0.5


def test_stop_reasons_and_flag():
    assert stop_reason(float("nan"), 0.0, 0, 5, 0.0, None, False) == "non_finite"
    assert stop_reason(1.0, 1.0, 5, 5, 0.0, None, False) == "early_stopping"
    assert stop_reason(1.0, 1.0, 0, 5, 2.0, 1.0, False) == "time_budget"
    assert stop_reason(1.0, 1.0, 0, 5, 0.0, None, True) == "converged"
    assert stop_reason(1.0, 1.0, 0, 5, 0.0, None, False) is None
    with StopFlag() as flag:
        signal.raise_signal(signal.SIGTERM)
        assert flag.reason == "interrupted"
    assert stop_reason(1.0, 1.0, 0, 5, 0.0, None, False, flag.reason) == "interrupted"


def _replay_patience(val, patience, min_delta=0.0):
    """(best epoch, best val, epochs run) that early stopping with ``patience`` gives on the
    validation history ``val`` of a longer run; with ``min_delta``, only a value below
    (1 - min_delta) x the last such value restarts the patience."""
    best, best_val = -1, float("inf")
    mark, mark_val = -1, float("inf")
    for epoch, v in enumerate(val):
        if v < best_val:
            best, best_val = epoch, v
        if v < (1 - min_delta) * mark_val:
            mark, mark_val = epoch, v
        if epoch - mark >= patience:
            return best, best_val, epoch + 1
    return best, best_val, len(val)


@pytest.mark.parametrize("patience,min_delta", [(6, 0.0), (8, 0.03)])
def test_shorter_patience_is_the_longer_run_cut_short(patience, min_delta):
    """Early stopping is a cut of the same deterministic run (docs/deviations.md P12, P13: the
    patience and min_delta only decide when to stop looking): a run stops where the replay
    of a longer run's history says, with the same best epoch and validation loss."""
    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.learning.pinn_train import TrainConfig, train_pinn
    from rampnet.quadrotor import hummingbird

    af = hummingbird()
    ds = synthetic_dataset(600, 0.05, af, seed=3)
    base = dict(n_points=400, hidden=(16, 16), max_epochs=80, sigma=1.0, progress=False,
                threads=1, seed=1)
    long = train_pinn(TrainConfig.preset("quick", **base, patience=1000), af, ds)
    val = long.history["val"]
    best, best_val, run = _replay_patience(val, patience, min_delta)
    assert run < len(val), "the history has no gap of the patience: pick a smaller one"
    if min_delta:
        assert run < _replay_patience(val, patience)[2], "min_delta changes nothing here"
    short = train_pinn(TrainConfig.preset("quick", **base, patience=patience,
                                          min_delta=min_delta), af, ds)
    assert (short.best_epoch, short.epochs_run, short.stopped_reason) == (
        best, run, "early_stopping")
    assert short.best_val == best_val
    assert short.history["val"] == val[:run]


# ------------------------------------------------------------------ one loop, one stop rule
def _least_squares_loop(vals, patience=100, epochs=10):
    """:func:`run_epochs` on a tiny least-squares problem whose validation loss is read from
    ``vals`` (one per epoch); returns (LoopEnd, BestWeights)."""
    import time

    from rampnet.learning.loop import Stage, run_epochs

    A, b, w = _problem()
    closure = CachedClosure([w], lambda: (((A @ w - b) ** 2).sum(), None))
    best = BestWeights(torch.nn.Module())
    it = iter(vals)
    end = run_epochs([Stage("lbfgs", epochs, make_optimizer("lbfgs", [w], 1.0))], closure,
                     val=lambda: next(it), best=best, patience=patience, budget_s=None,
                     t_start=time.perf_counter())
    return end, best


def test_a_non_finite_validation_loss_stops_the_loop_as_non_finite():
    """The one stop rule judges the validation loss as well as the training loss: a NaN or
    infinite validation loss ends the run as ``non_finite`` at that epoch, never as early
    stopping later (KNODE's loop used to pass 0.0 in its place)."""
    for bad in (float("nan"), float("inf")):
        end, best = _least_squares_loop([3.0, 2.0, bad, 1.0, 0.5], patience=2)
        assert (end.stopped, end.epochs) == ("non_finite", 3)
        assert end.history["val"][:2] == [3.0, 2.0] and best.epoch == 1
    end, _ = _least_squares_loop([3.0, 2.0, 2.5, 2.6, 2.7], patience=2)
    assert (end.stopped, end.epochs) == ("early_stopping", 4)  # finite: the patience rule


def _nan_on_validation(monkeypatch, kind):
    """Make each trainer's validation loss NaN (its training loss stays finite)."""
    if kind == "knode":
        import rampnet.learning.knode_train as kt

        step = kt.hybrid_step

        def hybrid(net, af, x, u, dt, substeps=1):
            out = step(net, af, x, u, dt, substeps)
            return out if torch.is_grad_enabled() else out * float("nan")  # val: no grad

        monkeypatch.setattr(kt, "hybrid_step", hybrid)
    else:
        from rampnet.learning.pinn_train import _Problem

        monkeypatch.setattr(_Problem, "val", lambda self: float("nan"))


@pytest.mark.parametrize("kind", ["pinn", "pinn-id", "knode"])
def test_every_trainer_ends_a_nan_validation_as_non_finite(kind, monkeypatch):
    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.learning.knode_train import KnodeTrainConfig, train_knode
    from rampnet.learning.pinn_id_train import IdTrainConfig, train_pinn_id
    from rampnet.learning.pinn_train import TrainConfig, train_pinn
    from rampnet.quadrotor import hummingbird

    af = hummingbird()
    ds = synthetic_dataset(200, 0.05, af, seed=2)
    _nan_on_validation(monkeypatch, kind)
    small = dict(max_epochs=20, patience=2)
    if kind == "knode":
        r = train_knode(KnodeTrainConfig.preset("quick", hidden=4, **small), ds)
    elif kind == "pinn":
        r = train_pinn(TrainConfig.preset("quick", n_points=100, hidden=(8,), **small), af, ds)
    else:
        r = train_pinn_id(IdTrainConfig.preset("quick", n_points=100, hidden=(8,),
                                               id_max_evals=2, **small), af, ds)
    assert (r.stopped_reason, r.epochs_run, r.best_epoch) == ("non_finite", 1, -1)
    assert math.isfinite(r.history["loss"][0]) and math.isnan(r.history["val"][0])


def test_a_trainers_threads_limit_torch_and_the_blas_pools_and_are_put_back():
    """``threads`` of a training config is one limiter (rampnet.blas.limit_threads): inside
    the loop torch and every BLAS/OpenMP pool have that many threads; afterwards their own."""
    from threadpoolctl import threadpool_info

    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.learning.pinn_train import TrainConfig, train_pinn
    from rampnet.quadrotor import hummingbird

    af = hummingbird()
    before = (torch.get_num_threads(), [p["num_threads"] for p in threadpool_info()])
    seen = []

    def look(epoch, record):
        seen.append((torch.get_num_threads(), {p["num_threads"] for p in threadpool_info()}))

    cfg = TrainConfig.preset("quick", n_points=60, hidden=(4,), max_epochs=2)
    assert cfg.threads == 1  # the quick preset: one thread, as paper and every sweep task
    train_pinn(cfg, af, synthetic_dataset(60, 0.05, af, seed=1), callback=look)
    assert seen == [(1, {1})] * 2
    assert (torch.get_num_threads(), [p["num_threads"] for p in threadpool_info()]) == before
