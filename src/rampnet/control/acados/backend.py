"""acados SQP-RTI backend (HPIPM, partial condensing) of the tracking MPC.

Models with a cheap symbolic step (``model.casadi_step()``, unless the model asks for
``solver_form = "affine"``) are compiled into the solver -
with their constants (trained weights) as runtime parameters when the model offers
``casadi_step_parametric()``, so one build serves every retrained model. A model with a
symbolic base step and a learned correction (``casadi_base_step()``, RAMP-Net's nominal
base) enters as a hybrid: the base compiled, the correction as per-stage affine parameters
(``linearize_correction``). All others enter as per-stage affine models whose values and
Jacobians the controller computes batched and passes as parameters (see
:mod:`rampnet.control.acados`).

Cost scaling: acados multiplies stage costs by dt but not the terminal cost; the terminal
weight is passed as ``dt * Q_terminal`` so that the problem equals the CasADi backend's
(sum of stage costs + terminal cost, all unscaled) up to the constant factor dt / 2.
"""
from __future__ import annotations

import re

import numpy as np

from rampnet.control.acados import (
    build_solver,
    get_iterate,
    iterate_finite,
    make_tracking_ocp,
    pack_affine_params,
    pack_reduced_params,
    set_iterate,
    set_stage_params,
    set_tracking_rows,
)
from rampnet.control.rti import RtiProblem, RtiSolution
from rampnet.models.base import DynamicsModel, Linearization, ModelForm, ReducedLinearization
from rampnet.quadrotor.dynamics import NX


class AcadosRtiBackend:
    """``offset``: the solve takes per-stage additive offsets of the step (online adaptation):
    in F0 of the affine forms, as per-stage parameters after theta of a compiled step."""

    name = "acados"

    def __init__(self, problem: RtiProblem, model: DynamicsModel, offset: bool = False,
                 form: ModelForm | None = None) -> None:
        """``form``: the model's :class:`~rampnet.models.base.ModelForm` (the controller's,
        computed once; ``model.form()`` when not given)."""
        self.problem = problem
        form = model.form() if form is None else form
        step, theta, base = form.solver_step, form.theta, form.base
        self.needs_linearization = form.needs_linearization
        #: which of the model's linearisations the solver takes: "full" (F, A, B of the whole
        #: step, affine model) or "correction" (of F minus the compiled base step, hybrid model)
        self.linearization = "correction" if form.hybrid else "full"
        self.x_cols = np.asarray(form.x_cols) if form.hybrid else None
        kind = {"hybrid": "hyb", "affine": "aff"}.get(form.solver) or (
            "par" if theta is not None else "sym")
        #: a compiled step with an offset parameter (adaptation)
        self.offset = bool(offset) and step is not None
        kind += "_off" if self.offset else ""
        kind += "_act" if form.nx > NX else ""  # the rotor thrusts as states
        name = re.sub(r"\W", "_", f"rampnet_{model.name}_{kind}")
        Q, R = np.diag(problem.Q), np.diag(problem.R)
        ocp = make_tracking_ocp(name, form.nx, form.nu, problem.N, problem.N * problem.dt, Q, R,
                                problem.dt * np.diag(problem.Q_terminal), problem.u_min,
                                problem.u_max, disc_dyn=step, base_dyn=base, x_cols=self.x_cols,
                                offset=self.offset)
        self.solver = build_solver(ocp)
        self._theta = np.zeros(0) if theta is None else np.asarray(theta, dtype=float)
        if theta is not None or self.offset:  # the same theta on every stage, offsets 0
            row = np.concatenate([self._theta, np.zeros(form.nx if self.offset else 0)])
            set_stage_params(self.solver, np.tile(row, (problem.N + 1, 1)))
        #: the stage parameter rows, reused every solve
        self._params = np.empty((problem.N, int(self.solver.acados_ocp.dims.np)))

    def solve(self, x0: np.ndarray, X_guess: np.ndarray, U_guess: np.ndarray,
              Yx: np.ndarray, Yu: np.ndarray, lin: Linearization | None,
              offset: np.ndarray | None = None) -> RtiSolution:
        """``offset`` (N, 13): per-stage offsets of a compiled step built with ``offset``."""
        solver, n = self.solver, self.problem.N
        set_tracking_rows(solver, x0, Yx, Yu)
        if offset is not None and self.offset:
            P = self._params
            P[:, :self._theta.shape[0]] = self._theta
            P[:, self._theta.shape[0]:] = offset
            set_stage_params(solver, P)
        if self.needs_linearization:
            # a reduced linearisation carries its point z = [x[cols], u] (the MPC's X_guess[:n],
            # U_guess): packed as it is, without densifying A and B
            if isinstance(lin, ReducedLinearization) and self.x_cols is not None \
                    and (lin.x_cols is self.x_cols or np.array_equal(lin.x_cols, self.x_cols)):
                P = pack_reduced_params(lin.F, lin.J, lin.z, out=self._params)
            else:
                P = pack_affine_params(lin.F, lin.A, lin.B, X_guess[:n], U_guess, self.x_cols)
            set_stage_params(solver, P)
        set_iterate(solver, X_guess, U_guess)
        status = int(solver.solve())
        X, U = get_iterate(solver)
        return RtiSolution(X=X, U=U, status=status,
                           message="" if status == 0 else f"acados status {status}",
                           finite=iterate_finite(solver))
