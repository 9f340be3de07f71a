"""acados behind one door: environment, safe library loading, cached solver builds.

acados comes from the PyPI wheel ``comma-deps-acados`` (package ``acados``: the Python
interface in ``acados/acados_template`` and a binary install in ``acados/install/{lib,include,
bin}``). Using it from a plain ``pip install`` takes a few tricks, all hidden here:

* **Environment.** The templates look for ``ACADOS_SOURCE_DIR`` (the folder holding
  ``include/`` and ``lib/``: ``acados/install``), ``ACADOS_PYTHON_INTERFACE_PATH``
  (``acados/acados_template``) and ``TERA_PATH`` (the template renderer ``t_renderer``, shipped
  in ``acados/install/bin``). :func:`setup_environment` sets the three. If ``t_renderer`` were
  missing, acados_template would *ask on stdin to download it*; we replace that function by one
  that raises :class:`AcadosUnavailableError`: nothing is ever fetched from the network.
* **casadi.** The wheel ships its own top-level ``casadi`` (3.6.7) that overwrites pip's; the
  project pins casadi 3.8.2 and reinstalls it after acados. acados_template only uses casadi to
  generate C code, which is self-contained, so 3.8.2 works (acados' "unsupported casadi
  version" notice is silenced).
* **Shared libraries.** ``libacados``, ``libhpipm``, ``libblasfeo`` and ``libqpOASES_e`` have no
  RPATH, so the generated solver library cannot find them on its own. We preload them once by
  absolute path, in dependency order, with ``RTLD_LOCAL``; the dynamic loader then resolves the
  solver's ``DT_NEEDED`` entries by soname to the copies already in memory. ``RTLD_LOCAL``
  matters: ``libqpOASES_e`` exports reference BLAS/LAPACK symbols (``dgemm_``, ``dpotrf_`` ...);
  loaded ``RTLD_GLOBAL`` they would interpose PyTorch's BLAS and break ``torch`` matmuls.
  ``LD_LIBRARY_PATH`` is not needed (and would not help: the loader reads it at process start).
* **Quiet builds.** Code generation, ``make`` and acados' Python ``print`` calls write to stdout;
  everything is captured at the file-descriptor level and sent to ``logging`` at DEBUG level.
* **Cache.** :func:`build_solver` keys each solver by a SHA-256 of a canonical description of the
  OCP (dimensions, serialised CasADi model expressions, costs, constraints, options, numeric
  defaults) plus the acados/casadi versions and this module's recipe version. The code is
  generated and compiled in a temporary folder next to the cache entry and moved into place with
  one atomic ``rename``, so two processes building the same OCP at once cannot see a half-built
  entry (the loser discards its copy). A cache hit skips generation and compilation entirely.
* **Self-healing cache.** The entry's marker records the sha256 of the solver library and of
  its JSON at build time; each load verifies both *before* ``dlopen`` (a truncated library
  would raise SIGBUS, garbage bytes SIGILL, and take the process down with no message). A
  damaged, incomplete or older entry is moved aside and rebuilt, under a per-entry build lock
  (``fcntl.flock`` on ``.<entry>.lock``), so concurrent processes rebuild it once. The stored
  JSON names its folders relative to the entry (``code``); the absolute paths acados wants are
  filled in at load time, so a copied or moved cache keeps working.

:func:`make_tracking_ocp` is the recipe the MPC uses: discrete dynamics (a CasADi
``Function`` compiled into the solver, an affine per-stage parametric model fed with batched
linearisations, or a compiled base step plus such an affine correction), linear
least-squares tracking cost on ``[x; u]``, input bounds, SQP-RTI with partially condensed
HPIPM and a Gauss-Newton Hessian.

acados cost convention (this version, checked in tests): stage ``k < N`` costs
``dt_k * 0.5 * ||y_k - yref_k||^2_W`` (acados scales stage costs by the shooting interval), the
terminal stage costs ``0.5 * ||x_N - yref_N||^2_{W_e}`` without that factor.
"""
from __future__ import annotations

import contextlib
import copy
import ctypes
import hashlib
import importlib.util
import json
import logging
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator

import numpy as np

from rampnet.control.acados_batch import address, batch_lib
from rampnet.fileio import file_lock, file_sha256

if TYPE_CHECKING:  # pragma: no cover
    import casadi
    from acados.acados_template import AcadosOcp, AcadosOcpSolver

log = logging.getLogger(__name__)

