"""Issue 14, failure 2: datasets validated on content before any trainer (one validator)."""
from __future__ import annotations

import numpy as np
import pytest

from rampnet.cli import main
from rampnet.errors import ConfigError
from rampnet.learning.dataset import TransitionDataset, synthetic_dataset
from rampnet.learning.validate import DataRules, validate_dataset
from rampnet.quadrotor.params import hummingbird

AF = hummingbird()
DT = 0.05


@pytest.fixture(scope="module")
def good():
    return synthetic_dataset(400, DT, AF, seed=3)


def _with(ds, dt=None, **arrays):
    a = {"x": ds.x.copy(), "u": ds.u.copy(), "x_next": ds.x_next.copy(), **arrays}
    return TransitionDataset(a["x"], a["u"], a["x_next"], dt or ds.dt, AF)


def _bad_cases(ds):
    """(rule, dataset) pairs: each breaks exactly the named rule first."""
    x, u, xn = ds.x.copy(), ds.u.copy(), ds.x_next.copy()
    def changed(a, index, value):
        a = a.copy()
        a[index] = value
        return a

    q_scaled = changed(x, (5, slice(3, 7)), 1.1 * x[5, 3:7])
    q_zero = changed(x, (7, slice(3, 7)), 0.0)
    fast = changed(x, (9, slice(7, 10)), [1e6, 0, 0])
    spin = changed(x, (2, slice(10, 13)), [0, 0, 500.0])
    far = changed(x, (0, 0), 1e9)
    neg = changed(u, (4, 1), -10.0)
    big = changed(u, (6, 2), 100.0)
    rep = np.repeat(np.arange(4), 100)
    shuffled = xn[np.random.default_rng(0).permutation(len(xn))]
    return [
        ("min_transitions", TransitionDataset(x[:2], u[:2], xn[:2], DT, AF)),
        ("unit_quaternions", _with(ds, x=q_scaled)),
        ("unit_quaternions", _with(ds, x=q_zero)),
        ("speed", _with(ds, x=fast)),
        ("body_rates", _with(ds, x=spin)),
        ("position", _with(ds, x=far)),
        ("thrusts", _with(ds, u=neg)),
        ("thrusts", _with(ds, u=big)),
        ("duplicates", TransitionDataset(x[rep], u[rep], xn[rep], DT, AF)),
        ("time_consistency", _with(ds, x_next=shuffled)),
        ("time_consistency", _with(ds, dt=0.01)),  # recorded at 0.05 s, labelled 0.01 s
    ]


def test_good_datasets_pass(good, tmp_path):
    seen = validate_dataset(good)
    assert seen["duplicate_fraction"] == 0.0 and seen["quat_x"] < 1e-12
    # a real (short) collection from the disturbed plant passes with a wide margin
    from rampnet.collect import CollectConfig, collect

    real = collect(CollectConfig(radii=(3.0,), speeds=(1.75,), backend="casadi"))
    seen = validate_dataset(real)
    rules = DataRules()
    assert seen["residual_velocity"] < rules.max_residual_accel / 5
    assert seen["residual_body_rates"] < rules.max_residual_alpha / 5


def test_each_rule_refuses_its_bad_dataset_by_name(good):
    for rule, ds in _bad_cases(good):
        with pytest.raises(ConfigError, match=f"rule '{rule}'"):
            validate_dataset(ds)


@pytest.mark.parametrize("kind", ["pinn", "knode", "gp"])
def test_every_trainer_refuses_content_invalid_files_before_training(kind, good, tmp_path,
                                                                     capsys):
    """Checksummed (valid as files) but garbage: every trainer exits 2 naming the rule, and
    writes no model."""
    for n, (rule, ds) in enumerate(_bad_cases(good)):
        path = ds.save(tmp_path / f"bad{n}.npz")
        out = tmp_path / f"m{n}.{kind}"
        assert main(["train", kind, "--data", str(path), "--out", str(out),
                     "--preset", "quick"]) == 2, rule
        err = capsys.readouterr().err
        assert f"rule '{rule}'" in err and "Traceback" not in err
        assert not out.exists()


