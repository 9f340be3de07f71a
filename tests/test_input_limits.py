"""The limits of the inputs (issue 34, classes 7 and 9): inputs bounded and typed at the edge,
no option silently ignored. Each rule is tested over the cases found (the issue's probes are samples): output
paths distinct from each other; CSV size, comment block and JSON depth bounded; metadata
comments never set provenance keys; numbers bounded where they are read; overrides bounded
at planning; special files refused by every reader (and no reader outside ``filekind``);
options that would be unused refused."""
from __future__ import annotations

import ast
import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from rampnet.cli import main
from rampnet.errors import ConfigError, RampnetError

SRC = Path(__file__).resolve().parents[1] / "src" / "rampnet"


@pytest.fixture
def hover_csv(tmp_path):
    """A 6 s hover log with rotor thrusts T0..T3 (read, then refused by the data rules as
    duplicates: every refusal below comes before that)."""
    from rampnet.learning.dataset import write_log_csv
    from rampnet.quadrotor.dynamics import hover_input, hover_state
    from rampnet.quadrotor.params import hummingbird

    t = np.arange(0, 6, 0.01)
    x, u = np.tile(hover_state(), (len(t), 1)), np.tile(hover_input(hummingbird()), (len(t), 1))
    return write_log_csv(tmp_path / "h.csv", t, x, u)


def _with_comments(path: Path, comments: list[str]) -> Path:
    text = path.read_text()
    out = path.with_name("c.csv")
    out.write_text("".join(f"# {c}\n" for c in comments) + text)
    return out


# ------------------------------------------------------------------ distinct outputs
@pytest.mark.parametrize("spelling", ["same", "./same", "dir/../same"])
def test_two_outputs_of_import_never_share_a_file(hover_csv, tmp_path, monkeypatch, capsys,
                                                  spelling):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "dir").mkdir()
    code = main(["import", "--csv", str(hover_csv), "--dt", "0.05", "--out", "same.npz",
                 "--holdout", "condition=x", "--holdout-out", f"{spelling}.npz"])
    assert code == 2 and "two outputs of one command never share a file" in \
        capsys.readouterr().err
    assert not (tmp_path / "same.npz").exists()


# ------------------------------------------------------------------ CSV bounds
@pytest.mark.parametrize("reader", ["import", "dataset"])
def test_a_csv_larger_than_its_bound_is_refused_before_parsing(hover_csv, monkeypatch, reader):
    import rampnet.learning.dataset as dataset
    import rampnet.learning.log_import as log_import

    size = hover_csv.stat().st_size
    monkeypatch.setattr(dataset, "MAX_CSV_BYTES", size - 1)
    monkeypatch.setattr(log_import, "MAX_CSV_BYTES", size - 1)
    with pytest.raises(ConfigError, match=f"{size} bytes, more than the {size - 1}"):
        if reader == "import":
            log_import.read_flight_csv(hover_csv)
        else:
            dataset.read_log_csv(hover_csv)


