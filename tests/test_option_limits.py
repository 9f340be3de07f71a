"""The limits of the options (issue 22, classes 4 and 5): every size has an upper bound checked
before any allocation, every numeric training option has a range in which training can
succeed, and ``--overrides`` is checked against one schema generated from the experiment
catalog."""
from __future__ import annotations

import json
import os
import re
import threading
from pathlib import Path

import pytest

from rampnet.cli import main
from rampnet.errors import ConfigError

DOCS = Path(__file__).resolve().parents[1] / "docs" / "reproduce.md"


# ------------------------------------------------------------------ class 4: sizes
@pytest.mark.parametrize("kind, args", [
    ("pinn", ["--set", "hidden=100000,100000"]),               # 80 GB of weights
    ("pinn", ["--set", "hidden=" + ",".join(["8"] * 100)]),    # 100 layers
    ("pinn", ["--set", "n_points=1000000000000"]),
    ("pinn", ["--set", "val_fraction=0"]),                     # no validation loss
    ("pinn", ["--set", "data_ratio=0.0001"]),                  # |D| = 0 of 5000
    ("pinn", ["--set", "data_ratio=1e9"]),                     # |P| = 0
    ("pinn", ["--set", "max_epochs=1000000000000"]),
    ("pinn", ["--threads", "100000"]),
    ("knode", ["--set", "hidden=100000000"]),
    ("knode", ["--set", "n_data=1000000000000"]),
    ("knode", ["--set", "val_fraction=0"]),
    ("knode", ["--threads", "100000"]),
    ("gp", ["--set", "n_points=1000000000"]),
])
def test_train_sizes_are_bounded_before_any_work(kind, args, tmp_path, no_work, capsys):
    data = tmp_path / "D.npz"
    data.write_bytes(b"not read: the settings are refused first")
    try:
        code = main(["train", kind, "--data", str(data), "--out", str(tmp_path / "m"), *args])
    except SystemExit as exc:  # argparse's own refusal (--threads)
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert "internal error" not in err and "Traceback" not in err
    assert re.search(r"hidden|n_points|val_fraction|data_ratio|max_epochs|threads|n_data", err)


def test_python_api_bounds():
    from rampnet.experiments.latency import latency_table
    from rampnet.learning.knode_train import KnodeTrainConfig
    from rampnet.learning.pinn_train import TrainConfig

    with pytest.raises(ConfigError, match="hidden"):
        TrainConfig(hidden=(100000, 100000))
    with pytest.raises(ConfigError, match="threads"):
        TrainConfig(threads=100000)
    with pytest.raises(ConfigError, match="val_fraction"):
        KnodeTrainConfig(val_fraction=0.0)
    with pytest.raises(ConfigError, match="hidden"):
        latency_table(repeats=1, hidden=(100000, 100000))
    # the largest allowed sizes are accepted (the bounds are not too tight)
    TrainConfig(hidden=(2048,) * 16, n_points=200_000, threads=256)


def test_a_validation_split_of_nothing_is_refused_before_training():
    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.learning.pinn_train import TrainConfig, train_pinn
    from rampnet.quadrotor.params import hummingbird

    af = hummingbird()
    ds = synthetic_dataset(20, 0.05, af, seed=1)  # 1 % of 20 rows rounds to none
    cfg = TrainConfig.preset("quick", n_points=40, val_fraction=0.01, max_epochs=2)
    with pytest.raises(ConfigError, match="val_fraction"):
        train_pinn(cfg, af, ds)


def test_fly_duration_is_bounded(tmp_path, no_work):
    with pytest.raises(SystemExit) as exc:
        main(["fly", "--duration", "1e9", "--out", str(tmp_path / "f")])
    assert exc.value.code == 2
    from rampnet.experiments.sweep import fly_task

    with pytest.raises(ConfigError, match="duration"):
        fly_task(controller="nominal-mpc", duration=1e9)


