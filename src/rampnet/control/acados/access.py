"""Fast copies in and out of a built solver (warm start, plan, references, stage
parameters): ctypes bindings made once per solver and the compiled loops of
:mod:`rampnet.control.acados.batch`."""
from __future__ import annotations

import ctypes
import logging
from typing import TYPE_CHECKING

import numpy as np

from rampnet.control.acados.batch import address, batch_lib
from rampnet.errors import ShapeError

if TYPE_CHECKING:  # pragma: no cover
    from acados.acados_template import AcadosOcpSolver

log = logging.getLogger(__name__)


class _ParamSetter:
    """``{name}_acados_update_params`` bound once (acados' own ``set`` re-binds it per call)."""

    def __init__(self, solver: "AcadosOcpSolver") -> None:
        fn = getattr(solver.shared_lib, f"{solver.model_name}_acados_update_params")
        fn.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.POINTER(ctypes.c_double), ctypes.c_int]
        fn.restype = ctypes.c_int
        self.fn, self.capsule = fn, solver.capsule
        self.np = int(solver.acados_ocp.dims.np)
        self.batch = batch_lib()
        self.fn_address = address(fn)

    def __call__(self, P: np.ndarray, first_stage: int = 0) -> None:
        P = np.ascontiguousarray(P, dtype=np.float64)
        if P.ndim != 2 or P.shape[1] != self.np:
            raise ShapeError("P", P.shape, f"(stages, {self.np})")
        base = P.ctypes.data
        if self.batch is not None:
            bad = self.batch.rampnet_params(self.fn_address, self.capsule, first_stage,
                                            P.shape[0], base, self.np)
            if bad:
                raise RuntimeError(f"acados update_params failed at stage {bad - 1}")
            return
        stride = P.strides[0]
        ptr_t = ctypes.POINTER(ctypes.c_double)
        for k in range(P.shape[0]):
            status = self.fn(self.capsule, first_stage + k, ctypes.cast(base + k * stride, ptr_t),
                             self.np)
            if status != 0:
                raise RuntimeError(f"acados update_params failed at stage {first_stage + k}")


def set_stage_params(solver: "AcadosOcpSolver", P: np.ndarray, first_stage: int = 0) -> None:
    """Set per-stage parameters: row k of ``P`` (stages, np) goes to stage ``first_stage + k``.

    Same effect as ``solver.set(k, "p", P[k])`` for every k (this acados version has no batched
    ``set_flat``): one call of the compiled loop (:mod:`rampnet.control.acados.batch`), or
    the per-stage calls with the ctypes binding done once per solver.
    """
    setter = getattr(solver, "_rampnet_param_setter", None)
    if setter is None:
        setter = solver._rampnet_param_setter = _ParamSetter(solver)
    setter(P, first_stage)


class _Io(ctypes.Structure):
    """The pointers and sizes of an MPC step's copies (``rampnet_io`` of
    :mod:`rampnet.control.acados.batch`), for its one-argument calls."""

    _fields_ = [(name, ctypes.c_void_p) for name in (
        "cost_set", "constraints_set", "out_set", "out_get", "config", "dims", "nlp_in",
        "nlp_out")] + [(name, ctypes.c_int) for name in ("N", "nx", "nu", "ny")] + [
        (name, ctypes.c_void_p) for name in ("x0", "yref", "yref_e", "xs", "us")]


