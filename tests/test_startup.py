"""Issue 32, item 2: start-up. Every ``--help`` and the parser import no torch, scipy, casadi or
matplotlib (they cost ~3 s), and a flight without a learned model imports no torch. Each check
runs in a fresh interpreter, whose ``sys.modules`` says what was imported; the times are
measured in docs/performance.md, never asserted here."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest
from helpers import TESTS, child_env

HEAVY = ("torch", "scipy", "casadi", "matplotlib", "sklearn")


def _run(code: str, *args: str, timeout: float = 300) -> dict:
    """The last stdout line (JSON) of ``code`` run in a fresh interpreter."""
    res = subprocess.run([sys.executable, "-c", textwrap.dedent(code), *args],
                         capture_output=True, text=True, timeout=timeout,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


_HELP = """
import argparse, contextlib, io, json, sys
from rampnet.cli import build_parser, main

def commands(parser, argv=()):
    yield list(argv)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from commands(sub, (*argv, name))

helped = []
for argv in commands(build_parser()):
    with contextlib.redirect_stdout(io.StringIO()) as out:
        try:
            main([*argv, "--help"])
        except SystemExit:
            pass
    assert "usage: rampnet" in out.getvalue(), argv
    helped.append(" ".join(argv))
print(json.dumps({"helped": helped,
                  "heavy": [m for m in sys.argv[1:] if m in sys.modules]}))
"""


def test_no_help_imports_a_heavy_library():
    got = _run(_HELP, *HEAVY)
    # every command and every training kind was asked (the walk above found them all)
    from rampnet.registry import KINDS

    assert {"", "fly", "collect", "reproduce", *(f"train {k}" for k in KINDS)} <= set(
        got["helped"])
    assert got["heavy"] == [], f"--help imported {got['heavy']}"


_FLY = """
import contextlib, io, json, sys
from rampnet.cli import main

codes = {}
for controller in ("nominal-mpc", "ideal-mpc", "pid"):
    with contextlib.redirect_stdout(io.StringIO()):
        codes[controller] = main(["fly", "--controller", controller, "--duration", "5",
                                  "--out", f"{sys.argv[1]}/{controller}"])
before = "torch" in sys.modules
import rampnet.models.pinn  # a learned model's module: the check below can see torch
print(json.dumps({"codes": codes, "torch": before, "torch_after_pinn": "torch" in sys.modules}))
"""


def test_flights_without_a_learned_model_import_no_torch(tmp_path):
    got = _run(_FLY, str(tmp_path))
    assert got["codes"] == {"nominal-mpc": 0, "ideal-mpc": 0, "pid": 0}
    for c in got["codes"]:
        assert (tmp_path / c / "flight.npz").is_file()
    assert got["torch"] is False, "a flight without a learned model imported torch"
    assert got["torch_after_pinn"] is True  # the probe sees an import when there is one


# the modules the parser and the help read, and those of a flight without a learned model
LIGHT = ("rampnet", "rampnet.cli", "rampnet.registry", "rampnet.presets", "rampnet.lazy",
         "rampnet.sim.disturbances", "rampnet.control.settings", "rampnet.learning",
         "rampnet.learning.train_configs", "rampnet.learning.dataset", "rampnet.models",
         "rampnet.models.defaults", "rampnet.collect", "rampnet.experiments.paper",
         "rampnet.experiments.calibrate", "rampnet.trajectories", "rampnet.sim",
         "rampnet.control")

_IMPORTS = """
import importlib, json, sys
heavy, light = sys.argv[1].split(","), sys.argv[2].split(",")
seen = {}
for name in light:
    importlib.import_module(name)
    seen[name] = [m for m in heavy if m in sys.modules]
print(json.dumps(seen))
"""


def test_the_light_modules_import_no_heavy_library():
    """Imported one after another: the first module that pulls a heavy library is named."""
    seen = _run(_IMPORTS, ",".join(HEAVY), ",".join(LIGHT))
    first = next(((m, h) for m, h in seen.items() if h), None)
    assert first is None, f"importing {first[0]} imported {first[1]}"


@pytest.mark.parametrize("package", ["rampnet.sim", "rampnet.control", "rampnet.models",
                                     "rampnet.learning"])
def test_every_lazy_name_is_its_modules_object(package):
    """A package's lazy names (rampnet.lazy) resolve to the very objects of their modules,
    and ``__all__`` lists only names that resolve."""
    import importlib

    pkg = importlib.import_module(package)
    assert set(pkg.__all__) == set(pkg._EXPORTS)
    for name, where in pkg._EXPORTS.items():
        module = importlib.import_module(where, package)
        assert getattr(pkg, name) is getattr(module, name), name
    assert set(pkg._EXPORTS) <= set(dir(pkg))
    with pytest.raises(AttributeError, match="no_such_name"):
        pkg.no_such_name  # noqa: B018


# ------------------------------------------------------------------ the first acados build
_BUILD = """
import json, logging, sys
from rampnet.cli import configure_logging
from rampnet.control import acados as ab
from test_acados_backend import _tiny_ocp

configure_logging(0)  # the command line's default: warnings, and the notices
for _ in range(2):
    ab.build_solver(_tiny_ocp(3.25), sys.argv[1])
print(json.dumps({}))
"""


def test_the_first_acados_build_is_said_once(tmp_path):
    from rampnet.control import acados as ab

    ok, why = ab.acados_available()
    if not ok:
        pytest.skip(f"acados unavailable: {why}")
    res = subprocess.run([sys.executable, "-c", _BUILD, str(tmp_path)], capture_output=True,
                         text=True, timeout=300, env=child_env(TESTS, OMP_NUM_THREADS="1"))
    assert res.returncode == 0, res.stderr[-3000:]
    said = [line for line in res.stderr.splitlines() if "building the acados solver" in line]
    # the build, not the cache hit after it, at the default verbosity
    assert said == [f"INFO rampnet.control.acados.build: building the acados solver for tiny "
                    f"(first use, ~15 s; cached in {tmp_path})"], res.stderr