def test_a_grid_beyond_the_cap_is_refused_and_the_flag_raises_it(tmp_path, no_work, capsys):
    from rampnet.experiments.paper import MAX_TASKS, build_plan, make_config, plan_regimes

    # a training and a flight a variant, per regime and seed (9 seeds): past the cap
    per_variant = 2 * len(plan_regimes(make_config("quick"))) * 9
    variants = {f"v{i}": {"sigma": 0.001 * i} for i in range(MAX_TASKS // per_variant + 100)}
    path = tmp_path / "big.json"
    path.write_text(json.dumps({"ablations": {"variants": variants}}))
    assert main(["reproduce", "--only", "ablations", "--seeds", "9", "--overrides", str(path),
                 "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert "--max-tasks" in err and "internal error" not in err
    small = {f"v{i}": {"sigma": 0.001 * i} for i in range(50)}
    cfg = make_config("quick", "ablations", overrides={"ablations": {"variants": small}})
    with pytest.raises(ConfigError, match="at most 40 tasks"):
        build_plan(cfg, max_tasks=40)
    assert len(build_plan(cfg, max_tasks=1000)["ablations"]) > 40


def test_overrides_on_a_fifo_or_a_device_are_refused_without_reading(tmp_path, no_work,
                                                                     capsys):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    codes = []
    t = threading.Thread(target=lambda: codes.append(main(
        ["reproduce", "--overrides", str(fifo), "--out", str(tmp_path / "s")])), daemon=True)
    t.start()
    t.join(30)
    if t.is_alive():  # the old code blocks in open(): unblock it, then fail
        with open(fifo, "w"):
            pass
        t.join(10)
        pytest.fail("--overrides on a FIFO blocked")
    assert codes == [2]
    assert main(["reproduce", "--overrides", "/dev/zero", "--out", str(tmp_path / "s")]) == 2
    assert "regular file" in capsys.readouterr().err


# ------------------------------------------------------------------ class 5: the schema
@pytest.mark.parametrize("overrides, named, nearest", [
    ({"generalisation": {"regimes": ["paper"]}}, "generalisation", "generalization"),
    ({"generalization": {"casez": []}}, "casez", "cases"),
    ({"ablatons": {}}, "ablatons", "ablations"),
    ({"generalization": {"cases": [{"name": "x", "trajectory": "circle", "spede": 2.0}]}},
     "spede", "speed"),
    ({"ablations": {"variants": {"mine": {"sigmaa": 0.0}}}}, "sigmaa", "sigma"),
    ({"collect": {"radiis": [3.0]}}, "radiis", "radii"),
    ({"fig5": {"methods": ["ramp-nett"]}}, "ramp-nett", "ramp-net"),
    ({"regimes": ["calibratd"]}, "calibratd", "calibrated"),
])
def test_misspelt_overrides_are_refused_with_the_nearest_name(overrides, named, nearest,
                                                              tmp_path, no_work, capsys):
    path = tmp_path / "o.json"
    path.write_text(json.dumps(overrides))
    assert main(["reproduce", "--overrides", str(path), "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert named in err and f"did you mean {nearest!r}" in err, err
    assert len(err.strip().splitlines()) == 1 and "internal error" not in err


@pytest.mark.parametrize("overrides, where", [
    ({"fig5": {"speeds": "fast"}}, "speeds"),
    ({"fig5": {"speeds": [1.0, "x"]}}, "speeds"),
    ({"n_points": "many"}, "n_points"),
    ({"n_points": 2.5}, "n_points"),
    ({"flight": {"duration": 1e9}}, "duration"),
    ({"fig4": {"ratios": [0.5] * 5000}}, "ratios"),
    ({"generalization": {"cases": {"name": "x"}}}, "cases"),
    ({"collect": {"seed": 3}}, "seed"),          # the plan sets it: a TypeError before
    ({"flight": {"controller": "pid"}}, "controller"),
    ({"table3": {"hidden": [100000, 100000]}}, "hidden"),
    ({"n_points": 10**12}, "n_points"),
])
def test_overrides_of_the_wrong_type_or_size_exit_2(overrides, where, tmp_path, no_work,
                                                    capsys):
    path = tmp_path / "o.json"
    path.write_text(json.dumps(overrides))
    assert main(["reproduce", "--overrides", str(path), "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert where in err and "internal error" not in err, err


def test_the_schema_accepts_every_grid_of_the_catalog():
    from rampnet.experiments.paper import FULL, QUICK, check_overrides

    check_overrides(FULL)
    check_overrides(QUICK)


def test_the_documented_keys_are_the_schema():
    from rampnet.experiments.paper import schema_keys

    text = DOCS.read_text()
    block = text.split("<!-- overrides-keys -->")[1]
    documented = sorted(re.findall(r"^\| `([a-z0-9_.A-Z]+)` \|", block, flags=re.M))
    assert documented == schema_keys()


def test_read_overrides_from_python_refuses_what_is_not_a_json_object(tmp_path):
    """experiments.paper.read_overrides: the file's JSON object, as json.loads reads it;
    not JSON or not an object is refused by --overrides, another kind of file by its kind."""
    from rampnet.errors import ModelFileError
    from rampnet.experiments.paper import read_overrides

    good = {"fig4": {"speeds": [1.0, 2.0]}, "regimes": ["paper"]}
    path = tmp_path / "o.json"
    path.write_text(json.dumps(good))
    assert read_overrides(path) == json.loads(path.read_text()) == good
    for text, match in (("[1, 2]", "a JSON object"), ("{nope", "readable JSON")):
        path.write_text(text)
        with pytest.raises(ConfigError, match=f"--overrides.*{match}"):
            read_overrides(path)
    npz = tmp_path / "o.npz"
    npz.write_bytes(b"PK\x03\x04" + b"\x00" * 26)
    with pytest.raises(ModelFileError, match="--overrides .*not a JSON object file"):
        read_overrides(npz)
