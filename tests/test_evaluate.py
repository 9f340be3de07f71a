"""rampnet.learning.evaluate.evaluate_models: open-loop errors at every horizon step, per group,
per flight and per condition, against independent computations; and ``rampnet evaluate``."""
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rampnet.cli import main
from rampnet.errors import ConfigError
from rampnet.learning.dataset import TransitionDataset
from rampnet.learning.evaluate import (NOMINAL, STATE_GROUPS, evaluate_models,
                                       format_evaluation, geodesic_angle, window_starts)
from rampnet.models.knode import KnodeModel, zero_weights
from rampnet.models.nominal import NominalModel
from rampnet.quadrotor.params import hummingbird
from rampnet.quadrotor.quaternion import rotvec_to_quat
from recorded import assert_matches_recorded

DT = 0.05


def flights_of(plant, lengths, seed=0, conditions=None) -> TransitionDataset:
    """Chained flights of ``plant.step`` (one row at a time): x_next[i] == x[i + 1] within a
    flight, random thrusts around hover."""
    af = plant.airframe
    rng = np.random.default_rng(seed)
    xs, us, xn, fl = [], [], [], []
    for i, n in enumerate(lengths):
        x = np.zeros(13)
        x[:3] = rng.uniform(-1, 1, 3) + [0, 0, 1]
        x[3:7] = rotvec_to_quat(rng.uniform(-0.2, 0.2, (1, 3)))[0]
        x[7:10] = rng.uniform(-1, 1, 3)
        x[10:13] = rng.uniform(-0.5, 0.5, 3)
        for _ in range(n):
            u = af.hover_thrusts * rng.uniform(0.9, 1.1, 4)
            x1 = np.asarray(plant.step(x[None], u[None]))[0]
            xs.append(x), us.append(u), xn.append(x1), fl.append(i)
            x = x1
    flights = [{"name": f"f{i}", **({"condition": conditions[i]} if conditions else {})}
               for i in range(len(lengths))]
    return TransitionDataset(np.array(xs), np.array(us), np.array(xn), DT, af, {},
                             np.array(fl), flights)


def wrong_knode(af, scale=0.5):
    """A KNODE whose residual is not zero (a 'learned' model that is not nominal)."""
    w = zero_weights(8, seed=1)
    w["W2"] = np.random.default_rng(2).normal(0, scale, w["W2"].shape)
    return KnodeModel(af, DT, w)


def test_geodesic_angle_matches_scipy():
    rng = np.random.default_rng(0)
    a = Rotation.random(200, random_state=1)
    b = Rotation.random(200, random_state=2)
    small = a * Rotation.from_rotvec(rng.normal(0, 1e-7, (50, 3)).repeat(4, axis=0))
    for p, t in ((b, a), (small, a)):
        qp = np.roll(p.as_quat(), 1, axis=1)  # scipy x,y,z,w -> w,x,y,z
        qt = np.roll(t.as_quat(), 1, axis=1)
        qp[::3] *= -1.0  # q and -q are one attitude
        want = (t.inv() * p).magnitude()
        assert np.allclose(geodesic_angle(qp, qt), want, rtol=1e-9, atol=1e-13)
        # unnormalised predictions are normalised first
        assert np.allclose(geodesic_angle(3.0 * qp, qt), want, rtol=1e-9, atol=1e-13)


def test_nominal_errors_equal_a_hand_rollout():
    af = hummingbird()
    plant = wrong_knode(af)
    data = flights_of(plant, [12, 9], seed=3)
    H = 4
    ev = evaluate_models(data, {}, horizon_s=H * DT)
    assert ev.models == [NOMINAL] and ev.horizon_steps == H
    nominal = NominalModel(af, DT)
    # windows by hand: starts whose H rows lie in one flight
    starts = [k for k in range(len(data)) if k + H <= len(data)
              and len(set(data.flight[k:k + H])) == 1]
    assert list(window_starts(data, H)) == starts and ev.n_windows == len(starts)
    norms = np.zeros((len(starts), H, 4))
    for i, k in enumerate(starts):
        x = data.x[k].copy()
        for j in range(H):
            x = nominal.step(x[None], data.u[k + j][None])[0]
            t = data.x_next[k + j]
            angle = (Rotation.from_quat(np.roll(t[3:7], -1)).inv()
                     * Rotation.from_quat(np.roll(x[3:7], -1))).magnitude()
            norms[i, j] = [np.linalg.norm(x[:3] - t[:3]), np.linalg.norm(x[7:10] - t[7:10]),
                           angle, np.linalg.norm(x[10:13] - t[10:13])]
    for g, name in enumerate(STATE_GROUPS):
        got = ev.overall[NOMINAL]
        assert np.allclose(got.rmse[name], np.sqrt(np.mean(norms[:, :, g] ** 2, axis=0)),
                           rtol=1e-8, atol=1e-15)
        assert np.allclose(got.mean[name], norms[:, :, g].mean(axis=0), rtol=1e-8, atol=1e-15)
        # per flight: the same norms over that flight's windows
        for f in ev.flights:
            mine = np.array([data.flight[k] == f["flight"] for k in starts])
            assert f["n_windows"] == mine.sum()
            assert np.allclose(f["errors"][NOMINAL].mean[name], norms[mine, :, g].mean(axis=0),
                               rtol=1e-8, atol=1e-15)
    # an open-loop drift grows with the horizon
    assert ev.overall[NOMINAL].rmse["position"][-1] > ev.overall[NOMINAL].rmse["position"][0]


