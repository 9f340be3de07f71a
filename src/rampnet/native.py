"""Small C sources compiled once per source version into a cache, and loaded with ctypes.

The helpers of the closed loop that are a few C loops (the acados per-stage loops,
``control/acados/batch``; the PINN network pass, ``models/pinn_kernel``) are built with the
system C compiler (``$CC``, default ``cc``) into ``cache_root``: the shared library is named
by the digest of its source and flags, written atomically under a lock (parallel workers
build it once) and verified against its checksum on every load. A caller that gets an
error keeps its Python path; building never runs at import. Sources kept as ``.c`` files of a
package (package data, compiled with warnings on in the tests) are read by
:func:`package_sources`.
"""
from __future__ import annotations

import functools
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from importlib import resources
from pathlib import Path
from typing import Callable

from rampnet.fileio import (atomic_write, atomic_write_text, file_lock, file_sha256, read_bytes,
                            read_text)


def default_cache_root() -> Path:
    """The rampnet build cache: ``$RAMPNET_CACHE`` or ``~/.cache/rampnet``. RuntimeError where
    the home folder does not exist: it is never made (``HOME=/a/b/c`` made all of ``/a/b/c``);
    the command line then flies with CasADi (``--backend auto``, a warning) or refuses
    (``--backend acados``), naming ``RAMPNET_CACHE``."""
    env = os.environ.get("RAMPNET_CACHE")
    if env:
        return Path(env).expanduser()
    home = Path.home()
    if not home.is_dir():
        raise RuntimeError(f"the home folder {home} does not exist (HOME), and rampnet does "
                           "not make it; RAMPNET_CACHE names another cache folder")
    return home / ".cache" / "rampnet"


def source_digest(source: str, flags: tuple[str, ...] = ()) -> str:
    """The 16-hex-digit name of a build of ``source`` with ``flags``."""
    return hashlib.sha256("\0".join((source, *flags)).encode()).hexdigest()[:16]


def compiled_library(source: str, stem: str, root: Path,
                     flags: tuple[str, ...] = ("-O2",)) -> Path:
    """The shared library ``root/{stem}-{digest}.so`` of the C ``source`` (built on first
    use with ``$CC {flags} -shared -fPIC``, verified by its checksum on every call).
    Raises RuntimeError where no compiler is found or the build fails."""
    root.mkdir(parents=True, exist_ok=True)
    name = f"{stem}-{source_digest(source, flags)}"
    lib, sha = root / f"{name}.so", root / f"{name}.sha256"
    with file_lock(root, name):
        if lib.is_file() and sha.is_file() \
                and read_text(sha, "checksum file", 4096).strip() == file_sha256(lib):
            return lib
        cc = os.environ.get("CC", "cc")
        if shutil.which(cc) is None:
            raise RuntimeError(f"C compiler '{cc}' not found")
        with tempfile.TemporaryDirectory(dir=root, prefix=f".{name}-") as tmp:
            src, out = Path(tmp) / f"{stem}.c", Path(tmp) / f"{stem}.so"
            src.write_text(source)
            res = subprocess.run([cc, *flags, "-shared", "-fPIC", "-o", str(out), str(src)],
                                 capture_output=True, text=True)
            if res.returncode != 0 or not out.is_file():
                raise RuntimeError(f"{cc} failed: {res.stderr[-2000:]}")
            with atomic_write(lib) as fh:
                fh.write(read_bytes(out, "compiled library", None))
        atomic_write_text(sha, file_sha256(lib) + "\n")
    return lib


#: (cache folder, $CC, source digest) -> what :func:`load_compiled` loaded, or why it failed
_loaded: dict[tuple, object] = {}
_failed: dict[tuple, str] = {}


def _key(source: str, stem: str, flags: tuple[str, ...]) -> tuple[tuple, Path | None,
                                                                   Exception | None]:
    """(the memo key of a build here, its cache folder or None, why there is none)."""
    cc = os.environ.get("CC", "cc")
    try:
        root = default_cache_root()
    except RuntimeError as exc:  # no cache folder: nothing can be built
        return ("", cc, stem), None, exc
    return (str(root), cc, source_digest(source, flags)), root, None


def load_compiled(source: str, stem: str, load: Callable[[Path], object],
                  flags: tuple[str, ...] = ("-O2",), what: str = "compiled code",
                  log: logging.Logger | None = None, level: int = logging.INFO,
                  instead: str = "the Python path runs"):
    """``load(library path)`` of the C ``source`` built by :func:`compiled_library` into the
    :func:`default_cache_root`, or None where it cannot be built or loaded (the reason logged
    once at ``level`` on ``log``, "WHAT not available (REASON); INSTEAD"; :func:`failure`
    returns it). Both are remembered per process for the cache folder, ``$CC`` and the
    source's digest, so a failure under one environment (a missing compiler, a HOME that
    does not exist) never stops a build under another."""
    key, root, exc = _key(source, stem, flags)
    if key in _loaded:
        return _loaded[key]
    if key in _failed:
        return None
    try:
        if exc is not None:
            raise exc
        _loaded[key] = load(compiled_library(source, stem, root, flags))
    except Exception as err:  # noqa: BLE001 - any build or load failure: the caller's path
        _failed[key] = f"{type(err).__name__}: {err}"
        (log or logging.getLogger(__name__)).log(level, "%s not available (%s); %s", what,
                                                 _failed[key][:300], instead)
        return None
    return _loaded[key]


def failure(source: str, stem: str, flags: tuple[str, ...] = ("-O2",)) -> str | None:
    """Why :func:`load_compiled` of this source gave None here (None: loaded, or not tried
    under this environment)."""
    return _failed.get(_key(source, stem, flags)[0])


@functools.lru_cache(maxsize=64)
def package_sources(package: str, *names: str) -> str:
    """The text of the package data files ``names`` (paths relative to ``package``, e.g.
    ``"c/window.c"``), joined in order into one C source; read once per process (package
    data does not change while it runs; every compiled helper asks for its source each time
    it is built, to key :func:`load_compiled`)."""
    root = resources.files(package)  # package data: importlib's reader, never a user's path
    return "\n".join(root.joinpath(name).read_text(encoding="utf-8")  # package data:
                     for name in names)


__all__ = ["compiled_library", "default_cache_root", "failure", "load_compiled", "package_sources",
           "source_digest"]
