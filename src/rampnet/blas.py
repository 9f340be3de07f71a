"""Thread limits: :class:`limit_threads` for a whole run (a training, a sweep task: torch's
and every BLAS/OpenMP pool's threads), :class:`BlasLimit` for at most n BLAS threads inside a
block, cheaply enough to wrap every control step.

The matrix products of one control step are small (a 260 x 128 GEMM of the PINN pass, a
129 x 129 GEMV of last-layer adaptation). OpenBLAS splits them over its threads, and on a
machine with fewer free cores than threads (a busy box, a process pinned to one core, the
workers of a sweep) the calling thread then spins until its helpers are scheduled: measured
5x the one-thread time for last-layer adaptation's update with two threads on one busy core
(docs/performance.md, log: the adaptation cost). One thread is as fast when idle.
"""
from __future__ import annotations

from functools import cache

__all__ = ["BlasLimit", "limit_threads", "rescan"]


@cache
def _controller():
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover - scikit-learn brings it
        return None
    return ThreadpoolController()


@cache
def _libs() -> tuple:
    """threadpoolctl's controllers of the loaded BLAS libraries (empty without threadpoolctl)."""
    ctl = _controller()
    return () if ctl is None else tuple(ctl.select(user_api="blas").lib_controllers)


def rescan() -> None:
    """See the BLAS libraries loaded since the first :class:`BlasLimit` (e.g. scipy's, bound
    by a compiled pass or by ``scipy.linalg.blas``)."""
    _controller.cache_clear()
    _libs.cache_clear()


class BlasLimit:
    """At most ``n`` BLAS threads inside the ``with`` block, restored after it. One get (and,
    where more are set, two sets) per library on controllers bound once: ~2 us, where
    threadpoolctl's ``limit`` re-inspects every library (~25 us idle, 90 us loaded)."""

    __slots__ = ("n", "saved")

    def __init__(self, n: int) -> None:
        self.n, self.saved = n, ()

    def __enter__(self) -> None:
        saved = []
        for lib in _libs():
            k = lib.get_num_threads()
            if k is not None and k > self.n:
                lib.set_num_threads(self.n)
                saved.append((lib, k))
        self.saved = saved

    def __exit__(self, *exc) -> None:
        for lib, k in self.saved:
            lib.set_num_threads(k)


class limit_threads:
    """Cap torch's and the BLAS/OpenMP pools' threads at ``threads`` until :meth:`restore` (or
    the ``with`` block's end); ``threads=None`` changes nothing. The one limiter of a whole run:
    every trainer (``threads`` of its config), each sweep task and worker, the latency table.

    More threads than free cores make the small products of a training epoch or a model step
    much slower (the caller spins until its helpers are scheduled): ``rampnet train pinn
    --preset quick`` with torch's two threads took 68.9 s where one thread took 2.4 s on a
    loaded 2-core box (docs/pinn.md, log: `quick` is one thread)."""

    def __init__(self, threads: int | None) -> None:
        self._torch = self._old = self._pools = None
        if threads is None:
            return
        import numpy  # noqa: F401 - load the BLAS before limiting it
        import torch

        # the pools first: torch's set_num_threads also sets the OpenMP pool, whose own
        # value must be the one saved (and put back after torch's, in reverse order)
        self._torch, self._old = torch, torch.get_num_threads()
        try:
            from threadpoolctl import threadpool_limits

            self._pools = threadpool_limits(limits=threads)
        except ImportError:  # pragma: no cover - scikit-learn depends on it
            self._pools = None
        torch.set_num_threads(threads)

    def restore(self) -> None:
        if self._torch is not None:
            self._torch.set_num_threads(self._old)
        if self._pools is not None:
            self._pools.restore_original_limits()
        self._torch = self._pools = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.restore()
        return False
