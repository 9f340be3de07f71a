"""The MPC's optimal control problem: tracking cost, input bounds, SQP-RTI with HPIPM, and
the dynamics (compiled, per-stage affine, or a compiled base plus an affine correction)."""
from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

from rampnet.control.acados.env import _quiet, setup_environment
from rampnet.errors import ConfigError, ShapeError

if TYPE_CHECKING:  # pragma: no cover
    import casadi
    from acados.acados_template import AcadosOcp

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------------
# the MPC recipe
# --------------------------------------------------------------------------------------------
def affine_param_size(nx: int, nu: int, nk: int | None = None) -> int:
    """Length of the per-stage parameter vector of the affine model: nx + nx nk + nx nu + nk + nu
    (nk = nx, or the number of ``x_cols``)."""
    nk = nx if nk is None else nk
    return nx + nx * nk + nx * nu + nk + nu


def pack_affine_params(F0: np.ndarray, A: np.ndarray, B: np.ndarray, x_bar: np.ndarray,
                       u_bar: np.ndarray, x_cols: np.ndarray | None = None) -> np.ndarray:
    """Stage parameters (N, np) of the affine model from batched linearisations.

    Layout of one row: ``[F0 (nx), vec(A) (nx*nk), vec(B) (nx*nu), x_bar (nk), u_bar (nu)]`` with
    ``vec`` **column-major** (Fortran order, CasADi's ``reshape`` convention):
    ``vec(A)[i + nx*j] = A[i, j]``. Inputs: F0 (N, nx), A (N, nx, nx), B (N, nx, nu),
    x_bar (N, nx), u_bar (N, nu). ``x_cols`` (nk,): only these columns of A and entries of
    x_bar (the model's other columns are zero); None = all. The rows of
    :func:`pack_reduced_params` with J = [A[:, :, x_cols], B], z = [x_bar[:, x_cols], u_bar].
    """
    F0, A, B = np.asarray(F0, float), np.asarray(A, float), np.asarray(B, float)
    x_bar, u_bar = np.asarray(x_bar, float), np.asarray(u_bar, float)
    if x_cols is not None:
        A, x_bar = A[:, :, x_cols], x_bar[:, x_cols]
    return pack_reduced_params(F0, np.concatenate([A, B], axis=2),
                               np.concatenate([x_bar, u_bar], axis=1))


def pack_reduced_params(F0: np.ndarray, J: np.ndarray, z: np.ndarray,
                        out: np.ndarray | None = None) -> np.ndarray:
    """Stage parameters (N, nx + nx*nz + nz) of the affine model ``F0 + J (z - z_bar)`` in
    the inputs z = [x[x_cols], u]: rows ``[F0 (nx), vec(J) (nx*nz), z_bar (nz)]``, ``vec``
    column-major (so vec(J) = [vec(A[:, x_cols]), vec(B)], the layout of
    :func:`pack_affine_params`). F0 (N, nx), J (N, nx, nz) (any float dtype), z (N, nz);
    written into ``out`` when given (three copies, no allocation)."""
    n, nx = F0.shape
    nz = z.shape[1]
    if J.shape != (n, nx, nz) or z.shape != (n, nz):
        raise ShapeError("F0/J/z", (F0.shape, J.shape, z.shape),
                         f"(N, {nx}), (N, {nx}, nz), (N, nz)")
    if out is None:
        out = np.empty((n, nx + nx * nz + nz))
    elif out.shape != (n, nx + nx * nz + nz) or out.dtype != np.float64:
        raise ShapeError("out", out.shape, f"({n}, {nx + nx * nz + nz}) float64")
    out[:, :nx] = F0
    jt = out[:, nx:nx + nx * nz]
    jt.shape = (n, nz, nx)  # a view (raises rather than copy)
    jt[...] = J.transpose(0, 2, 1)
    out[:, nx + nx * nz:] = z
    return out


