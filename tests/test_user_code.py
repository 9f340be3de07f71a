"""The user's own code is reported as the user's; fly --plant and collect --height exist
(issue 22, class 7)."""
import json
import textwrap

import numpy as np

from rampnet.cli import main

MODULE = textwrap.dedent('''
    from rampnet.quadrotor import hummingbird
    from rampnet.sim import Disturbances, Plant
    from rampnet.trajectories import Circle

    def broken_plant(seed):
        raise RuntimeError("boom in my plant")

    def broken_trajectory(speed=1.0, height=1.0, radius=3.0, duration=None):
        raise KeyError("no such lap")

    class WindyPlant(Plant):
        def __init__(self, seed):
            wind = Disturbances(wind_mean=(1.5, 0.0, 0.0), drag_linear=(0.3, 0.3, 0.1))
            super().__init__(hummingbird(), wind, seed=seed)

    def make_windy(seed):
        return WindyPlant(seed)
''')


def _module(tmp_path, monkeypatch, name):
    (tmp_path / f"{name}.py").write_text(MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))


def test_a_users_plant_factory_error_is_theirs(tmp_path, monkeypatch, capsys):
    _module(tmp_path, monkeypatch, "userplants_a")
    code = main(["collect", "--plant", "userplants_a:broken_plant", "--radii", "3",
                 "--speeds", "1", "--out", str(tmp_path / "D.npz")])
    err = capsys.readouterr().err
    assert code == 2
    assert "your plant factory userplants_a:broken_plant raised RuntimeError: boom in my plant" \
        in err
    assert "internal error" not in err


def test_a_users_trajectory_error_is_theirs(tmp_path, monkeypatch, capsys):
    _module(tmp_path, monkeypatch, "userplants_b")
    code = main(["fly", "--trajectory", "userplants_b:broken_trajectory", "--duration", "2",
                 "--out", str(tmp_path / "f")])
    err = capsys.readouterr().err
    assert code == 2 and "your trajectory userplants_b:broken_trajectory raised KeyError" in err


def test_fly_flies_a_users_plant_and_says_so(tmp_path, monkeypatch, capsys):
    _module(tmp_path, monkeypatch, "userplants_c")
    out = tmp_path / "windy"
    assert main(["fly", "--plant", "userplants_c:make_windy", "--duration", "6",
                 "--disturbances", "none", "--backend", "casadi", "--out", str(out),
                 "--json"]) == 0
    calm = tmp_path / "calm"
    assert main(["fly", "--duration", "6", "--disturbances", "none", "--backend", "casadi",
                 "--out", str(calm), "--json"]) == 0
    from rampnet.flightlog import FlightLog

    config = FlightLog.load(out / "flight.npz").config
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.strip()]
    assert rows[0]["rmse"] > 2 * rows[1]["rmse"]  # the wind of the user's plant flew
    assert config["plant"] == "custom: userplants_c.WindyPlant"
    assert config["disturbance_config"] is None


def test_collect_height_sets_the_training_flights_hover_height(tmp_path):
    out = tmp_path / "D.npz"
    assert main(["collect", "--radii", "3", "--speeds", "1", "--height", "2.5",
                 "--disturbances", "none", "--backend", "casadi", "--out", str(out)]) == 0
    from rampnet.learning.dataset import TransitionDataset

    z = TransitionDataset.load(out).x[:, 2]
    assert abs(np.median(z) - 2.5) < 0.1


def test_a_users_plant_from_python_is_checked_and_sets_the_flights_airframe(tmp_path,
                                                                            monkeypatch):
    """flightspec.user_plant builds the factory's plant for a seed (refused unless a
    PlantProtocol); on_plant adopts its airframe, or refuses a flight chosen for another."""
    from dataclasses import replace

    import pytest

    from rampnet.errors import ConfigError
    from rampnet.flightspec import FlightSpec, on_plant, user_plant
    from rampnet.quadrotor import hummingbird

    _module(tmp_path, monkeypatch, "userplants_e")
    (tmp_path / "userplants_f.py").write_text("def not_a_plant(seed):\n    return seed\n")
    plant = user_plant("userplants_e:make_windy", 3, "--plant")
    assert plant.airframe == hummingbird()
    with pytest.raises(ConfigError, match="--plant.*PlantProtocol"):
        user_plant("userplants_f:not_a_plant", 0, "--plant")
    heavy = replace(hummingbird(), name="heavy", mass=1.0)
    spec = FlightSpec(airframe=heavy.to_dict())
    assert on_plant(spec, plant, "plant P", adopt=True).airframe_value == hummingbird()
    with pytest.raises(ConfigError, match="plant P.*mass"):
        on_plant(spec, plant, "plant P", adopt=False)
    assert on_plant(FlightSpec(), plant, "plant P", adopt=False) == FlightSpec()
