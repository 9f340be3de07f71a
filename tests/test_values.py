"""Runs carry values, resolved once at the edge (issue 19, item 3).

A flight spec, a collect task and a training task hold the airframe, the plant's
disturbances, the MPC settings and the training config as values; their keys hash those
values, so editing a preset re-runs exactly the tasks whose values it changes.
"""
import json

import pytest

import rampnet.learning.pinn_train as pinn_train
import rampnet.sim.disturbances as disturbances_mod
from rampnet.errors import ConfigError
from rampnet.experiments.paper import build_plan, make_config, plan_tasks
from rampnet.flightspec import FlightSpec
from rampnet.quadrotor import Airframe, hummingbird, layout_positions
from rampnet.sim import Disturbances

X_FRAME = Airframe(name="x-frame", mass=2.5, inertia=(0.03, 0.032, 0.055),
                   rotor_positions=layout_positions("x", 0.17), rotor_spin=(-1, 1, -1, 1),
                   k_drag=0.016, rotor_max_thrust=(15.0,) * 4)


def _keys(mode="quick"):
    tasks = plan_tasks(build_plan(make_config(mode)))
    return {t.key: t for t in tasks}


def test_flight_spec_holds_values_and_round_trips_through_json():
    spec = FlightSpec(disturbances="paper")
    assert spec.plant == Disturbances.preset("paper").to_dict()
    assert spec.airframe == hummingbird().to_dict()
    assert spec.mpc["N"] == 20 and len(spec.mpc["Q"]) == 13
    again = FlightSpec(**json.loads(json.dumps(spec.to_dict())))
    assert again == spec and again.key() == spec.key()
    # a plant that is no preset travels as its value, labelled
    windy = Disturbances(wind_mean=(2.0, 0.0, 0.0))
    custom = FlightSpec(disturbances="windy", plant=windy.to_dict())
    assert custom.disturbance_value == windy and custom.key() != spec.key()
    assert FlightSpec(airframe=X_FRAME.to_dict()).airframe_value == X_FRAME


def test_flight_spec_refuses_contradicting_and_unknown_values():
    with pytest.raises(ConfigError, match="mpc.N"):
        FlightSpec(N=20, mpc={"N": 10})
    with pytest.raises(ConfigError, match="mpc.Qq"):
        FlightSpec(mpc={"Qq": [1.0] * 13})
    with pytest.raises(ConfigError, match="disturbances"):
        FlightSpec(disturbances="no-such-preset")
    with pytest.raises(ConfigError, match="Disturbances.wind"):
        FlightSpec(disturbances="mine", plant={"wind": [1, 0, 0]})
    with pytest.raises(ConfigError, match="Airframe.k_drag"):
        FlightSpec(airframe={**hummingbird().to_dict(), "k_drag": 0.0})


def test_editing_a_plant_preset_reruns_exactly_the_tasks_it_changes(monkeypatch):
    before = _keys()
    presets = dict(disturbances_mod._PRESETS)
    presets["calibrated"] = {**presets["calibrated"], "wind_mean": (1.0, 0.0, 0.0)}
    monkeypatch.setattr(disturbances_mod, "_PRESETS", presets)
    after = _keys()
    # what depends on the calibrated plant's values: its datasets (and those of the plants the
    # robustness and adaptation experiments derive from it, labelled "calibrated: ..." and
    # "calibrated+change"), the trainings that
    # read them (not the physics-only one, keyed without data), the flights on it or of those
    # models
    def on_it(label):  # "calibrated", "calibrated: mass x1.3", "calibrated+payload"
        return label.split(":")[0].split("+")[0] == "calibrated"

    data = {k for k, t in before.items() if t.kind == "collect"
            and on_it(t.params["config"]["disturbances"])}
    trains = {k for k, t in before.items() if t.kind == "train" and t.params["data"] in data}
    flights = {k for k, t in before.items() if t.kind == "fly" and (
        on_it(t.params["spec"]["disturbances"]) or t.params["model"] in trains)}
    assert data and trains and flights
    assert set(before) - set(after) == data | trains | flights
    assert len(set(after) - set(before)) == len(data | trains | flights)


