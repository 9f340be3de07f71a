"""Cached, checksummed solver builds keyed by a canonical description of the OCP; see
:mod:`rampnet.control.acados`."""
from __future__ import annotations

import copy
import hashlib
import json
import logging
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rampnet.control.acados.env import (
    AcadosUnavailableError, _quiet, acados_version, setup_environment)
from rampnet import native
from rampnet.fileio import file_lock, file_sha256, read_text
from rampnet.errors import ConfigError

if TYPE_CHECKING:  # pragma: no cover
    from acados.acados_template import AcadosOcp, AcadosOcpSolver

log = logging.getLogger(__name__)

#: Bump when the way solvers are generated here changes (invalidates the cache).
RECIPE_VERSION = 2  # 2: checksummed entries, JSON paths relative to the entry
_MARKER = "rampnet_build.json"


# --------------------------------------------------------------------------------------------
# canonical description and cache
# --------------------------------------------------------------------------------------------
def _canonical(value: Any, model_symbols: list | None = None) -> Any:
    import casadi as ca

    if isinstance(value, (ca.SX, ca.MX)):
        if value.is_empty():
            return {"casadi_empty": list(value.shape)}
        if value.is_valid_input():
            return {"casadi_sym": str(value), "shape": list(value.shape)}
        if model_symbols:
            syms = [s for s in model_symbols if type(s) is type(value)]
            fn = ca.Function("expr", syms, [value])
            return {"casadi_fn": hashlib.sha256(fn.serialize().encode()).hexdigest(),
                    "shape": list(value.shape)}
        return {"casadi_str": hashlib.sha256(str(value).encode()).hexdigest()}
    if isinstance(value, ca.DM):
        return {"dm": np.asarray(value, dtype=float).tolist()}
    if isinstance(value, ca.Function):
        return {"casadi_fn": hashlib.sha256(value.serialize().encode()).hexdigest()}
    if isinstance(value, np.ndarray):
        return {"nd": value.astype(float).tolist() if value.dtype.kind in "fiub" else value.tolist(),
                "shape": list(value.shape)}
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, dict):
        return {str(k): _canonical(v, model_symbols) for k, v in sorted(value.items())}
    if isinstance(value, (list, tuple)):
        return [_canonical(v, model_symbols) for v in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return {"repr": repr(value)}


def _public_vars(obj: Any) -> dict:
    out = {}
    for key, val in vars(obj).items():
        name = key.split("__", 1)[-1] if key.startswith("_") else key
        out[name] = val
    return out


def describe_ocp(ocp: "AcadosOcp") -> dict:
    """A JSON-able canonical description of ``ocp`` (what :func:`build_solver` hashes)."""
    import casadi as ca

    model = ocp.model
    symbols = [s for s in (model.x, model.u, model.z, model.p, model.xdot)
               if isinstance(s, (ca.SX, ca.MX)) and not s.is_empty()]
    model_vars = {k: v for k, v in _public_vars(model).items()}
    root = setup_environment()
    return {
        "recipe": RECIPE_VERSION,
        "acados": acados_version(),
        "acados_root": str(root),
        "casadi": ca.__version__,
        "model": {k: _canonical(v, symbols) for k, v in sorted(model_vars.items())},
        "dims": _canonical(_public_vars(ocp.dims)),
        "cost": _canonical(_public_vars(ocp.cost)),
        "constraints": _canonical(_public_vars(ocp.constraints)),
        "solver_options": _canonical(_public_vars(ocp.solver_options)),
        "parameter_values": _canonical(np.asarray(ocp.parameter_values, dtype=float)),
    }


def ocp_hash(ocp: "AcadosOcp") -> str:
    text = json.dumps(describe_ocp(ocp), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def default_cache_root() -> Path:
    """The acados solver cache: ``acados`` in the rampnet build cache."""
    return native.default_cache_root() / "acados"


def _lib_path(entry: Path, model_name: str) -> Path:
    return entry / "code" / f"libacados_ocp_solver_{model_name}.so"


def _generate_and_compile(ocp: "AcadosOcp", workdir: Path, final: Path) -> None:
    from acados.acados_template import AcadosOcpSolver

    code = workdir / "code"
    ocp.code_export_directory = str(code)
    json_file = workdir / "acados_ocp_nlp.json"
    cwd = os.getcwd()
    try:
        with _quiet("acados code generation"):
            AcadosOcpSolver.generate(ocp, json_file=str(json_file))
            AcadosOcpSolver.build(str(code), with_cython=False, verbose=False)
        build_log = _quiet.last_output  # type: ignore[attr-defined]
    finally:
        os.chdir(cwd)
    if not _lib_path(workdir, ocp.model.name).is_file():
        # rerun make verbosely to get the compiler's message into the error
        import subprocess

        res = subprocess.run(["make", "ocp_shared_lib"], cwd=code, capture_output=True, text=True)
        raise AcadosUnavailableError(
            f"compiling the acados solver '{ocp.model.name}' failed (build folder {code}, "
            "removed):\n"
            f"{build_log}\n{res.stdout[-4000:]}\n{res.stderr[-4000:]}")
    # the JSON stores absolute paths; keep them relative to the entry (filled in at load)
    data = json.loads(read_text(json_file, "acados solver JSON"))
    data["code_export_directory"] = "code"
    data["json_file"] = "acados_ocp_nlp.json"
    json_file.write_text(json.dumps(data))


_JSON = "acados_ocp_nlp.json"


def verify_entry(entry: Path, name: str) -> str | None:
    """Why the cache ``entry`` cannot be loaded safely (None: its library and JSON are the
    files recorded at build, by sha256). Reads files only; nothing is loaded."""
    marker, lib, js = entry / _MARKER, _lib_path(entry, name), entry / _JSON
    if not entry.is_dir():
        return "missing"
    try:
        info = json.loads(read_text(marker, "acados cache marker", 1 << 20))
    except (OSError, ValueError) as exc:
        return f"marker {marker.name} unreadable ({type(exc).__name__})"
    if not isinstance(info, dict) or "so_sha256" not in info or "json_sha256" not in info:
        return "marker without checksums (an older cache entry)"
    for path, key in ((lib, "so_sha256"), (js, "json_sha256")):
        if not path.is_file():
            return f"{path.name} missing"
        if file_sha256(path) != info[key]:
            return f"{path.name} does not match its build checksum (damaged)"
    return None


def _move_aside(root: Path, entry: Path, name: str) -> None:
    """Remove ``entry`` (atomically renamed away first, so no reader sees it half deleted)."""
    if not entry.exists():
        return
    stale = Path(tempfile.mkdtemp(prefix=f".stale-{name}-", dir=root))
    try:
        os.rename(entry, stale / "entry")
    except OSError:
        pass
    shutil.rmtree(stale, ignore_errors=True)


def _load(ocp: "AcadosOcp", entry: Path) -> "AcadosOcpSolver":
    """Load a verified entry: its JSON with the absolute paths of here and now."""
    from acados.acados_template import AcadosOcpSolver

    root = setup_environment()
    data = json.loads(read_text(entry / _JSON, "acados solver JSON"))
    data["code_export_directory"] = str(entry / "code")
    data["acados_lib_path"] = str(root / "lib")
    data["acados_include_path"] = str(root / "include")
    ocp.code_export_directory = str(entry / "code")
    fd, tmp = tempfile.mkstemp(prefix="rampnet-acados-", suffix=".json")  # entry may be read-only
    try:
        data["json_file"] = tmp
        with os.fdopen(fd, "w") as fh:
            json.dump(data, fh)
        with _quiet("acados solver load"):
            return AcadosOcpSolver(ocp, json_file=tmp, build=False, generate=False,
                                   verbose=False)
    finally:
        Path(tmp).unlink(missing_ok=True)


def _build_entry(ocp: "AcadosOcp", root: Path, entry: Path, digest: str, name: str,
                 t0: float) -> None:
    """Generate and compile ``ocp`` in a temporary folder and move it to ``entry`` (a
    damaged entry there is moved aside first). Call with the entry's build lock held."""
    work = Path(tempfile.mkdtemp(prefix=f".build-{name}-{digest[:8]}-", dir=root))
    try:
        _generate_and_compile(ocp, work, entry)
        (work / _MARKER).write_text(json.dumps({
            "hash": digest, "model": name, "acados": acados_version(),
            "built_at": time.time(), "build_s": time.perf_counter() - t0,
            "so_sha256": file_sha256(_lib_path(work, name)),
            "json_sha256": file_sha256(work / _JSON)}))
        _move_aside(root, entry, name)
        try:
            os.rename(work, entry)
        except OSError as exc:
            raise AcadosUnavailableError(f"cannot store the acados solver in {entry}: {exc}; "
                                         "delete that folder and retry") from exc
    finally:
        shutil.rmtree(work, ignore_errors=True)


def build_solver(ocp: "AcadosOcp", cache_root: Path | str | None = None) -> "AcadosOcpSolver":
    """Build (or load from the cache) the acados solver of ``ocp``.

    The cache entry is ``cache_root/<model name>-<sha256 prefix>``; default ``cache_root`` is
    ``$RAMPNET_CACHE/acados`` or ``~/.cache/rampnet/acados``. The returned solver carries
    ``rampnet_cache_dir`` (Path), ``rampnet_cache_hit`` (bool) and ``rampnet_build_s`` (s).
    Build and load output goes to ``logging`` (a build's start at INFO, the rest at DEBUG),
    none to stdout. The entry is verified (checksums) before its library is loaded, and
    rebuilt when damaged or incomplete.
    """
    from acados.acados_template.acados_ocp_solver import make_ocp_dims_consistent

    t0 = time.perf_counter()
    setup_environment()
    name = ocp.model.name
    if not name or not name.isidentifier():
        raise ConfigError("ocp.model.name", name, "a C identifier (letters, digits, _)")
    digest = ocp_hash(ocp)
    root = Path(cache_root).expanduser() if cache_root is not None else default_cache_root()
    root.mkdir(parents=True, exist_ok=True)
    entry = root / f"{name}-{digest[:24]}"
    ocp = copy.deepcopy(ocp)  # acados mutates the OCP it generates; keep the caller's intact
    hit = verify_entry(entry, name) is None
    if not hit:
        with file_lock(root, entry.name):
            why = verify_entry(entry, name)  # another process may have built it meanwhile
            if why is not None:
                if why != "missing":
                    log.warning("acados cache entry %s: %s; rebuilding it", entry, why)
                # said at INFO, which the command line shows (cli.main): not 15 s of silence
                log.info("building the acados solver for %s (first use, ~15 s; cached in %s)",
                         name, root)
                _build_entry(ocp, root, entry, digest, name, t0)
            else:
                make_ocp_dims_consistent(ocp)
    else:
        make_ocp_dims_consistent(ocp)
    solver = _load(ocp, entry)
    solver.rampnet_cache_dir = entry
    solver.rampnet_cache_hit = hit
    solver.rampnet_build_s = time.perf_counter() - t0
    log.debug("acados solver %s %s in %.3f s", name, "loaded" if hit else "built",
              solver.rampnet_build_s)
    return solver


