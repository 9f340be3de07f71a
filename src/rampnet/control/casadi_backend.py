"""CasADi-only RTI backend: one Gauss-Newton SQP step of the multiple-shooting problem as a QP.

Used where acados cannot load.  The QP is built once, symbolically in its parameters (initial
state, per-stage linearisations, references), and solved by CasADi's ``qpsol`` (qrqp or OSQP).
With the stage models linearised at the current iterate this is exactly the QP that acados'
SQP-RTI solves, so both backends give the same controls (tested).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from rampnet.control.rti import RtiProblem, RtiSolution
from rampnet.models.base import Linearization
from rampnet.quadrotor.dynamics import NU


class CasadiRtiBackend:
    """Gauss-Newton RTI over the affine stage models F0 + A (x - x_bar) + B (u - u_bar)."""

    name = "casadi"
    needs_linearization = True

    def __init__(self, problem: RtiProblem, qp_solver: str = "qrqp") -> None:
        self.problem = problem
        n = problem.N
        NX = self._nx = problem.nx  # noqa: N806 - the state size: 13, or 17 with rotor thrusts
        X = ca.SX.sym("X", NX, n + 1)
        U = ca.SX.sym("U", NU, n)
        x0 = ca.SX.sym("x0", NX)
        F0 = ca.SX.sym("F0", NX, n)
        A = ca.SX.sym("A", NX * NX, n)  # column-major vec(A_k) per column
        B = ca.SX.sym("B", NX * NU, n)
        xbar = ca.SX.sym("xbar", NX, n)
        ubar = ca.SX.sym("ubar", NU, n)
        yx = ca.SX.sym("yx", NX, n + 1)
        yu = ca.SX.sym("yu", NU, n)
        Q = ca.diag(ca.DM(problem.Q))
        R = ca.diag(ca.DM(problem.R))
        Qe = ca.diag(ca.DM(problem.Q_terminal))
        cost = 0
        g = [X[:, 0] - x0]
        for k in range(n):
            ex, eu = X[:, k] - yx[:, k], U[:, k] - yu[:, k]
            cost += ca.bilin(Q, ex, ex) + ca.bilin(R, eu, eu)
            Ak = ca.reshape(A[:, k], NX, NX)
            Bk = ca.reshape(B[:, k], NX, NU)
            pred = F0[:, k] + Ak @ (X[:, k] - xbar[:, k]) + Bk @ (U[:, k] - ubar[:, k])
            g.append(X[:, k + 1] - pred)
        ee = X[:, n] - yx[:, n]
        cost += ca.bilin(Qe, ee, ee)
        # interleave [x0, u0, x1, u1, ..., xN] so the KKT matrix is banded
        w = ca.vertcat(*[ca.vertcat(X[:, k], U[:, k]) for k in range(n)], X[:, n])
        p = ca.vertcat(*(ca.vec(s) for s in (x0, F0, A, B, xbar, ubar, yx, yu)))
        opts: dict = {"error_on_fail": False}
        if qp_solver == "qrqp":
            opts.update(print_iter=False, print_header=False, print_info=False)
        else:
            opts["osqp"] = {"verbose": False, "eps_abs": 1e-8, "eps_rel": 1e-8,
                            "max_iter": 20000, "polish": True}
        self._solver = ca.qpsol("rti_qp", qp_solver, {"x": w, "p": p, "f": cost,
                                                      "g": ca.vertcat(*g)}, opts)
        self._ng = NX * (n + 1)
        lb = np.full((n, NX + NU), -np.inf)
        ub = np.full((n, NX + NU), np.inf)
        lb[:, NX:], ub[:, NX:] = problem.u_min, problem.u_max
        self._lbx = np.concatenate([lb.ravel(), np.full(NX, -np.inf)])
        self._ubx = np.concatenate([ub.ravel(), np.full(NX, np.inf)])

    def solve(self, x0: np.ndarray, X_guess: np.ndarray, U_guess: np.ndarray,
              Yx: np.ndarray, Yu: np.ndarray, lin: Linearization | None) -> RtiSolution:
        n, NX = self.problem.N, self._nx  # noqa: N806
        assert lin is not None, "the casadi backend needs stage linearisations"
        # column-major vec of each A_k, stacked as columns: (169, N) flattened column-major
        A = lin.A.transpose(0, 2, 1).reshape(n, NX * NX)
        B = lin.B.transpose(0, 2, 1).reshape(n, NX * NU)
        p = np.concatenate([
            x0, lin.F.ravel(), A.ravel(), B.ravel(), X_guess[:n].ravel(), U_guess.ravel(),
            Yx.ravel(), Yu.ravel(),
        ])
        w0 = np.concatenate([np.hstack([X_guess[:n], U_guess]).ravel(), X_guess[n]])
        sol = self._solver(x0=w0, p=p, lbx=self._lbx, ubx=self._ubx, lbg=0, ubg=0)
        ok = bool(self._solver.stats().get("success", False))
        w = np.asarray(sol["x"]).ravel()
        XU = w[: n * (NX + NU)].reshape(n, NX + NU)
        X = np.vstack([XU[:, :NX], w[n * (NX + NU):]])
        U = XU[:, NX:]
        return RtiSolution(X=X, U=U, status=0 if ok else 1,
                           message="" if ok else str(self._solver.stats().get("return_status")))