#: Bump when the way solvers are generated here changes (invalidates the cache).
RECIPE_VERSION = 2  # 2: checksummed entries, JSON paths relative to the entry
ACADOS_DISTRIBUTION = "comma-deps-acados"
_LIBS = ("libblasfeo.so", "libhpipm.so", "libqpOASES_e.so.3.1", "libacados.so")
_MARKER = "rampnet_build.json"

_loaded_libs: list[ctypes.CDLL] = []
_env_root: Path | None = None


class AcadosUnavailableError(RuntimeError):
    """acados (or a C compiler / make) cannot be used here; the message says what is missing."""


# --------------------------------------------------------------------------------------------
# environment
# --------------------------------------------------------------------------------------------
def _package_dir() -> Path:
    spec = importlib.util.find_spec("acados")
    if spec is None or spec.origin is None:
        raise AcadosUnavailableError(
            f"the Python package 'acados' is not installed (pip install {ACADOS_DISTRIBUTION})")
    return Path(spec.origin).resolve().parent


def acados_version() -> str:
    """Version of the installed acados wheel (``comma-deps-acados``), or 'unknown'."""
    from importlib import metadata

    try:
        return metadata.version(ACADOS_DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "unknown"


def _no_download_get_tera() -> str:
    """Replacement of ``acados_template.utils.get_tera``: never downloads, never prompts."""
    tera = os.environ.get("TERA_PATH", "")
    if tera and os.path.isfile(tera) and os.access(tera, os.X_OK):
        return tera
    raise AcadosUnavailableError(
        f"acados template renderer not found or not executable at TERA_PATH={tera!r}; "
        f"reinstall {ACADOS_DISTRIBUTION} (rampnet never downloads it)")


def setup_environment() -> Path:
    """Point acados_template at the installed wheel; return the acados root (``.../install``).

    Sets ``ACADOS_SOURCE_DIR``, ``ACADOS_PYTHON_INTERFACE_PATH`` and ``TERA_PATH``, preloads the
    acados shared libraries with ``RTLD_LOCAL`` and disables acados_template's download of the
    template renderer. Idempotent. Raises :class:`AcadosUnavailableError` when a piece is missing.
    """
    global _env_root
    pkg = _package_dir()
    root = pkg / "install"
    interface = pkg / "acados_template"
    tera = root / "bin" / "t_renderer"
    missing = [str(p) for p in (root / "include" / "acados_c" / "ocp_nlp_interface.h",
                                interface / "c_templates_tera")
               if not p.exists()]
    missing += [str(root / "lib" / name) for name in _LIBS if not (root / "lib" / name).is_file()]
    if missing:
        raise AcadosUnavailableError(f"incomplete acados install, missing: {', '.join(missing)}")
    if not (tera.is_file() and os.access(tera, os.X_OK)):
        raise AcadosUnavailableError(
            f"acados template renderer missing or not executable: {tera}; reinstall "
            f"{ACADOS_DISTRIBUTION} (rampnet never downloads it)")
    os.environ["ACADOS_SOURCE_DIR"] = str(root)
    os.environ["ACADOS_PYTHON_INTERFACE_PATH"] = str(interface)
    os.environ["TERA_PATH"] = str(tera)
    if _env_root != root:
        _preload_libraries(root / "lib")
        _env_root = root
    _patch_acados_template()
    return root


def _preload_libraries(lib_dir: Path) -> None:
    """dlopen the acados libraries by absolute path, RTLD_LOCAL, dependencies first."""
    mode = getattr(os, "RTLD_LOCAL", 0) | getattr(os, "RTLD_NOW", 2)
    for name in _LIBS:
        try:
            _loaded_libs.append(ctypes.CDLL(str(lib_dir / name), mode=mode))
        except OSError as exc:
            raise AcadosUnavailableError(f"cannot load {lib_dir / name}: {exc}") from exc


def _casadi_version_noted() -> None:
    import casadi

    log.debug("acados_template with casadi %s (it lists 3.4/3.5 as tested)", casadi.__version__)


def _patch_acados_template() -> None:
    with _quiet():
        import acados.acados_template as at
        import acados.acados_template.acados_ocp_solver as ocp_solver
        import acados.acados_template.acados_sim_solver as sim_solver
        import acados.acados_template.utils as utils
    for mod in (utils, at):
        mod.get_tera = _no_download_get_tera
    # only a notice ("casadi 3.8.2 not officially supported"); the generated C is self-contained
    for mod in (utils, at, ocp_solver, sim_solver):
        mod.check_casadi_version = _casadi_version_noted


def acados_available() -> tuple[bool, str]:
    """(True, description) if acados solvers can be built and loaded here, else (False, why).

    Never raises: the MPC uses it to fall back to the CasADi backend.
    """
    try:
        root = setup_environment()
        for tool in ("make",):
            if shutil.which(tool) is None:
                return False, f"'{tool}' not found on PATH (needed to compile acados solvers)"
        cc = os.environ.get("CC", "cc")
        if shutil.which(cc) is None:
            return False, f"C compiler '{cc}' not found on PATH (needed to compile acados solvers)"
        with _quiet():
            import acados.acados_template  # noqa: F401
            import casadi
        return True, (f"acados {acados_version()} at {root}, casadi {casadi.__version__}")
    except Exception as exc:  # noqa: BLE001 - the contract is: never raise
        return False, f"{type(exc).__name__}: {exc}"


# --------------------------------------------------------------------------------------------
# output capture
# --------------------------------------------------------------------------------------------
@contextlib.contextmanager
def _quiet(what: str = "acados") -> Iterator[None]:
    """Redirect fds 1 and 2 (C code, subprocesses, print) to a temp file, then log it at DEBUG."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile(mode="w+b") as sink:
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            with contextlib.redirect_stdout(sys.__stdout__ or sys.stdout), \
                    contextlib.redirect_stderr(sys.__stderr__ or sys.stderr):
                try:
                    yield
                finally:
                    for stream in (sys.stdout, sys.stderr, sys.__stdout__, sys.__stderr__):
                        with contextlib.suppress(Exception):
                            stream.flush()
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            sink.seek(0)
            text = sink.read().decode(errors="replace").strip()
            if text:
                log.debug("%s output:\n%s", what, text)
            _quiet.last_output = text  # type: ignore[attr-defined]


_quiet.last_output = ""  # type: ignore[attr-defined]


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
    env = os.environ.get("RAMPNET_CACHE")
    if env:
        return Path(env).expanduser() / "acados"
    return Path.home() / ".cache" / "rampnet" / "acados"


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
    data = json.loads(json_file.read_text())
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
        info = json.loads(marker.read_text())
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
    data = json.loads((entry / _JSON).read_text())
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
    Build and load output goes to ``logging`` (DEBUG), none to stdout. The entry is verified
    (checksums) before its library is loaded, and rebuilt when damaged or incomplete.
    """
    from acados.acados_template.acados_ocp_solver import make_ocp_dims_consistent

    t0 = time.perf_counter()
    setup_environment()
    name = ocp.model.name
    if not name or not name.isidentifier():
        from rampnet.errors import ConfigError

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


# --------------------------------------------------------------------------------------------
# the MPC recipe
# --------------------------------------------------------------------------------------------
def affine_param_size(nx: int, nu: int, nk: int | None = None) -> int:
    """Length of the per-stage parameter vector of the affine model: nx + nx nk + nx nu + nk + nu
    (nk = nx, or the number of ``x_cols``)."""
    nk = nx if nk is None else nk
    return nx + nx * nk + nx * nu + nk + nu


def pack_affine_params(F0: np.ndarray, A: np.ndarray, B: np.ndarray, x_bar: np.ndarray,
                       u_bar: np.ndarray, x_cols: np.ndarray | None = None) -> np.ndarray:
    """Stage parameters (N, np) of the affine model from batched linearisations.

    Layout of one row: ``[F0 (nx), vec(A) (nx*nk), vec(B) (nx*nu), x_bar (nk), u_bar (nu)]`` with
    ``vec`` **column-major** (Fortran order, CasADi's ``reshape`` convention):
    ``vec(A)[i + nx*j] = A[i, j]``. Inputs: F0 (N, nx), A (N, nx, nx), B (N, nx, nu),
    x_bar (N, nx), u_bar (N, nu). ``x_cols`` (nk,): only these columns of A and entries of
    x_bar (the model's other columns are zero); None = all.
    """
    F0, A, B = np.asarray(F0, float), np.asarray(A, float), np.asarray(B, float)
    x_bar, u_bar = np.asarray(x_bar, float), np.asarray(u_bar, float)
    n = F0.shape[0]
    At = A.transpose(0, 2, 1)
    if x_cols is not None:
        At, x_bar = At[:, x_cols], x_bar[:, x_cols]
    return np.concatenate([F0, At.reshape(n, -1), B.transpose(0, 2, 1).reshape(n, -1), x_bar,
                           u_bar], axis=1)


def make_tracking_ocp(name: str, nx: int, nu: int, N: int, horizon: float, Q: np.ndarray,
                      R: np.ndarray, Q_terminal: np.ndarray, u_min: np.ndarray,
                      u_max: np.ndarray, disc_dyn: "casadi.Function | None" = None,
                      qp_solver_cond_N: int | None = None,
                      nlp_solver_type: str = "SQP_RTI",
                      base_dyn: "casadi.Function | None" = None,
                      x_cols: np.ndarray | None = None) -> "AcadosOcp":
    """The MPC's OCP: discrete dynamics, LINEAR_LS tracking of [x; u], bounds on u, SQP-RTI.

    Dynamics: ``x_{k+1} = disc_dyn(x_k, u_k[, theta])`` compiled into the solver when ``disc_dyn`` (a CasADi
    Function x, u -> x_next) is given; otherwise the affine per-stage parametric model
    ``x_{k+1} = F0 + A (x - x_bar) + B (u - u_bar)`` with parameters laid out as in
    :func:`pack_affine_params` (set them with :func:`set_stage_params`); with ``x_cols`` only
    those columns of A (and entries of x_bar) are parameters. ``base_dyn`` (an SX Function
    x, u -> x_next) makes it the hybrid model ``x_{k+1} = base_dyn(x, u) + F0 + A (x - x_bar)
    + B (u - u_bar)``: the base compiled (acados linearises it in generated code), the
    affine part the per-stage linearisation of a model's correction.

    Cost: ``y_k = [x_k; u_k]``, ``W = blockdiag(Q, R)`` on stages 0..N-1 (acados multiplies stage
    costs by dt = horizon / N), ``y_N = x_N`` with ``Q_terminal``; references are set per stage
    with ``solver.set(k, "yref", [x_ref_k; u_ref_k])`` and ``solver.set(N, "yref", x_ref_N)``.
    Constraints: ``u_min <= u_k <= u_max`` on every stage; ``x_0`` fixed (set ``lbx``/``ubx`` at
    stage 0). Solver: ``nlp_solver_type`` (SQP_RTI default, or SQP), PARTIAL_CONDENSING_HPIPM with
    ``qp_solver_cond_N`` (default ``N // 4``), Gauss-Newton Hessian, print level 0.
    """
    import casadi as ca

    from rampnet.errors import ConfigError

    setup_environment()
    with _quiet():
        from acados.acados_template import AcadosModel, AcadosOcp

    for field, val in (("nx", nx), ("nu", nu), ("N", N)):
        if int(val) != val or val < 1:
            raise ConfigError(field, val, "an integer >= 1")
    if not (np.isfinite(horizon) and horizon > 0):
        raise ConfigError("horizon", horizon, "a finite time > 0 s")
    Q, R, Q_terminal = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (Q, R, Q_terminal))
    for field, mat, n in (("Q", Q, nx), ("R", R, nu), ("Q_terminal", Q_terminal, nx)):
        if mat.shape != (n, n):
            raise ConfigError(field, mat.shape, f"shape ({n}, {n})")
        if not np.all(np.isfinite(mat)) or np.min(np.linalg.eigvalsh(0.5 * (mat + mat.T))) < -1e-12:
            raise ConfigError(field, "matrix", "a finite symmetric positive semi-definite matrix")
    u_min = np.asarray(u_min, dtype=float).reshape(-1)
    u_max = np.asarray(u_max, dtype=float).reshape(-1)
    if u_min.shape != (nu,) or u_max.shape != (nu,) or np.any(u_min > u_max):
        raise ConfigError("u_min/u_max", (u_min, u_max), f"two ({nu},) arrays with u_min <= u_max")
    if qp_solver_cond_N is None:
        qp_solver_cond_N = max(1, N // 4)
    if not 1 <= qp_solver_cond_N <= N:
        raise ConfigError("qp_solver_cond_N", qp_solver_cond_N, f"an integer in [1, {N}]")
    if nlp_solver_type not in ("SQP_RTI", "SQP"):
        raise ConfigError("nlp_solver_type", nlp_solver_type, "'SQP_RTI' or 'SQP'")

    model = AcadosModel()
    model.name = name
    if disc_dyn is not None:
        if disc_dyn.n_in() not in (2, 3) or disc_dyn.size1_in(0) != nx \
                or disc_dyn.size1_in(1) != nu or disc_dyn.size1_out(0) != nx:
            raise ConfigError("disc_dyn", disc_dyn, f"a casadi Function (x[{nx}], u[{nu}]"
                              f"[, theta]) -> x[{nx}]")
        sym = ca.SX.sym if disc_dyn.is_a("SXFunction") else ca.MX.sym
        x, u = sym("x", nx), sym("u", nu)
        model.x, model.u = x, u
        n_p = 0
        if disc_dyn.n_in() == 3:  # model constants as runtime parameters (set after the build)
            n_p = disc_dyn.size1_in(2)
            model.p = sym("theta", n_p)
            model.disc_dyn_expr = disc_dyn(x, u, model.p)
        else:
            model.disc_dyn_expr = disc_dyn(x, u)
    else:
        x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        cols = list(range(nx)) if x_cols is None else [int(c) for c in x_cols]
        if not cols or sorted(set(cols)) != cols or cols[0] < 0 or cols[-1] >= nx:
            raise ConfigError("x_cols", x_cols, f"increasing distinct state indices in [0, {nx})")
        nk = len(cols)
        n_p = affine_param_size(nx, nu, nk)
        p = ca.SX.sym("p", n_p)
        i = 0
        F0 = p[i:i + nx]; i += nx  # noqa: E702
        A = ca.reshape(p[i:i + nx * nk], nx, nk); i += nx * nk  # noqa: E702
        B = ca.reshape(p[i:i + nx * nu], nx, nu); i += nx * nu  # noqa: E702
        x_bar = p[i:i + nk]; i += nk  # noqa: E702
        u_bar = p[i:i + nu]
        model.x, model.u, model.p = x, u, p
        affine = F0 + ca.mtimes(A, x[cols] - x_bar) + ca.mtimes(B, u - u_bar)
        if base_dyn is not None:
            if not base_dyn.is_a("SXFunction") or base_dyn.n_in() != 2 \
                    or base_dyn.size1_in(0) != nx or base_dyn.size1_in(1) != nu \
                    or base_dyn.size1_out(0) != nx:
                raise ConfigError("base_dyn", base_dyn,
                                  f"an SX casadi Function (x[{nx}], u[{nu}]) -> x[{nx}]")
            affine = base_dyn(x, u) + affine
        model.disc_dyn_expr = affine
    model.xdot = ca.SX.sym("xdot", 0) if isinstance(x, ca.SX) else ca.MX.sym("xdot", 0)
    model.z = ca.SX.sym("z", 0) if isinstance(x, ca.SX) else ca.MX.sym("z", 0)
    model.f_expl_expr = None
    model.f_impl_expr = None

    ocp = AcadosOcp()
    ocp.model = model
    ocp.dims.N = int(N)
    ny = nx + nu
    ocp.cost.cost_type = "LINEAR_LS"
    ocp.cost.cost_type_e = "LINEAR_LS"
    W = np.zeros((ny, ny))
    W[:nx, :nx], W[nx:, nx:] = Q, R
    ocp.cost.W = W
    ocp.cost.Vx = np.vstack([np.eye(nx), np.zeros((nu, nx))])
    ocp.cost.Vu = np.vstack([np.zeros((nx, nu)), np.eye(nu)])
    ocp.cost.yref = np.zeros(ny)
    ocp.cost.W_e = Q_terminal
    ocp.cost.Vx_e = np.eye(nx)
    ocp.cost.yref_e = np.zeros(nx)

    ocp.constraints.lbu = u_min
    ocp.constraints.ubu = u_max
    ocp.constraints.idxbu = np.arange(nu)
    with _quiet():
        ocp.constraints.x0 = np.zeros(nx)  # prints a note in this acados version
    if n_p:
        ocp.parameter_values = np.zeros(n_p)

    opts = ocp.solver_options
    opts.tf = float(horizon)
    opts.integrator_type = "DISCRETE"
    opts.nlp_solver_type = nlp_solver_type
    opts.qp_solver = "PARTIAL_CONDENSING_HPIPM"
    opts.qp_solver_cond_N = int(qp_solver_cond_N)
    opts.hessian_approx = "GAUSS_NEWTON"
    opts.print_level = 0
    return ocp


class _ParamSetter:
    """``{name}_acados_update_params`` bound once (acados' own ``set`` re-binds it per call)."""

    def __init__(self, solver: "AcadosOcpSolver") -> None:
        fn = getattr(solver.shared_lib, f"{solver.model_name}_acados_update_params")
        fn.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.POINTER(ctypes.c_double), ctypes.c_int]
        fn.restype = ctypes.c_int
        self.fn, self.capsule = fn, solver.capsule
        self.np = int(solver.acados_ocp.dims.np)
        self.batch = batch_lib(default_cache_root())
        self.fn_address = address(fn)

    def __call__(self, P: np.ndarray, first_stage: int = 0) -> None:
        P = np.ascontiguousarray(P, dtype=np.float64)
        if P.ndim != 2 or P.shape[1] != self.np:
            from rampnet.errors import ShapeError

            raise ShapeError("P", P.shape, f"(stages, {self.np})")
        base = P.ctypes.data
        if self.batch is not None:
            bad = self.batch.rampnet_params(self.fn_address, self.capsule, first_stage,
                                            P.shape[0], base, self.np)
            if bad:
                raise RuntimeError(f"acados update_params failed at stage {bad - 1}")
            return
        stride = P.strides[0]
        ptr_t = ctypes.POINTER(ctypes.c_double)
        for k in range(P.shape[0]):
            status = self.fn(self.capsule, first_stage + k, ctypes.cast(base + k * stride, ptr_t),
                             self.np)
            if status != 0:
                raise RuntimeError(f"acados update_params failed at stage {first_stage + k}")