def test_editing_a_training_preset_reruns_exactly_the_trainings_and_their_flights(monkeypatch):
    before = _keys()
    presets = {k: dict(v) for k, v in pinn_train.PRESETS.items()}
    presets["quick"]["patience"] = presets["quick"].get("patience", 100) + 7
    # in place: the table is TrainConfig's own (learning.train_configs), re-exported here
    monkeypatch.setitem(pinn_train.PRESETS, "quick", presets["quick"])
    after = _keys()
    gone, new = set(before) - set(after), set(after) - set(before)
    pinn_trains = {k for k, t in before.items() if t.kind == "train"
                   and t.params["model"] == "pinn"}
    flights_of = {k for k, t in before.items() if t.kind == "fly"
                  and t.params["model"] in pinn_trains}
    assert pinn_trains and flights_of
    assert gone == pinn_trains | flights_of  # exactly these, nothing else
    assert len(new) == len(gone)
    assert all(after[k].params["config"]["patience"] == presets["quick"]["patience"]
               for k in new if after[k].kind == "train")


def test_names_stay_labels_of_the_rows():
    tasks = plan_tasks(build_plan(make_config("quick", only="fig5")))
    train = next(t for t in tasks if t.kind == "train")
    assert train.labels["preset"] == "quick" and "seed" in train.labels["opts"]
    assert "preset" not in train.params  # the key hashes the config, not its name


def test_reproduce_airframe_override_reaches_every_dataset_and_flight():
    cfg = make_config("quick", only="fig5", overrides={"airframe": X_FRAME.to_dict()})
    tasks = plan_tasks(build_plan(cfg))
    assert tasks
    for t in tasks:
        if t.kind == "fly":
            assert t.params["spec"]["airframe"] == X_FRAME.to_dict()
        if t.kind == "collect":
            assert t.params["config"]["airframe"] == X_FRAME.to_dict()


def test_a_training_states_and_records_how_much_data_it_fits(tmp_path):
    """An imported dataset (a flight log) is fitted whole by default; --budget paper caps it at
    the preset's |D|; the line is told before training and the model file records it."""
    import numpy as np

    from rampnet.learning.dataset import TransitionDataset, synthetic_dataset
    from rampnet.registry import train
    from rampnet.safefile import header_of

    syn = synthetic_dataset(1500, 0.05, hummingbird(), seed=3)
    t = 0.05 * np.arange(len(syn) + 1)  # one chained "log" through the synthetic states
    x = np.vstack([syn.x, syn.x_next[-1:]])
    log = TransitionDataset(syn.x, syn.u, syn.x_next, 0.05, syn.airframe,
                            {"source": "log", "log_rows": len(t)})
    path = log.save(tmp_path / "log.npz")
    assert x.shape[0] == t.shape[0]
    said = []
    quick = {"max_epochs": 2, "patience": 5}
    whole = train("pinn", path, tmp_path / "a.pinn", preset="quick", config=quick,
                  announce=said.append)
    val = int(round(0.2 * len(log)))
    assert whole.summary["data_use"] == {"rows": 1500, "validation": val,
                                         "used": 1500 - val, "cap": whole.summary["data_use"]["cap"]}
    assert whole.summary["data_use"]["cap"] >= 1500 - val
    assert said and "fits 1200 of the dataset's 1500" in said[0]
    assert header_of(tmp_path / "a.pinn")["training"]["data_use"]["used"] == 1500 - val
    capped = train("pinn", path, tmp_path / "b.pinn", preset="quick", config=quick,
                   budget="paper", announce=said.append)
    assert capped.summary["data_use"]["used"] == 500  # quick: n_points 1000, |D|/|P| = 1
    assert "capped at n_data = 500" in said[-1] and "--budget all" in said[-1]


def test_a_concatenation_of_imported_logsis_imported():
    from rampnet.learning.dataset import TransitionDataset, synthetic_dataset
    from rampnet.learning.trained import is_imported

    syn = synthetic_dataset(40, 0.05, hummingbird(), seed=1)
    logs = [TransitionDataset(syn.x, syn.u, syn.x_next, 0.05, syn.airframe, {"source": "log"})
            for _ in range(2)]
    assert is_imported(TransitionDataset.concatenate(logs))
    assert not is_imported(syn)
    assert not is_imported(TransitionDataset.concatenate([logs[0], syn]))
