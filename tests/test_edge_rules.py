"""Rules at the edges of input and environment: every collect setting bounded where it is
parsed; a least data size for every trainer; every output of a command checked before any
work; a UTF-8 byte-order mark read past by every text reader; numbers in messages as plain
Python, never ``np.float64(...)``; a home folder that does not exist is never made. (Issue 34:
the probe's failures "still from before", each fixed as a class and tested by its rule.)"""
from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import work_started

from rampnet.cli import main
from rampnet.errors import TRAIN_DATA_MIN, ConfigError, plain

SRC = Path(__file__).resolve().parents[1] / "src"


@pytest.fixture
def no_work(no_work, monkeypatch):
    """conftest's, and no collection, training flight, reproduction or calibration either."""
    import rampnet.collect as collect
    import rampnet.experiments as experiments
    import rampnet.experiments.calibrate as calibrate
    import rampnet.flight as flight

    for mod, name in ((collect, "collect"), (flight, "fly"), (experiments, "reproduce"),
                      (calibrate, "calibrate")):
        monkeypatch.setattr(mod, name, work_started)


# ------------------------------------------------------------------ collect settings
#: one value out of range for every CollectConfig field (the rule: each one is bounded)
BAD_COLLECT = {
    "trajectory": "no-such-reference", "radii": (0.0,), "speeds": (1e3,),
    "disturbances": "no-such-plant", "excitation_std": 1000.0, "height": -1.0,
    "seed": -1, "horizon": 0.0, "N": 0, "backend": "gpu", "trajectory_seed": -3,
    "airframe": {"mass": -1.0}, "plant": {"thrust_noise_std": -1.0},
}


def test_every_collect_setting_has_a_bad_case_below():
    from rampnet.collect import CollectConfig

    assert set(BAD_COLLECT) == {f.name for f in dataclasses.fields(CollectConfig)}


@pytest.mark.parametrize("name", sorted(BAD_COLLECT))
def test_every_collect_setting_is_bounded_where_parsed(name, monkeypatch):
    import rampnet.flight as flight
    from rampnet.collect import CollectConfig

    monkeypatch.setattr(flight, "fly", lambda *a, **k: pytest.fail("flew"))
    with pytest.raises(ConfigError) as err:
        CollectConfig(**{name: BAD_COLLECT[name]})
    assert str(BAD_COLLECT[name])[:6].strip("(,{'") in str(err.value)


def test_the_excitation_bound_is_half_the_weakest_rotor():
    from rampnet.collect import EXCITATION_MAX_SHARE, CollectConfig
    from rampnet.quadrotor.params import hummingbird

    top = EXCITATION_MAX_SHARE * float(hummingbird().max_thrusts.min())
    assert CollectConfig(excitation_std=top).excitation_std == top
    with pytest.raises(ConfigError, match=r"\[0, 3(\.00)?\d*\] N"):
        CollectConfig(excitation_std=top * 1.001)


def test_an_infeasible_training_flight_is_refused_and_a_feasible_one_kept():
    from rampnet.collect import CollectConfig

    # v^2 / r: 25 m/s^2 at r = 0.01 m, 0.5 m/s (and its attitude motion needs rotor thrusts
    # outside [0, 6] N); 2.5 m/s^2 at r = 0.1 m
    with pytest.raises(ConfigError, match=r"radius 0\.01 m at 0\.5 m/s.*infeasible"):
        CollectConfig(radii=(0.01,), speeds=(0.5,))
    assert CollectConfig(radii=(0.1,), speeds=(0.5,)).radii == (0.1,)


