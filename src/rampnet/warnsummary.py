"""Repeated warnings said once, with their count.

* Python warnings: a GP fit's scikit-learn ``ConvergenceWarning`` (a hyperparameter at its
  bound) comes once per restart and axis; inside :func:`counted_warnings` they are recorded
  instead, and the caller says them once (:meth:`WarningCount.line`) and stores the counts
  (model file, row).
* Log warnings: a sweep's tasks (each training's overfitting note, a dataset's check run by
  every trainer of it) would print one line per task from the worker processes; inside
  :func:`held_log_warnings` the ``rampnet`` loggers' warnings are recorded instead, by their
  :func:`gist` (the message with its numbers and quoted text masked, so one warning of many
  trainings is one key), and :func:`said_once` makes the sweep's one closing log message:
  each distinct warning once, with the number of tasks that raised it.
"""
from __future__ import annotations

import contextlib
import logging
import re
import warnings
from collections import Counter
from dataclasses import dataclass, field
from typing import Iterator

#: most characters of one warning's text kept in a row (``warning_text``) and said
TEXT_MAX = 600
#: a number as it appears in a message (integers, decimals, exponents, percentages' digits)
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
#: a quoted example inside a message ('...', "..."): the first of many, not the warning's kind
_QUOTED = re.compile(r"'[^']*'|\"[^\"]*\"")
#: how the tasks of a kind are counted in :func:`said_once`
_TASKS_OF_KIND = {"train": "training", "fly": "flight", "collect": "dataset",
                  "latency": "timing", "import": "import"}


@dataclass
class WarningCount:
    """Warnings seen, by key (``counts``: a category name, or a log message's :func:`gist`),
    with the first message of each (``examples``)."""

    counts: Counter = field(default_factory=Counter)
    examples: dict = field(default_factory=dict)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def add(self, key: str, message: str) -> None:
        self.counts[key] += 1
        self.examples.setdefault(key, " ".join(str(message).split())[:TEXT_MAX])

    def line(self, what: str) -> str | None:
        """``"gp fit: 12 warnings: 12 x ConvergenceWarning (e.g. '...')"``; None when none."""
        if not self.counts:
            return None
        parts = [f"{n} x {name} (e.g. {self.examples[name][:160]!r})"
                 for name, n in self.counts.most_common()]
        return f"{what}: {self.total} warning(s), said once here: " + "; ".join(parts)

    def to_dict(self) -> dict:
        return dict(self.counts)


@contextlib.contextmanager
def counted_warnings() -> Iterator[WarningCount]:
    """Record (do not print) every warning raised inside, each occurrence counted."""
    seen = WarningCount()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield seen
        finally:
            for w in caught:
                seen.add(w.category.__name__, w.message)


def gist(message: str) -> str:
    """``message`` with its numbers as ``#`` and its quoted text as ``'...'``: the key under
    which one warning of many tasks is counted (the overfitting note of 12 trainings, with 12
    different rises, is one key)."""
    text = _QUOTED.sub("'...'", " ".join(str(message).split()))
    return _NUMBER.sub("#", text)[:TEXT_MAX]


class _Holder(logging.Handler):
    """Records WARNING and above in a :class:`WarningCount`; hands lower records on to the
    root logger's handlers (so ``-v`` info lines still show)."""

    def __init__(self, seen: WarningCount) -> None:
        super().__init__(logging.NOTSET)
        self.seen = seen

    def emit(self, record: logging.LogRecord) -> None:
        if record.levelno < logging.WARNING:
            logging.getLogger().handle(record)
            return
        try:
            message = record.getMessage()
        except Exception:  # noqa: BLE001 - a malformed log call is recorded, not raised
            message = str(record.msg)
        self.seen.add(gist(message), message)


@contextlib.contextmanager
def held_log_warnings(name: str = "rampnet") -> Iterator[WarningCount]:
    """Record (do not print) the warnings logged to the ``name`` loggers inside, by their
    :func:`gist`, each occurrence counted; their info and debug lines pass as before."""
    logger = logging.getLogger(name)
    seen = WarningCount()
    holder = _Holder(seen)
    propagate = logger.propagate
    logger.addHandler(holder)
    logger.propagate = False
    try:
        yield seen
    finally:
        logger.removeHandler(holder)
        logger.propagate = propagate


def said_once(rows, of: str = "the tasks",
              counts_in: str | None = "results.jsonl, column warnings") -> str | None:
    """The one message of the warnings in ``rows`` (result rows: ``kind``, ``warnings``
    {key: count}, ``warning_text`` {key: first message}): each distinct warning once, with
    its count of tasks by kind, most frequent first; None when none. A category whose count a
    logged line already says (the GP fit's ``ConvergenceWarning``) is not said twice."""
    counts, tasks, texts = Counter(), {}, {}
    for row in rows:
        for key, n in (row.get("warnings") or {}).items():
            counts[key] += int(n)
            tasks.setdefault(key, Counter())[_TASKS_OF_KIND.get(row.get("kind"), "task")] += 1
            text = (row.get("warning_text") or {}).get(key)
            if text and key not in texts:
                texts[key] = str(text)
    if not counts:
        return None
    logged = " ".join(texts.values())
    lines = []
    for key, n in counts.most_common():
        if key not in texts and f"x {key}" in logged:
            continue
        by_kind = ", ".join(f"{k} {what}{'s' if k != 1 else ''}"
                            for what, k in sorted(tasks[key].items(),
                                                  key=lambda kv: (-kv[1], kv[0])))
        times = "" if n == sum(tasks[key].values()) else f"{n} times in "
        lines.append(f"  - {texts.get(key, key)} ({times}{by_kind})")
    where = f" (counts per task in {counts_in})" if counts_in else ""
    return (f"{len(lines)} distinct warning(s) of {of}, each said once{where}:\n"
            + "\n".join(lines))


__all__ = ["WarningCount", "counted_warnings", "gist", "held_log_warnings", "said_once",
           "TEXT_MAX"]
