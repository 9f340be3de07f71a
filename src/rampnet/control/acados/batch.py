"""Per-stage loops of the acados C interface in one compiled call each.

An MPC step copies the warm start in (N + 1 state rows, N input rows), the plan out (the
same), the references in (N rows) and, for RAMP-Net, its per-stage parameters (N + 1 rows):
about 110 calls of the acados C interface. From Python each is a ctypes call (~1 us of
overhead apiece, ~0.1 ms per step, a quarter of nominal MPC's step; docs/performance.md).
This acados (comma-deps-acados) has no batched ``set_flat``, so a ten-line C loop does it:
it takes the acados function to call as a pointer, so it links against nothing and serves
every solver; it is compiled once per source version with the solvers' compiler into the
acados build cache (``rampnet.native``: checksummed like the solver entries). Where it
cannot be built, the callers keep their Python loops (the same calls, in the same order:
identical results); the reason is logged once.
"""
from __future__ import annotations

import ctypes
import logging
from pathlib import Path

from rampnet.native import compiled_library

log = logging.getLogger(__name__)

#: the loops; ``fn`` is ``ocp_nlp_out_get/set``, ``ocp_nlp_cost_model_set`` or
#: ``ocp_nlp_constraints_model_set`` (all: config, dims, out|in, stage, field, value), or a
#: solver's ``{name}_acados_update_params`` (capsule, stage, values, np)
SOURCE = r"""
typedef void (*rampnet_io_fn)(void *, void *, void *, int, const char *, void *);
typedef int (*rampnet_param_fn)(void *, int, double *, int);

void rampnet_rows(rampnet_io_fn fn, void *config, void *dims, void *obj, const char *field,
                  int first, int n, double *data, int stride)
{
    for (int k = 0; k < n; k++)
        fn(config, dims, obj, first + k, field, data + (long)k * stride);
}

int rampnet_params(rampnet_param_fn fn, void *capsule, int first, int n, double *data, int np)
{
    for (int k = 0; k < n; k++)
        if (fn(capsule, first + k, data + (long)k * np, np) != 0)
            return first + k + 1;
    return 0;
}
"""

_lib: ctypes.CDLL | None = None
_failed: str | None = None


def batch_lib(cache_root: Path) -> ctypes.CDLL | None:
    """The compiled loops (``rampnet_rows``, ``rampnet_params``), built in ``cache_root`` on
    first use, or None where they cannot be built here (then use the per-stage calls)."""
    global _lib, _failed
    if _lib is not None or _failed is not None:
        return _lib
    try:
        lib = ctypes.CDLL(str(compiled_library(SOURCE, "rampnet-batch", Path(cache_root))))
        lib.rampnet_rows.argtypes = [ctypes.c_void_p] * 4 + [
            ctypes.c_char_p, ctypes.c_int, ctypes.c_int, ctypes.c_void_p, ctypes.c_int]
        lib.rampnet_rows.restype = None
        lib.rampnet_params.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int,
                                       ctypes.c_int, ctypes.c_void_p, ctypes.c_int]
        lib.rampnet_params.restype = ctypes.c_int
        _lib = lib
    except Exception as exc:  # noqa: BLE001 - any failure: keep the Python loops
        _failed = f"{type(exc).__name__}: {exc}"
        log.warning("acados batch loops not available (%s); using per-stage calls", _failed)
    return _lib


def address(fn) -> int:
    """The C address of a ctypes function (to hand to the loops)."""
    return ctypes.cast(fn, ctypes.c_void_p).value


__all__ = ["SOURCE", "batch_lib", "address"]