class _OutAccess:
    """``ocp_nlp_out_get`` / ``ocp_nlp_out_set`` bound once, for whole-trajectory copies.

    Copies go through persistent buffers whose stage addresses are computed once (numpy's
    ``.ctypes`` attribute costs microseconds per access).
    """

    def __init__(self, solver: "AcadosOcpSolver") -> None:
        lib = solver.shared_lib
        sig = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p,
               ctypes.c_void_p]
        self.get = lib.ocp_nlp_out_get
        self.get.argtypes, self.get.restype = sig, None
        self.set = lib.ocp_nlp_out_set
        self.set.argtypes, self.set.restype = sig, None
        self.args = (solver.nlp_config, solver.nlp_dims, solver.nlp_out)
        dims = solver.acados_ocp.dims
        self.N, self.nx, self.nu = int(solver.N), int(dims.nx), int(dims.nu)
        self.xs = np.zeros((self.N + 1, self.nx))
        self.us = np.zeros((self.N, self.nu))
        self.batch = batch_lib()
        self.get_address, self.set_address = address(self.get), address(self.set)
        xa, ua = self.xs.ctypes.data, self.us.ctypes.data
        self.x_ptrs = [xa + k * self.xs.strides[0] for k in range(self.N + 1)]
        self.u_ptrs = [ua + k * self.us.strides[0] for k in range(self.N)]
        self.io = _Io(out_set=self.set_address, out_get=self.get_address,
                      config=self.args[0], dims=self.args[1], nlp_out=self.args[2],
                      N=self.N, nx=self.nx, nu=self.nu, xs=xa, us=ua)
        self.io_address = ctypes.addressof(self.io)
        #: whether the values of the last :func:`get_iterate` were all finite
        self.finite = True


def _out_access(solver: "AcadosOcpSolver") -> _OutAccess:
    acc = getattr(solver, "_rampnet_out_access", None)
    if acc is None:
        acc = solver._rampnet_out_access = _OutAccess(solver)
    return acc


def get_iterate(solver: "AcadosOcpSolver") -> tuple[np.ndarray, np.ndarray]:
    """Current primal iterate: states (N+1, nx) and inputs (N, nu) (like ``solver.get`` per
    stage). :func:`iterate_finite` then tells whether every value was finite."""
    acc = _out_access(solver)
    if acc.batch is not None:
        acc.finite = bool(acc.batch.rampnet_iterate(acc.io_address, 1))
    else:
        _copy_rows(acc, acc.get, acc.get_address)
        acc.finite = bool(np.isfinite(acc.xs).all() and np.isfinite(acc.us).all())
    return acc.xs.copy(), acc.us.copy()


def iterate_finite(solver: "AcadosOcpSolver") -> bool:
    """Whether the states and inputs the last :func:`get_iterate` read were all finite."""
    return _out_access(solver).finite


def _copy_rows(acc: _OutAccess, fn, fn_address: int) -> None:
    """``fn`` (ocp_nlp_out_get or _set) over every stage's x and u, between the solver and
    ``acc.xs`` / ``acc.us``: one compiled loop each, or the per-stage calls."""
    if acc.batch is not None:
        acc.batch.rampnet_rows(fn_address, *acc.args, b"x", 0, acc.N + 1, acc.x_ptrs[0], acc.nx)
        acc.batch.rampnet_rows(fn_address, *acc.args, b"u", 0, acc.N, acc.u_ptrs[0], acc.nu)
        return
    for k, ptr in enumerate(acc.x_ptrs):
        fn(*acc.args, k, b"x", ptr)
    for k, ptr in enumerate(acc.u_ptrs):
        fn(*acc.args, k, b"u", ptr)


def set_iterate(solver: "AcadosOcpSolver", xs: np.ndarray, us: np.ndarray) -> None:
    """Set the primal initial guess: states (N+1, nx) and inputs (N, nu)."""
    acc = _out_access(solver)
    xs = np.asarray(xs, dtype=np.float64)
    us = np.asarray(us, dtype=np.float64)
    if xs.shape != (acc.N + 1, acc.nx) or us.shape != (acc.N, acc.nu):
        bad, shape, want = (("xs", xs.shape, (acc.N + 1, acc.nx)) if xs.shape != (acc.N + 1, acc.nx)
                            else ("us", us.shape, (acc.N, acc.nu)))
        raise ShapeError(bad, shape, str(want))
    acc.xs[:] = xs
    acc.us[:] = us
    if acc.batch is not None:
        acc.batch.rampnet_iterate(acc.io_address, 0)
    else:
        _copy_rows(acc, acc.set, acc.set_address)


