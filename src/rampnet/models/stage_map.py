"""A CasADi function of one stage ``(x[13], u[4])``, evaluated over n stages into NumPy arrays.

CasADi's ``Function.map(n)`` evaluates a per-stage expression for n stages in one call, but a
plain call converts every input and output through ``DM`` (for a (13, 17) Jacobian over 20
stages that conversion alone is ~0.15 ms, several times the arithmetic). ``StageMap`` binds
the mapped function once to preallocated arrays through CasADi's ``FunctionBuffer`` and
copies only the raw column-major buffers; where this CasADi has no buffer API it falls back
to the plain call. Written here because CasADi offers no batched NumPy entry point.

``compile=True`` additionally has CasADi's JIT compile the per-stage function to C (its
"shell" compiler with ``$CC``, default gcc; ~0.15 s for the nominal ODE's Jacobian, once per
process and expression; ~3x faster than CasADi's virtual machine); where no C compiler
works, the virtual machine (the reason logged once).

Not thread-safe: the buffers are shared between calls.
"""
from __future__ import annotations

import hashlib
import logging
import os
import shutil
import tempfile

import numpy as np

from rampnet.quadrotor.dynamics import NU, NX

log = logging.getLogger(__name__)

_compiled: dict[str, object] = {}
#: compiler ($CC) -> why the JIT failed with it (then it is not tried again with that one;
#: a failure under one compiler never stops the JIT under another)
_jit_failed: dict[str, str] = {}


def jit_compiled(fn):
    """``fn`` (a CasADi SX Function) JIT-compiled to C, cached per process by its serialized
    form; ``fn`` itself where compilation fails (logged once per compiler)."""
    import casadi as ca

    cc = os.environ.get("CC", "gcc")
    if cc in _jit_failed:
        return fn
    key = hashlib.sha256(fn.serialize().encode()).hexdigest()
    if key not in _compiled:
        folder = tempfile.mkdtemp(prefix="rampnet-jit-")
        try:
            ins = fn.sx_in()
            _compiled[key] = ca.Function(
                fn.name(), ins, fn.call(ins), fn.name_in(), fn.name_out(),
                {"jit": True, "compiler": "shell", "jit_cleanup": False,
                 "jit_options": {"compiler": cc, "flags": ["-O2"],
                                 "directory": folder + os.sep, "cleanup": False}})
        except Exception as exc:  # noqa: BLE001 - any compiler failure: the virtual machine
            _jit_failed[cc] = f"{type(exc).__name__}: {exc}"
            log.info("CasADi JIT unavailable (%s); using CasADi's virtual machine",
                     _jit_failed[cc][:300])
            return fn
        finally:
            # the library is loaded by now: its files are not needed (and a worker process
            # that ends by os._exit would never run an atexit clean-up)
            shutil.rmtree(folder, ignore_errors=True)
    return _compiled[key]


class StageMap:
    """``fn(x, u) -> outs`` of a CasADi SX ``Function`` with two column inputs (default sizes
    (13,), (4,): a state and an input) and dense outputs.

    Calling with (n, nx) states and (n, nu) inputs returns one array per output: (n, r) for an
    (r, 1) output, (n, r, c) for an (r, c) output. ``compile``: see the module docstring.
    """

    def __init__(self, fn, compile: bool = False, nx: int = NX, nu: int = NU) -> None:
        if fn.n_in() != 2 or fn.size_in(0) != (nx, 1) or fn.size_in(1) != (nu, 1):
            raise ValueError(f"StageMap wants a function of x ({nx}, 1) and u ({nu}, 1), got "
                             f"{fn.size_in(0)} and {fn.size_in(1)}")
        self.nx, self.nu = nx, nu
        for i in range(fn.n_out()):
            if not fn.sparsity_out(i).is_dense():
                raise ValueError(f"StageMap: output {i} of {fn.name()} is sparse; densify it")
        self.fn = jit_compiled(fn) if compile else fn
        self.shapes = [fn.size_out(i) for i in range(fn.n_out())]
        self._maps: dict[int, dict] = {}

    def _entry(self, n: int) -> dict:
        entry = self._maps.get(n)
        if entry is None:
            mapped = self.fn.map(n)
            entry = {"fn": mapped}
            try:
                buf, trig = mapped.buffer()
                args = [np.zeros(n * self.nx), np.zeros(n * self.nu)]
                res = [np.zeros(n * r * c) for r, c in self.shapes]
                for i, a in enumerate(args):
                    buf.set_arg(i, memoryview(a))
                for i, a in enumerate(res):
                    buf.set_res(i, memoryview(a))
                entry.update(buf=buf, trig=trig, args=args, res=res)
            except (AttributeError, NotImplementedError, RuntimeError, TypeError):
                pass  # no buffer API in this CasADi: plain calls
            self._maps[n] = entry
        return entry

    def _shape(self, flat: np.ndarray, n: int, r: int, c: int) -> np.ndarray:
        # column-major: stage k's (r, c) block is the transpose of a C-order (c, r) block
        if c == 1:
            return flat.reshape(n, r)
        return flat.reshape(n, c, r).transpose(0, 2, 1)

    def __call__(self, x: np.ndarray, u: np.ndarray, copy: bool = True) -> tuple[np.ndarray, ...]:
        """Outputs at (n, 13) states and (n, 4) inputs; ``copy=False`` returns views of the shared
        buffers, valid until the next call."""
        n = x.shape[0]
        entry = self._entry(n)
        if "trig" in entry:
            entry["args"][0][:] = x.ravel()
            entry["args"][1][:] = u.ravel()
            entry["trig"]()
            if entry["buf"].ret() != 0:
                raise RuntimeError(f"CasADi evaluation of {self.fn.name()} failed")
            out = tuple(self._shape(a, n, r, c) for a, (r, c) in zip(entry["res"], self.shapes))
            return tuple(a.copy() for a in out) if copy else out
        res = entry["fn"](np.asarray(x, dtype=float).T, np.asarray(u, dtype=float).T)
        res = res if isinstance(res, (list, tuple)) else [res]
        return tuple(self._shape(np.asarray(a).ravel(order="F"), n, r, c)
                     for a, (r, c) in zip(res, self.shapes))
