"""The measurement window every adaptation method shares, and what its C steps share.

The window's rows (times, states, commands) live in the NumPy arrays of :class:`Ring`, which
the Python path reads and writes and the C steps (``c/window.c``) too: both paths see one
window. Here also: the update codes and the counters (:data:`COUNTS`), written into the C
sources as macros (:func:`c_source`), and the binding of a C step's window calls
(:class:`RingStep`, :func:`c_call`).
"""
from __future__ import annotations

import ctypes

import casadi as ca
import numpy as np

from rampnet.native import package_sources
from rampnet.quadrotor.dynamics import NU, NX

#: update codes of a measurement: updated, rejected (non-finite, beyond the gate), and the
#: estimator reset to its prior after a non-finite update
UPDATED, REJECTED_NONFINITE, REJECTED_GATE, RESET = 1, 2, 3, 4
#: the counters, in the order of the C array
COUNTS = ("updates", "resets", "rejected_gate", "rejected_nonfinite", "clipped")
#: the counters each update code adds to
COUNTED = {UPDATED: ("updates",), RESET: ("updates", "resets"),
           REJECTED_GATE: ("rejected_gate",), REJECTED_NONFINITE: ("rejected_nonfinite",)}
#: the window's time tolerance (s): a recorded time within it of t - dt starts the window
T_TOL = 1e-6


def c_prelude() -> str:
    """The update codes and the counters' slots as C macros (``RN_UPDATED``,
    ``RN_COUNT_CLIPPED``, ...): the C sources use these names, not numbers."""
    codes = {"UPDATED": UPDATED, "REJECTED_NONFINITE": REJECTED_NONFINITE,
             "REJECTED_GATE": REJECTED_GATE, "RESET": RESET}
    lines = ["/* from rampnet/control/adapt/window.py */"]
    lines += [f"#define RN_{name} {v}" for name, v in codes.items()]
    lines += [f"#define RN_COUNT_{name.upper()} {i}" for i, name in enumerate(COUNTS)]
    lines.append(f"#define RN_NCOUNTS {len(COUNTS)}")
    return "\n".join(lines) + "\n"


def c_source(*names: str) -> str:
    """The prelude and the package's C files ``names`` (in ``c/``), in order: one C source
    (what a step compiles after its generated code)."""
    return c_prelude() + package_sources(__package__, *(f"c/{n}" for n in names))


class Ring:
    """The window's rows: times (cap), states (cap, 13), commands (cap, 4), and
    ``idx`` = [start, end, cap] (int64), rows in time order, start..end the live ones."""

    def __init__(self, capacity: int = 256) -> None:
        self.t = np.zeros(capacity)
        self.x = np.zeros((capacity, NX))
        self.u = np.zeros((capacity, NU))
        self.idx = np.array([0, 0, capacity], dtype=np.int64)

    def clear(self) -> None:
        self.idx[:2] = 0

    def append(self, t: float, x: np.ndarray, u: np.ndarray) -> None:
        """Add a row (finite x and u only); a time not after the last one starts a new
        window (time went back)."""
        start, end, cap = (int(v) for v in self.idx)
        if end > start and t <= self.t[end - 1]:
            start = end = 0
        if not (np.isfinite(x).all() and np.isfinite(u).all()):
            self.idx[:2] = start, end
            return
        if end == cap:  # full: keep the newest half at the front
            if end - start > cap // 2:
                start = end - cap // 2
            keep = end - start
            for a in (self.t, self.x, self.u):
                a[:keep] = a[start:end]
            start, end = 0, keep
        self.t[end], self.x[end], self.u[end] = t, x, u
        self.idx[:2] = start, end + 1

    def window(self, t0: float):
        """(x at t0, the mean u of the rows from t0 on) with rows before t0 dropped; None
        when no row is at t0 (within :data:`T_TOL`)."""
        times, i, end = self.t, int(self.idx[0]), int(self.idx[1])
        while i < end and times[i] < t0 - T_TOL:
            i += 1
        self.idx[0] = i
        if i == end or abs(times[i] - t0) > T_TOL:
            return None
        return self.x[i], self.u[i:end].sum(axis=0) / (end - i)


def renamed(fn: ca.Function, name: str) -> ca.Function:
    """``fn`` under another name (the C symbol of its generated code)."""
    sym = ca.SX.sym if fn.is_a("SXFunction") else ca.MX.sym
    ins = [sym(f"i{k}", fn.sparsity_in(k)) for k in range(fn.n_in())]
    return ca.Function(name, ins, fn.call(ins))


def c_call(lib: ctypes.CDLL, symbol: str, second):
    """``symbol`` of ``lib`` typed as ``int symbol(void **table, second)``."""
    fn = getattr(lib, symbol)
    fn.argtypes, fn.restype = [ctypes.c_void_p, second], ctypes.c_int
    return fn


class RingStep:
    """A C step on a pointer table ``_address`` whose window slots are ``c/window.c``'s
    (x_in and u_in in the arrays ``x``, ``u``): its window and record calls, :meth:`record`,
    and :meth:`intact` (True: whether the arrays it was bound to are still the method's)."""

    def _bind_ring(self, lib: ctypes.CDLL) -> None:
        self._window = c_call(lib, "rampnet_adapt_window", ctypes.c_double)
        self._record = c_call(lib, "rampnet_adapt_record", ctypes.c_double)

    def record(self, t: float, x: np.ndarray, u: np.ndarray) -> None:
        """The command u applied at the measured (t, x): one row of the window."""
        self.x[:] = x
        self.u[:] = u
        self._record(self._address, t)

    def intact(self) -> bool:
        return True
