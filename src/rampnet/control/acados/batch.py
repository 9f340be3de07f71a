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
identical results); the reason is logged once. The MPC's own copies (tracking data, the
iterate in and out) go through ``rampnet_tracking`` / ``rampnet_iterate``: one call each,
with one argument, a struct of the pointers bound once per solver (a ctypes call's cost
grows with its arguments, ~0.1-0.2 us apiece).
"""
from __future__ import annotations

import ctypes
import logging
from pathlib import Path

from rampnet.native import load_compiled

log = logging.getLogger(__name__)

#: the loops; ``rampnet_tracking`` and ``rampnet_iterate`` take one struct of every
#: pointer and size an MPC step's copies need (``access._Io``, bound once per solver);
#: ``fn`` is ``ocp_nlp_out_get/set``, ``ocp_nlp_cost_model_set`` or
#: ``ocp_nlp_constraints_model_set`` (all: config, dims, out|in, stage, field, value), or a
#: solver's ``{name}_acados_update_params`` (capsule, stage, values, np)
SOURCE = r"""
#include <math.h>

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

/* one MPC step's copies through one call: the fields of rampnet.control.acados.access._Io */
typedef struct {
    rampnet_io_fn cost_set, constraints_set, out_set, out_get;
    void *config, *dims, *nlp_in, *nlp_out;
    int N, nx, nu, ny;
    double *x0, *yref, *yref_e, *xs, *us;
} rampnet_io;

/* x_0 fixed (lbx = ubx = x0), the stage references yref (N rows of ny), the terminal one */
void rampnet_tracking(const rampnet_io *io)
{
    io->constraints_set(io->config, io->dims, io->nlp_in, 0, "lbx", io->x0);
    io->constraints_set(io->config, io->dims, io->nlp_in, 0, "ubx", io->x0);
    for (int k = 0; k < io->N; k++)
        io->cost_set(io->config, io->dims, io->nlp_in, k, "yref", io->yref + (long)k * io->ny);
    io->cost_set(io->config, io->dims, io->nlp_in, io->N, "yref", io->yref_e);
}

/* the primal iterate between the solver and xs (N + 1 rows of nx), us (N rows of nu): out of
   the solver when get (returns 1 if every value read is finite), else into it (returns 1) */
int rampnet_iterate(const rampnet_io *io, int get)
{
    rampnet_io_fn fn = get ? io->out_get : io->out_set;
    for (int k = 0; k <= io->N; k++)
        fn(io->config, io->dims, io->nlp_out, k, "x", io->xs + (long)k * io->nx);
    for (int k = 0; k < io->N; k++)
        fn(io->config, io->dims, io->nlp_out, k, "u", io->us + (long)k * io->nu);
    if (!get)
        return 1;
    for (long i = 0; i < (long)(io->N + 1) * io->nx; i++)
        if (!isfinite(io->xs[i]))
            return 0;
    for (long i = 0; i < (long)io->N * io->nu; i++)
        if (!isfinite(io->us[i]))
            return 0;
    return 1;
}
"""

def _bind(path: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(path))
    lib.rampnet_rows.argtypes = [ctypes.c_void_p] * 4 + [
        ctypes.c_char_p, ctypes.c_int, ctypes.c_int, ctypes.c_void_p, ctypes.c_int]
    lib.rampnet_rows.restype = None
    lib.rampnet_params.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int,
                                   ctypes.c_int, ctypes.c_void_p, ctypes.c_int]
    lib.rampnet_params.restype = ctypes.c_int
    lib.rampnet_tracking.argtypes = [ctypes.c_void_p]
    lib.rampnet_tracking.restype = None
    lib.rampnet_iterate.argtypes = [ctypes.c_void_p, ctypes.c_int]
    lib.rampnet_iterate.restype = ctypes.c_int
    return lib


def batch_lib() -> ctypes.CDLL | None:
    """The compiled loops (``rampnet_rows``, ``rampnet_params``, ``rampnet_tracking``,
    ``rampnet_iterate``), built in the rampnet cache on first use, or None where they cannot
    be built here (then use the per-stage calls; the reason is logged once per cache folder
    and compiler, :func:`rampnet.native.load_compiled`)."""
    return load_compiled(SOURCE, "rampnet-batch", _bind, what="acados batch loops", log=log,
                         level=logging.WARNING, instead="using per-stage calls")


def address(fn) -> int:
    """The C address of a ctypes function (to hand to the loops)."""
    return ctypes.cast(fn, ctypes.c_void_p).value


__all__ = ["SOURCE", "batch_lib", "address"]
