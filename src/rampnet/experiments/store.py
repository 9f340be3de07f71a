"""The results table of a sweep: one JSON line per finished task, and a lock on the folder.

* ``results.jsonl`` -- one row (a flat-ish dict) per finished task, appended with one checked
  ``write`` + ``fsync`` each, so a killed sweep loses nothing that finished. A write that
  stores less than the whole row (a full disk) is undone (the file truncated back) and raises
  ``OSError``; a torn last line left by a killed process is moved to ``results.jsonl.torn``
  before the next append (so the next row never lands on it) and ignored on read. Rows are
  keyed by the task's config hash; :func:`load_results` keeps the last row of each key, so a
  re-run never duplicates a row.
* Every row carries ``row_sha256`` (sha256 of its canonical JSON without that field): a row
  edited by hand, or with implausible numbers (negative or non-finite metrics), is read back
  as ``refused: ...`` -- never a number in the report, and re-run by the next sweep. A row also
  lists the files it wrote (``files``) and read (``inputs``) with their sha256;
  :func:`verify_files` finds a model swapped for another, or deleted, so that the sweep
  re-runs the tasks concerned instead of trusting them.
* ``results.csv`` -- the same rows as a table, rewritten at the end of a sweep.
* ``.lock`` -- ``pid hostname`` of the sweep that owns the folder. A second sweep on the same
  folder is refused (:class:`SweepLocked`); the lock of a process that no longer exists (same
  host) is taken over.
"""
from __future__ import annotations

import csv
import hashlib
import json
import logging
import math
import os
import socket
from pathlib import Path

from rampnet.errors import NORMAL_STOPS, ConfigError, RampnetError
from rampnet.fileio import (atomic_write, file_sha256, open_nofollow, open_regular, pid_alive,
                            read_text, rename, restore_nonfinite, strict_value)
from rampnet.flightlog import FlightLog
from rampnet.flightspec import reference_feasibility

log = logging.getLogger(__name__)

RESULTS_JSONL = "results.jsonl"
#: a sweep's flight folders, ``flights/KEY`` (sweep.flight_dir), and the files each holds
#: (written by flightspec.run_flight); a flown row records both in ``files``
FLIGHTS_DIR = "flights"
FLIGHT_FILES = ("flight.npz", "summary.json")
TORN_SUFFIX = ".torn"
ROW_CHECKSUM = "row_sha256"
#: metrics that, in an ``ok`` row, must be finite numbers in [0, METRIC_MAX] (else the row
#: is refused): m, m s, s
CHECKED_METRICS = ("rmse", "dtw", "train_s")
METRIC_MAX = 1e9
RESULTS_CSV = "results.csv"
LOCK_FILE = ".lock"

#: statuses of a task that is finished for good: a re-run skips it. Anything else
#: ("error: ...", "skipped: ...") is tried again by the next run.
FINAL_STATUSES = ("ok", "crashed", "infeasible")


def normal_stops() -> tuple[str, ...]:
    """``stop_reason`` values of a task that ended normally: ``completed`` (it returned) or
    a trainer's own stop rule (:data:`rampnet.errors.NORMAL_STOPS`)."""
    return ("completed",) + NORMAL_STOPS


def ended_normally(row: dict) -> bool:
    """The row says how its task ended (``stop_reason``) and that was normally."""
    return str(row.get("stop_reason", "")) in normal_stops()


def is_final(row: dict) -> bool:
    """A row a re-run may skip: a final status, reached by a task that ended normally."""
    return str(row.get("status", "")) in FINAL_STATUSES and ended_normally(row)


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
    return value  # a non-finite float: null + its reason on disk (fileio.strict_value)


def row_checksum(row: dict) -> str:
    """sha256 of the row's canonical JSON (sorted keys, no spaces), ``row_sha256`` left out."""
    body = {k: v for k, v in row.items() if k != ROW_CHECKSUM}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":"))
                          .encode()).hexdigest()


def file_digests(out_dir: str | os.PathLike, paths) -> dict[str, str]:
    """``{path relative to out_dir: sha256}`` of the regular files among ``paths``."""
    out = Path(out_dir)
    return {os.path.relpath(p, out): file_sha256(p) for p in map(Path, paths) if p.is_file()}


def _write_all(fd: int, data: bytes) -> int:
    return os.write(fd, data)