class _InAccess:
    """``ocp_nlp_cost_model_set`` / ``ocp_nlp_constraints_model_set`` bound once.

    acados' own ``solver.set`` re-declares the ctypes signature and queries dimensions on every
    call (~15 us); the MPC sets N+3 such fields per control step.
    """

    def __init__(self, solver: "AcadosOcpSolver") -> None:
        lib = solver.shared_lib
        sig = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p,
               ctypes.c_void_p]
        self.cost = lib.ocp_nlp_cost_model_set
        self.cost.argtypes = sig
        self.constraints = lib.ocp_nlp_constraints_model_set
        self.constraints.argtypes = sig
        self.args = (solver.nlp_config, solver.nlp_dims, solver.nlp_in)
        dims = solver.acados_ocp.dims
        self.N, self.nx, self.ny = int(solver.N), int(dims.nx), int(dims.ny)
        self.batch = batch_lib()
        self.cost_address = address(self.cost)
        # the step's data, written here and sent by one call (rampnet_tracking)
        self.x0 = np.zeros(self.nx)
        self.Y = np.zeros((self.N, self.ny))
        self.y_e = np.zeros(self.nx)
        self.io = _Io(cost_set=self.cost_address, constraints_set=address(self.constraints),
                      config=self.args[0], dims=self.args[1], nlp_in=self.args[2], N=self.N,
                      nx=self.nx, ny=self.ny, x0=self.x0.ctypes.data, yref=self.Y.ctypes.data,
                      yref_e=self.y_e.ctypes.data)
        self.io_address = ctypes.addressof(self.io)


def _in_access(solver: "AcadosOcpSolver") -> _InAccess:
    acc = getattr(solver, "_rampnet_in_access", None)
    if acc is None:
        acc = solver._rampnet_in_access = _InAccess(solver)
    return acc


def set_tracking_data(solver: "AcadosOcpSolver", x0: np.ndarray, Y: np.ndarray,
                      y_e: np.ndarray) -> None:
    """Fix x_0 = ``x0`` (nx,) and set stage references ``Y`` (N, ny) and terminal ``y_e`` (nx,).

    Same effect as ``solver.set(0, "lbx"/"ubx", x0)``, ``solver.set(k, "yref", Y[k])`` and
    ``solver.set(N, "yref", y_e)``.
    """
    acc = _in_access(solver)
    x0, Y, y_e = np.asarray(x0), np.asarray(Y), np.asarray(y_e)
    if x0.shape != (acc.nx,) or Y.shape != (acc.N, acc.ny) or y_e.shape != (acc.nx,):
        raise ShapeError("x0/Y/y_e", (x0.shape, Y.shape, y_e.shape),
                         f"({acc.nx},), ({acc.N}, {acc.ny}), ({acc.nx},)")
    acc.x0[:] = x0
    acc.Y[:] = Y
    acc.y_e[:] = y_e
    _send_tracking(acc)


def set_tracking_rows(solver: "AcadosOcpSolver", x0: np.ndarray, Yx: np.ndarray,
                      Yu: np.ndarray) -> None:
    """:func:`set_tracking_data` with ``Y = [Yx[:N], Yu]`` and ``y_e = Yx[N]``: the state
    references (N+1, nx) and input references (N, nu) as the MPC holds them, copied straight
    into the solver's rows (no stacked copy)."""
    acc = _in_access(solver)
    n, nx = acc.N, acc.nx
    if x0.shape != (nx,) or Yx.shape != (n + 1, nx) or Yu.shape != (n, acc.ny - nx):
        raise ShapeError("x0/Yx/Yu", (x0.shape, Yx.shape, Yu.shape),
                         f"({nx},), ({n + 1}, {nx}), ({n}, {acc.ny - nx})")
    acc.x0[:] = x0
    acc.Y[:, :nx] = Yx[:n]
    acc.Y[:, nx:] = Yu
    acc.y_e[:] = Yx[n]
    _send_tracking(acc)


def _send_tracking(acc: _InAccess) -> None:
    """The buffers ``acc.x0``, ``acc.Y``, ``acc.y_e`` into the solver: one compiled call, or
    the same acados calls one by one."""
    if acc.batch is not None:
        acc.batch.rampnet_tracking(acc.io_address)
        return
    acc.constraints(*acc.args, 0, b"lbx", acc.io.x0)
    acc.constraints(*acc.args, 0, b"ubx", acc.io.x0)
    base, stride = acc.io.yref, acc.Y.strides[0]
    for k in range(acc.N):
        acc.cost(*acc.args, k, b"yref", base + k * stride)
    acc.cost(*acc.args, acc.N, b"yref", acc.io.yref_e)
