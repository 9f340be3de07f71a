"""Issue 34 item 8: the recorded u must explain x (input_consistency) and rows equal within a
tolerance count once (min_distinct).

Probes: a ``u`` column shuffled against ``x`` trained and flew 33 % worse than nominal with
status ok; 1000 copies of one transition with 1e-6 to 1e-4 jitter passed (GP's validation
residual 0.000). Real-like data must still pass: collected D (``rampnet.collect`` on the paper
plant), the same with a 0.03 s rotor lag, the stored fixture, the synthetic dataset.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rampnet.collect import CollectConfig, collect
from rampnet.learning.check_profiles import rules_for
from rampnet.learning.dataset import TransitionDataset, synthetic_dataset
from rampnet.learning.validate import (INPUT_COLUMNS, DataCheckError, effective_distinct,
                                       input_consistency, validate_dataset)
from rampnet.models.nominal import NominalModel
from rampnet.quadrotor.params import hummingbird

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "dataset.npz"


@pytest.fixture(scope="module")
def collected():
    return collect(CollectConfig(radii=(3.0,), speeds=(1.0, 1.5)))


@pytest.fixture(scope="module")
def lagged():
    af = hummingbird().to_dict()
    af["motor_time_constant"] = 0.03
    return collect(CollectConfig(radii=(3.0,), speeds=(1.0, 1.5), airframe=af))


def _with_u(d, u):
    return TransitionDataset(d.x, u, d.x_next, d.dt, d.airframe, flight=d.flight,
                             flights=d.flights)


def _shifted(d, k):
    """u rolled k rows within each flight (u[i] := u[i - k])."""
    u, fid = d.u.copy(), np.asarray(d.flight)
    for f in np.unique(fid):
        r = np.flatnonzero(fid == f)
        u[r] = np.roll(d.u[r], k, axis=0)
    return _with_u(d, u)


def _rules(d):
    """The rules that refuse ``d`` with foreign inputs refused (the strict profile's setting;
    the default only warns: see test_foreign_inputs_are_a_warning_by_default)."""
    with pytest.raises(DataCheckError) as err:
        validate_dataset(d, rules=rules_for("default", {"refuse_foreign_inputs": "1"}))
    return {f.rule for f in err.value.failures}, str(err.value)


def _datasets(collected, lagged):
    return {"collected": collected, "lagged": lagged,
            "fixture": TransitionDataset.load(FIXTURE),
            "synthetic": synthetic_dataset(600, 0.05, hummingbird(), seed=5)}


def test_real_like_data_passes_both_rules(collected, lagged):
    rules = rules_for("default")
    for name, d in _datasets(collected, lagged).items():
        seen = validate_dataset(d)
        cons = seen["input_consistency"]
        assert cons["measurable"], name
        assert cons["ratio_permuted"] <= rules.max_input_ratio, (name, cons)
        assert cons["ratio_shifted"] <= rules.max_shift_ratio, (name, cons)
        assert seen["distinct_fraction"] == 1.0, name
    # the lag mixes the previous command into a step: u one row back nearly as good
    lag = validate_dataset(lagged)["input_consistency"]
    assert lag["best_shift"] == "back" and 0.8 < lag["ratio_shifted"] < 1.0


@pytest.mark.parametrize("which", ["collected", "lagged", "fixture", "synthetic"])
def test_u_shuffled_against_x_is_refused(collected, lagged, which):
    d = _datasets(collected, lagged)[which]
    perm = np.random.default_rng(1).permutation(len(d))
    rules, msg = _rules(_with_u(d, d.u[perm]))
    assert "input_consistency" in rules
    assert "inputs do not match the states" in msg


def test_foreign_inputs_are_a_warning_by_default(collected, caplog):
    """The default profile says it once, with the ratios, and keeps the data (a real
    near-vertical flight whose thrusts barely vary, PX4's SITL log, measures as a shuffle)."""
    d = _with_u(collected, collected.u[np.random.default_rng(1).permutation(len(collected))])
    with caplog.at_level("WARNING"):
        seen = validate_dataset(d)
    said = [r.getMessage() for r in caplog.records if "explains the body rates" in r.getMessage()]
    assert len(said) == 1 and "--checks strict" in said[0]
    assert seen["input_consistency"]["ratio_permuted"] > rules_for("default").max_input_ratio


@pytest.mark.parametrize("k", [1, -1])
def test_u_one_row_off_within_each_flight_is_refused(collected, k):
    rules, msg = _rules(_shifted(collected, k))
    assert rules == {"input_consistency"}
    assert "inputs do not match the states" in msg


def test_the_ratios_agree_with_a_direct_computation(collected):
    """The measure against a second implementation: the errors of the recorded and the
    one-row-back u computed row by row over one flight's interior rows, after a per-column
    straight-line fit of the predicted steps to the recorded ones (numpy's polyfit)."""
    d = collected
    first = np.flatnonzero(np.asarray(d.flight) == 0)
    sub = d.take(first, "one flight")
    cons = input_consistency(sub.x, sub.u, sub.x_next, NominalModel(sub.airframe, sub.dt),
                             np.zeros(len(sub), int), np.ones(len(sub), bool))
    model = NominalModel(sub.airframe, sub.dt)
    c = INPUT_COLUMNS
    p_rec, p_prev, steps = [], [], []
    for i in range(1, len(sub) - 1):
        xi = sub.x[i:i + 1]
        p_rec.append(model.step(xi, sub.u[i:i + 1])[0, c] - sub.x[i, c])
        p_prev.append(model.step(xi, sub.u[i - 1:i])[0, c] - sub.x[i, c])
        steps.append(sub.x_next[i, c] - sub.x[i, c])
    steps = np.asarray(steps)
    scale = np.sqrt(np.mean(np.square(steps), axis=0))

    def fitted_rms(pred):
        pred = np.asarray(pred) / scale
        y = steps / scale
        res = [y[:, j] - np.polyval(np.polyfit(pred[:, j], y[:, j], 1), pred[:, j])
               for j in range(len(c))]
        return np.sqrt(np.mean(np.square(res)))

    assert cons["rows"] == len(sub) - 2
    assert cons["error"] == pytest.approx(fitted_rms(p_rec), rel=1e-6)
    assert cons["previous"] == pytest.approx(fitted_rms(p_prev), rel=1e-6)


@pytest.mark.parametrize("jitter", [1e-6, 1e-5, 1e-4])
@pytest.mark.parametrize("relative", [False, True])
def test_copies_of_one_transition_with_jitter_are_refused(collected, jitter, relative):
    rng = np.random.default_rng(0)
    i = len(collected) // 2  # a moving row: no column at zero
    x, u, xn = (a[i:i + 1] for a in (collected.x, collected.u, collected.x_next))

    def jit(a):
        noise = jitter * rng.normal(size=(1000, a.shape[1]))
        return a + (noise * np.abs(a) if relative else noise)

    rules, msg = _rules(TransitionDataset(jit(x), jit(u), jit(xn), collected.dt,
                                          collected.airframe))
    assert "min_distinct" in rules and "copies" in msg


def test_the_distinct_count_is_a_grid_count():
    """effective_distinct against a hand count: three clusters of rows, jitter below the
    grid; -0.0 and 0.0 are one value."""
    x = np.zeros((6, 13))
    u = np.zeros((6, 4))
    x[:, 0] = [0.0, -1e-9, 1.0, 1.0 + 1e-5, 2.0, 2.0 - 1e-5]
    assert effective_distinct(x, u, 1e-3, 1e-3) == 3
    assert effective_distinct(x, u, 1e-9, 1e-9) == 6


def test_the_limits_are_settable(collected):
    """An override loosens a rule: the one-row-off u passes with max_input_ratio=1.5,
    max_shift_ratio=3; the copies pass with min_distinct_fraction=0."""
    loose = rules_for("default", {"max_input_ratio": "1.5", "max_shift_ratio": "3",
                                  "refuse_foreign_inputs": "1"})
    validate_dataset(_shifted(collected, 1), rules=loose)
    rng = np.random.default_rng(0)
    i = len(collected) // 2
    copies = TransitionDataset(*(a[i:i + 1] + 1e-5 * rng.normal(size=(1000, a.shape[1]))
                                 for a in (collected.x, collected.u, collected.x_next)),
                               collected.dt, collected.airframe)
    validate_dataset(copies, rules=rules_for("default", {"min_distinct_fraction": 0}))


def test_the_degraded_real_like_flight_passes_and_its_shuffle_is_refused(tmp_path):
    """The degraded log of test_data_checks (noise, held samples, resets, PWM spikes, an 8 %
    velocity scale) imports and passes; the same dataset with u shuffled is refused."""
    from test_data_checks import _degrade, _import, _write, _yawed
    from test_log_import import _log_rows

    t, x, u = _log_rows(duration=12.0)
    xd, pwm, _ = _degrade(t, _yawed(x), u)
    out = tmp_path / "D.npz"
    assert _import(_write(tmp_path, "deg.csv", t, xd, pwm), out) == 0
    d = TransitionDataset.load(out)
    seen = validate_dataset(d)
    rules = rules_for("default")
    cons = seen["input_consistency"]
    assert cons["measurable"] and seen["distinct_fraction"] == 1.0
    assert cons["ratio_permuted"] <= rules.max_input_ratio
    assert cons["ratio_shifted"] <= rules.max_shift_ratio
    perm = np.random.default_rng(1).permutation(len(d))
    assert "input_consistency" in _rules(_with_u(d, d.u[perm]))[0]
