"""Benchmark helpers: time a call, and write results into a section of ``docs/performance.md``.

Each benchmark owns the text between ``<!-- NAME:start -->`` and ``<!-- NAME:end -->``; a
re-run replaces it and leaves the other sections as they are.
"""
from __future__ import annotations

import datetime
import os
import platform
import time
from pathlib import Path
from typing import Callable

import numpy as np

from rampnet.fileio import atomic_write_text, read_text


def time_call(fn: Callable[[], object], repeats: int, warmup: int = 20) -> dict:
    """Wall times of ``fn()`` after ``warmup`` calls: mean, median and p90 in s."""
    for _ in range(warmup):
        fn()
    ts = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts[i] = time.perf_counter() - t0
    return {"mean_s": float(ts.mean()), "median_s": float(np.median(ts)),
            "p90_s": float(np.percentile(ts, 90)), "repeats": int(repeats)}


def machine_line() -> str:
    """One line naming the machine and the date, for the head of a result section."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{datetime.date.today().isoformat()}, {cpu}, {os.cpu_count()} cores, "
            f"Python {platform.python_version()}")


def update_section(path: str | Path, name: str, body: str) -> Path:
    """Replace (or append) section ``name`` of the markdown file at ``path`` with ``body``."""
    path = Path(path)
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    text = read_text(path, "performance notes") if path.exists() else "# Performance\n"
    block = f"{start}\n{body.rstrip()}\n{end}"
    if start in text and end in text:
        head, rest = text.split(start, 1)
        text = head + block + rest.split(end, 1)[1]
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    return atomic_write_text(path, text)
