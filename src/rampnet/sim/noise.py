"""The plant's random streams, drawn in blocks: what a sim step takes is a slice.

A :class:`NoiseStream` hands out the rows of ``rng.standard_normal((n, dim))`` calls
(white noise) or of an Ornstein-Uhlenbeck process driven by them, ``BLOCK`` rows drawn at a
time. NumPy's ``Generator.standard_normal`` fills its output in order from one stream, so
``take(a)`` then ``take(b)`` returns exactly the numbers of two draws of a and b rows (and of
one of a + b): blocks change no realisation, only the per-step cost (one slice instead of a
draw and, for an OU process, a loop of NumPy calls over the sim steps).

The OU recursion ``y_k = s z_k + a y_(k-1)`` (``s = std sqrt(1 - a^2)``, the exact AR(1)
of the process over one sim step) runs over a block in one compiled C loop (built once into
the rampnet cache by :mod:`rampnet.native`, with no floating-point contraction: the same
operations, in the same order, as the Python loop it falls back to where no compiler
works).
"""
from __future__ import annotations

import ctypes
import logging
import math
from typing import Callable

import numpy as np

from rampnet.native import load_compiled

log = logging.getLogger(__name__)

#: sim steps drawn at once (a 20 s flight at 500 Hz takes 10 000)
BLOCK = 2048

OU_SOURCE = r"""
void rampnet_ou(double *out, long rows, int dim, double a, double *y)
{
    for (long k = 0; k < rows; k++)
        for (int j = 0; j < dim; j++) {
            double v = out[k * dim + j] + a * y[j];
            out[k * dim + j] = v;
            y[j] = v;
        }
}
"""
#: no fused multiply-add: ``out + a * y`` rounded twice, as NumPy computes it
OU_FLAGS = ("-O2", "-ffp-contract=off")

def _ou_lib():
    """The compiled OU loop, or None where it cannot be built here (logged once)."""
    return load_compiled(OU_SOURCE, "rampnet-ou", _bind_ou, OU_FLAGS, "compiled OU loop", log)


def _bind_ou(path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(path))
    lib.rampnet_ou.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_int,
                               ctypes.c_double, ctypes.c_void_p]
    lib.rampnet_ou.restype = None
    return lib


def ou_recursion(out: np.ndarray, a: float, y: np.ndarray) -> None:
    """In place over the rows of ``out`` (rows, dim), C-contiguous float64:
    ``out[k] = out[k] + a * out[k - 1]``, ``out[-1]`` taken as ``y`` (dim,), which ends as
    the last row."""
    lib = _ou_lib()
    if lib is not None:
        lib.rampnet_ou(out.ctypes.data, out.shape[0], out.shape[1], a, y.ctypes.data)
        return
    state = y.copy()
    for k in range(out.shape[0]):
        state = out[k] + a * state
        out[k] = state
    y[:] = state


class NoiseStream:
    """Rows (n, dim) of a generator's standard normals times ``std`` (white noise), or of
    the OU process ``y_k = std sqrt(1 - a^2) z_k + a y_(k-1)`` from ``y0`` when ``a`` is
    given: the numbers of per-step ``rng.standard_normal((n, dim))`` draws, drawn ``block``
    rows at a time (``then`` applied to them)."""

    def __init__(self, rng: np.random.Generator, dim: int, std: float,
                 a: float | None = None, y0: np.ndarray | None = None,
                 block: int = BLOCK, then: Callable[[np.ndarray], np.ndarray] | None = None
                 ) -> None:
        self.rng, self.dim, self.std, self.a = rng, int(dim), float(std), a
        #: applied to each block (row-wise arithmetic the caller would do per step, e.g.
        #: ``eff * (1 + v)``: the same operations on the same numbers, once per block)
        self.then = then
        self.block = int(block)
        self.y = None if a is None else np.array(y0, dtype=np.float64)
        self._rows = np.zeros((0, self.dim))
        self._next = 0

    def _refill(self, need: int) -> None:
        rest = self._rows[self._next:]
        fresh = self.rng.standard_normal((max(self.block, need - len(rest)), self.dim))
        if self.a is None:
            fresh *= self.std
        else:
            fresh *= self.std * math.sqrt(1.0 - self.a * self.a)
            ou_recursion(fresh, self.a, self.y)
        if self.then is not None:
            fresh = self.then(fresh)
        self._rows = np.concatenate([rest, fresh]) if len(rest) else fresh
        self._next = 0

    def take(self, n: int) -> np.ndarray:
        """The next n rows (n, dim): a view, valid until the stream is refilled."""
        if self._next + n > len(self._rows):
            self._refill(n)
        k = self._next
        self._next = k + n
        return self._rows[k:k + n]


__all__ = ["BLOCK", "NoiseStream", "ou_recursion"]