@pytest.mark.parametrize("block", ["lines", "bytes"])
@pytest.mark.parametrize("reader", ["import", "dataset"])
def test_a_comment_block_beyond_its_bounds_is_refused(hover_csv, reader, block):
    from rampnet.learning import dataset, log_import

    comments = ([f"c{i}" for i in range(dataset.MAX_COMMENT_LINES + 1)] if block == "lines"
                else ["x" * 1000] * (dataset.MAX_COMMENT_BYTES // 1000 + 1))
    path = _with_comments(hover_csv, comments)
    read = log_import.read_flight_csv if reader == "import" else dataset.read_log_csv
    with pytest.raises(ConfigError, match="comment lines"):
        read(path)
    read(_with_comments(hover_csv, comments[:10]))  # a few comments are metadata, kept


def test_metadata_comments_are_kept_beside_provenance(hover_csv):
    from rampnet.learning.log_import import read_flight_csv

    meta = read_flight_csv(_with_comments(hover_csv, ["condition = 100wind"])).meta
    assert meta["condition"] == "100wind" and meta["csv"].endswith("c.csv")


def _provenance_keys():
    from rampnet.learning.log_import import PROVENANCE_KEYS

    return sorted(PROVENANCE_KEYS)


@pytest.mark.parametrize("key", _provenance_keys())
def test_a_comment_never_sets_a_provenance_key(hover_csv, key):
    """``# csv = /etc/passwd``, ``# source = sim``, ``# thrust_map = 7`` (an internal error
    before) and every other key rampnet records itself."""
    from rampnet.learning.log_import import read_flight_csv

    with pytest.raises(ConfigError, match=f"metadata key = '{key}'"):
        read_flight_csv(_with_comments(hover_csv, [f"{key} = 7"]))


def test_the_recorded_provenance_is_what_the_importer_measured(hover_csv):
    """Every provenance key that a dataset of the log records is set by the importer (so
    PROVENANCE_KEYS is complete): the keys of a flight's metadata without comments."""
    from rampnet.learning.dataset import TransitionDataset
    from rampnet.learning.log_import import PROVENANCE_KEYS, read_flight_csv
    from rampnet.quadrotor.params import hummingbird

    table = read_flight_csv(hover_csv)
    d = TransitionDataset.from_log(table.t, table.x, table.inputs, 0.05, hummingbird(),
                                   meta=table.meta)
    assert set(d.meta) - {"thrust_map"} <= PROVENANCE_KEYS | {"airframe_name"}
    assert set(d.meta) <= PROVENANCE_KEYS


# ------------------------------------------------------------------ JSON depth
DEEP = "[" * 30_000 + "]" * 30_000


@pytest.mark.parametrize("what", ["airframe", "pid gains", "overrides", "read_json"])
def test_deep_json_is_refused_with_a_message(tmp_path, capsys, what):
    """A 30 000-deep JSON airframe was an internal error (exit 3)."""
    path = tmp_path / ("f.json")
    path.write_text(DEEP if what != "airframe" else '{"name": ' + DEEP + "}")
    if what == "airframe":
        code = main(["fly", "--airframe", str(path), "--out", str(tmp_path / "o")])
    elif what == "pid gains":
        code = main(["fly", "--controller", "pid", "--model", str(path), "--out",
                     str(tmp_path / "o")])
    elif what == "overrides":
        code = main(["reproduce", "--overrides", str(path), "--out", str(tmp_path / "o")])
    else:
        from rampnet.fileio import read_json

        with pytest.raises(ValueError, match="nested deeper than"):
            read_json(path)
        return
    err = capsys.readouterr().err
    assert code == 2 and "internal error" not in err, err


def test_json_just_within_the_depth_bound_reads():
    from rampnet.fileio import MAX_JSON_DEPTH, loads_json

    assert loads_json("[" * MAX_JSON_DEPTH + "]" * MAX_JSON_DEPTH) is not None
    with pytest.raises(ValueError):
        loads_json("[" * (MAX_JSON_DEPTH + 1) + "]" * (MAX_JSON_DEPTH + 1))


# ------------------------------------------------------------------ numbers with bounds
AIRFRAME_NUMBERS = ["mass", "rotor_constant", "max_rotor_speed", "k_drag", "gravity"]
BAD_NUMBERS = {"401 digits": int("9" * 401), "1e308": 1e308, "nan": float("nan"),
               "inf": float("inf"), "bool": True, "text": "7"}


@pytest.mark.parametrize("value", list(BAD_NUMBERS), ids=list(BAD_NUMBERS))
@pytest.mark.parametrize("name", AIRFRAME_NUMBERS + ["rotor_max_thrust", "inertia"])
def test_every_airframe_number_is_bounded(name, value):
    from rampnet.quadrotor.params import Airframe, hummingbird

    v = BAD_NUMBERS[value]
    d = {**hummingbird().to_dict(), name: [v] * (4 if name == "rotor_max_thrust" else 3)
         if name in ("rotor_max_thrust", "inertia") else v}
    with pytest.raises(ConfigError):
        Airframe.from_dict(d)


@pytest.mark.parametrize("thrust", [1e308, 1e6, 100.0])
def test_rotors_beyond_any_vehicles_thrust_to_weight_are_refused(thrust, tmp_path, capsys):
    """``max_thrust = 1e308`` crashed the flight (exit 3); here any thrust-to-weight above
    MAX_THRUST_TO_WEIGHT is refused, from the file as from Python."""
    from rampnet.quadrotor.params import MAX_THRUST_TO_WEIGHT, Airframe, hummingbird

    af = hummingbird()
    d = {**af.to_dict(), "rotor_max_thrust": [thrust] * 4}
    ratio = 4 * thrust / (af.mass * af.gravity)
    if ratio <= MAX_THRUST_TO_WEIGHT:
        Airframe.from_dict(d)
        return
    with pytest.raises(ConfigError):
        Airframe.from_dict(d)
    path = tmp_path / "a.toml"
    path.write_text(f'name = "big"\nmass = {af.mass}\nmax_thrust = {thrust!r}\n')
    assert main(["fly", "--airframe", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "internal error" not in capsys.readouterr().err


# ------------------------------------------------------------------ overrides at planning
PLANNING = [({"fig6": {"speeds": [1e300]}}, "speed"), ({"fig5": {"speeds": [1e300]}}, "speed"),
            ({"fig5": {"radii": [1e300]}}, "radius"),
            ({"collect": {"speeds": [1e300]}}, "speeds"),
            ({"collect": {"radii": [1e300]}}, "radii"),
            ({"collect": {"radii": [-1.0]}}, "radii")]


@pytest.mark.parametrize("overrides,field", PLANNING, ids=[json.dumps(o) for o, _ in PLANNING])
def test_overrides_are_bounded_at_planning_before_any_work(tmp_path, capsys, overrides, field):
    """``--overrides`` speeds [1e300] trained 4 models before every flight failed."""
    path = tmp_path / "o.json"
    path.write_text(json.dumps(overrides))
    out = tmp_path / "sweep"
    assert main(["reproduce", "--overrides", str(path), "--out", str(out)]) == 2
    assert f"{field} = " in capsys.readouterr().err
    assert not (out / "results.jsonl").exists()  # nothing ran


# ------------------------------------------------------------------ special files
def _readers(tmp: Path):
    """Every reader of a file rampnet reads, as a callable of the path."""
    from rampnet.control.pid import PidGains
    from rampnet.experiments.store import load_plan, load_results
    from rampnet.fileio import file_sha256, read_json
    from rampnet.flightlog import FlightLog
    from rampnet.learning.dataset import TransitionDataset, read_log_csv
    from rampnet.learning.log_import import read_flight_csv
    from rampnet.quadrotor import load_airframe
    from rampnet.safefile import header_of, load_model_file

    def in_folder(fn, name):
        def call(p):
            (tmp / "sweep").mkdir(exist_ok=True)
            target = tmp / "sweep" / name
            if not target.exists():
                os.mkfifo(target)
            return fn(tmp / "sweep")
        return call

    return {"dataset": TransitionDataset.load, "flight log": FlightLog.load,
            "model file": lambda p: load_model_file(p, "pinn"), "model header": header_of,
            "airframe": lambda p: load_airframe(p.with_suffix(".json")),
            "pid gains": PidGains.load, "CSV log": read_flight_csv, "CSV dataset": read_log_csv,
            "JSON": read_json, "checksum": file_sha256,
            "results.jsonl": in_folder(load_results, "results.jsonl"),
            "tasks.json": in_folder(load_plan, "tasks.json")}


READERS = ["dataset", "flight log", "model file", "model header", "airframe", "pid gains",
           "CSV log", "CSV dataset", "JSON", "checksum", "results.jsonl", "tasks.json"]


@pytest.mark.parametrize("reader", READERS)
def test_every_reader_refuses_a_fifo_at_once(tmp_path, reader):
    """A FIFO as results.jsonl hung verify and --report-only: no reader waits on one (an
    alarm turns a hang into a failure)."""
    fifo = tmp_path / "f"
    os.mkfifo(fifo)
    os.mkfifo(tmp_path / "f.json")
    fn = _readers(tmp_path)[reader]

    def hang(*_):
        raise TimeoutError(f"{reader} waited on a FIFO")
    old = signal.signal(signal.SIGALRM, hang)
    signal.alarm(20)
    try:
        with pytest.raises((OSError, RampnetError)) as caught:
            fn(fifo)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    assert not isinstance(caught.value, TimeoutError)
    assert "FIFO" in str(caught.value) or "regular file" in str(caught.value), caught.value


#: reads outside fileio that are allowed: the kernel's own files
KERNEL_FILES = {"benchreport.py", "reaper.py", "fileio.py", "experiments/loopback.py"}
READ_CALLS = {"read_text", "read_bytes", "load"}


def _raw_reads(source: str) -> list[int]:
    """Lines of ``path.read_text()``, ``path.read_bytes()``, ``np.load(path)``, a builtin
    ``open(path)`` for reading and ``os.open(path, O_RDONLY...)`` in ``source``."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
        if name in ("read_text", "read_bytes") and isinstance(f, ast.Attribute) and not node.args:
            lines.append(node.lineno)
        elif name == "load" and isinstance(f, ast.Attribute) and getattr(f.value, "id", "") in \
                ("np", "numpy", "json"):
            arg = node.args[0] if node.args else None
            if not (isinstance(arg, ast.Name) and arg.id == "fh"):  # an opened regular file
                lines.append(node.lineno)
        elif name == "open" and (isinstance(f, ast.Name) or (
                isinstance(f, ast.Attribute) and getattr(f.value, "id", "") != "os")):
            first = 0 if isinstance(f, ast.Attribute) else 1  # path.open(mode), open(p, mode)
            mode = node.args[first] if len(node.args) > first else next(
                (k.value for k in node.keywords if k.arg == "mode"), None)
            if mode is None or (isinstance(mode, ast.Constant) and "r" in str(mode.value)):
                lines.append(node.lineno)
        elif name == "open" and isinstance(f, ast.Attribute) and getattr(f.value, "id", "") == "os":
            if "O_RDONLY" in ast.unparse(node):
                lines.append(node.lineno)
    return sorted(lines)


def test_no_file_is_read_outside_the_one_opener():
    """The rule: rampnet reads a file only through ``filekind.open_regular`` (and its
    read_bytes / read_text / read_json, re-exported by ``fileio``), which refuses special
    files and bounds sizes."""
    assert _raw_reads("x = p.read_text()\nwith open(p) as f: pass\nnp.load(p)\n"
                      "p.open(newline='')\n") == [1, 2, 3, 4]
    assert _raw_reads("with open(p, 'w') as f: pass\nnp.load(fh)\n") == []
    found = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        if rel == "filekind.py":  # the one opener
            continue
        for n in _raw_reads(path.read_text()):
            line = path.read_text().splitlines()[n - 1]
            if rel in KERNEL_FILES and "/proc" in line or "# not a read:" in line \
                    or "# package data:" in line:  # importlib.resources, never a user's path
                continue
            found.append(f"{rel}:{n}: {line.strip()}")
    assert not found, "\n".join(found)


# ------------------------------------------------------------------ no option ignored
@pytest.fixture
def airframe_file(tmp_path):
    from rampnet.quadrotor import hummingbird, save_airframe

    return save_airframe(hummingbird(), tmp_path / "af.json")


IGNORED = {
    "fly --adapt with pid": (["fly", "--controller", "pid", "--adapt", "observer"], "--adapt"),
    "fly --model with nominal-mpc": (["fly", "--controller", "nominal-mpc", "--model",
                                      "{airframe}"], "--model"),
    "fly --model with ideal-mpc": (["fly", "--controller", "ideal-mpc", "--model",
                                    "{airframe}"], "--model"),
    "import --holdout-out without --holdout": (
        ["import", "--csv", "{csv}", "--dt", "0.05", "--out", "{tmp}/D.npz", "--holdout-out",
         "{tmp}/H.npz"], "--holdout-out"),
    "import --command-range with thrusts": (
        ["import", "--csv", "{csv}", "--dt", "0.05", "--out", "{tmp}/D.npz",
         "--command-range", "1000,2000"], "--command-range"),
    "import --thrust-curve with thrusts": (
        ["import", "--csv", "{csv}", "--dt", "0.05", "--out", "{tmp}/D.npz",
         "--thrust-curve", "0.5"], "--thrust-curve"),
    "reproduce --executor local --address": (
        ["reproduce", "--executor", "local", "--address", "10.0.0.1:6379", "--out",
         "{tmp}/s"], "--address"),
    "reproduce --airframe with an overrides airframe": (
        ["reproduce", "--airframe", "{airframe}", "--overrides", "{overrides}", "--out",
         "{tmp}/s"], "--airframe"),
}


@pytest.mark.parametrize("case", list(IGNORED))
def test_an_option_that_would_be_unused_is_refused(case, tmp_path, hover_csv, airframe_file,
                                                   capsys):
    argv, flag = IGNORED[case]
    overrides = tmp_path / "ov.json"
    overrides.write_text(json.dumps({"airframe": {"name": "x"}}))
    argv = [a.format(csv=hover_csv, tmp=tmp_path, airframe=airframe_file, overrides=overrides)
            for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"{flag} = " in err, err
    assert not (tmp_path / "D.npz").exists() and not (tmp_path / "s" / "results.jsonl").exists()


def _gain_names():
    from dataclasses import fields

    from rampnet.control.pid import PidGains

    return [f.name for f in fields(PidGains)]


@pytest.mark.parametrize("missing", ["all"] + _gain_names())
def test_a_gains_file_missing_a_gain_is_refused_not_filled_with_defaults(tmp_path, missing):
    """``{"gains": {}}`` flew the default gains silently (issue 34)."""
    from rampnet.control.pid import GAINS_FILE, PidGains

    gains = json.loads(Path(GAINS_FILE).read_text())["gains"]
    kept = {} if missing == "all" else {k: v for k, v in gains.items() if k != missing}
    path = tmp_path / "g.json"
    path.write_text(json.dumps({"gains": kept}))
    with pytest.raises(ConfigError, match="every gain"):
        PidGains.load(path)
    path.write_text(json.dumps({"gains": gains}))
    assert PidGains.load(path) == PidGains.load()


def test_the_config_a_finished_sweep_writes_is_a_sweep_config(tmp_path):
    """--report-only refused every finished sweep: its config.json carries the run's record
    (``sweep``) beside the grids, which the type check did not know. The keys a run writes
    are one tuple (paper.RUN_KEYS); a record of the wrong type is still refused."""
    from rampnet.experiments.paper import check_sweep_config
    from rampnet.errors import ConfigError
    from rampnet.experiments.paper import make_config

    path = tmp_path / "config.json"
    cfg = make_config("quick", ["actuator"], 1)
    path.write_text(json.dumps({**cfg, "sweep": {"line": "13 tasks", "workers": 2}}))
    check_sweep_config(path)
    path.write_text(json.dumps({**cfg, "sweep": ["13 tasks"]}))
    with pytest.raises(ConfigError, match="sweep"):
        check_sweep_config(path)
