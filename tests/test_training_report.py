"""What a training says when it ends: its validation loss, its unit, the nominal model's value
on the same validation samples, one sample count, and the overfitting hint."""
from __future__ import annotations

import logging
import re

import numpy as np
import pytest

from rampnet.integrators import rk4
from rampnet.learning.dataset import TransitionDataset, synthetic_dataset
from rampnet.quadrotor.dynamics import nominal_ode
from rampnet.quadrotor.params import hummingbird

AF = hummingbird()
T = 0.05

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _nominal_next(x, u):
    """The nominal model's step written out here: one RK4 step of Eq. (8) over T."""
    return rk4(lambda xx, uu: nominal_ode(xx, uu, AF), x, u, T, 1)


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    """A 'flight log' of 8 chained flights of 19 transitions (a plant with linear drag; fitted
    whole by default, budget auto): the block split holds out 2 flights, 38 rows, where
    round(0.2 x 152) = 30."""
    syn = synthetic_dataset(152, T, AF, seed=4)
    xs, us, xn = [], [], []
    for f in range(8):
        x = syn.x[f].copy()
        for k in range(19):
            u = syn.u[19 * f + k]
            nxt = _nominal_next(x, u)
            nxt[7:10] -= 0.01 * x[7:10]
            xs.append(x)
            us.append(u)
            xn.append(nxt)
            x = nxt
    log = TransitionDataset(np.array(xs), np.array(us), np.array(xn), T, AF, {"source": "log"})
    return log, log.save(tmp_path_factory.mktemp("report") / "log.npz")


def _number(line: str, label: str) -> float:
    return float(re.search(label + r" ([-+0-9.e]+)", line).group(1))


def _train(kind, path, tmp_path, said, **config):
    from rampnet.registry import train

    return train(kind, path, tmp_path / f"m.{kind}", preset="quick", config=config,
                 announce=said.append)


@pytest.mark.parametrize("kind", ["pinn", "knode"])
def test_the_closing_line_gives_the_nominal_models_validation_loss(kind, imported, tmp_path):
    """The nominal value beside the validation loss equals the nominal model's loss on the
    validation split computed here from scratch (its split, its weights s_j, a hand RK4),
    and the model's own loss in the same units, computed the same way, is the best val."""
    from rampnet.registry import make_model

    data, path = imported
    said = []
    small = ({"n_points": 300, "hidden": (16, 16), "max_epochs": 15} if kind == "pinn"
             else {"hidden": 8, "max_epochs": 15})
    trained = _train(kind, path, tmp_path, said, **small)
    s = trained.summary
    train_ds, val = data.split(0.2, 0)
    model = make_model({"pinn": "ramp-net", "knode": "knode-mpc"}[kind], AF, T, trained.path)
    if kind == "pinn":
        # s_j T = the std of the nominal one-step error over the training transitions
        sigma = T * model.net.out_scale.detach().numpy()
        resid = train_ds.x_next - _nominal_next(train_ds.x, train_ds.u)
        np.testing.assert_allclose(sigma, np.maximum(resid.std(0), sigma), rtol=1e-12)
    else:
        sigma = np.maximum((train_ds.x_next - train_ds.x).std(0), 1e-6)

    def loss(pred):
        return float((((pred - val.x_next) / sigma) ** 2).sum(axis=1).mean())

    nominal = loss(_nominal_next(val.x, val.u))
    assert s["val_nominal"] == pytest.approx(nominal, rel=1e-9)
    assert s["best_val"] == pytest.approx(loss(np.asarray(model.step(val.x, val.u))), rel=1e-6)
    line = trained.line
    assert _number(line, "best val") == pytest.approx(s["best_val"], rel=1e-3)
    assert _number(line, r"\(nominal") == pytest.approx(nominal, rel=1e-3)
    share = float(re.search(r"([0-9.e+-]+) % of nominal", line).group(1))
    assert share == pytest.approx(100 * s["best_val"] / nominal, rel=1e-2)
    assert f"mean over {len(val)} validation transitions of sum_j (e_j / s_j)^2" in line
    assert s["val_unit"] in line and s["n_val"] == len(val)


@pytest.mark.parametrize("kind", ["pinn", "knode", "gp"])
def test_one_sample_count_per_fit(kind, imported, tmp_path, caplog):
    """What the training says it fits before it starts, what it reports at the end and what
    it fitted are one count: the training split beside the validation split actually drawn
    (the trainers' block split), with no 'fewer than asked' warning for a whole-data fit."""
    data, path = imported
    train_ds, val = data.split(0.2, 0)
    assert len(val) != round(0.2 * len(data))  # the block split: not the rounded share
    said = []
    small = {"pinn": {"hidden": (8,), "max_epochs": 3}, "knode": {"hidden": 4, "max_epochs": 3},
             "gp": {}}[kind]
    with caplog.at_level(logging.WARNING):
        trained = _train(kind, path, tmp_path, said, **small)
    assert f"fits {len(train_ds)} of the dataset's {len(data)} transitions " \
           f"({len(val)} held out" in said[0]
    assert f" on {len(train_ds)} transitions" in trained.line
    assert trained.summary["n_data"] == len(train_ds) and trained.summary["n_val"] == len(val)
    assert not [r for r in caplog.records if "fewer than" in r.getMessage()]


def _fake_run(val, best_epoch):
    from rampnet.learning.loop import TrainingRun

    return TrainingRun(config=None, history={"val": val, "loss": [1.0] * len(val)},
                       best_epoch=best_epoch, best_val=val[best_epoch],
                       stopped_reason="early_stopping", epochs_run=len(val), wall_s=1.0,
                       n_data=10)


