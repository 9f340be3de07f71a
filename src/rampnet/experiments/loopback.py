"""A Ray cluster of several nodes on this machine (every node on 127.0.0.1), for the
distributed tests and the scaling bench (``bench/bench_scaling.py``).

Each node is a ``ray start`` of its own (a head and ``nodes - 1`` workers) with
``cpus_per_node`` CPUs, in one temp dir of its own; :meth:`LoopbackCluster.stop` ends only
the processes of this cluster (never ``ray stop``, which would end every Ray of the machine).
A sweep runs on it with ``run_sweep(..., executor="ray", address=cluster.address)``. Linux
only (processes are found through ``/proc``).
"""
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


def free_port() -> int:
    """A TCP port of 127.0.0.1 free now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pids_with(text: str) -> dict[int, str]:
    """{pid: command line} of the processes whose command line contains ``text``."""
    out = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                raw = Path(f"/proc/{d.name}/cmdline").read_bytes()
                cmd = raw.replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if text in cmd:
                out[int(d.name)] = cmd
    return out


def children(pids) -> set[int]:
    """The direct children of the processes ``pids``."""
    kids = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int(Path(f"/proc/{d.name}/stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            if ppid in pids:
                kids.add(int(d.name))
    return kids


class LoopbackCluster:
    """``nodes`` Ray nodes on 127.0.0.1 with ``cpus_per_node`` CPUs each.

    ``address``: what ``ray.init`` / ``run_sweep(address=...)`` takes; ``worker_raylets``:
    the pids of the worker nodes' raylets (in start order). Use as a context manager, or call
    :meth:`stop`.
    """

    def __init__(self, nodes: int = 2, cpus_per_node: int = 1, timeout_s: float = 180) -> None:
        if nodes < 1 or cpus_per_node < 1:
            raise ValueError(f"nodes = {nodes}, cpus_per_node = {cpus_per_node}: both >= 1")
        self.temp = tempfile.mkdtemp(prefix="rnr-", dir="/tmp")  # short: socket path limit
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
        self.timeout_s = timeout_s
        ray = [sys.executable, "-m", "ray.scripts.scripts", "start", "--node-ip-address",
               "127.0.0.1", "--num-cpus", str(cpus_per_node), "--temp-dir", self.temp,
               "--disable-usage-stats"]
        self.worker_raylets: list[int] = []
        try:
            self._run(ray + ["--head", "--port", str(self.port), "--include-dashboard", "false"])
            known = set(self._raylets())
            if len(known) != 1:
                raise RuntimeError(f"the head node started {len(known)} raylets, not 1")
            for _ in range(nodes - 1):
                self._run(ray + ["--address", self.address])
                new = set(self._raylets()) - known
                if len(new) != 1:
                    raise RuntimeError(f"a worker node started {len(new)} raylets, not 1")
                self.worker_raylets += sorted(new)
                known |= new
        except BaseException:
            self.stop()
            raise

    def _run(self, argv) -> None:
        subprocess.run(argv, env=self.env, check=True, timeout=self.timeout_s,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def _raylets(self) -> list[int]:
        return [p for p, cmd in pids_with(self.temp).items() if "raylet/raylet" in cmd]

    def processes(self) -> dict[int, str]:
        """{pid: command line} of this cluster's processes still alive."""
        return pids_with(self.temp)

    def stop(self) -> None:
        """SIGKILL every process of this cluster (three passes: Ray restarts some), and
        remove its temp dir."""
        for _ in range(3):
            mine = set(pids_with(self.temp))
            mine = (mine | children(mine)) - {os.getpid()}
            for pid in mine:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            time.sleep(1)
        shutil.rmtree(self.temp, ignore_errors=True)

    def __enter__(self) -> LoopbackCluster:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