class ResultStore:
    """Append-only, crash-safe results of the sweep in ``out_dir``."""

    def __init__(self, out_dir: str | os.PathLike, name: str = RESULTS_JSONL) -> None:
        self.dir = Path(out_dir)
        self.name = name
        self.path = self.dir / name

    def append(self, row: dict) -> None:
        """Write one row durably: checksummed, one checked ``write``, ``fsync``. A torn tail
        is repaired first; a short write is undone and raises ``OSError``."""
        if "key" not in row:
            raise ValueError("a result row needs a 'key'")
        self.dir.mkdir(parents=True, exist_ok=True)
        row = strict_value(_jsonable(row))  # strict JSON: a NaN is null + its reason
        row[ROW_CHECKSUM] = row_checksum(row)
        data = (json.dumps(row, sort_keys=True, allow_nan=False) + "\n").encode()
        fd = open_nofollow(self.path, os.O_RDWR | os.O_APPEND | os.O_CREAT)
        try:
            size = self._repair_tail(fd)
            try:
                n = _write_all(fd, data)
                if n != len(data):
                    raise OSError(28, f"only {n} of {len(data)} bytes of a result row were "
                                      f"written to {self.path} (disk full?); the row is not "
                                      "stored")
                os.fsync(fd)
            except BaseException:
                try:  # never leave part of a row behind
                    os.ftruncate(fd, size)
                except OSError:
                    pass
                raise
        finally:
            os.close(fd)

    def _repair_tail(self, fd: int) -> int:
        """Cut a torn last line (no final newline) off, saving it to ``.torn``; new size."""
        size = os.fstat(fd).st_size
        if size == 0 or os.pread(fd, 1, size - 1) == b"\n":
            return size
        pos, tail = size, b""
        while pos > 0:
            start = max(0, pos - 65536)
            chunk = os.pread(fd, pos - start, start)
            nl = chunk.rfind(b"\n")
            if nl >= 0:
                tail = chunk[nl + 1:] + tail
                pos = start + nl + 1
                break
            tail, pos = chunk + tail, start
        tfd = open_nofollow(self.path.with_name(self.path.name + TORN_SUFFIX),
                            os.O_WRONLY | os.O_APPEND | os.O_CREAT)
        with os.fdopen(tfd, "ab") as fh:
            fh.write(tail + b"\n")
        os.ftruncate(fd, pos)
        log.warning("%s ended in a torn line (%d bytes, an interrupted write): moved to %s",
                    self.path, len(tail), self.path.name + TORN_SUFFIX)
        return pos

    def load(self) -> list[dict]:
        return load_results(self.dir, self.name)

    def by_key(self) -> dict[str, dict]:
        return {row["key"]: row for row in self.load()}

    def write_csv(self) -> Path:
        return write_csv(self.load(), self.dir / RESULTS_CSV)


#: what an ``ok`` row of each kind must hold (a row without it is refused and run again):
#: a flight its tracking metrics (RMSE in m, DTW in m)
REQUIRED = {"fly": ("rmse", "dtw")}
#: the fields of a flight row copied from its ``summary.json`` (compared on every resume)
FLIGHT_FIELDS = ("rmse", "dtw", "solve_ms_median", "solve_ms_p99", "solve_ms_mean", "failures",
                 "steps", "failures_total", "steps_total", "truncated", "status", "feasible",
                 "backend", "event")
#: largest summary.json read back, bytes
MAX_SUMMARY_BYTES = 1 << 20


def check_row(row: dict) -> str | None:
    """Why a stored row cannot be trusted (None: it can)."""
    if row.get(ROW_CHECKSUM) is None:
        return "no row checksum (written by an older rampnet, or edited)"
    if row.get(ROW_CHECKSUM) != row_checksum(row):
        return "row checksum mismatch (edited after it was written?)"
    if row.get("status") == "ok":
        for name in REQUIRED.get(str(row.get("kind")), ()):
            if row.get(name) is None or row.get(name) == {}:
                return f"no {name} (an ok {row.get('kind')} row must have one)"
        for name in CHECKED_METRICS:
            v = row.get(name)
            if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool)
                                      and math.isfinite(v) and 0 <= v <= METRIC_MAX):
                return f"implausible {name} = {v!r}"
    return None