def test_a_validation_loss_that_rose_over_40_percent_is_said_as_overfitting(caplog):
    """The hint is judged on the last epoch against the best one: 41 % above is said (log
    and line), 39 % is not; NaNs after the best are skipped."""
    from rampnet.learning.loop import OVERFIT_RISE, overfit_note, overfit_rise, run_epochs
    from rampnet.learning.trained import Trained, said_overfit

    assert OVERFIT_RISE == 0.4
    rose = _fake_run([3.0, 1.0, 1.2, 1.41, float("nan")], 1)
    assert overfit_rise(rose) == pytest.approx(0.41)
    assert "rose 41 % after its best epoch 1" in overfit_note(rose)
    assert overfit_note(_fake_run([3.0, 1.0, 1.2, 1.39], 1)) is None
    assert overfit_rise(_fake_run([3.0, 1.0], 1)) is None  # nothing after the best
    with caplog.at_level(logging.WARNING):
        trained = said_overfit(Trained("knode", None, {}, "knode: trained"), rose)
    assert trained.line.startswith("WARNING: overfitting (validation loss 41 % above")
    assert trained.summary["overfit_rise"] == pytest.approx(0.41)
    assert any("overfits" in r.getMessage() for r in caplog.records)
    assert run_epochs  # the loop records the history the note reads (test_loop.py)


def test_a_training_forced_to_overfit_says_so():
    """KNODE with a wide network on 40 transitions with noisy next states and a long patience:
    the training loss falls, the validation loss ends > 40 % above its best, and the
    registry's line says so."""
    from rampnet.learning.knode_train import KnodeTrainConfig, train_knode
    from rampnet.learning.trained import Trained, said_overfit

    syn = synthetic_dataset(40, T, AF, seed=5)
    rng = np.random.default_rng(0)
    noisy = syn.x_next + rng.normal(0, 1, syn.x_next.shape) * (syn.x_next - syn.x).std(0)
    data = TransitionDataset(syn.x, syn.u, noisy, T, AF, {})
    r = train_knode(KnodeTrainConfig.preset("quick", hidden=64, max_epochs=150,
                                            patience=150), data)
    assert r.history["loss"][-1] < 0.5 * r.history["loss"][r.best_epoch]
    trained = said_overfit(Trained("knode", None, {}, "knode: trained"), r)
    assert trained.summary["overfit_rise"] > 0.4, r.history["val"]
    assert trained.line.startswith("WARNING: overfitting")


def test_pinn_id_prints_its_physics_with_units_and_nominal_values():
    from rampnet.quadrotor.idphysics import NOMINAL_THETA, THETA_NAMES, THETA_UNITS, PhysicsParams

    p = PhysicsParams.from_physical(mass_scale=1.1, drag_linear=(0.1, 0.2, 0.3),
                                    wind=(1.0, 0.0, 0.0))
    parts = p.table().split(", ")
    assert len(parts) == len(THETA_NAMES)
    for part, name, unit, nom, v in zip(parts, THETA_NAMES, THETA_UNITS, NOMINAL_THETA,
                                        p.vector()):
        value = f"{name}={v:.4g}"
        assert part == (f"{value} (nominal {nom:g})" if unit == "-"
                        else f"{value} {unit} (nominal {nom:g})")
    assert "k1x=0.09091 N/(m/s) (nominal 0)" in p.table()
    assert "wind_x=1 m/s (nominal 0)" in p.table()


def test_a_notebook_gets_tqdm_auto(monkeypatch):
    """In a Jupyter kernel the epochs go to tqdm.auto's bar (not lines on stderr)."""
    from tqdm.auto import tqdm as auto_tqdm

    from rampnet import progress

    monkeypatch.setattr(progress, "in_notebook", lambda: True)
    bar = progress.progress(True, 10, "PINN", "epoch")
    try:
        assert isinstance(bar, auto_tqdm)
    finally:
        bar.close()
    assert progress.progress(False, 10, "PINN", "epoch") is None
    monkeypatch.setattr(progress, "in_notebook", lambda: False)
    assert isinstance(progress.progress(True, 10, "PINN", "epoch"), progress.LineProgress)


def test_the_gp_line_gives_the_nominal_residual_rmse(imported, tmp_path):
    """The GP's nominal numbers: the RMSE of the nominal model's body-frame acceleration
    residual on the validation split, computed here with scipy's rotations."""
    from scipy.spatial.transform import Rotation

    data, path = imported
    trained = _train("gp", path, tmp_path, [])
    _, val = data.split(0.2, 0)
    a_world = (val.x_next[:, 7:10] - _nominal_next(val.x, val.u)[:, 7:10]) / T
    rot = Rotation.from_quat(val.x[:, [4, 5, 6, 3]])  # (w, x, y, z) -> scipy's (x, y, z, w)
    a_body = rot.inv().apply(a_world)
    nominal = np.sqrt((a_body ** 2).mean(axis=0))
    # scipy normalises the quaternions, the GP's rotation takes them as stored (|q| = 1 to
    # ~1e-6 after an RK4 step): equal to that
    np.testing.assert_allclose(trained.summary["nominal_val_rmse"], nominal, rtol=1e-5)
    shown = re.search(r"\(nominal ([0-9./]+),", trained.line).group(1).split("/")
    np.testing.assert_allclose([float(v) for v in shown], nominal, atol=6e-4)
    assert f"RMSE over {len(val)} validation transitions" in trained.line
