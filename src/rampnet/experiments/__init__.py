"""Every experiment of the paper as a declarative, resumable sweep (``rampnet reproduce``).

* :mod:`~rampnet.experiments.sweep` -- tasks (collect / train / fly / latency) and running one.
* :mod:`~rampnet.experiments.executors` -- the scheduler, local processes or Ray.
* :mod:`~rampnet.experiments.store` -- the results table (JSONL, CSV) and the folder lock.
* :mod:`~rampnet.experiments.catalog` -- one module per experiment: its grid, plan, published
  numbers and report section (``catalog.MODULES``, the registry).
* :mod:`~rampnet.experiments.paper` -- a run's configuration (``--quick`` / ``--full``,
  ``--only``, ``--seeds``) and its plan, from the catalog.
* :mod:`~rampnet.experiments.report` -- ``report.md`` and its figures
  (:mod:`~rampnet.experiments.report_kit`: what the sections are built with).

From Python::

    from rampnet.experiments import reproduce
    reproduce("quick", only="fig6", out="runs/reproduce")
"""
from __future__ import annotations

import logging
from pathlib import Path

from rampnet.fileio import atomic_write_text, check_no_links, json_text
from rampnet.experiments.executors import SweepResult, run_sweep
from rampnet.experiments.paper import (EXPERIMENTS, MAX_TASKS, build_plan, make_config,
                                       plan_tasks)
from rampnet.experiments.store import (LOCK_FILE, RESULTS_CSV, RESULTS_JSONL, ResultStore,
                                       SweepLock, SweepLocked, load_results)
from rampnet.experiments.sweep import Task, run_task
from rampnet.benchreport import machine_line
from rampnet.provenance import source_line, source_state

log = logging.getLogger(__name__)

#: the files :func:`reproduce` writes at the top of its folder (checked before any work:
#: one of them a folder would fail after the sweep); report.md and headline.md are
#: report.REPORT_MD and HEADLINE_MD (not imported here: the report loads matplotlib)
SWEEP_FILES = ("config.json", "tasks.json", LOCK_FILE, RESULTS_JSONL, RESULTS_CSV,
               "report.md", "headline.md")

__all__ = ["reproduce", "run_sweep", "run_task", "build_plan", "make_config", "plan_tasks",
           "load_results", "ResultStore", "SweepLock", "SweepLocked", "SweepResult", "Task",
           "EXPERIMENTS", "SWEEP_FILES", "write_report"]


def write_report(out_dir, rows=None) -> Path:
    # the report's modules add ~16 ms to every command (the parser reads this package)
    from rampnet.experiments.report import write_report as _write

    return _write(out_dir, rows)


def _write_json(path: Path, obj) -> None:
    atomic_write_text(path, json_text(obj, indent=1))


def reproduce(mode: str = "quick", only=None, seeds: int = 1, *, out="runs/reproduce",
              executor: str = "local", workers: int | None = None, address: str | None = None,
              progress: bool = True, report: bool = True, overrides: dict | None = None,
              limit: int | None = None, max_tasks: int = MAX_TASKS
              ) -> tuple[SweepResult, Path | None]:
    """Run (or resume) the paper's experiments into ``out`` and write ``report.md``.

    Returns the sweep's summary and the report's path (None with ``report=False``).
    Raises :class:`SweepLocked` when another sweep runs on ``out``; a ConfigError for
    overrides that do not fit the schema or a plan of more than ``max_tasks`` tasks.
    """
    cfg = make_config(mode, only, seeds, overrides)
    out = Path(out)
    check_no_links(out, "out")  # nothing inside the folder is followed out of it
    plan = build_plan(cfg, max_tasks)
    tasks = plan_tasks(plan)
    started = source_state()  # what code runs: its end state says whether it changed
    with SweepLock(out):
        _write_json(out / "config.json", cfg)
        atomic_write_text(out / "tasks.json", json_text([t.to_dict() for t in tasks], indent=0))
        report_path = None
        try:
            result = run_sweep(tasks, out, executor=executor, workers=workers, address=address,
                               progress=progress, limit=limit, lock=False)
        except KeyboardInterrupt:
            if report:  # what finished is stored: report it before giving up
                write_report(out)
            raise
        # the report's modules add ~16 ms to every command (the parser reads this package)
        from rampnet.experiments.report import versions

        ended = source_state()
        if ended["digest"] != started["digest"]:
            log.warning("the rampnet source changed while this sweep ran (%s): its tasks ran "
                        "on two trees; run it from one checkout that does not change",
                        source_line(started, ended))
        cfg["sweep"] = {"line": result.line(), "executor": executor, "workers": workers,
                        "wall_s": result.wall_s, "machine": machine_line(),
                        "versions": {**versions(), "rampnet source": source_line(started, ended)},
                        "source": {"start": started, "end": ended}}
        _write_json(out / "config.json", cfg)
        if report:
            report_path = write_report(out)
    return result, report_path
