"""Issue 22, class 9: the distributed path. A sweep on a two-node Ray cluster started on this
machine (``ray start``, both nodes given 127.0.0.1, 1 CPU each), the worker node's raylet
killed with SIGKILL mid-run, finishes with rows equal to a local run's."""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from test_experiments import comparable, tiny_flights

from rampnet.experiments import load_results, run_sweep
from rampnet.experiments.sweep import fly_task

pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pids_with(text: str) -> dict[int, str]:
    """{pid: command line} of the processes whose command line contains ``text``."""
    out = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if text in cmd:
                out[int(d.name)] = cmd
    return out


def _children(pids) -> set[int]:
    kids = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            if ppid in pids:
                kids.add(int(d.name))
    return kids


class _Cluster:
    """A head and one worker node on 127.0.0.1, in their own temp dir; ``stop()`` ends only
    the processes of this cluster (never ``ray stop``, which would end every Ray here)."""

    def __init__(self) -> None:
        self.temp = tempfile.mkdtemp(prefix="rnr-", dir="/tmp")  # short: socket path limit
        self.port = _free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
        ray = [sys.executable, "-m", "ray.scripts.scripts", "start", "--node-ip-address",
               "127.0.0.1", "--num-cpus", "1", "--temp-dir", self.temp,
               "--disable-usage-stats"]
        self._run(ray + ["--head", "--port", str(self.port), "--include-dashboard", "false"])
        head = set(self._raylets())
        self._run(ray + ["--address", self.address])
        worker = set(self._raylets()) - head
        assert len(head) == 1 and len(worker) == 1, (head, worker)
        self.worker_raylet = worker.pop()

    def _run(self, argv) -> None:
        subprocess.run(argv, env=self.env, check=True, timeout=180, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)

    def _raylets(self) -> list[int]:
        return [p for p, cmd in _pids_with(self.temp).items() if "raylet/raylet" in cmd]

    def stop(self) -> None:
        for _ in range(3):
            mine = set(_pids_with(self.temp))
            mine = (mine | _children(mine)) - {os.getpid()}
            for pid in mine:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            time.sleep(1)
        shutil.rmtree(self.temp, ignore_errors=True)


@pytest.mark.parametrize("kill", ["raylet", "node"])
def test_a_sweep_on_two_nodes_survives_a_killed_node_with_the_local_rows(kill, tmp_path):
    """``raylet``: SIGKILL of the worker node's raylet alone (the issue's case; the task's
    worker process outlives it and still returns its small result to the driver);
    ``node``: the raylet and every process under it, the running task's worker included (a
    machine lost): the task is lost and runs again on the head node."""
    ray = pytest.importorskip("ray", reason="ray not installed (pip install 'rampnet[ray]')")
    import threading

    tasks = tiny_flights(4) + [fly_task(controller="nominal-mpc", trajectory="circle",
                                        speed=v, radius=3.0, duration=10.0,
                                        disturbances="paper", seed=1) for v in (1.0, 1.5)]
    run_sweep(tasks, tmp_path / "local", workers=1, progress=False)
    cluster = _Cluster()
    out = tmp_path / "ray"
    killed = []

    def kill_worker_node_mid_task():
        """Once a task runs on the worker node (a ``ray::run_task`` process whose parent is
        that node's raylet), SIGKILL the raylet: the task is lost mid-flight."""
        deadline = time.time() + 300
        while time.time() < deadline:
            busy = [pid for pid, cmd in _pids_with("ray::run_task").items()
                    if pid in _children({cluster.worker_raylet})]
            if busy:
                time.sleep(1.0)  # well inside its flight
                victims = [cluster.worker_raylet]
                if kill == "node":
                    victims += sorted(_children({cluster.worker_raylet}))
                for pid in victims:
                    try:
                        os.kill(pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                killed.append(busy[0])
                return
            time.sleep(0.1)

    killer = threading.Thread(target=kill_worker_node_mid_task, daemon=True)
    try:
        killer.start()
        res = run_sweep(tasks, out, executor="ray", address=cluster.address, workers=2,
                        progress=False)
    finally:
        if ray.is_initialized():
            ray.shutdown()
        cluster.stop()
    assert killed, "the worker node was never killed mid-task"
    assert res.ran == len(tasks)
    rows = load_results(tmp_path / "ray")
    assert len(rows) == len(tasks) and all(r["status"] == "ok" for r in rows), \
        [r["status"] for r in rows]
    assert comparable(rows) == comparable(load_results(tmp_path / "local"))
    assert _pids_with(cluster.temp) == {}  # nothing of the cluster left


DRIVER = """
import sys
from pathlib import Path
from rampnet.experiments.executors import run_sweep
from rampnet.experiments.sweep import fly_task
tasks = [fly_task(controller="nominal-mpc", trajectory="circle", radius=3.0, speed=1.0,
                  duration=120.0, seed=0)]
run_sweep(tasks, Path(sys.argv[1]), executor="ray", workers=1, progress=False)
"""


def test_a_killed_driver_leaves_no_process_of_its_local_ray_behind(tmp_path):
    """SIGKILL of a sweep that started its own local Ray, while a task runs: 0 processes of
    its session after 20 s (before: Ray's DashboardAgent and RuntimeEnvAgent outlived it by
    1-3 minutes; rampnet.reaper ends them)."""
    pytest.importorskip("ray", reason="ray not installed (pip install 'rampnet[ray]')")
    with (tmp_path / "err.txt").open("w") as err:
        proc = subprocess.Popen([sys.executable, "-c", DRIVER, str(tmp_path / "out")],
                                start_new_session=True, stdout=subprocess.DEVNULL, stderr=err)
    sid = proc.pid

    def session():
        return [p for p in _pids_with("") if _sid(p) == sid and not _zombie(p)]

    try:
        deadline = time.time() + 240
        while time.time() < deadline and not any(
                "ray::run_task" in _pids_with("ray::run_task").get(p, "") for p in session()):
            assert proc.poll() is None, (tmp_path / "err.txt").read_text()[-2000:]
            time.sleep(0.5)
        assert time.time() < deadline, "the task never started"
        assert len(session()) >= 4  # gcs, raylet, agents, the task's worker
        proc.kill()
        proc.wait(10)
        time.sleep(20)
        assert session() == [], {p: _pids_with("").get(p, "")[:80] for p in session()}
    finally:
        for pid in session():
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _sid(pid: int) -> int | None:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[3])
    except (OSError, ValueError, IndexError):
        return None


def _zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True
