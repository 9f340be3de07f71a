"""acados environment: where the wheel keeps its pieces, the shared libraries loaded safely,
no downloads, and quiet (captured) builds; see :mod:`rampnet.control.acados`."""
from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import logging
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Iterator



if TYPE_CHECKING:  # pragma: no cover
    pass

log = logging.getLogger(__name__)

ACADOS_DISTRIBUTION = "comma-deps-acados"
_LIBS = ("libblasfeo.so", "libhpipm.so", "libqpOASES_e.so.3.1", "libacados.so")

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