@pytest.mark.parametrize("argv,named", [
    (["--radii", "0.01"], "radius 0.01 m"),
    (["--excitation", "1000"], "excitation_std = 1000.0"),
    (["--horizon", "50"], "horizon = 50.0"),
])
def test_collect_refuses_out_of_range_settings_before_any_flight(argv, named, tmp_path,
                                                                  no_work, capsys):
    out = tmp_path / "D.npz"
    assert main(["collect", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert named in err and "expected" in err and err.count("\n") == 1
    assert not out.exists()


# ------------------------------------------------------------------ least data per trainer
def _tiny(n: int):
    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.quadrotor.params import hummingbird

    return synthetic_dataset(n, 0.05, hummingbird(), seed=0)


@pytest.mark.parametrize("kind", ["pinn", "pinn-id", "knode"])
def test_every_trainer_config_refuses_fewer_than_the_least_data(kind):
    from rampnet.learning.train_configs import IdTrainConfig, KnodeTrainConfig, TrainConfig

    if kind == "knode":
        KnodeTrainConfig.preset("quick", n_data=TRAIN_DATA_MIN)
        with pytest.raises(ConfigError, match=f"n_data.*\\[{TRAIN_DATA_MIN}, "):
            KnodeTrainConfig.preset("quick", n_data=TRAIN_DATA_MIN - 1)
        return
    cls = TrainConfig if kind == "pinn" else IdTrainConfig
    # |D| = round(n_points r / (1 + r)): 10 of 20 at r = 1, 9 of 18
    assert cls.preset("quick", n_points=2 * TRAIN_DATA_MIN, data_ratio=1.0).n_data \
        == TRAIN_DATA_MIN
    with pytest.raises(ConfigError, match=f"gives \\|D\\| >= {TRAIN_DATA_MIN}"):
        cls.preset("quick", n_points=2 * TRAIN_DATA_MIN - 2, data_ratio=1.0)


@pytest.mark.parametrize("kind", ["pinn", "pinn-id", "knode", "gp"])
def test_every_trainer_refuses_a_training_split_below_the_least_data(kind):
    from rampnet.learning.gp_fit import fit_gp
    from rampnet.learning.knode_train import train_knode
    from rampnet.learning.pinn_id_train import train_pinn_id
    from rampnet.learning.pinn_train import train_pinn
    from rampnet.learning.train_configs import (GpConfig, IdTrainConfig, KnodeTrainConfig,
                                                TrainConfig)

    data = _tiny(11)  # a 20 % validation split leaves 8 or 9
    run = {"pinn": lambda: train_pinn(TrainConfig.preset("quick", max_epochs=1), data.airframe,
                                      data, T=data.dt),
           "pinn-id": lambda: train_pinn_id(IdTrainConfig.preset("quick", max_epochs=1),
                                            data.airframe, data, T=data.dt),
           "knode": lambda: train_knode(KnodeTrainConfig.preset("quick", max_epochs=1), data),
           "gp": lambda: fit_gp(GpConfig.preset("quick"), data)}[kind]
    with pytest.raises(ConfigError, match=f"at least {TRAIN_DATA_MIN} training transitions"):
        run()


def test_train_knode_n_data_1_is_refused_before_the_data_is_read(tmp_path, no_work, capsys):
    data = tmp_path / "D.npz"
    data.write_bytes(b"never read")
    assert main(["train", "knode", "--data", str(data), "--out", str(tmp_path / "m"),
                 "--set", "n_data=1"]) == 2
    assert f"n_data = 1 is not allowed: expected an integer in [{TRAIN_DATA_MIN}," \
        in capsys.readouterr().err


# ------------------------------------------------------------------ every output, before work
@pytest.mark.parametrize("argv,blocked", [
    (["train", "gp", "--data", "{d}", "--out", "{o}/m.gp"], "m.loss.png"),
    (["train", "knode", "--data", "{d}", "--out", "{o}/m.knode"], "m.partial.knode"),
    (["fly", "--controller", "pid", "--out", "{o}"], "flight.png"),
    (["fly", "--controller", "pid", "--out", "{o}"], "summary.json"),
    (["fly", "--controller", "pid", "--out", "{o}"], "flight.npz"),
    (["reproduce", "--only", "table3", "--out", "{o}"], "report.md"),
    (["reproduce", "--only", "table3", "--out", "{o}"], "results.jsonl"),
    (["reproduce", "--only", "table3", "--out", "{o}"], "headline.md"),
    (["calibrate", "--quick", "--out", "{o}"], "calibration.md"),
    (["calibrate", "--quick", "--out", "{o}"], "evaluations.jsonl"),
])
def test_every_output_of_a_command_is_checked_before_any_work(argv, blocked, tmp_path, no_work,
                                                              capsys):
    from rampnet.learning.loop import partial_path

    d = tmp_path / "D.npz"
    d.write_bytes(b"not read")
    o = tmp_path / "out"
    o.mkdir()
    argv = [a.format(d=d, o=o) for a in argv]
    if blocked.startswith("m.partial"):
        blocked = partial_path(Path(argv[argv.index("--out") + 1])).name
    (o / blocked).mkdir()  # a folder where the command writes a file
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert blocked in err and "a file name (it is a folder)" in err and err.count("\n") == 1


def test_the_sweep_files_are_the_reports():
    from rampnet.experiments import SWEEP_FILES
    from rampnet.experiments.report import HEADLINE_MD, REPORT_MD

    assert {REPORT_MD, HEADLINE_MD} <= set(SWEEP_FILES)


# ------------------------------------------------------------------ a byte-order mark
def _text_files(tmp: Path) -> dict:
    """A file of each text kind rampnet reads, and the reader (path -> a comparable value)."""
    from rampnet.control.pid import PidGains
    from rampnet.filekind import read_json, require_kind
    from rampnet.learning.dataset import read_log_csv, write_log_csv
    from rampnet.learning.log_import import read_flight_csv
    from rampnet.quadrotor import load_airframe
    from rampnet.quadrotor.dynamics import hover_input, hover_state
    from rampnet.quadrotor.params import hummingbird

    t = np.arange(0, 2, 0.01)
    x = np.tile(hover_state(), (len(t), 1))
    u = np.tile(hover_input(hummingbird()), (len(t), 1))
    csv = write_log_csv(tmp / "log.csv", t, x, u)
    example = Path(__file__).resolve().parents[1] / "examples" / "second_vehicle"
    toml = tmp / "frame.toml"
    toml.write_text((example / "x_frame.toml").read_text())
    import tomllib

    frame_json = tmp / "frame.json"
    frame_json.write_text(json.dumps(tomllib.loads(toml.read_text())))
    gains = tmp / "gains.json"
    gains.write_text((SRC / "rampnet" / "control" / "pid_gains.json").read_text())
    overrides = tmp / "overrides.json"
    overrides.write_text(json.dumps({"fig5": {"speeds": [1.0]}}))

    def kind_then_json(p):
        require_kind(p, ("json",), "--overrides", "a JSON object file")
        return read_json(p)

    def table(p, fn):
        return [np.asarray(a).tolist() for a in fn(p)][:2] if fn is read_log_csv else \
            repr(fn(p))[:4000]

    return {"CSV dataset": (csv, lambda p: table(p, read_log_csv)),
            "CSV log": (csv, lambda p: repr(read_flight_csv(p))[:2000]),
            "airframe TOML": (toml, lambda p: load_airframe(p).to_dict()),
            "airframe JSON": (frame_json, lambda p: load_airframe(p).to_dict()),
            "PID gains": (gains, lambda p: PidGains.load(p).to_dict()),
            "overrides JSON": (overrides, kind_then_json)}


@pytest.mark.parametrize("kind", ["CSV dataset", "CSV log", "airframe TOML", "airframe JSON",
                                  "PID gains", "overrides JSON"])
def test_every_text_reader_reads_past_a_byte_order_mark(kind, tmp_path):
    path, read = _text_files(tmp_path)[kind]
    plain_value = read(path)
    marked = path.with_name("bom-" + path.name)
    marked.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    assert read(marked) == plain_value


def test_the_overrides_of_a_sweep_may_begin_with_a_byte_order_mark(tmp_path, capsys):
    o = tmp_path / "o.json"
    o.write_bytes(b"\xef\xbb\xbf" + json.dumps({"fig5": {"speedz": [1.0]}}).encode())
    assert main(["reproduce", "--overrides", str(o), "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert "speedz" in err and "text file" not in err  # read as JSON, its key judged
    assert not (tmp_path / "s" / "results.jsonl").exists()  # refused at planning


# ------------------------------------------------------------------ numbers in messages
@pytest.mark.parametrize("value,shown", [
    (np.float64(0.48), "0.48"), (np.float32(0.5), "0.5"), (np.int64(3), "3"),
    (np.bool_(True), "True"), ((np.float64(1.5), np.int32(2)), "(1.5, 2)"),
    ({"a": np.float64(2.0)}, "{'a': 2.0}"), (np.arange(3.0), "[0.0, 1.0, 2.0]"),
])
def test_numbers_in_messages_are_plain_python(value, shown):
    from rampnet.learning.validate import DataCheckError, Failure

    assert repr(plain(value)) == shown
    for err in (ConfigError("x", value, "y"),
                DataCheckError("d.npz", [Failure("", "rule", value, "y")])):
        assert f"= {shown} is not allowed" in str(err) and "np." not in str(err)


@pytest.mark.parametrize("defect", ["time reversal", "nan thrust", "nan state"])
@pytest.mark.parametrize("reader", ["import", "dataset"])
def test_a_bad_rows_message_shows_no_numpy_types(defect, reader, tmp_path, capsys):
    from rampnet.learning.dataset import read_log_csv, write_log_csv
    from rampnet.quadrotor.dynamics import hover_input, hover_state
    from rampnet.quadrotor.params import hummingbird

    t = np.arange(0, 2, 0.01)
    x = np.tile(hover_state(), (len(t), 1))
    u = np.tile(hover_input(hummingbird()), (len(t), 1))
    if defect == "time reversal":
        t[50] = t[40]
    elif defect == "nan thrust":
        u[30, 2] = np.nan
    else:
        x[30, 0] = np.nan
    path = write_log_csv(tmp_path / "log.csv", t, x, u)
    if reader == "import":
        assert main(["import", "--csv", str(path), "--dt", "0.05", "--out",
                     str(tmp_path / "D.npz")]) == 2
        text = capsys.readouterr().err
    else:
        from rampnet.learning.dataset import TransitionDataset
        from rampnet.quadrotor.params import hummingbird

        with pytest.raises(ConfigError) as err:
            TransitionDataset.from_log(*read_log_csv(path), T=0.05, airframe=hummingbird())
        text = str(err.value)
    assert "np." not in text and "float64" not in text, text


# ------------------------------------------------------------------ a home that does not exist
@pytest.mark.parametrize("backend,code", [("auto", 0), ("acados", 2)])
def test_a_home_folder_that_does_not_exist_is_never_made(backend, code, tmp_path):
    home = tmp_path / "a" / "b" / "c"
    env = {**os.environ, "HOME": str(home), "PYTHONPATH": str(SRC)}
    for var in ("RAMPNET_CACHE", "MPLCONFIGDIR", "XDG_CACHE_HOME", "XDG_CONFIG_HOME"):
        env.pop(var, None)
    res = subprocess.run([sys.executable, "-m", "rampnet.cli", "fly", "--controller",
                          "nominal-mpc", "--duration", "6", "--backend", backend, "--out",
                          str(tmp_path / "fly")], env=env, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == code, res.stderr[-2000:]
    assert not (tmp_path / "a").exists()
    assert "RAMPNET_CACHE" in res.stderr and str(home) in res.stderr
    if code == 0:
        assert "casadi" in res.stderr and (tmp_path / "fly" / "flight.png").is_file()