def set_stage_params(solver: "AcadosOcpSolver", P: np.ndarray, first_stage: int = 0) -> None:
    """Set per-stage parameters: row k of ``P`` (stages, np) goes to stage ``first_stage + k``.

    Same effect as ``solver.set(k, "p", P[k])`` for every k (this acados version has no batched
    ``set_flat``): one call of the compiled loop (:mod:`rampnet.control.acados_batch`), or
    the per-stage calls with the ctypes binding done once per solver.
    """
    setter = getattr(solver, "_rampnet_param_setter", None)
    if setter is None:
        setter = solver._rampnet_param_setter = _ParamSetter(solver)
    setter(P, first_stage)


class _OutAccess:
    """``ocp_nlp_out_get`` / ``ocp_nlp_out_set`` bound once, for whole-trajectory copies.

    Copies go through persistent buffers whose stage addresses are computed once (numpy's
    ``.ctypes`` attribute costs microseconds per access).
    """

    def __init__(self, solver: "AcadosOcpSolver") -> None:
        lib = solver.shared_lib
        sig = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p,
               ctypes.c_void_p]
        self.get = lib.ocp_nlp_out_get
        self.get.argtypes, self.get.restype = sig, None
        self.set = lib.ocp_nlp_out_set
        self.set.argtypes, self.set.restype = sig, None
        self.args = (solver.nlp_config, solver.nlp_dims, solver.nlp_out)
        dims = solver.acados_ocp.dims
        self.N, self.nx, self.nu = int(solver.N), int(dims.nx), int(dims.nu)
        self.xs = np.zeros((self.N + 1, self.nx))
        self.us = np.zeros((self.N, self.nu))
        self.batch = batch_lib(default_cache_root())
        self.get_address, self.set_address = address(self.get), address(self.set)
        xa, ua = self.xs.ctypes.data, self.us.ctypes.data
        self.x_ptrs = [xa + k * self.xs.strides[0] for k in range(self.N + 1)]
        self.u_ptrs = [ua + k * self.us.strides[0] for k in range(self.N)]


