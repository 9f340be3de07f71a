"""The results table of a sweep: one JSON line per finished task, and a lock on the folder.

* ``results.jsonl`` -- one row (a flat-ish dict) per finished task, appended with one
  ``write`` + ``fsync`` each, so a killed sweep loses nothing that finished. A torn last line
  (the process died mid-write) is ignored on read. Rows are keyed by the task's config hash;
  :func:`load_results` keeps the last row of each key, so a re-run never duplicates a row.
* ``results.csv`` -- the same rows as a table, rewritten at the end of a sweep.
* ``.lock`` -- ``pid hostname`` of the sweep that owns the folder. A second sweep on the same
  folder is refused (:class:`SweepLocked`); the lock of a process that no longer exists (same
  host) is taken over.
"""
from __future__ import annotations

import csv
import json
import logging
import math
import os
import socket
from pathlib import Path

from rampnet.errors import RampnetError
from rampnet.fileio import atomic_write

log = logging.getLogger(__name__)

RESULTS_JSONL = "results.jsonl"
RESULTS_CSV = "results.csv"
LOCK_FILE = ".lock"

#: statuses of a task that is finished for good: a re-run skips it. Anything else
#: ("error: ...", "skipped: ...") is tried again by the next run.
FINAL_STATUSES = ("ok", "crashed", "infeasible")


def is_final(row: dict) -> bool:
    return str(row.get("status", "")) in FINAL_STATUSES


class SweepLocked(RampnetError):
    """Another live sweep owns the output folder."""


def _jsonable(value):
    """Plain JSON types (numpy scalars and arrays, tuples, paths converted)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return _jsonable(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return value  # json writes NaN / Infinity, Python reads them back
    return value


class ResultStore:
    """Append-only, crash-safe results of the sweep in ``out_dir``."""

    def __init__(self, out_dir: str | os.PathLike) -> None:
        self.dir = Path(out_dir)
        self.path = self.dir / RESULTS_JSONL

    def append(self, row: dict) -> None:
        """Write one row durably (one ``write`` and ``fsync``)."""
        if "key" not in row:
            raise ValueError("a result row needs a 'key'")
        self.dir.mkdir(parents=True, exist_ok=True)
        line = json.dumps(_jsonable(row), sort_keys=True) + "\n"
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, line.encode())
            os.fsync(fd)
        finally:
            os.close(fd)

    def load(self) -> list[dict]:
        return load_results(self.dir)

    def by_key(self) -> dict[str, dict]:
        return {row["key"]: row for row in self.load()}

    def write_csv(self) -> Path:
        return write_csv(self.load(), self.dir / RESULTS_CSV)


def load_results(out_dir: str | os.PathLike) -> list[dict]:
    """All result rows of the sweep in ``out_dir``, one per key (the last one written wins),
    in the order their keys first appeared. Undecodable lines (a torn write) are skipped."""
    path = Path(out_dir) / RESULTS_JSONL
    if not path.exists():
        return []
    rows: dict[str, dict] = {}
    with path.open("r", encoding="utf-8") as fh:
        for n, line in enumerate(fh, 1):
            line = line.strip()
            if not line:
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                log.warning("%s line %d is not valid JSON (an interrupted write?): skipped",
                            path, n)
                continue
            if isinstance(row, dict) and "key" in row:
                rows[row["key"]] = row
    return list(rows.values())


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, (dict, list)):
        return json.dumps(value, sort_keys=True)
    return str(value)


def write_csv(rows: list[dict], path: str | os.PathLike) -> Path:
    """``rows`` as a CSV table (columns: the union of the rows' keys, nested values as JSON)."""
    path = Path(path)
    first = ["key", "kind", "experiments", "method", "trajectory", "radius", "speed", "seed",
             "status", "rmse", "dtw", "train_s", "wall_s", "error"]
    seen = {c for r in rows for c in r}
    columns = [c for c in first if c in seen] + sorted(seen - set(first))
    with atomic_write(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for r in rows:
            writer.writerow([_cell(r.get(c)) for c in columns])
    return path


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


class SweepLock:
    """Exclusive ownership of a sweep folder (``with SweepLock(dir): ...``)."""

    def __init__(self, out_dir: str | os.PathLike) -> None:
        self.path = Path(out_dir) / LOCK_FILE
        self.held = False

    def acquire(self) -> "SweepLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        me = f"{os.getpid()} {socket.gethostname()}\n"
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                owner = self._owner()
                if owner is None:  # unreadable / empty: being written right now, or junk
                    pid, host = None, None
                else:
                    pid, host = owner
                if (pid is not None and pid != os.getpid() and host == socket.gethostname()
                        and not _pid_alive(pid)):
                    self._take_over(pid)
                    continue
                who = f"process {pid} on {host}" if pid is not None else "another process"
                raise SweepLocked(
                    f"another sweep ({who}) is running on {self.path.parent}: wait for it, "
                    f"or use another --out; if it is dead, remove {self.path}") from None
            with os.fdopen(fd, "w") as fh:
                fh.write(me)
                fh.flush()
                os.fsync(fh.fileno())
            self.held = True
            return self
        raise SweepLocked(f"could not take the lock {self.path}")

    def _take_over(self, dead_pid: int) -> None:
        """Remove the stale lock of ``dead_pid`` -- and only that one: it is first renamed
        aside (atomic), and put back if a live sweep had replaced it meanwhile."""
        aside = self.path.with_name(f"{LOCK_FILE}.stale.{os.getpid()}")
        try:
            os.replace(self.path, aside)
        except FileNotFoundError:
            return
        try:
            text = aside.read_text().split()
            if text and text[0] != str(dead_pid):  # not the stale one: restore it
                try:
                    os.link(aside, self.path)
                except FileExistsError:
                    pass
            else:
                log.warning("took over the stale lock of dead process %d on %s", dead_pid,
                            self.path.parent)
        finally:
            aside.unlink(missing_ok=True)

    def _owner(self) -> tuple[int, str] | None:
        try:
            text = self.path.read_text().split()
            return int(text[0]), text[1] if len(text) > 1 else ""
        except (OSError, ValueError, IndexError):
            return None

    def release(self) -> None:
        if self.held:
            owner = self._owner()
            if owner is not None and owner[0] == os.getpid():
                self.path.unlink(missing_ok=True)
            self.held = False

    def __enter__(self) -> "SweepLock":
        return self.acquire()

    def __exit__(self, *exc) -> bool:
        self.release()
        return False
