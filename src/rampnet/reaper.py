"""``python -m rampnet.reaper PID``: end, with SIGKILL, every process that descended from
``PID`` once ``PID`` is gone, whatever ended it (SIGKILL included).

A sweep that starts its own local Ray (``--executor ray`` without ``--address``) runs this
beside it: Ray's task workers die with their raylet, but its agents (DashboardAgent,
RuntimeEnvAgent, ~160 MB) outlived a SIGKILLed driver by 1-3 minutes. The reaper keeps a list
of ``PID``'s descendants (pid and start time, so a reused pid is never hit), refreshed every
``interval`` s, and kills what is left of it when ``PID`` ends; a normal end of the sweep
stops it first (SIGTERM).
"""
from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path


def _stat(pid: int) -> tuple[int, int] | None:
    """(parent pid, start time in clock ticks) of ``pid``; None when it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return int(fields[1]), int(fields[19])
    except (OSError, ValueError, IndexError):
        return None


def descendants(root: int) -> dict[int, int]:
    """``{pid: start time}`` of every living descendant of ``root`` (Linux /proc)."""
    parent_of: dict[int, tuple[int, int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and (st := _stat(int(d.name))) is not None:
            parent_of[int(d.name)] = st
    found, frontier = {}, {root}
    while frontier:
        kids = {p for p, (pp, _) in parent_of.items() if pp in frontier and p not in found}
        found.update({p: parent_of[p][1] for p in kids})
        frontier = kids
    return found


def reap(root: int, interval: float = 0.5) -> int:
    """Watch ``root``; when it is gone, SIGKILL its last known descendants (and theirs).
    Returns how many processes were killed."""
    me = os.getpid()
    known: dict[int, int] = {}
    while _stat(root) is not None and os.getppid() == root:
        known.update(descendants(root))
        known.pop(me, None)
        time.sleep(interval)
    killed = 0
    for _ in range(3):  # what they started meanwhile too
        for pid, started in list(known.items()):
            st = _stat(pid)
            if st is None or st[1] != started:
                known.pop(pid)
                continue
            known.update({k: v for k, v in descendants(pid).items() if k != me})
            try:
                os.kill(pid, signal.SIGKILL)
                killed += 1
            except ProcessLookupError:
                pass
        time.sleep(0.2)
    return killed


def start_reaper(root: int | None = None):
    """A reaper process (``subprocess.Popen``) for ``root`` (default: this process); stop it
    with ``.terminate()`` when the processes it guards ended normally. None off Linux."""
    import subprocess

    if not sys.platform.startswith("linux"):
        return None
    root = os.getpid() if root is None else root
    return subprocess.Popen([sys.executable, "-m", "rampnet.reaper", str(root)],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C of the sweep is the sweep's
    reap(int(sys.argv[1]))
