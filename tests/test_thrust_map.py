"""Issue 31 item 2: one thrust map per vehicle, fitted on the training flights, applied
unchanged to held-out flights (``rampnet import --holdout``, ``--thrust-map FROM``).

Two simulated flights of the Hummingbird (rampnet.collect), logged as motor commands of the
true map T = 0.9 T_max c^2: one of the vehicle as it is (training), one carrying a 20 %
payload (held out). Imported with the vehicle's airframe file (its mass without payload),
the held-out flight's own vertical motion would fit a scale of ~0.9 / 1.2 = 0.75 (thrusts
that hold up the airframe's mass), hiding the payload's 0.2 m g that a model is meant to
learn or be judged on; with the vehicle's map it keeps the true thrusts.
"""
from __future__ import annotations

import json
import logging
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from helpers import patch_everywhere
from rampnet.cli import main
from rampnet.errors import ConfigError
from rampnet.learning.dataset import TransitionDataset
from rampnet.learning.thrust_map import MAP_DEPARTURE, limits_note, load_thrust_map
from rampnet.quadrotor.params import hummingbird

AF = hummingbird()
TRUE_SCALE = 0.9
PAYLOAD = 1.2


@pytest.fixture(scope="module")
def flights():
    from rampnet.collect import CollectConfig, collect

    base = collect(CollectConfig(radii=(3.0,), speeds=(1.75,)))
    heavy = collect(CollectConfig(radii=(3.0,), speeds=(1.5,), seed=3,
                                  airframe=replace(AF, mass=AF.mass * PAYLOAD).to_dict()))
    return base, heavy


def _csv(path: Path, d: TransitionDataset, condition: str) -> Path:
    """A flight of ``d`` as a logger's CSV of motor commands c = sqrt(T / (0.9 T_max))."""
    t = d.dt * np.arange(len(d) + 1)
    x = np.vstack([d.x, d.x_next[-1:]])
    u = np.vstack([d.u, d.u[-1:]])
    c = np.sqrt(u / (TRUE_SCALE * AF.max_thrusts))
    header = "t,px,py,pz,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz,m0,m1,m2,m3"
    np.savetxt(path, np.column_stack([t, x, c]), delimiter=",", fmt="%.17g",
               header=f"# condition = {condition}\n{header}", comments="")
    return path