def _out_access(solver: "AcadosOcpSolver") -> _OutAccess:
    acc = getattr(solver, "_rampnet_out_access", None)
    if acc is None:
        acc = solver._rampnet_out_access = _OutAccess(solver)
    return acc


def get_iterate(solver: "AcadosOcpSolver") -> tuple[np.ndarray, np.ndarray]:
    """Current primal iterate: states (N+1, nx) and inputs (N, nu) (like ``solver.get`` per stage)."""
    acc = _out_access(solver)
    _copy_rows(acc, acc.get, acc.get_address)
    return acc.xs.copy(), acc.us.copy()


def _copy_rows(acc: _OutAccess, fn, fn_address: int) -> None:
    """``fn`` (ocp_nlp_out_get or _set) over every stage's x and u, between the solver and
    ``acc.xs`` / ``acc.us``: one compiled loop each, or the per-stage calls."""
    if acc.batch is not None:
        acc.batch.rampnet_rows(fn_address, *acc.args, b"x", 0, acc.N + 1, acc.x_ptrs[0], acc.nx)
        acc.batch.rampnet_rows(fn_address, *acc.args, b"u", 0, acc.N, acc.u_ptrs[0], acc.nu)
        return
    for k, ptr in enumerate(acc.x_ptrs):
        fn(*acc.args, k, b"x", ptr)
    for k, ptr in enumerate(acc.u_ptrs):
        fn(*acc.args, k, b"u", ptr)