def refused(row: dict, why: str) -> dict:
    """The row as the sweep and the report see an untrusted one: not final, no numbers."""
    keep = {k: row[k] for k in ("key", "kind", "deps", "experiments", "method", "trajectory",
                                "radius", "speed", "seed") if k in row}
    return {**keep, "status": f"refused: {why}", "stop_reason": "refused", "error": why}


def load_results(out_dir: str | os.PathLike, name: str = RESULTS_JSONL) -> list[dict]:
    """All result rows of the sweep in ``out_dir`` (file ``name``), one per key (the last one
    written wins), in the order their keys first appeared. Undecodable lines (a torn write)
    are skipped; a row that fails :func:`check_row` comes back as a ``refused: ...`` row."""
    import io

    path = Path(out_dir) / name
    if not os.path.lexists(path):
        return []
    rows: dict[str, dict] = {}
    bad = 0
    with io.TextIOWrapper(open_regular(path, "results table", None), encoding="utf-8",
                          errors="replace") as fh:  # a FIFO there is refused, never waited on
        for n, line in enumerate(fh, 1):
            line = line.strip()
            if not line:
                continue
            try:
                row = json.loads(line)
            except (json.JSONDecodeError, RecursionError):
                log.warning("%s line %d is not valid JSON (an interrupted write?): skipped",
                            path, n)
                continue
            if isinstance(row, dict) and isinstance(row.get("key"), str):
                why = check_row(row)  # the row as stored: its checksum covers null_reasons
                if why is not None:
                    bad += 1
                    row = refused(row, why)
                rows[row["key"]] = restore_nonfinite(row)  # NaN again, as it was appended
    if bad:
        log.warning("%s: %d row(s) refused (checksum or values); their tasks run again",
                    path, bad)
    return list(rows.values())


def verify_files(row: dict, out_dir: str | os.PathLike, cache: dict | None = None
                 ) -> str | None:
    """Why the files a row wrote or read are not the ones it recorded (None: they are)."""
    out = Path(out_dir)
    cache = {} if cache is None else cache
    for field in ("files", "inputs"):
        for rel, digest in (row.get(field) or {}).items():
            p = out / rel
            if rel not in cache:
                cache[rel] = file_sha256(p) if p.is_file() else None
            if cache[rel] is None:
                return f"{rel} is missing"
            if cache[rel] != digest:
                return f"{rel} is not the file this task {'wrote' if field == 'files' else 'used'}"
    return None


