"""Issue 22, class 9: the distributed path. A sweep on a two-node Ray cluster started on this
machine (``ray start``, both nodes given 127.0.0.1, 1 CPU each), the worker node's raylet
killed with SIGKILL mid-run, finishes with rows equal to a local run's."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from test_experiments import comparable, tiny_flights

from rampnet.experiments import load_results, run_sweep
from rampnet.experiments.loopback import LoopbackCluster, children, pids_with
from rampnet.experiments.sweep import fly_task

pytestmark = pytest.mark.slow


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
    cluster = LoopbackCluster(nodes=2, cpus_per_node=1)
    out = tmp_path / "ray"
    killed = []

    def kill_worker_node_mid_task():
        """Once a task runs on the worker node (a ``ray::run_task`` process whose parent is
        that node's raylet), SIGKILL the raylet: the task is lost mid-flight."""
        deadline = time.time() + 300
        while time.time() < deadline:
            busy = [pid for pid, cmd in pids_with("ray::run_task").items()
                    if pid in children({cluster.worker_raylets[0]})]
            if busy:
                time.sleep(1.0)  # well inside its flight
                victims = [cluster.worker_raylets[0]]
                if kill == "node":
                    victims += sorted(children({cluster.worker_raylets[0]}))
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
    assert pids_with(cluster.temp) == {}  # nothing of the cluster left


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
        return [p for p in pids_with("") if _sid(p) == sid and not _zombie(p)]

    try:
        deadline = time.time() + 240
        while time.time() < deadline and not any(
                "ray::run_task" in pids_with("ray::run_task").get(p, "") for p in session()):
            assert proc.poll() is None, (tmp_path / "err.txt").read_text()[-2000:]
            time.sleep(0.5)
        assert time.time() < deadline, "the task never started"
        assert len(session()) >= 4  # gcs, raylet, agents, the task's worker
        proc.kill()
        proc.wait(10)
        time.sleep(20)
        assert session() == [], {p: pids_with("").get(p, "")[:80] for p in session()}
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