def test_the_plant_itself_has_zero_error_and_nominal_does_not():
    af = hummingbird()
    plant = wrong_knode(af)
    data = flights_of(plant, [15, 15, 10], seed=4, conditions=["calm", "wind", "calm"])
    ev = evaluate_models(data, {"plant": plant, "nominal-copy": NominalModel(af, DT)},
                         horizon_s=0.25, by="condition")
    assert ev.models == [NOMINAL, "plant", "nominal-copy"] and ev.horizon_steps == 5
    for g in STATE_GROUPS:
        assert np.max(ev.overall["plant"].rmse[g]) < 1e-12
        assert np.max(ev.overall[NOMINAL].rmse[g]) > 1e-6
        # a second nominal model gives nominal's numbers
        assert np.allclose(ev.overall["nominal-copy"].rmse[g], ev.overall[NOMINAL].rmse[g],
                           rtol=1e-12, atol=0)
    assert set(ev.conditions) == {"calm", "wind"}
    assert ev.conditions["calm"]["flights"] == [0, 2]
    assert sum(c["n_windows"] for c in ev.conditions.values()) == ev.n_windows
    # a condition's mean is its flights' means weighted by their windows
    calm = [f for f in ev.flights if f["flight"] in (0, 2)]
    weighted = sum(f["n_windows"] * f["errors"][NOMINAL].mean["velocity"] for f in calm) / \
        sum(f["n_windows"] for f in calm)
    assert np.allclose(ev.conditions["calm"]["errors"][NOMINAL].mean["velocity"], weighted)
    # strict JSON, the same numbers
    doc = json.loads(json.dumps(ev.to_dict(), allow_nan=False))
    assert doc["overall"]["nominal"]["rmse"]["position"] == \
        pytest.approx(list(ev.overall[NOMINAL].rmse["position"]))
    assert len(doc["horizons_s"]) == 5 and doc["horizons_s"][-1] == pytest.approx(0.25)
    table = format_evaluation(ev)
    assert "| plant | 5 (0.25 s) |" in table and "(0 %)" in table and "(100 %)" in table


def test_a_lagged_model_gets_the_lagged_inputs():
    from rampnet.learning.actuator_data import lagged_transitions

    af = hummingbird()
    plant = wrong_knode(af)
    raw = flights_of(plant, [20], seed=5)
    tau = 0.03
    lagged = lagged_transitions(raw, tau)
    assert not np.allclose(lagged.u, raw.u)
    # the recorded states answer the lagged thrusts (the plant flew behind the lag), chained
    x = raw.x[0].copy()
    xs, xn = [], []
    for k in range(len(raw)):
        x1 = plant.step(x[None], lagged.u[k][None])[0]
        xs.append(x), xn.append(x1)
        x = x1
    data = TransitionDataset(np.array(xs), raw.u, np.array(xn), DT, af, {}, raw.flight,
                             raw.flights)
    ev = evaluate_models(data, {"lagged": plant, "unlagged": plant}, horizon_s=0.2,
                         lags={"lagged": tau})
    assert ev.models == [NOMINAL, "nominal (lag 30 ms)", "lagged", "unlagged"]
    assert np.max(ev.overall["lagged"].rmse["rates"]) < 1e-12
    assert np.max(ev.overall["unlagged"].rmse["rates"]) > 1e-6
    assert ev.lags == {"nominal (lag 30 ms)": tau, "lagged": tau}
    assert "30 ms rotor lag" in format_evaluation(ev)