def test_a_held_out_flight_with_a_payload_gets_the_training_map(flights, tmp_path, capsys,
                                                                caplog):
    base, heavy = flights
    train = _csv(tmp_path / "train.csv", base, "empty")
    held = _csv(tmp_path / "payload.csv", heavy, "payload")
    out = tmp_path / "D.npz"
    with caplog.at_level(logging.WARNING):
        assert main(["import", "--csv", str(train), "--csv", str(held), "--dt", "0.05",
                     "--holdout", "condition=payload", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    d, h = TransitionDataset.load(out), TransitionDataset.load(tmp_path / "D.holdout.npz")
    vehicle = d.meta["thrust_map"]
    assert h.meta["thrust_map"] == vehicle and vehicle["fitted_on"] == ["train.csv"]
    # fitted on the training flight: the true map, within the fit's 1 % (drag, the hold)
    assert vehicle["scale"] == pytest.approx(TRUE_SCALE, rel=0.01)
    # the held-out flight gets it: its thrusts are the true ones, not 1.2 x
    np.testing.assert_allclose(h.u, heavy.u * vehicle["scale"] / TRUE_SCALE, rtol=1e-9)
    np.testing.assert_allclose(h.u, heavy.u, rtol=0.01)
    # its own scale is the diagnostic, the payload in it, and is warned of once
    (flight,) = [f for f in h.flights if f.get("condition") == "payload"]
    assert flight["thrust_scale_flight"] == pytest.approx(TRUE_SCALE / PAYLOAD, rel=0.03)
    assert flight["thrust_map"]["scale"] == vehicle["scale"]
    said = [r.getMessage() for r in caplog.records if r.getMessage().startswith("thrust map")]
    assert len(said) == 1 and "payload.csv" in said[0] and "train.csv" not in said[0]
    # the map's full command (0.9 T_max) is not the airframe file's T_max: said, both numbers
    (limits,) = [r.getMessage() for r in caplog.records
                 if r.getMessage().startswith("thrust limits")]
    assert f"{vehicle['scale'] * AF.max_thrust:.4g} N per rotor at full command" in limits
    assert f"max_thrust is {AF.max_thrust:.4g} N" in limits and "more thrust" in limits
    assert "one per vehicle, fitted on 1 training flight" in printed
    # the training flight's own scale is the map (one flight): no departure
    (own,) = [f for f in d.flights if f.get("condition") == "empty"]
    assert abs(own["thrust_scale_flight"] / vehicle["scale"] - 1) < MAP_DEPARTURE

    # the held-out log imported on its own later, with --thrust-map D.npz: the same thrusts
    alone = tmp_path / "H.npz"
    assert main(["import", "--csv", str(held), "--dt", "0.05", "--thrust-map", str(out),
                 "--out", str(alone)]) == 0
    np.testing.assert_array_equal(TransitionDataset.load(alone).u, h.u)
    # without it, the flight fits its own map and hides the payload: what the map prevents
    own_fit = tmp_path / "own.npz"
    assert main(["import", "--csv", str(held), "--dt", "0.05", "--out", str(own_fit)]) == 0
    np.testing.assert_allclose(TransitionDataset.load(own_fit).u, heavy.u / PAYLOAD, rtol=0.03)
    # a JSON map does the same
    js = tmp_path / "map.json"
    js.write_text(json.dumps({"scale": vehicle["scale"], "curve": 1.0}))
    assert main(["import", "--csv", str(held), "--dt", "0.05", "--thrust-map", str(js),
                 "--out", str(alone)]) == 0
    np.testing.assert_allclose(TransitionDataset.load(alone).u, h.u, rtol=1e-12)


def test_a_map_for_other_rotors_or_out_of_range_is_refused(tmp_path, capsys):
    js = tmp_path / "map.json"
    js.write_text(json.dumps({"scale": 0.9, "curve": 1.0, "full_command_N": [9.0] * 4}))
    with pytest.raises(ConfigError, match="T_max"):
        load_thrust_map(js, AF)
    js.write_text(json.dumps({"scale": 1.5}))
    with pytest.raises(ConfigError, match="scale"):
        load_thrust_map(js, AF)
    # a dataset without a map (thrusts in N)
    from rampnet.learning.dataset import synthetic_dataset

    path = synthetic_dataset(50, 0.05, AF).save(tmp_path / "D.npz")
    with pytest.raises(ConfigError, match="no thrust_map"):
        load_thrust_map(path, AF)
    assert main(["import", "--csv", str(tmp_path / "missing.csv"), "--dt", "0.05",
                 "--thrust-map", str(js), "--out", str(tmp_path / "o.npz")]) == 2


def test_the_limits_note_names_both_thrusts_beyond_the_fits_spread():
    tmax = AF.max_thrust
    assert limits_note(None, AF) is None
    # within MAP_DEPARTURE (the fit's own spread x 2.5): the airframe's T_max is the vehicle's
    assert limits_note({"scale": 1.0 + 0.9 * MAP_DEPARTURE}, AF) is None
    weak = limits_note({"scale": 0.8, "full_command_N": [0.8 * tmax] * 4}, AF)
    assert f"{0.8 * tmax:.4g} N per rotor" in weak and f"max_thrust is {tmax:.4g} N" in weak
    assert "25 % more thrust than the logged vehicle" in weak  # 1 / 0.8 - 1
    strong = limits_note({"scale": 1.1}, AF)
    assert "9 % less thrust" in strong and f"max_thrust = {1.1 * tmax:.4g}" in strong


def test_a_flight_of_a_model_trained_on_an_import_says_its_thrust_limits(tmp_path, caplog,
                                                                         monkeypatch):
    """The import's map goes into the model file (``training.thrust_map``) and building a
    flight of that model warns with both numbers (here before the controller is built)."""
    from rampnet.flightspec import FlightSpec, thrust_limits_note
    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.safefile import header_of

    data = synthetic_dataset(300, 0.05, AF, seed=2)
    data.meta = {**data.meta, "thrust_map": {"scale": 0.8, "curve": 1.0,
                                             "full_command_N": (0.8 * AF.max_thrusts).tolist()}}
    path = data.save(tmp_path / "D.npz")
    model = tmp_path / "m.gp"
    assert main(["train", "gp", "--data", str(path), "--out", str(model), "--preset",
                 "quick"]) == 0
    assert header_of(model)["training"]["thrust_map"]["scale"] == 0.8
    note = thrust_limits_note(model, AF)
    assert note is not None and f"{0.8 * AF.max_thrust:.4g} N per rotor" in note
    assert thrust_limits_note(tmp_path / "missing.gp", AF) is None

    class Built(Exception):
        pass

    def stop(*a, **k):
        raise Built

    import rampnet.registry as registry

    patch_everywhere(monkeypatch, registry, "make_controller", stop)  # flightspec's too
    spec = FlightSpec.for_model(model, "gp-mpc")
    with caplog.at_level(logging.WARNING), pytest.raises(Built):
        spec.build()
    assert [r for r in caplog.records if r.getMessage() == note]
    # a model of simulated data (no map): nothing said
    caplog.clear()
    plain = tmp_path / "p.gp"
    data.meta = {k: v for k, v in data.meta.items() if k != "thrust_map"}
    assert main(["train", "gp", "--data", str(data.save(tmp_path / "S.npz")), "--out",
                 str(plain), "--preset", "quick"]) == 0
    assert thrust_limits_note(plain, AF) is None
