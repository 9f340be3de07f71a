"""A sweep's shutdown (issue 14, failure 7): SIGTERM / SIGINT to ``rampnet reproduce`` leaves no
process behind (workers, forkserver, resource tracker), counted with ``ps`` over the run's
session."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from rampnet.experiments import load_results


def _session_pids(sid: int) -> list[int]:
    out = subprocess.run(["ps", "-e", "-o", "pid=,sid=,stat="], capture_output=True,
                         text=True).stdout
    pids = []
    for line in out.splitlines():
        pid, s, stat = line.split()[:3]
        if int(s) == sid and not stat.startswith("Z"):
            pids.append(int(pid))
    return pids


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True,
                         text=True).stdout
    return [int(p) for p in out.split()]


SCRIPT = textwrap.dedent("""
    import sys
    from pathlib import Path
    import rampnet.experiments as ex
    from rampnet.experiments.executors import run_sweep
    from rampnet.experiments.sweep import fly_task
    out = Path(sys.argv[1])
    tasks = [fly_task(controller="nominal-mpc", trajectory="circle", radius=3.0,
                      speed=1.0 + 0.1 * i, duration=120.0, seed=0) for i in range(3)]
    def reproduce(*a, **k):  # the real scheduler and pool, small long-running tasks
        return run_sweep(tasks, out, workers=2, progress=False), out / "report.md"
    ex.reproduce = reproduce
    from rampnet.cli import main
    sys.exit(main(["reproduce", "--workers", "2", "--out", str(out)]))
""")


def default_sigint() -> None:
    """In the child, before exec: SIGINT's default disposition, whatever the test run
    inherited (a suite started as a background job from a script has SIGINT ignored, and a
    Python started with SIGINT ignored never installs its KeyboardInterrupt handler)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_signal_to_reproduce_leaves_no_process_behind(sig, tmp_path):
    out = tmp_path / "sweep"
    errfile = tmp_path / "stderr.txt"
    with errfile.open("w") as fh:  # a file, not a pipe: orphans holding a pipe would hang us
        proc = subprocess.Popen([sys.executable, "-c", SCRIPT, str(out)],
                                start_new_session=True, stdout=subprocess.DEVNULL, stderr=fh,
                                preexec_fn=default_sigint)
    sid = proc.pid
    try:
        deadline = time.time() + 120
        # the pool is up when the forkserver has started workers (grand-children)
        while time.time() < deadline and len(_session_pids(sid)) < 4:
            time.sleep(0.2)
        running = _session_pids(sid)
        if len(running) < 4:
            proc.kill()
            proc.wait(10)
            pytest.fail(f"the sweep did not start its pool: {running}; "
                        f"{errfile.read_text()[-2000:]}")
        time.sleep(1.0)
        os.kill(proc.pid, sig)
        proc.wait(timeout=60)
        err = errfile.read_text()
        if sig == signal.SIGKILL:  # no handler runs: the pool must die with the process
            assert proc.returncode == -sig, err
        else:
            assert proc.returncode == 128 + sig, err
        assert "Traceback" not in err
        deadline = time.time() + 20
        while time.time() < deadline and _session_pids(sid):
            time.sleep(0.2)
        left = _session_pids(sid)
        assert not left, f"processes left behind: {left}"
    finally:
        for pid in _session_pids(sid):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if proc.poll() is None:
            proc.kill()
    if sig != signal.SIGKILL:  # (a SIGKILLed sweep's lock is taken over by the next one)
        assert not (out / ".lock").exists()  # the lock was released on the way out
    assert load_results(out) == []  # nothing that did not finish was stored
