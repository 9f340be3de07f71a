"""Issue 14, failures 3 and 8 (and part of 9): package data read-only, paths and environment
checked before any work, --backend auto falls back, no traceback on any CLI path."""
from __future__ import annotations

import logging
import os
from pathlib import Path

import pytest
from helpers import patch_everywhere, work_started

import rampnet
from rampnet.cli import build_parser, check_solver_cache, main

PKG = Path(rampnet.__file__).resolve().parent


@pytest.fixture
def no_work(no_work, monkeypatch):
    """conftest's, and no tuning, collection, reproduction or calibration either: the checks
    must refuse before work starts."""
    import rampnet.collect as collect
    import rampnet.experiments as experiments
    import rampnet.experiments.calibrate as calibrate
    import rampnet.pid_tune as pid_tune

    for mod, name in ((pid_tune, "tune_pid"), (collect, "collect"),
                      (experiments, "reproduce"), (calibrate, "calibrate")):
        patch_everywhere(monkeypatch, mod, name, work_started)  # rampnet.cli's bindings too


def test_tune_pid_default_is_in_the_working_folder_and_the_package_is_refused(
        tmp_path, monkeypatch, no_work, capsys):
    out = build_parser().parse_args(["tune-pid"]).out
    monkeypatch.chdir(tmp_path)
    assert PKG not in out.resolve().parents and out.resolve().parent == tmp_path.resolve()
    gains = PKG / "control" / "pid_gains.json"
    before = gains.read_bytes()
    assert main(["tune-pid", "--budget", "1", "--out", str(gains)]) == 2
    assert "outside the installed package" in capsys.readouterr().err
    assert gains.read_bytes() == before


def test_tune_pid_writes_its_default_file_in_the_working_folder(tmp_path, monkeypatch):
    import rampnet.pid_tune as pid_tune
    from rampnet.control.pid import PidGains

    seen = {}

    def fake(budget, seed, out, progress, airframe=None):
        seen["out"] = out
        return pid_tune.TuneResult(PidGains(), 0.1, 0.2, 1, 0.0, [])

    monkeypatch.setattr(pid_tune, "tune_pid", fake)
    monkeypatch.chdir(tmp_path)
    assert main(["tune-pid", "--budget", "1"]) == 0
    assert Path(seen["out"]).resolve() == tmp_path.resolve() / "pid_gains.json"


@pytest.mark.parametrize("argv", [
    ["fly", "--out", "{f}/sub"],
    ["collect", "--out", "{f}/D.npz"],
    ["train", "gp", "--data", "{d}", "--out", "{f}/m.gp"],
    ["train", "gp", "--data", "{d}", "--out", "{dir}"],
    ["reproduce", "--out", "{f}/sweep"],
    ["reproduce", "--out", "{f}"],
    ["tune-pid", "--out", "{f}/g.json"],
    ["calibrate", "--quick", "--out", "{f}/cal"],
])
def test_unwritable_outputs_are_refused_before_any_work(argv, tmp_path, no_work, capsys):
    f = tmp_path / "regular_file"
    f.write_text("x")
    d = tmp_path / "D.npz"
    d.write_bytes(b"not read")
    argv = [a.format(f=f, d=d, dir=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "--out" in err


def test_report_only_on_a_wrong_folder_is_one_line(tmp_path, capsys):
    assert main(["reproduce", "--report-only", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "config.json" in err and err.count("\n") == 1


@pytest.mark.parametrize("kind", ["fifo", "dir", "device"])
def test_fifo_device_or_folder_as_input_is_refused_without_reading(kind, tmp_path, no_work,
                                                                   capsys):
    if kind == "fifo":
        path = tmp_path / "pipe"
        os.mkfifo(path)  # opening it would block for ever
    elif kind == "dir":
        path = tmp_path
    else:
        path = Path("/dev/zero")  # reading it never ends
    assert main(["train", "knode", "--data", str(path), "--out", str(tmp_path / "m")]) == 2
    assert main(["fly", "--controller", "ramp-net", "--model", str(path),
                 "--out", str(tmp_path / "fly")]) == 2
    err = capsys.readouterr().err
    assert "regular file" in err and "Traceback" not in err


def test_unusable_cache_or_home(tmp_path, monkeypatch, caplog):
    f = tmp_path / "file"
    f.write_text("x")
    monkeypatch.delenv("RAMPNET_CACHE", raising=False)
    monkeypatch.setenv("HOME", str(f))  # ~/.cache lies under a regular file
    with caplog.at_level(logging.WARNING):
        assert check_solver_cache("auto") == "casadi"
    assert "casadi" in caplog.text
    from rampnet.errors import ConfigError

    with pytest.raises(ConfigError, match="RAMPNET_CACHE"):
        check_solver_cache("acados")
    assert check_solver_cache("casadi") == "casadi"
    monkeypatch.setenv("RAMPNET_CACHE", str(tmp_path / "cache"))
    assert check_solver_cache("acados") == "acados"
    monkeypatch.setenv("RAMPNET_CACHE", "/proc/rampnet-cache")  # no file can be made there
    assert check_solver_cache("auto") == "casadi"


def test_backend_auto_falls_back_to_casadi_when_acados_cannot_build(monkeypatch, caplog):
    import rampnet.control.acados as ab
    import rampnet.control.acados.backend as ar
    from rampnet.control.casadi_backend import CasadiRtiBackend
    from rampnet.control.mpc import make_backend
    from rampnet.control.rti import RtiProblem
    from rampnet.control.settings import MpcSettings
    from rampnet.models.nominal import NominalModel
    from rampnet.quadrotor.params import hummingbird

    def broken(*a, **k):
        raise ab.AcadosUnavailableError("compiling the acados solver failed (test)")

    monkeypatch.setattr(ab, "acados_available", lambda: (True, "pretend"))
    monkeypatch.setattr(ar, "AcadosRtiBackend", broken)
    af = hummingbird()
    settings = MpcSettings(backend="auto")
    problem = RtiProblem.from_settings(settings, af)
    model = NominalModel(af, settings.dt)
    with caplog.at_level(logging.WARNING):
        backend = make_backend(settings, problem, model)
    assert isinstance(backend, CasadiRtiBackend) and "compiling the acados" in caplog.text
    with pytest.raises(ab.AcadosUnavailableError):
        make_backend(MpcSettings(backend="acados"), problem, model)


def test_an_unexpected_error_is_one_line_without_traceback(monkeypatch, capsys):
    import rampnet.cli as cli

    def bug(args):
        raise RuntimeError("something nobody expected")

    monkeypatch.setattr(cli, "_cmd_collect", bug)
    parser = cli.build_parser
    monkeypatch.setattr(cli, "build_parser", lambda: _with_func(parser(), "collect", bug))
    assert cli.main(["collect"]) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "internal error" in err and "Traceback" not in err


def _with_func(parser, command, fn):
    for action in parser._subparsers._group_actions:
        action.choices[command].set_defaults(func=fn)
    return parser