def test_worse_than_nominal_is_detected_and_said_loudly(good, tmp_path, capsys, monkeypatch,
                                                        caplog):
    from rampnet.learning import validate
    from rampnet.models.nominal import NominalModel

    class Offset(NominalModel):
        def step(self, x, u):
            return super().step(x, u) + 0.05

    worse = validate.versus_nominal(Offset(AF, DT), good, 0.2, 0)
    assert worse["worse_than_nominal"] and worse["val_rmse_ratio_v"] > 1
    # the plant itself (nominal + the synthetic drag and wind): better than nominal
    from rampnet.integrators import rk4
    from rampnet.quadrotor.dynamics import nominal_ode

    class Plant:
        def step(self, x, u):
            def f(xx, uu):
                d = nominal_ode(xx, uu, AF)
                d[..., 7:10] += -0.3 * xx[..., 7:10] + np.array([0.2, 0.0, 0.0])
                return d
            return rk4(f, x, u, DT, 10)

    better = validate.versus_nominal(Plant(), good, 0.2, 0)
    assert not better["worse_than_nominal"] and better["val_rmse_ratio_v"] < 1e-3
    # the nominal model itself: not worse (ratios 1); a model right on v but wrong on the
    # attitude by more than GROSS_RATIO: worse
    same = validate.versus_nominal(NominalModel(AF, DT), good, 0.2, 0)
    assert not same["worse_than_nominal"] and same["val_rmse_ratio_q"] == 1.0

    truth = {row.tobytes(): nxt for row, nxt in zip(good.x, good.x_next)}

    class ScaledError(NominalModel):  # nominal's one-step error times (1 + k), exactly
        def __init__(self, k):
            super().__init__(AF, DT)
            self.k = k

        def step(self, x, u):
            nom = super().step(x, u)
            target = np.stack([truth[row.tobytes()] for row in x])
            return nom + self.k * (nom - target)

    near = validate.versus_nominal(ScaledError(0.005), good, 0.2, 0)  # a physics-only PINN
    assert abs(near["val_rmse_ratio_v"] - 1.005) < 1e-9 and not near["worse_than_nominal"]
    assert validate.versus_nominal(ScaledError(0.02), good, 0.2, 0)["worse_than_nominal"]

    class BadAttitude(Plant):
        def step(self, x, u):
            out = super().step(x, u)
            out[:, 3:7] = x[:, 3:7]  # no rotation at all
            return out

    gross = validate.versus_nominal(BadAttitude(), good, 0.2, 0)
    assert gross["worse_than_nominal"] and gross["val_rmse_ratio_q"] > validate.GROSS_RATIO
    # rampnet train says so (and the summary row carries the flag)
    monkeypatch.setattr(validate, "versus_nominal", lambda *a: worse)
    path = good.save(tmp_path / "D.npz")
    assert main(["train", "gp", "--data", str(path), "--out", str(tmp_path / "m.gp"),
                 "--preset", "quick"]) == 0
    assert "WARNING: worse than the nominal model" in capsys.readouterr().out
    assert "WORSE than the nominal" in caplog.text


def test_the_report_lists_models_worse_than_nominal(tmp_path):
    from rampnet.experiments.report import _status_section
    from rampnet.experiments.report_kit import Ctx
    from rampnet.experiments.sweep import collect_task, train_task

    data = collect_task(seed=0, radii=(3.0,), speeds=(1.0,))
    good, bad = (train_task("pinn", data, "quick", seed=s) for s in (0, 1))
    rows = {good.key: {"key": good.key, "status": "ok", "stop_reason": "early_stopping"},
            bad.key: {"key": bad.key, "status": "ok", "stop_reason": "early_stopping",
                      "method": "pinn", "worse_than_nominal": True,
                      "train_info": {"val_rmse_ratio_v": 1.7, "val_rmse_ratio_p": 0.9}}}
    text = _status_section(Ctx({}, {"fig4": [data, good, bad]}, rows, tmp_path))
    assert "WARNING: 1 trained model(s)" in text and bad.key in text and "v x1.7" in text
    assert good.key not in text