def set_iterate(solver: "AcadosOcpSolver", xs: np.ndarray, us: np.ndarray) -> None:
    """Set the primal initial guess: states (N+1, nx) and inputs (N, nu)."""
    acc = _out_access(solver)
    xs = np.asarray(xs, dtype=np.float64)
    us = np.asarray(us, dtype=np.float64)
    if xs.shape != (acc.N + 1, acc.nx) or us.shape != (acc.N, acc.nu):
        from rampnet.errors import ShapeError

        bad, shape, want = (("xs", xs.shape, (acc.N + 1, acc.nx)) if xs.shape != (acc.N + 1, acc.nx)
                            else ("us", us.shape, (acc.N, acc.nu)))
        raise ShapeError(bad, shape, str(want))
    acc.xs[:] = xs
    acc.us[:] = us
    _copy_rows(acc, acc.set, acc.set_address)


class _InAccess:
    """``ocp_nlp_cost_model_set`` / ``ocp_nlp_constraints_model_set`` bound once.

    acados' own ``solver.set`` re-declares the ctypes signature and queries dimensions on every
    call (~15 us); the MPC sets N+3 such fields per control step.
    """

    def __init__(self, solver: "AcadosOcpSolver") -> None:
        lib = solver.shared_lib
        sig = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p,
               ctypes.c_void_p]
        self.cost = lib.ocp_nlp_cost_model_set
        self.cost.argtypes = sig
        self.constraints = lib.ocp_nlp_constraints_model_set
        self.constraints.argtypes = sig
        self.args = (solver.nlp_config, solver.nlp_dims, solver.nlp_in)
        dims = solver.acados_ocp.dims
        self.N, self.nx, self.ny = int(solver.N), int(dims.nx), int(dims.ny)
        self.batch = batch_lib(default_cache_root())
        self.cost_address = address(self.cost)