@pytest.mark.parametrize("kwargs, words", [
    ({"horizon_s": 0.01}, "at least the dataset's step"),
    ({"horizon_s": -1.0}, "a finite time > 0 s"),
    ({"horizon_s": 5.0}, "consecutive transitions"),
    ({"by": "nope"}, "present: ['condition', 'name']"),
    ({"lags": {"ghost": 0.03}}, "a name of the models"),
])
def test_bad_requests_are_refused_by_name(kwargs, words):
    af = hummingbird()
    data = flights_of(NominalModel(af, DT), [10], conditions=["a"])
    with pytest.raises(ConfigError) as exc:
        evaluate_models(data, {"m": NominalModel(af, DT)}, **kwargs)
    assert words in str(exc.value)


def test_a_model_of_another_step_is_refused():
    af = hummingbird()
    data = flights_of(NominalModel(af, DT), [10])
    with pytest.raises(ConfigError, match="dataset's dt"):
        evaluate_models(data, {"m": NominalModel(af, 0.1)})


def test_evaluate_command_table_json_plot_and_refusals(tmp_path, capsys):
    """``rampnet evaluate``: model files of every kind against nominal, a model trained behind
    a rotor lag given the lagged inputs, strict JSON equal to the library's numbers; a model
    of another step or airframe exits 2 naming it."""
    from dataclasses import replace
    from pathlib import Path

    from rampnet.quadrotor.params import hummingbird

    fixtures = Path(__file__).parent / "fixtures"
    af = hummingbird()
    plant = wrong_knode(af)
    data = flights_of(plant, [14, 12], seed=7, conditions=["calm", "wind"])
    data.save(tmp_path / "held.npz")
    plant.save(tmp_path / "plant.safetensors")
    lagged = KnodeModel(af, DT, plant.weights,
                        header={"training": {"actuator": {"motor_time_constant": 0.03}}})
    lagged.save(tmp_path / "lagged.safetensors")
    models = [tmp_path / "plant.safetensors", tmp_path / "lagged.safetensors",
              *(fixtures / f"{k}.safetensors" for k in ("pinn", "knode", "gp"))]
    out = tmp_path / "ev"
    argv = ["evaluate", "--data", str(tmp_path / "held.npz"), "--horizon", "0.3",
            "--by", "condition", "--out", str(out)]
    assert main(argv + [a for m in models for a in ("--model", str(m))]) == 0  # recorded-exact: an exit code
    text = capsys.readouterr().out
    assert "| plant | 6 (0.3 s) |" in text and "| nominal | 1 (0.05 s) |" in text
    assert "lagged: evaluated on the dataset taken through its 30 ms rotor lag" in text
    doc = json.loads((out / "evaluate.json").read_text(),
                     parse_constant=lambda c: pytest.fail(f"non-strict JSON: {c}"))
    assert doc["kinds"] == {"plant": "knode", "lagged": "knode", "pinn": "pinn",
                            "knode": "knode", "gp": "gp"}
    assert doc["lags_s"] == {"nominal (lag 30 ms)": 0.03, "lagged": 0.03}
    assert set(doc["conditions"]) == {"calm", "wind"} and len(doc["flights"]) == 2
    assert max(doc["overall"]["plant"]["rmse"]["position"]) < 1e-12
    want = evaluate_models(data, {"plant": plant}, 0.3).overall
    # this run's library numbers, written and parsed back (repr round-trips float64)
    assert_matches_recorded(doc["overall"]["nominal"]["mean_norm"]["attitude"],
                            list(want["nominal"].mean["attitude"]), ulps=0,
                            why="no arithmetic: this run's numbers, JSON round trip")
    assert (out / "evaluate.png").stat().st_size > 10_000

    # refusals: exit 2, one line naming the value, no traceback
    KnodeModel(af, 0.1, plant.weights).save(tmp_path / "slow.safetensors")
    KnodeModel(replace(af, mass=2 * af.mass), DT, plant.weights).save(tmp_path / "heavy.safetensors")
    cases = {"slow.safetensors": "T = 0.1 s", "heavy.safetensors": "mass",
             "held.npz": "not a rampnet model file"}
    for name, words in cases.items():
        assert main(argv + ["--model", str(tmp_path / name)]) == 2
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err, err
    assert main(argv[:-4] + ["--by", "nokey", "--model", str(models[0])]) == 2  # recorded-exact: an exit code
    assert "present:" in capsys.readouterr().err
