"""Safe files: checksums over arrays and atomic writes (temp file in the target folder + rename).

:func:`atomic_write` is the one writer of every file rampnet produces (datasets, model files,
flight logs, figures, results, reports): a unique temporary name beside the target, fsync of
the file, one ``os.replace``, then fsync of the folder, so that neither a killed process nor a
power cut leaves half a file or loses the rename.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import IO, Iterator

import numpy as np

from rampnet.filekind import (MAX_JSON_DEPTH, READ_MAX_BYTES, SpecialFileError,  # noqa: F401
                              loads_json, open_regular, read_bytes, read_json, read_text)
from rampnet.errors import ConfigError


def arrays_sha256(*arrays: np.ndarray) -> str:
    """sha256 over dtype, shape and C-order bytes of each array, in order."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode())
        h.update(json.dumps(list(a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 (hex) of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open_regular(path, "file", None) as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def check_no_links(folder: str | os.PathLike, flag: str = "output folder") -> None:
    """Refuse an output ``folder`` that holds a symbolic link anywhere inside it (a planted
    ``results.jsonl -> elsewhere`` would make a sweep write, and its torn-line repair
    truncate, a file outside the folder): a ConfigError naming the link and its target.
    The folder itself may be a link (the user's choice of where it lives); a missing
    folder holds nothing. Nothing is followed while looking."""
    top = Path(folder)
    if not top.is_dir():
        return
    for root, dirs, files in os.walk(top, followlinks=False):
        for name in dirs + files:
            p = Path(root) / name
            if p.is_symlink():
                raise ConfigError(flag, str(folder), f"a folder without symbolic links inside "
                                  f"({p} -> {os.readlink(p)} would be followed out of it; "
                                  "replace it by the file itself or use another folder)")


def open_nofollow(path: str | os.PathLike, flags: int, mode: int = 0o666) -> int:
    """``os.open`` that never follows a symbolic link at ``path`` itself (O_NOFOLLOW): a
    link there raises OSError(ELOOP) with a message that names it."""
    import errno

    try:
        return os.open(path, flags | getattr(os, "O_NOFOLLOW", 0), mode)
    except OSError as exc:
        if exc.errno == errno.ELOOP or Path(path).is_symlink():
            raise OSError(errno.ELOOP, f"{path} is a symbolic link (to {os.readlink(path)}): "
                                       "rampnet does not write through links inside an output "
                                       "folder; replace it by the file itself") from None
        raise


@contextlib.contextmanager
def file_lock(folder: str | os.PathLike, name: str) -> Iterator[None]:
    """Exclusive lock ``folder/.name.lock`` across processes (blocks until free)."""
    import fcntl

    fd = os.open(Path(folder) / f".{name}.lock", os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        try:
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this host (owned by anyone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def die_with_parent(expected_parent: int | None = None) -> bool:
    """Make this process die (SIGKILL) when its parent does, whatever signal ends the parent
    (SIGKILL included): Linux ``prctl(PR_SET_PDEATHSIG)``. If the parent is already gone
    (it is no longer ``expected_parent``, default the parent at call time, or this process
    was re-parented), exit at once. Returns False where the platform has no such call (the
    caller then relies on :func:`watch_parent`). The signal is sent when the parent
    *thread* that forked this process ends."""
    import ctypes
    import signal
    import sys

    parent = os.getppid() if expected_parent is None else expected_parent
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) != 0:  # 1 = PR_SET_PDEATHSIG
            return False
    except (OSError, AttributeError):
        return False
    if os.getppid() != parent:  # the parent died before the call took effect
        os._exit(1)
    return True


def watch_parent(pid: int, interval_s: float = 0.5) -> None:
    """Exit this process (``os._exit``) as soon as process ``pid`` is gone: a daemon thread
    polls it every ``interval_s`` seconds. For a pool worker whose parent is a forkserver:
    the worker then ends with the main process even if the forkserver outlives it."""
    import threading
    import time

    def watch() -> None:
        while pid_alive(pid) and os.getppid() != 1:
            time.sleep(interval_s)
        os._exit(1)

    threading.Thread(target=watch, name=f"watch-parent-{pid}", daemon=True).start()


def current_umask() -> int:
    """The process's umask (read without changing it where /proc allows)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


def remove_stale_temps(path: str | os.PathLike) -> int:
    """Remove the temporary files of :func:`atomic_write` for ``path`` left by processes
    that no longer exist (killed mid-write: ``.NAME.PID.XXXX.tmp``); returns how many."""
    path = Path(path)
    n = 0
    head = f".{path.name}."
    try:
        candidates = [p for p in path.parent.iterdir()
                      if p.name.startswith(head) and p.name.endswith(".tmp")]
    except OSError:
        return 0
    for p in candidates:
        pid = p.name[len(head):].split(".", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not pid_alive(int(pid)):
            p.unlink(missing_ok=True)
            n += 1
    return n


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb", **open_kwargs) -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success it replaces ``path`` in one rename.

    ``mode`` "wb" or "w" (text: UTF-8 unless ``encoding`` is given; ``open_kwargs`` go to
    ``open``, e.g. ``newline=""`` for csv). A process killed mid-write leaves ``path`` as it
    was (never half a file) and no temporary file behind on an exception; the temporary file
    of a process killed mid-write (named with its pid) is removed by the next write of
    ``path``. The file gets the permissions of the umask (0666 & ~umask), as ``open`` would
    give it.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if "b" not in mode:
        open_kwargs.setdefault("encoding", "utf-8")
    remove_stale_temps(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.",
                               suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
        with os.fdopen(fd, mode, **open_kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        rename(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def rename(src: str | os.PathLike, dst: str | os.PathLike) -> None:
    """Move ``src`` to ``dst`` in one atomic step (replacing ``dst``; same folder or file
    system), made durable by an fsync of ``dst``'s folder. The one rename every writer and
    lock of rampnet goes through."""
    os.replace(src, dst)
    _fsync_dir(Path(dst).parent)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through :func:`atomic_write`; returns the path."""
    with atomic_write(path, "w") as fh:
        fh.write(text)
    return Path(path)


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (a no-op where folders cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)  # not a read: a folder opened to fsync it
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


#: why a value may be missing from a summary (the reason written beside its null)
NULL_REASONS = {
    "rmse": "no sample in the metric window (t >= metric_start)",
    "dtw": "no sample in the metric window (t >= metric_start)",
    "solve_ms_median": "no controller solve in the metric window",
    "solve_ms_p99": "no controller solve in the metric window",
    "solve_ms_mean": "no controller solve in the metric window",
    "rmse_pre_change": "no sample before the plant's change",
    "rmse_post_change": "no sample after the plant's change",
    "worst_transient": "no sample after the plant's change",
    "recovery_s": "not recovered by the end of the flight (or no pre-change error to "
                  "recover to, or the flight did not end ok)",
}
NULL_REASONS_KEY = "null_reasons"


def _strict(value, path: str, reasons: dict, known: dict):
    """``value`` with every non-finite float replaced by None; ``reasons[path]`` says why."""
    if isinstance(value, dict):
        return {k: _strict(v, f"{path}.{k}" if path else str(k), reasons, known)
                for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict(v, f"{path}[{i}]", reasons, known) for i, v in enumerate(value)]
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return _strict(value.tolist(), path, reasons, known)
    if isinstance(value, float) and not np.isfinite(value):
        reasons[path] = f"{value!r}: " + known.get(path.rsplit(".", 1)[-1], "undefined")
        return None
    return value


def strict_value(obj, reasons: dict | None = None):
    """``obj`` as strict JSON values: a dict gets every non-finite float replaced by None and
    ``null_reasons`` (path -> what it was and why) added, as :func:`json_text` writes it."""
    found: dict = {}
    clean = _strict(obj, "", found, {**NULL_REASONS, **(reasons or {})})
    if found and isinstance(clean, dict):
        clean[NULL_REASONS_KEY] = {**clean.get(NULL_REASONS_KEY, {}), **found}
    return clean


def restore_nonfinite(obj: dict) -> dict:
    """The inverse of :func:`strict_value` for a dict read back: every value named by a path
    of ``null_reasons`` (``a.b``, ``x[1]``) that is null gets its float back (nan, inf, -inf,
    from the reason's first word), and ``null_reasons`` is dropped."""
    import copy
    import re

    reasons = obj.get(NULL_REASONS_KEY)
    if not isinstance(reasons, dict):
        return obj
    out = copy.deepcopy({k: v for k, v in obj.items() if k != NULL_REASONS_KEY})
    for path, why in reasons.items():
        value = {"nan": float("nan"), "inf": float("inf"), "-inf": float("-inf")}.get(
            str(why).split(":", 1)[0])
        steps = [int(i) if i else k for k, i in re.findall(r"([^.\[\]]+)|\[(\d+)\]", str(path))]
        node = out
        for step in steps[:-1]:
            try:
                node = node[step]
            except (KeyError, IndexError, TypeError):
                node = None
                break
        if value is None or not steps or not isinstance(node, (dict, list)):
            continue
        try:
            if node[steps[-1]] is None:
                node[steps[-1]] = value
        except (KeyError, IndexError, TypeError):
            pass
    return out


def json_text(obj, *, indent: int | None = 2, sort_keys: bool = False,
              reasons: dict | None = None) -> str:
    """Strict JSON text of ``obj`` (RFC 8259: no NaN / Infinity, which strict parsers refuse),
    ending in a newline: every non-finite float becomes ``null`` and, when ``obj`` is a dict,
    ``obj["null_reasons"][path]`` says what it was and why it is missing (``reasons`` maps a
    key to its reason; default :data:`NULL_REASONS`). The one writer of rampnet's JSON files."""
    clean = strict_value(obj, reasons)
    return json.dumps(clean, indent=indent, sort_keys=sort_keys, allow_nan=False) + "\n"
