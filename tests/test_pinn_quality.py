"""Does the trained PINN predict the disturbed plant better than the nominal model?

Fast: a small PINN (the default "nominal" ansatz, P over D's box and the flight envelope) on
the synthetic disturbed plant (drag + constant push) beats the
nominal RK4 model one step ahead; the ablation switches (physics-only, data-only, sigma = 0,
the "taylor" and old "increment" ansatzes) train and give finite models.
Slow (``-m slow``): the paper-size PINN on real disturbed flights of the ``paper`` plant
(``rampnet collect``) beats the nominal model on held-out flights, one and 20 steps open loop,
in every state group (p, q, v, w).
"""
from __future__ import annotations

import numpy as np
import pytest

from rampnet.learning import TrainConfig, synthetic_dataset, train_pinn
from rampnet.learning.evaluate import prediction_errors
from rampnet.models import NominalModel
from rampnet.models.pinn import PinnModel
from rampnet.quadrotor.params import hummingbird

T = 0.05
AF = hummingbird()


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_pinn_beats_nominal_on_synthetic_plant():
    """~10 s: 1500 transitions of the synthetic plant, 2 x 64 net, 150 L-BFGS epochs."""
    ds = synthetic_dataset(1500, T, AF, seed=1)
    test = synthetic_dataset(500, T, AF, seed=2)
    cfg = TrainConfig.preset("quick", n_points=2400, hidden=(64, 64), max_epochs=150,
                             patience=150, sigma=0.0, seed=0)
    res = train_pinn(cfg, AF, ds)
    pinn = PinnModel.from_training(res, AF)
    e_p = prediction_errors(pinn, test, 1)
    e_n = prediction_errors(NominalModel(AF, T), test, 1)
    # the synthetic disturbance acts on v (and through v on p): the PINN must learn it
    assert e_p["v"] < 0.3 * e_n["v"], (e_p, e_n)
    assert e_p["p"] < 0.5 * e_n["p"], (e_p, e_n)
    # and not lose much of what the nominal model gets right (q, w are undisturbed here):
    # within 5 % of the RMS one-step increment of the group ("nominal" ansatz: q and w errors
    # ~1e-6 absolute; "taylor": q 3 %, w 0.1 % of the increment; the old "increment" ansatz:
    # q 8 %, w 4 %)
    inc = test.x_next - test.x
    for g, sl in (("q", slice(3, 7)), ("w", slice(10, 13))):
        rms_inc = np.sqrt(np.mean(np.sum(inc[:, sl] ** 2, axis=1)))
        assert e_p[g] < 0.05 * rms_inc, (g, e_p[g], rms_inc)


@pytest.mark.parametrize("overrides", [
    dict(mode="data"), dict(mode="physics"), dict(sigma=0.0), dict(sigma=1.0),
    dict(sigma=1.0, noise_scale="raw", ansatz="increment"), dict(noise="fixed"),
    dict(ansatz="taylor", position_input=True, envelope_fraction=0.0),
])
def test_ablation_switches_train(overrides):
    ds = synthetic_dataset(200, T, AF, seed=3)
    cfg = TrainConfig.preset("quick", n_points=200, hidden=(16, 16), max_epochs=8,
                             patience=8, **overrides)
    res = train_pinn(cfg, AF, ds)
    mode = overrides.get("mode", "both")
    assert (res.n_data == 0) == (mode == "physics")
    assert (res.n_colloc == 0) == (mode == "data")
    assert res.epochs_run >= 1 and np.isfinite(res.best_val)
    model = PinnModel.from_training(res, AF)
    assert model.net.ansatz == overrides.get("ansatz", "nominal")
    assert model.net.position_input == overrides.get("position_input", False)
    assert np.isfinite(model.step(ds.x[:5], ds.u[:5])).all()
    assert model.linearize(ds.x[:5], ds.u[:5]).is_finite()


@pytest.mark.slow
def test_pinn_beats_nominal_on_held_out_flights(tmp_path):
    """Real data: D from the training circles, a held-out circle (r = 3 m at 1.25 m/s,
    another seed). Paper-size net and point counts; 300 epochs (~1 min on one core) are
    enough: the validation loss bottoms out at ~150-300 epochs (docs/pinn.md)."""
    from rampnet.collect import CollectConfig, collect

    D = collect(CollectConfig(), progress=False)
    test = collect(CollectConfig(radii=(3.0,), speeds=(1.25,), seed=7), progress=False)
    cfg = TrainConfig.preset("paper", max_epochs=300, patience=300, progress=False,
                             threads=1)
    res = train_pinn(cfg, AF, D)
    pinn = PinnModel.from_training(res, AF)
    path = pinn.save(tmp_path / "pinn.safetensors")
    pinn = PinnModel.load(path, AF, T)
    nominal = NominalModel(AF, T)
    for H in (1, 20):
        e_p, e_n = prediction_errors(pinn, test, H), prediction_errors(nominal, test, H)
        for g in ("p", "q", "v"):
            assert e_p[g] < e_n[g], (H, g, e_p, e_n)
        # body rates: in the `paper` plant their error is the random walk the 1 N thrust
        # noise drives (no model can predict it; ~4.4 rad/s over 20 steps for both), so the
        # PINN must match nominal there, not beat it: within 5 % at 20 steps (measured 1.2 %
        # above in one run after a float32 reordering of the trainer, below before)
        assert e_p["w"] < (1.0 if H == 1 else 1.05) * e_n["w"], (H, "w", e_p, e_n)


def test_pinn_trained_in_a_small_box_does_not_lose_to_nominal_outside_it():
    """~7 s: trained on slow, level states (|v| <= 1.5 m/s, tilt <= 0.2 rad, |w| <= 0.5 rad/s),
    tested one step ahead on states far outside that box (some |v| > 3 m/s, tilts to 0.9 rad,
    rates to 3 rad/s, thrusts 0.2-1.8 x hover). Measured: p 0.56, v 0.59 of nominal's error;
    q, w ~1e-5 absolute. The previous default (taylor ansatz, position input, P = D's box,
    w_physics 1) lost here: p 1.8x nominal, q and w errors ~1e-2."""
    from rampnet.learning import TransitionDataset

    ds = synthetic_dataset(1000, T, AF, seed=1, speed=1.5, tilt=0.2, rate=0.5)
    far = synthetic_dataset(2000, T, AF, seed=2, speed=8.0, tilt=0.9, rate=3.0,
                            thrust_spread=0.8)
    keep = np.abs(far.x[:, 7:10]).max(axis=1) > 3.0
    far = TransitionDataset(far.x[keep], far.u[keep], far.x_next[keep], T, AF)
    cfg = TrainConfig.preset("quick", n_points=1600, hidden=(32, 32), max_epochs=100,
                             patience=100, sigma=0.0, seed=0)
    pinn = PinnModel.from_training(train_pinn(cfg, AF, ds), AF)
    e_p = prediction_errors(pinn, far, 1)
    e_n = prediction_errors(NominalModel(AF, T), far, 1)
    assert e_p["p"] <= e_n["p"] and e_p["v"] <= e_n["v"], (e_p, e_n)
    inc = far.x_next - far.x
    for g, sl in (("q", slice(3, 7)), ("w", slice(10, 13))):
        rms_inc = np.sqrt(np.mean(np.sum(inc[:, sl] ** 2, axis=1)))
        assert e_p[g] < 0.01 * rms_inc, (g, e_p[g], rms_inc)