def _same(a, b) -> bool:
    """Equal as stored values: numbers by value (nan equals nan), anything else by value
    and type."""
    def number(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    if number(a) and number(b):
        return a == b or (math.isnan(a) and math.isnan(b))
    return type(a) is type(b) and a == b


def verify_artifacts(row: dict, out_dir: str | os.PathLike, recompute: bool = True
                     ) -> str | None:
    """Why a final flight row disagrees with its own flight files (None: it agrees): every
    field of :data:`FLIGHT_FIELDS` equal to ``flights/KEY/summary.json``'s, and with
    ``recompute`` the RMSE (m) and DTW recomputed from ``flight.npz``
    (:func:`rampnet.metrics.flight_metrics`) equal to the row's to 1e-9 relative. Rows of
    other kinds, and flights that were not flown (``infeasible``), have nothing to compare."""
    own = f"{FLIGHTS_DIR}/{row.get('key')}"  # where a sweep flies it (sweep.flight_dir)
    if (row.get("kind") == "fly" and row.get("status") == "infeasible"
            and os.path.lexists(Path(out_dir) / own / FLIGHT_FILES[1])):
        return f"status 'infeasible', but {own} holds a flown flight's summary"
    if row.get("kind") != "fly" or row.get("status") not in ("ok", "crashed"):
        return None
    recorded = {str(k) for k in (row.get("files") or {})}
    if row.get("path") not in (None, own):
        return f"path = {row.get('path')!r} is not its own flight folder {own}"
    missing = [n for n in FLIGHT_FILES if f"{own}/{n}" not in recorded]
    if missing:  # a flight row lacking the record of its files: it lacks its artifacts
        return (f"the row does not record its flight files ({', '.join(missing)} of {own} "
                "missing from 'files')")
    folder = Path(out_dir) / own
    summary_path = folder / FLIGHT_FILES[1]
    try:
        summary = json.loads(read_text(summary_path, summary_path.name, MAX_SUMMARY_BYTES))
    except (OSError, ValueError, RecursionError) as exc:
        return f"{os.path.relpath(summary_path, out_dir)} is unreadable ({exc})"
    if not isinstance(summary, dict):
        return f"{os.path.relpath(summary_path, out_dir)} is not a summary"
    nulls = summary.get("null_reasons") if isinstance(summary.get("null_reasons"), dict) else {}
    for name in FLIGHT_FIELDS:
        theirs = summary.get(name)
        if theirs is None and name in nulls:  # strict JSON: a NaN is written as null + why
            theirs = float("nan")
        if name in row and not _same(row.get(name), theirs):
            return (f"{name} = {row.get(name)!r} in the row but {summary.get(name)!r} in "
                    f"{os.path.relpath(summary_path, out_dir)}")
    if not recompute:
        return None
    # the metrics (DTW) add ~80 ms: paid by a run that measures a flight
    from rampnet.metrics import flight_metrics

    try:
        metrics = flight_metrics(FlightLog.load(folder / FLIGHT_FILES[0]))
    except Exception as exc:  # noqa: BLE001 - any unreadable log means: fly it again
        return f"{os.path.relpath(folder / 'flight.npz', out_dir)} is unreadable ({exc})"
    if metrics["status"] != row.get("status"):
        return (f"status = {row.get('status')!r} in the row but {metrics['status']!r} in "
                f"{os.path.relpath(folder / 'flight.npz', out_dir)}")
    for name in ("rmse", "dtw"):
        a, b = row.get(name), metrics[name]
        if not (isinstance(a, (int, float)) and (math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
                                                 or (math.isnan(a) and math.isnan(b)))):
            return (f"{name} = {a!r} in the row but {b!r} recomputed from "
                    f"{os.path.relpath(folder / 'flight.npz', out_dir)}")
    return None


def audit(row: dict, out_dir: str | os.PathLike, cache: dict | None = None,
          plan: dict | None = None) -> str | None:
    """Why a final row is not to be trusted given its files (None: it is): its kind and
    status (:func:`unprovable`, against ``plan``, ``{key: task dict}``, where known), the files
    it recorded (:func:`verify_files`) and, for a flight, its metrics against its own flight
    files (:func:`verify_artifacts`)."""
    return (unprovable(row, plan) or verify_files(row, out_dir, cache)
            or verify_artifacts(row, out_dir))


# ------------------------------------------------------------------ provable rows (issue 34)
#: the task kinds of a sweep, and the final statuses a row of each may have
TASK_KINDS = ("collect", "train", "fly", "latency")
FINAL_OF_KIND = {"collect": ("ok",), "train": ("ok",), "latency": ("ok",),
                 "fly": FINAL_STATUSES}
#: the kinds whose ``ok`` row must record the files it wrote
WRITES_FILES = ("collect", "train", "fly")
#: largest tasks.json read, bytes (a 3000-task plan is ~10 MB)
MAX_PLAN_BYTES = 256 << 20
UNVERIFIABLE = "unverifiable: "


def stable_hash(obj) -> str:
    """The key rule of sweep tasks: sha256 (16 hex digits) of canonical JSON."""
    blob = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def task_fields(kind: str, params: dict, labels: dict | None = None) -> dict:
    """The fields a row copies from its task (what the table and the report show of it)."""
    labels = labels or {}
    row: dict = {}
    if kind == "fly":
        s = params["spec"]
        row.update(method=s["controller"], trajectory=s["trajectory"], radius=s["radius"],
                   speed=s["speed"], seed=s["seed"], disturbances=s["disturbances"],
                   duration=s["duration"], model=params["model"])
    elif kind == "train":
        row.update(method=params["model"], seed=params["config"].get("seed", 0),
                   preset=labels.get("preset"), opts=labels.get("opts", {}),
                   data=params["data"])
    elif kind == "collect":
        row.update(seed=params["config"]["seed"])
    return row


def load_plan(out_dir: str | os.PathLike) -> dict[str, dict] | None:
    """``{key: task dict}`` of the sweep's ``tasks.json`` (None where there is none); a
    ConfigError names a plan that is not one (not a regular file, too large, not JSON, a
    task whose kind and params do not hash to its key)."""
    path = Path(out_dir) / "tasks.json"
    if not os.path.lexists(path):
        return None
    try:
        tasks = json.loads(read_text(path, "tasks.json", MAX_PLAN_BYTES))
    except (OSError, ValueError, RecursionError) as exc:
        raise ConfigError("tasks.json", str(path), f"the plan of a sweep ({exc})") from None
    if not isinstance(tasks, list):
        raise ConfigError("tasks.json", str(path), "the plan of a sweep (a JSON list of tasks)")
    plan = {}
    for n, t in enumerate(tasks):
        ok = (isinstance(t, dict) and t.get("kind") in TASK_KINDS
              and isinstance(t.get("params"), dict) and isinstance(t.get("deps", []), list)
              and t.get("key") == stable_hash({"kind": t.get("kind"), "params": t.get("params")}))
        if not ok:
            raise ConfigError("tasks.json", str(path), f"the plan of a sweep (task {n} is not a "
                              "task whose kind and params hash to its key)")
        plan[t["key"]] = t
    return plan


def unprovable(row: dict, plan: dict | None = None) -> str | None:
    """Why a final row cannot be proven to be its task's (None: it can): a kind that is no
    task kind, a status that is no final status of its kind, an ``ok`` row of a kind that
    writes files without the record of them; with the sweep's ``plan``: a key that is no
    planned task, a kind, dependencies or task fields (controller, reference, speed, ...)
    that are not its task's, and an ``infeasible`` flight whose reference is feasible."""
    kind, status = row.get("kind"), str(row.get("status", ""))
    if kind not in TASK_KINDS:
        return f"{UNVERIFIABLE}kind {kind!r} is none of {', '.join(TASK_KINDS)}"
    if status not in FINAL_OF_KIND[kind]:
        return (f"{UNVERIFIABLE}status {status[:60]!r} is not a final status of a {kind} task "
                f"({', '.join(FINAL_OF_KIND[kind])})")
    if kind in WRITES_FILES and status in ("ok", "crashed") and not row.get("files"):
        return (f"{UNVERIFIABLE}the row does not record its {'flight ' * (kind == 'fly')}"
                f"files (an {status} {kind} task writes some)")
    if plan is None:
        return None
    task = plan.get(row.get("key"))
    if task is None:
        return f"{UNVERIFIABLE}its key is no task of the sweep's plan (tasks.json)"
    if task["kind"] != kind:
        return f"{UNVERIFIABLE}kind {kind!r}, but its key is the key of a {task['kind']} task"
    if list(row.get("deps") or []) != list(task.get("deps") or []):
        return f"{UNVERIFIABLE}deps {row.get('deps')!r} are not its task's"
    for name, value in task_fields(kind, task["params"], task.get("labels")).items():
        if name in row and not _same(row[name], value) and not (
                isinstance(value, (list, dict)) and row[name] == value):
            return (f"{UNVERIFIABLE}{name} = {row[name]!r}, but its task has {value!r}")
    if kind == "fly" and status == "infeasible":
        try:
            feasible = reference_feasibility(task["params"]["spec"]).feasible
        except Exception as exc:  # noqa: BLE001 - a spec that does not build: cannot tell
            return f"{UNVERIFIABLE}its feasibility cannot be recomputed ({exc})"
        if feasible:
            return "status 'infeasible', but its reference is feasible for its airframe"
    return None


def audited_results(out_dir: str | os.PathLike) -> list[dict]:
    """:func:`load_results`, with every final row that fails :func:`audit` turned into a
    ``refused: ...`` row (what ``--report-only`` reports: never a number its files do not
    back)."""
    cache: dict = {}
    rows = []
    plan = load_plan(out_dir)
    for row in load_results(out_dir):
        why = audit(row, out_dir, cache, plan) if is_final(row) else None
        rows.append(row if why is None else refused(row, why))
    return rows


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


class SweepLock:
    """Exclusive ownership of a sweep (or flight) folder (``with SweepLock(dir): ...``)."""

    def __init__(self, out_dir: str | os.PathLike, what: str = "sweep") -> None:
        self.path = Path(out_dir) / LOCK_FILE
        self.held = False
        self.what = what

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
                        and not pid_alive(pid)):
                    self._take_over(pid)
                    continue
                who = f"process {pid} on {host}" if pid is not None else "another process"
                raise SweepLocked(
                    f"another {self.what} ({who}) is running on {self.path.parent}: wait for it, "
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
            rename(self.path, aside)
        except FileNotFoundError:
            return
        try:
            text = read_text(aside, "lock file", 4096).split()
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
            text = read_text(self.path, "lock file", 4096).split()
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
