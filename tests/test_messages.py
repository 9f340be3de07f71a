"""Issue 22, class 8: messages a user can act on - clock refusals name the flag that relaxes
them, user text is never echoed whole, a wrong file is named by what it is."""
from __future__ import annotations

import json

import numpy as np
import pytest

from rampnet.cli import main
from rampnet.errors import MESSAGE_MAX, ConfigError, ModelFileError, shorten
from rampnet.filekind import NAMES, sniff

LIMIT = MESSAGE_MAX + 200  # the message plus "rampnet CMD: error: "


@pytest.fixture(scope="module")
def jittery_log():
    from test_log_import import _log_rows

    return _log_rows(duration=4.0)


@pytest.mark.parametrize("case", ["drift", "not_multiple", "gap"])
def test_clock_refusals_name_the_option_that_relaxes_them(case, tmp_path, capsys, jittery_log):
    from test_log_import import _csv

    t, x, u = (a.copy() for a in jittery_log)
    dt = 0.05
    if case == "drift":  # the step creeps by 3 % in the last third
        dts = np.diff(t)
        dts[2 * len(dts) // 3:] *= 1.03
        t = np.concatenate([[0.0], np.cumsum(dts)])
    elif case == "not_multiple":
        dt = 0.044
    else:
        keep = np.ones(len(t), bool)
        keep[101:104] = False
        t, x, u = t[keep], x[keep], u[keep]
    path = _csv(tmp_path / "log.csv", t, x, u)
    assert main(["import", "--csv", str(path), "--dt", str(dt),
                 "--out", str(tmp_path / "D.npz")]) == 2
    err = capsys.readouterr().err
    assert ("--max-gap" if case == "gap" else "--step-tol") in err, err


def _huge_header_csv(path, commas=40_000):
    path.write_text("t,px" + "," * commas + "\n0,1\n")
    return path


@pytest.mark.parametrize("argv", [
    lambda p: ["import", "--csv", str(_huge_header_csv(p / "h.csv")), "--dt", "0.05",
               "--out", str(p / "D.npz")],
    lambda p: ["import", "--csv", str(_huge_header_csv(p / "h.csv", 10 ** 6)), "--dt",
               "0.05", "--out", str(p / "D.npz")],
    lambda p: ["fly", "--trajectory", "x" * 100_000, "--out", str(p / "f")],
    lambda p: ["fly", "--trajectory", "mod:" + "y" * 100_000, "--out", str(p / "f")],
    lambda p: ["train", "pinn", "--data", str(p / "none.npz"), "--out", str(p / "m.st")],
    lambda p: ["collect", "--plant", "os:" + "z" * 50_000, "--out", str(p / "D.npz")],
    lambda p: ["reproduce", "--only", "fig4x," * 20_000, "--out", str(p / "r")],
])
def test_user_text_is_never_echoed_whole(argv, tmp_path, capsys):
    """The issue's case (a 40 000-comma header, before: a 160 KB message) and others like it:
    the one error line is at most MESSAGE_MAX characters and says how long the text was."""
    code = main(argv(tmp_path))
    err = capsys.readouterr().err
    assert code == 2 and 0 < len(err) <= LIMIT, (code, len(err), err[:300])


def test_shorten_and_every_error_class_bound_their_text():
    assert shorten("abc", 10) == "abc"
    s = shorten("x" * 1000, 50)
    assert len(s) == 50 and s.endswith("(1000 characters)")
    big = "v" * 10 ** 6
    assert len(str(ConfigError("f", big, big))) <= MESSAGE_MAX
    assert len(str(ModelFileError(big))) == MESSAGE_MAX


# ------------------------------------------------------------------ wrong files
def _wrong_files(tmp_path) -> dict:
    """One file of each kind a user may give in the wrong place."""
    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.quadrotor.params import hummingbird

    csv = tmp_path / "log.csv"
    csv.write_text("t,px,py,pz,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz,T0,T1,T2,T3\n0,0,0,1,1,0,0,0,0,0,0,"
                   "0,0,0,1,1,1,1\n")
    js = tmp_path / "gains.json"
    js.write_text(json.dumps({"gains": {}}))
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    binary = tmp_path / "noise.npz"
    binary.write_bytes(np.random.default_rng(0).bytes(3000))
    npz = synthetic_dataset(40, 0.05, hummingbird(), seed=0).save(tmp_path / "D.npz")
    plain = tmp_path / "notes.txt"
    plain.write_text("my flight notes\nsecond line\n")
    return {"csv": csv, "json": js, "empty": empty, "binary": binary, "zip": npz,
            "text": plain}


def _loaders():
    """Every path that loads a file a user names: (what, accepted kinds, argv or call)."""
    from rampnet.control.pid import PidGains
    from rampnet.flightlog import FlightLog
    from rampnet.learning.dataset import TransitionDataset
    from rampnet.quadrotor import load_airframe
    from rampnet.safefile import header_of

    def cli(*args):
        return lambda f, tmp: main([a.format(f=f, tmp=tmp) for a in args])

    return [
        ("train pinn --data", {"zip"}, cli("train", "pinn", "--data", "{f}", "--out",
                                           "{tmp}/m.safetensors")),
        ("train gp --data", {"zip"}, cli("train", "gp", "--data", "{f}", "--out",
                                         "{tmp}/m.safetensors")),
        ("fly ramp-net --model", {"safetensors"}, cli("fly", "--controller", "ramp-net",
                                                      "--model", "{f}", "--out", "{tmp}/f")),
        ("fly gp-mpc --model", {"safetensors"}, cli("fly", "--controller", "gp-mpc", "--model",
                                                    "{f}", "--out", "{tmp}/f")),
        ("fly pid --model", {"json"}, cli("fly", "--controller", "pid", "--model", "{f}",
                                          "--out", "{tmp}/f")),
        ("TransitionDataset.load", {"zip"}, lambda f, tmp: TransitionDataset.load(f)),
        ("FlightLog.load", {"zip"}, lambda f, tmp: FlightLog.load(f)),
        ("header_of", {"safetensors"}, lambda f, tmp: header_of(f)),
        ("PidGains.load", {"json"}, lambda f, tmp: PidGains.load(f)),
        ("load_airframe", {"json", "text", "csv"}, lambda f, tmp: load_airframe(
            f.rename(f.with_suffix(".json")) if f.suffix != ".json" else f)),
    ]


@pytest.mark.parametrize("what,kinds,load", _loaders(), ids=[w for w, _, _ in _loaders()])
def test_every_loader_names_a_wrong_file_by_what_it_is(what, kinds, load, tmp_path, capsys):
    """Before: numpy's "This file contains pickled (object) data", "truncated (header of
    3204715946152307828 bytes)", "Expecting value: line 1 column 1"."""
    from rampnet.errors import RampnetError

    for kind, path in _wrong_files(tmp_path).items():
        if kind in kinds:
            continue
        if what == "FlightLog.load" and kind == "zip":
            continue  # a zip that is no flight log: its own message (format)
        try:
            code = load(path, tmp_path)
            message = capsys.readouterr().err
            assert code == 2, (what, kind, message)
        except RampnetError as exc:
            message = str(exc)
        assert "is not" in message and NAMES[kind] in message, (what, kind, message)
        assert "pickle" not in message and "header of" not in message, message
        if kind == "csv" and "dataset" in what.lower() + message:
            assert "rampnet import" in message  # what to do with a flight log


@pytest.mark.parametrize("head,kind", [
    (b"PK\x03\x04rest", "zip"), (b"\x93NUMPY\x01\x00", "npy"), (b"", "empty"),
    (b"\x0f\x00\x00\x00\x00\x00\x00\x00{\"a\":1}        ", "safetensors"),
    (b'  \n{"a": 1}', "json"), (b"# c\nt,px,py\n0,1,2\n", "csv"), (b"mass = 0.5\n", "text"),
    (b"\xff\xfe\x00\x01binary\x00", "binary"), ("t,é,x\n".encode() + b"\xc3", "csv"),
])
def test_sniff(head, kind):
    assert sniff(head, len(head))[0] == kind