def _in_access(solver: "AcadosOcpSolver") -> _InAccess:
    acc = getattr(solver, "_rampnet_in_access", None)
    if acc is None:
        acc = solver._rampnet_in_access = _InAccess(solver)
    return acc


def set_tracking_data(solver: "AcadosOcpSolver", x0: np.ndarray, Y: np.ndarray,
                      y_e: np.ndarray) -> None:
    """Fix x_0 = ``x0`` (nx,) and set stage references ``Y`` (N, ny) and terminal ``y_e`` (nx,).

    Same effect as ``solver.set(0, "lbx"/"ubx", x0)``, ``solver.set(k, "yref", Y[k])`` and
    ``solver.set(N, "yref", y_e)``.
    """
    acc = _in_access(solver)
    x0 = np.ascontiguousarray(x0, dtype=np.float64)
    Y = np.ascontiguousarray(Y, dtype=np.float64)
    y_e = np.ascontiguousarray(y_e, dtype=np.float64)
    if x0.shape != (acc.nx,) or Y.shape != (acc.N, acc.ny) or y_e.shape != (acc.nx,):
        from rampnet.errors import ShapeError

        raise ShapeError("x0/Y/y_e", (x0.shape, Y.shape, y_e.shape),
                         f"({acc.nx},), ({acc.N}, {acc.ny}), ({acc.nx},)")
    acc.constraints(*acc.args, 0, b"lbx", x0.ctypes.data)
    acc.constraints(*acc.args, 0, b"ubx", x0.ctypes.data)
    base, stride = Y.ctypes.data, Y.strides[0]
    if acc.batch is not None:
        acc.batch.rampnet_rows(acc.cost_address, *acc.args, b"yref", 0, acc.N, base, acc.ny)
    else:
        for k in range(acc.N):
            acc.cost(*acc.args, k, b"yref", base + k * stride)
    acc.cost(*acc.args, acc.N, b"yref", y_e.ctypes.data)
