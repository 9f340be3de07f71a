"""Minibatch Adam (issue 31 item 5): the shuffle, the full-batch limit, convergence."""
from __future__ import annotations

import pytest
import torch

from rampnet.errors import ConfigError
from rampnet.learning import TrainConfig, synthetic_dataset, train_pinn
from rampnet.learning.loop import Minibatches
from rampnet.quadrotor.params import hummingbird

AF = hummingbird()
T = 0.05

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _cfg(**kw) -> TrainConfig:
    base = dict(n_points=600, hidden=(32, 32), optimizer="adam", lr=1e-3, max_epochs=40,
                patience=40, seed=0, dtype="float64")
    return TrainConfig.preset("quick", **{**base, **kw})


def test_every_row_of_every_part_once_per_epoch_in_the_parts_ratio():
    mb = Minibatches((100, 37, 0), 30, seed=3)
    assert mb.n_batches == 5  # ceil(137 / 30)
    epochs = [mb.epoch() for _ in range(2)]
    for batches in epochs:
        assert len(batches) == 5
        for k, n in enumerate((100, 37)):
            rows = torch.cat([b[k] for b in batches])
            assert torch.equal(torch.sort(rows).values, torch.arange(n))
            assert {len(b[k]) for b in batches} <= {n // 5, n // 5 + 1}
        assert all(b[2] is None for b in batches)
    assert not torch.equal(epochs[0][0][0], epochs[1][0][0])  # reshuffled each epoch
    again = Minibatches((100, 37, 0), 30, seed=3)
    assert all(torch.equal(a[0], b[0]) for a, b in zip(epochs[0], again.epoch()))
    # every batch holds a row of every non-empty part; one batch is the full batch
    assert Minibatches((1000, 3), 10, seed=0).n_batches == 3
    assert Minibatches((10, 5), 15, seed=0).epoch() == [None]


def test_a_batch_of_every_row_is_the_full_batch_exactly():
    ds = synthetic_dataset(200, T, AF, seed=2)
    full = train_pinn(_cfg(max_epochs=8), AF, ds)
    one = train_pinn(_cfg(max_epochs=8, batch_size=600), AF, ds)
    assert one.extra["n_batches"] == 1 and "n_batches" not in full.extra
    assert one.history["val"] == full.history["val"]
    assert one.history["loss"] == full.history["loss"]
    for a, b in zip(full.net.state_dict().values(), one.net.state_dict().values()):
        assert torch.equal(a, b)


def test_minibatch_adam_reaches_full_batch_lbfgs_validation_loss_and_repeats():
    """On a small disturbed plant, 8 minibatches per epoch for 40 epochs reach a validation
    loss within 30 % of full-batch L-BFGS's (the paper's optimiser) with its 40 epochs, and
    below full-batch Adam's with the same epochs (8x fewer steps); a second run of the same
    seed is the same run."""
    ds = synthetic_dataset(400, T, AF, seed=1)
    lbfgs = train_pinn(_cfg(optimizer="lbfgs", lr=1.0), AF, ds)
    full = train_pinn(_cfg(lr=3e-3), AF, ds)
    mini = train_pinn(_cfg(batch_size=75), AF, ds)
    assert mini.extra == {**mini.extra, "batch_size": 75, "n_batches": 8}
    assert mini.best_val < 0.05 * mini.val_nominal  # it learned the disturbance at all
    assert mini.best_val <= 1.3 * lbfgs.best_val, (mini.best_val, lbfgs.best_val)
    assert mini.best_val < full.best_val, (mini.best_val, full.best_val)
    again = train_pinn(_cfg(batch_size=75), AF, ds)
    assert again.history["val"] == mini.history["val"]
    other = train_pinn(_cfg(batch_size=75, seed=1), AF, ds)
    assert other.history["val"] != mini.history["val"]


def test_minibatches_are_an_adam_setting_and_absent_from_a_full_batch_config():
    with pytest.raises(ConfigError, match="batch_size"):
        TrainConfig.preset("paper", batch_size=512)
    with pytest.raises(ConfigError, match="batch_size"):
        _cfg(batch_size=-1)
    # an Adam warm-up before L-BFGS may take minibatches (L-BFGS stays full batch)
    warm = TrainConfig.preset("paper", batch_size=512, adam_epochs=10)
    assert warm.to_dict()["batch_size"] == 512
    assert TrainConfig.from_dict(warm.to_dict()) == warm
    # full batch: the dict (and so every sweep key) is the one before minibatches existed
    paper = TrainConfig.preset("paper")
    assert "batch_size" not in paper.to_dict()
    assert TrainConfig.from_dict(paper.to_dict()) == paper


def test_a_minibatched_warm_up_then_full_batch_lbfgs_runs_both_stages():
    ds = synthetic_dataset(400, T, AF, seed=4)
    r = train_pinn(_cfg(optimizer="lbfgs", lr=1.0, adam_epochs=3, adam_lr=1e-3,
                        batch_size=100, max_epochs=4), AF, ds)
    assert r.history["optimizer"] == ["adam"] * 3 + ["lbfgs"] * 4
    assert r.extra["n_batches"] == 6
    assert r.loss_evals >= 3 * 6 + 4  # six Adam steps per warm-up epoch


@torch.no_grad()
def test_the_loss_of_a_batch_is_the_loss_of_its_rows():
    """The fused pass on a selected batch equals the separate physics and data terms on the
    batch's rows (the unfused path: a second implementation), and select(None) is the full
    batch again."""
    from rampnet.learning.pinn_train import build_problem, minibatches_of

    cfg = _cfg(batch_size=100)
    prob = build_problem(cfg, AF, synthetic_dataset(400, T, AF, seed=5))
    full = float(prob.loss()[0])
    batch = minibatches_of(cfg, prob).epoch()[1]
    iP, iD = batch
    assert 0 < len(iP) < prob.P[0].shape[0] and 0 < len(iD) < prob.D[0].shape[0]
    prob.select(batch)
    got, lp, ld = prob.loss()
    t, x0, u, f0 = prob.P
    rows_p = (t[iP], x0[iP], u[iP], tuple(a[iP] for a in f0))
    want_p = float(prob.physics(rows_p, None))
    want_d = float(prob.data(tuple(a[iD] for a in prob.D)))
    assert lp == pytest.approx(want_p + prob.loss_floor, rel=1e-10)
    assert ld == pytest.approx(want_d, rel=1e-10)
    assert float(got) == pytest.approx(cfg.w_physics * want_p + cfg.w_data * want_d, rel=1e-10)
    assert abs(float(got) - full) > 1e-6 * full  # another loss than the full batch's
    prob.select(None)
    assert float(prob.loss()[0]) == full
