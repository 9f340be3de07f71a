"""Run a list of tasks, dependencies first, on local processes or on Ray; resumable.

:func:`run_sweep` is the one scheduler: it takes the lock of the output folder, loads the
rows already there (tasks with a final status are not run again), then keeps up to
``workers`` tasks in flight, starting a task once every task it depends on has a row. Each
finished task's row is appended to ``results.jsonl`` (fsync'd) the moment it arrives, so a
killed sweep loses only the tasks in flight. Executors:

* ``local`` -- a :class:`concurrent.futures.ProcessPoolExecutor` (forkserver, else spawn
  context) with ``workers`` processes; ``workers=0`` runs the tasks in this process (serial;
  handy for debugging).
* ``ray`` -- every task a ``ray.remote`` task; ``ray.init(address=...)`` for a cluster (the
  output folder must then be on a file system every node sees), else a local Ray instance
  with ``num_cpus=workers``. Needs ``pip install 'rampnet[ray]'``.
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging
import multiprocessing
import os
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from rampnet.errors import THREADS_MAX, ConfigError, RampnetError, check_threads
from rampnet.fileio import check_no_links, die_with_parent, watch_parent
from rampnet.experiments.store import ResultStore, SweepLock, audit, is_final, load_plan
from rampnet.experiments.sweep import Task, run_task
from rampnet.progress import progress as progress_of
from rampnet.warnsummary import said_once
from rampnet.blas import limit_threads
from rampnet.reaper import start_reaper

log = logging.getLogger(__name__)

EXECUTORS = ("local", "ray")
#: times Ray runs a task again when its node or worker died under it (--executor ray)
RAY_MAX_RETRIES = 3
#: seconds a sweep waits for a finished task before it may say it is still working
HEARTBEAT_S = 5.0


@dataclass
class SweepResult:
    """What one :func:`run_sweep` call did."""

    total: int
    already_done: int
    ran: int
    statuses: Counter = field(default_factory=Counter)
    wall_s: float = 0.0
    stopped: str = ""
    #: the warnings of the tasks run, each distinct one once with its count of tasks
    #: (:func:`rampnet.warnsummary.said_once`; logged once at the sweep's end), or None
    warnings: str | None = None

    def line(self) -> str:
        st = ", ".join(f"{n} {s}" for s, n in sorted(self.statuses.items()))
        return (f"{self.total} tasks: {self.already_done} already done, {self.ran} run "
                f"({st or 'none'}) in {self.wall_s:.1f} s" + (f"; {self.stopped}" if self.stopped
                                                               else ""))


def default_workers() -> int:
    return max(1, min(os.cpu_count() or 1, 8))


def unique_tasks(tasks) -> list[Task]:
    """``tasks`` with duplicates (same key) removed, first occurrence kept; checks deps."""
    seen: dict[str, Task] = {}
    for t in tasks:
        seen.setdefault(t.key, t)
    for t in seen.values():
        for d in t.deps:
            if d not in seen:
                raise ValueError(f"task {t.describe()} depends on {d}, which is not in the sweep")
    return list(seen.values())


class _Inline:
    """Runs each task at submit time in this process (``workers=0``)."""

    def submit(self, fn, *args):
        fut = cf.Future()
        try:
            fut.set_result(fn(*args))
        except BaseException as exc:  # noqa: BLE001
            if isinstance(exc, KeyboardInterrupt):
                raise
            fut.set_exception(exc)
        return fut

    def shutdown(self, **kw):
        pass


def _callers_context() -> tuple[dict, list]:
    """The caller's ``RAMPNET_*`` variables and ``sys.path`` now: a worker takes them at its
    start (:func:`_worker_init`), since the forkserver it is forked from keeps the ones of
    its own start, the first sweep of the process (a trainer named by
    ``RAMPNET_TRAIN_MODEL`` after that sweep, or a module path added since, was unseen)."""
    return ({k: v for k, v in os.environ.items() if k.startswith("RAMPNET_")}, list(sys.path))


def _worker_init(threads: int, main_pid: int | None = None,
                 context: tuple[dict, list] | None = None) -> None:
    # a worker ends with the sweep whatever signal ends it (SIGKILL included): with its
    # parent (the forkserver) by PR_SET_PDEATHSIG, and with the main process by a watch
    if main_pid is not None:
        die_with_parent()
        watch_parent(main_pid)
    if context is not None:  # the caller's RAMPNET_* and sys.path, not the forkserver's
        env, path = context
        for var in [k for k in os.environ if k.startswith("RAMPNET_") and k not in env]:
            del os.environ[var]
        os.environ.update(env)
        sys.path[:] = path
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(threads)

    global _LIMITER
    _LIMITER = limit_threads(threads)


_LIMITER = None


def _mp_context():
    methods = multiprocessing.get_all_start_methods()
    if "forkserver" not in methods:
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    # the forkserver imports rampnet.deathsig: it dies with this process (PR_SET_PDEATHSIG)
    ctx.set_forkserver_preload(["__main__", "rampnet.deathsig"])
    return ctx


class _LocalBackend:
    def __init__(self, workers: int, threads: int) -> None:
        self.workers, self.threads = workers, threads
        self.pool = self._new_pool()

    def _new_pool(self):
        if self.workers == 0:
            return _Inline()
        return cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=_mp_context(),
                                      initializer=_worker_init,
                                      initargs=(self.threads, os.getpid(),
                                                _callers_context()))

    @property
    def slots(self) -> int:
        return max(1, self.workers)

    def submit(self, task: Task, out_dir: str, dep_rows: dict):
        return self.pool.submit(run_task, task, out_dir, dep_rows, self.threads)

    def wait(self, futures, timeout: float | None = None):
        done, _ = cf.wait(futures, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return done

    def result(self, fut):
        return fut.result()

    def restart(self) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)
        self.pool = self._new_pool()

    def close(self, cancel: bool = False) -> None:
        procs = getattr(self.pool, "_processes", None)
        procs = list(procs.values()) if cancel and isinstance(procs, dict) else []
        self.pool.shutdown(wait=not cancel, cancel_futures=cancel)
        for p in procs:  # an interrupted sweep does not wait for the tasks in flight
            if p.is_alive():
                p.terminate()
        for p in procs:  # ... but for them to be gone, so that nothing outlives the sweep
            p.join(timeout=10)
        manager = getattr(self.pool, "_executor_manager_thread", None)
        if cancel and manager is not None:  # let the pool's thread finish before exit: it
            manager.join(timeout=10)        # otherwise races the interpreter's shutdown


def _ray_module():
    try:
        import ray
    except ImportError:
        raise RampnetError("--executor ray needs Ray: pip install 'rampnet[ray]' "
                           "(or pip install ray)") from None
    return ray


class _RayBackend:
    def __init__(self, workers: int, threads: int, address: str | None) -> None:
        ray = self.ray = _ray_module()
        self.workers, self.threads = max(1, workers), threads
        self.started_here, self.reaper = False, None
        if not ray.is_initialized():
            if address:
                ray.init(address=address, log_to_driver=False)
            else:  # a local Ray of this process: its processes end with it, SIGKILL too
                self.reaper = start_reaper()
                # "local": a new Ray of its own, never one that runs here already (without
                # it ray.init joins the machine's running cluster and refuses num_cpus)
                ray.init(address="local", num_cpus=self.workers, include_dashboard=False,
                         log_to_driver=False, configure_logging=False)
            self.started_here = True
        # a task lost with its node or worker process (a system failure) runs again
        # elsewhere; a task's own exception is its row (run_task catches it), never retried
        self.remote = ray.remote(num_cpus=1, max_retries=RAY_MAX_RETRIES)(run_task)

    @property
    def slots(self) -> int:
        if self.started_here:
            return self.workers
        return max(1, int(self.ray.cluster_resources().get("CPU", self.workers)))

    def submit(self, task: Task, out_dir: str, dep_rows: dict):
        return self.remote.remote(task, out_dir, dep_rows, self.threads)

    def wait(self, futures, timeout: float | None = None):
        ready, _ = self.ray.wait(list(futures), num_returns=1, timeout=timeout)
        return ready

    def result(self, ref):
        return self.ray.get(ref)

    def restart(self) -> None:
        pass

    def close(self, cancel: bool = False) -> None:
        if self.started_here:
            self.ray.shutdown()
        if self.reaper is not None:  # ended normally: nothing left to reap
            self.reaper.terminate()
            self.reaper.wait(timeout=10)
            self.reaper = None


def trusted_results(previous: dict[str, dict], out: Path, reasons: dict | None = None,
                    plan: dict | None = None) -> dict[str, dict]:
    """The stored rows a re-run may skip: final, provably their task's (``plan``: ``{key:
    task dict}``; kind, fields and status, :func:`~rampnet.experiments.store.unprovable`),
    their recorded files intact, a flight's metrics those of its own flight files
    (:func:`~rampnet.experiments.store.audit`), and every dependency trusted too (a task
    downstream of one that runs again runs again)."""
    cache: dict = {}
    results, stale = {}, []
    reasons = {} if reasons is None else reasons  # key -> why it runs again
    for k, r in previous.items():
        if plan is not None and k not in plan:  # not this sweep's task: never trusted
            reasons[k] = "unverifiable: its key is no task of the sweep's plan (tasks.json)"
            continue
        if not is_final(r):
            reasons[k] = f"its row is not final (status {str(r.get('status'))[:200]!r})"
            continue
        why = audit(r, out, cache, plan)
        if why is not None:
            stale.append(f"{r.get('kind', '?')} {k}: {why}")
            reasons[k] = why
            continue
        results[k] = r
    changed = True
    while changed:  # drop rows whose dependencies are not trusted (transitively)
        changed = False
        for k, r in list(results.items()):
            if any(d not in results for d in r.get("deps") or ()):
                del results[k]
                stale.append(f"{r.get('kind', '?')} {k}: a task it depends on runs again")
                reasons[k] = "a task it depends on runs again"
                changed = True
    if stale:
        log.warning("%d finished task(s) run again because their files changed or vanished: "
                    "%s", len(stale), "; ".join(stale[:5]) + (" ..." if len(stale) > 5 else ""))
    return results


def verify_sweep(out_dir) -> tuple[int, dict[str, str], dict[str, str]]:
    """What a re-run of the sweep in ``out_dir`` would run again, without running anything
    or taking its lock: ``(tasks, {key: why}, {key: description})`` over the tasks of
    ``tasks.json`` (or, without it, the keys of ``results.jsonl``). A task runs again when it
    has no row, its row is not final or is refused (checksum, a missing metric), its files
    changed, a flight's metrics disagree with its own ``summary.json`` / ``flight.npz``, or a
    task it depends on runs again (:func:`trusted_results`)."""
    out = Path(out_dir).resolve()
    check_no_links(out, "DIR")
    plan = load_plan(out)
    if plan is None:
        raise ConfigError("DIR", str(out_dir), "the folder of a sweep (it has no tasks.json, "
                                               "the plan rampnet reproduce writes)")
    rows = ResultStore(out).by_key()
    described: dict[str, str] = {}
    try:
        for k, t in plan.items():
            described[k] = Task(t["kind"], t["params"], tuple(t.get("deps", ()))).describe()
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError("DIR", str(out_dir), f"a sweep folder with a readable "
                                               f"tasks.json ({exc})") from None
    for k, r in rows.items():
        described.setdefault(k, f"{str(r.get('kind', '?'))[:40]} {k}")
    reasons: dict[str, str] = {}
    trusted = trusted_results(rows, out, reasons, plan)
    rerun = {k: reasons.get(k, "no row: never finished") for k in described if k not in trusted}
    return len(described), rerun, described


def run_sweep(tasks, out_dir, *, executor: str = "local", workers: int | None = None,
              address: str | None = None, threads: int | None = None, progress: bool = True,
              limit: int | None = None, on_row=None, lock: bool = True) -> SweepResult:
    """Run every task of ``tasks`` not already finished in ``out_dir``.

    Args:
        tasks: :class:`~rampnet.experiments.sweep.Task` objects (duplicates are merged).
        out_dir: the results folder (``results.jsonl``, ``data/``, ``models/``, ``flights/``).
        executor: ``"local"`` or ``"ray"``.
        workers: tasks in flight at once (default: CPUs, at most 8; 0 = inline, local only).
        address: Ray cluster address (``ray`` only).
        threads: torch/BLAS threads per task (default 1: results then do not depend on the
            number of workers - a different thread count changes BLAS summation order, and
            with it trained weights in their last bits).
        progress: show a tqdm bar on stderr.
        limit: stop (cleanly) once this many tasks have finished in this call.
        on_row: ``on_row(task, row)`` after each row is stored (a test hook).
        lock: take the folder's lock (False: the caller holds it).
    Raises:
        SweepLocked: another live sweep owns ``out_dir``.
    """
    if executor not in EXECUTORS:
        raise ConfigError("executor", executor, " or ".join(EXECUTORS))
    workers = default_workers() if workers is None else workers
    if (isinstance(workers, bool) or not isinstance(workers, int) or not 0 <= workers <= THREADS_MAX
            or (workers == 0 and executor != "local")):
        raise ConfigError("workers", workers, f"an integer in [1, {THREADS_MAX}] (0 = inline, "
                                              "local only)")
    threads = 1 if threads is None else check_threads("threads", threads)
    out = Path(out_dir).resolve()
    check_no_links(out, "out_dir")  # nothing inside the folder is followed out of it
    tasks = unique_tasks(tasks)
    started = time.perf_counter()
    with SweepLock(out) if lock else contextlib.nullcontext():
        store = ResultStore(out)
        results = trusted_results(store.by_key(), out,
                                  plan={t.key: t.to_dict() for t in tasks})
        pending = [t for t in tasks if t.key not in results]
        summary = SweepResult(total=len(tasks), already_done=len(tasks) - len(pending), ran=0)
        if not pending:
            summary.wall_s = time.perf_counter() - started
            store.write_csv()
            return summary
        backend = (_LocalBackend(workers, threads) if executor == "local"
                   else _RayBackend(workers, threads, address))
        bar = progress_of(progress, len(pending), "reproduce", "task")
        in_flight: dict = {}
        # long tasks on the critical path first: datasets, then training, then the rest
        order = {"collect": 0, "train": 1, "latency": 2, "fly": 3}
        waiting = sorted(pending, key=lambda t: order.get(t.kind, 9))
        cancelled = False
        ran_rows = []  # this call's rows, whose warnings are said once at the end
        try:
            while waiting or in_flight:
                if limit is not None and summary.ran >= limit:
                    summary.stopped = f"stopped after {limit} tasks (limit)"
                    break
                budget = backend.slots - len(in_flight)
                if limit is not None:
                    budget = min(budget, limit - summary.ran - len(in_flight))
                still = []
                for t in waiting:
                    if budget > 0 and all(d in results for d in t.deps):
                        deps = {d: results[d] for d in t.deps}
                        in_flight[backend.submit(t, str(out), deps)] = t
                        budget -= 1
                    else:
                        still.append(t)
                waiting = still
                if not in_flight:
                    if waiting:  # nothing can start: a dependency is missing from the sweep
                        raise RuntimeError("sweep deadlock: tasks wait for dependencies that "
                                           "never ran: " + ", ".join(t.describe()
                                                                     for t in waiting[:3]))
                    break
                done = backend.wait(list(in_flight), timeout=HEARTBEAT_S)
                if not done and bar is not None:
                    bar.set_postfix_str(f"{len(in_flight)} running, e.g. "
                                        f"{next(iter(in_flight.values())).describe()[:60]}")
                    bar.update(0)  # off a terminal: a line when none came for a while
                for fut in done:
                    task = in_flight.pop(fut)
                    try:
                        row = backend.result(fut)
                    except KeyboardInterrupt:
                        raise
                    except Exception as exc:  # noqa: BLE001 - a dead worker, a lost ray task
                        row = {"key": task.key, "kind": task.kind,
                               "status": f"error: worker failed: {exc.__class__.__name__}: "
                                         f"{exc}", "error": repr(exc), "wall_s": float("nan"),
                               "stop_reason": "worker_failed"}
                        if isinstance(exc, cf.process.BrokenProcessPool):
                            backend.restart()
                            for f2, t2 in list(in_flight.items()):  # lost with the pool
                                waiting.append(t2)
                                in_flight.pop(f2)
                    row["experiments"] = task.labels.get("experiments", [])
                    store.append(row)
                    results[task.key] = row
                    ran_rows.append(row)
                    summary.ran += 1
                    status = str(row.get("status", ""))
                    summary.statuses[status.split(":", 1)[0]] += 1
                    if bar is not None:
                        bar.update(1)
                        bar.set_postfix_str(f"{task.describe()[:48]}: {status[:30]}",
                                            refresh=False)
                    if status.startswith("error") and bar is not None:
                        bar.write(f"rampnet reproduce: {task.describe()}: {status[:300]}")
                    if on_row is not None:
                        on_row(task, row)
        except BaseException:
            cancelled = True
            raise
        finally:
            if bar is not None:
                bar.close()
            backend.close(cancel=cancelled)
            store.write_csv()
            summary.wall_s = time.perf_counter() - started
            summary.warnings = said_once(ran_rows)
            if summary.warnings:  # one logging call, after the bar is gone
                log.warning("%s", summary.warnings)
    return summary