def make_tracking_ocp(name: str, nx: int, nu: int, N: int, horizon: float, Q: np.ndarray,
                      R: np.ndarray, Q_terminal: np.ndarray, u_min: np.ndarray,
                      u_max: np.ndarray, disc_dyn: "casadi.Function | None" = None,
                      qp_solver_cond_N: int | None = None,
                      nlp_solver_type: str = "SQP_RTI",
                      base_dyn: "casadi.Function | None" = None,
                      x_cols: np.ndarray | None = None, offset: bool = False) -> "AcadosOcp":
    """The MPC's OCP: discrete dynamics, LINEAR_LS tracking of [x; u], bounds on u, SQP-RTI.

    Dynamics: ``x_{k+1} = disc_dyn(x_k, u_k[, theta])`` compiled into the solver when ``disc_dyn`` (a CasADi
    Function x, u -> x_next) is given; otherwise the affine per-stage parametric model
    ``x_{k+1} = F0 + A (x - x_bar) + B (u - u_bar)`` with parameters laid out as in
    :func:`pack_affine_params` (set them with :func:`set_stage_params`); with ``x_cols`` only
    those columns of A (and entries of x_bar) are parameters. ``base_dyn`` (an SX Function
    x, u -> x_next) makes it the hybrid model ``x_{k+1} = base_dyn(x, u) + F0 + A (x - x_bar)
    + B (u - u_bar)``: the base compiled (acados linearises it in generated code), the
    affine part the per-stage linearisation of a model's correction. ``offset`` (with
    ``disc_dyn``): ``x_{k+1} = disc_dyn(x, u[, theta]) + d`` with a per-stage parameter d (nx)
    after theta (an online adaptation's correction; the affine forms take it in F0).

    Cost: ``y_k = [x_k; u_k]``, ``W = blockdiag(Q, R)`` on stages 0..N-1 (acados multiplies stage
    costs by dt = horizon / N), ``y_N = x_N`` with ``Q_terminal``; references are set per stage
    with ``solver.set(k, "yref", [x_ref_k; u_ref_k])`` and ``solver.set(N, "yref", x_ref_N)``.
    Constraints: ``u_min <= u_k <= u_max`` on every stage; ``x_0`` fixed (set ``lbx``/``ubx`` at
    stage 0). Solver: ``nlp_solver_type`` (SQP_RTI default, or SQP), PARTIAL_CONDENSING_HPIPM with
    ``qp_solver_cond_N`` (default ``N // 4``), Gauss-Newton Hessian, print level 0.
    """
    import casadi as ca

    setup_environment()
    with _quiet():
        from acados.acados_template import AcadosModel, AcadosOcp

    for field, val in (("nx", nx), ("nu", nu), ("N", N)):
        if int(val) != val or val < 1:
            raise ConfigError(field, val, "an integer >= 1")
    if not (np.isfinite(horizon) and horizon > 0):
        raise ConfigError("horizon", horizon, "a finite time > 0 s")
    Q, R, Q_terminal = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (Q, R, Q_terminal))
    for field, mat, n in (("Q", Q, nx), ("R", R, nu), ("Q_terminal", Q_terminal, nx)):
        if mat.shape != (n, n):
            raise ConfigError(field, mat.shape, f"shape ({n}, {n})")
        if not np.all(np.isfinite(mat)) or np.min(np.linalg.eigvalsh(0.5 * (mat + mat.T))) < -1e-12:
            raise ConfigError(field, "matrix", "a finite symmetric positive semi-definite matrix")
    u_min = np.asarray(u_min, dtype=float).reshape(-1)
    u_max = np.asarray(u_max, dtype=float).reshape(-1)
    if u_min.shape != (nu,) or u_max.shape != (nu,) or np.any(u_min > u_max):
        raise ConfigError("u_min/u_max", (u_min, u_max), f"two ({nu},) arrays with u_min <= u_max")
    if qp_solver_cond_N is None:
        qp_solver_cond_N = max(1, N // 4)
    if not 1 <= qp_solver_cond_N <= N:
        raise ConfigError("qp_solver_cond_N", qp_solver_cond_N, f"an integer in [1, {N}]")
    if nlp_solver_type not in ("SQP_RTI", "SQP"):
        raise ConfigError("nlp_solver_type", nlp_solver_type, "'SQP_RTI' or 'SQP'")

    model = AcadosModel()
    model.name = name
    if disc_dyn is not None:
        if disc_dyn.n_in() not in (2, 3) or disc_dyn.size1_in(0) != nx \
                or disc_dyn.size1_in(1) != nu or disc_dyn.size1_out(0) != nx:
            raise ConfigError("disc_dyn", disc_dyn, f"a casadi Function (x[{nx}], u[{nu}]"
                              f"[, theta]) -> x[{nx}]")
        sym = ca.SX.sym if disc_dyn.is_a("SXFunction") else ca.MX.sym
        x, u = sym("x", nx), sym("u", nu)
        model.x, model.u = x, u
        n_p = 0
        if disc_dyn.n_in() == 3:  # model constants as runtime parameters (set after the build)
            n_p = disc_dyn.size1_in(2)
            model.p = sym("theta", n_p)
            model.disc_dyn_expr = disc_dyn(x, u, model.p)
        else:
            model.disc_dyn_expr = disc_dyn(x, u)
        if offset:  # an additive per-stage offset d after theta
            d = sym("d", nx)
            model.p = d if n_p == 0 else ca.vertcat(model.p, d)
            model.disc_dyn_expr = model.disc_dyn_expr + d
            n_p += nx
    else:
        x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        cols = list(range(nx)) if x_cols is None else [int(c) for c in x_cols]
        if not cols or sorted(set(cols)) != cols or cols[0] < 0 or cols[-1] >= nx:
            raise ConfigError("x_cols", x_cols, f"increasing distinct state indices in [0, {nx})")
        nk = len(cols)
        n_p = affine_param_size(nx, nu, nk)
        p = ca.SX.sym("p", n_p)
        i = 0
        F0 = p[i:i + nx]; i += nx  # noqa: E702
        A = ca.reshape(p[i:i + nx * nk], nx, nk); i += nx * nk  # noqa: E702
        B = ca.reshape(p[i:i + nx * nu], nx, nu); i += nx * nu  # noqa: E702
        x_bar = p[i:i + nk]; i += nk  # noqa: E702
        u_bar = p[i:i + nu]
        model.x, model.u, model.p = x, u, p
        affine = F0 + ca.mtimes(A, x[cols] - x_bar) + ca.mtimes(B, u - u_bar)
        if base_dyn is not None:
            if not base_dyn.is_a("SXFunction") or base_dyn.n_in() != 2 \
                    or base_dyn.size1_in(0) != nx or base_dyn.size1_in(1) != nu \
                    or base_dyn.size1_out(0) != nx:
                raise ConfigError("base_dyn", base_dyn,
                                  f"an SX casadi Function (x[{nx}], u[{nu}]) -> x[{nx}]")
            affine = base_dyn(x, u) + affine
        model.disc_dyn_expr = affine
    model.xdot = ca.SX.sym("xdot", 0) if isinstance(x, ca.SX) else ca.MX.sym("xdot", 0)
    model.z = ca.SX.sym("z", 0) if isinstance(x, ca.SX) else ca.MX.sym("z", 0)
    model.f_expl_expr = None
    model.f_impl_expr = None

    ocp = AcadosOcp()
    ocp.model = model
    ocp.dims.N = int(N)
    ny = nx + nu
    ocp.cost.cost_type = "LINEAR_LS"
    ocp.cost.cost_type_e = "LINEAR_LS"
    W = np.zeros((ny, ny))
    W[:nx, :nx], W[nx:, nx:] = Q, R
    ocp.cost.W = W
    ocp.cost.Vx = np.vstack([np.eye(nx), np.zeros((nu, nx))])
    ocp.cost.Vu = np.vstack([np.zeros((nx, nu)), np.eye(nu)])
    ocp.cost.yref = np.zeros(ny)
    ocp.cost.W_e = Q_terminal
    ocp.cost.Vx_e = np.eye(nx)
    ocp.cost.yref_e = np.zeros(nx)

    ocp.constraints.lbu = u_min
    ocp.constraints.ubu = u_max
    ocp.constraints.idxbu = np.arange(nu)
    with _quiet():
        ocp.constraints.x0 = np.zeros(nx)  # prints a note in this acados version
    if n_p:
        ocp.parameter_values = np.zeros(n_p)

    opts = ocp.solver_options
    opts.tf = float(horizon)
    opts.integrator_type = "DISCRETE"
    opts.nlp_solver_type = nlp_solver_type
    opts.qp_solver = "PARTIAL_CONDENSING_HPIPM"
    opts.qp_solver_cond_N = int(qp_solver_cond_N)
    opts.hessian_approx = "GAUSS_NEWTON"
    opts.print_level = 0
    return ocp


