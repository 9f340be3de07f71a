"""Real-time tracking MPC over any dynamics model, with safe fallbacks.

One real-time iteration (RTI) per control call: the previous plan, shifted to the current
time, is the linearisation point; the backend solves one QP.  Learned models are linearised
batched outside the solver (values and Jacobians of all N stages in one call) and enter the
QP as per-stage affine models; models with a cheap symbolic step can be compiled instead.

A solver failure, a non-finite solution, an exceeded time budget or a model returning
non-finite/absurd values never raises: the controller applies the previous plan shifted to
now (fallback 1) or, when no usable plan exists, hover thrust (fallback 2), and counts why.
"""
from __future__ import annotations

import logging
import math
import time
from collections import Counter
from dataclasses import dataclass
from typing import Callable

import numpy as np

from rampnet.control.reference import ReferenceTable
from rampnet.control.rti import RtiProblem, RtiSolution
from rampnet.control.settings import MpcSettings
from rampnet.errors import ConfigError, ShapeError, same_step
from rampnet.models.actuator import ActuatedModel
from rampnet.models.base import DynamicsModel, Linearization, ModelForm
from rampnet.quadrotor.dynamics import NX, hover_input

log = logging.getLogger(__name__)

#: Jacobian entries beyond this are treated as a model fault (a 0.05 s flow map of a
#: quadrotor has entries of order 1-10).
MAX_JACOBIAN = 1e6
FALLBACK_NONE, FALLBACK_SHIFTED_PLAN, FALLBACK_HOVER = 0, 1, 2
#: reference grid points per model step (dt / 50 = 1 ms: exact for 100, 200, 500, 1000 Hz)
REFERENCE_GRID = 50


@dataclass
class _Plan:
    t0: float
    X: np.ndarray  # (N+1, 13) at t0 + k dt
    U: np.ndarray  # (N, 4) on [t0 + k dt, t0 + (k+1) dt)


def make_backend(settings: MpcSettings, problem: RtiProblem, model: DynamicsModel,
                 form: ModelForm | None = None):
    """The RTI backend named by ``settings.backend`` ("auto": acados if it loads, else casadi),
    for ``model`` entering as ``form`` (``model.form()`` when not given)."""
    form = model.form() if form is None else form
    backend = settings.backend
    if backend in ("auto", "acados"):
        # only the backend a flight uses is loaded (each ~40 ms)
        from rampnet.control.acados import acados_available

        ok, why = acados_available()
        if ok:
            # only the backend a flight uses is loaded (each ~40 ms)
            from rampnet.control.acados.backend import AcadosRtiBackend

            try:
                # with adaptation on, a compiled step takes the correction as parameters
                return AcadosRtiBackend(problem, model, offset=settings.adapt.on, form=form)
            except ConfigError:  # a bad setting is the caller's, not the machine's
                raise
            except Exception as exc:  # noqa: BLE001 - "auto": any build/load failure falls back
                if backend == "acados":
                    raise
                why = f"the solver could not be built or loaded: {type(exc).__name__}: {exc}"
        elif backend == "acados":
            raise ConfigError("backend", backend, f"a backend that loads here (acados: {why})")
        log.warning("acados unusable (%s); using the casadi backend", why)
    # only the backend a flight uses is loaded (each ~40 ms)
    from rampnet.control.casadi_backend import CasadiRtiBackend

    return CasadiRtiBackend(problem, settings.qp_solver)


class MpcController:
    """``control(t, x) -> u`` tracking ``trajectory`` with ``model`` as the prediction model.

    Args:
        model: any :class:`~rampnet.models.base.DynamicsModel` with ``model.dt == settings.dt``.
        trajectory: object with ``sample(t, airframe)`` returning a reference with ``state()``
            (K, 13) and ``u`` (K, 4) feed-forward thrusts.
        settings: :class:`MpcSettings`.
        fault_injector: optional ``f(step_index) -> None | "status" | "nan" | "timeout" |
            "model"`` used by reliability tests to inject faults.

    With ``settings.adapt`` on, an :class:`~rampnet.control.adapt.Adapter` corrects the
    model's prediction from the flight's own transitions (:attr:`adapter`).

    A model with the rotor thrusts as states (:class:`~rampnet.models.actuator.ActuatedModel`,
    ``form.motor_time_constant`` > 0) predicts from ``[x, a]``: the controller estimates the
    thrusts ``a`` by running the same lag over the commands it sent (:attr:`actuator_state`;
    the first call, with nothing sent yet, takes the reference's feed-forward thrust), and the
    solver's decision variable is the command.
    """

    def __init__(self, model: DynamicsModel, trajectory, settings: MpcSettings | None = None,
                 fault_injector: Callable[[int], str | None] | None = None) -> None:
        self.settings = settings or MpcSettings()
        if not same_step(model.dt, self.settings.dt):
            raise ConfigError("model.dt", model.dt,
                              f"the MPC step horizon/N = {self.settings.dt:g} s")
        if self.settings.motor_time_constant > 0.0 and not isinstance(model, ActuatedModel):
            model = ActuatedModel(model, self.settings.motor_time_constant)
        self.model = model
        self.airframe = model.airframe
        self.trajectory = trajectory
        #: how the model enters the solver and the adapter, computed once
        self.form = model.form()
        if self.form.nx != NX and self.settings.adapt.on:
            raise ConfigError("adapt", self.settings.adapt.method,
                              "off with an actuator state (motor_time_constant > 0): online "
                              "adaptation of a model with the rotor thrusts as states is not "
                              "implemented")
        self.problem = RtiProblem.from_settings(self.settings, self.airframe, self.form.nx)
        self._tau = float(self.form.motor_time_constant)
        self.adapter = None
        if self.settings.adapt.on:
            # local: adaptation imports scipy's BLAS and its compiled steps, which a flight
            # with the frozen model never needs (issue 32: start-up)
            from rampnet.control.adapt import make_adapter

            self.adapter = make_adapter(self.settings.adapt, model, self.form)
        self.backend = make_backend(self.settings, self.problem, model, self.form)
        self.fault_injector = fault_injector
        self.name = f"{model.name}-mpc"
        self._hover = hover_input(self.airframe)
        self.reset()

    def reset(self) -> None:
        """Forget the plan and the counters (call before a new flight)."""
        self._plan: _Plan | None = None
        self._step = 0
        self.last_fallback = FALLBACK_NONE
        self.fallback_reasons: Counter[str] = Counter()
        self.last_solution: RtiSolution | None = None
        self._table: ReferenceTable | None = None
        self._shift_rows: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        #: the rotor thrusts (4, N) the controller estimates from its own commands (models
        #: with an actuator state), and the last command sent with its time
        self.actuator_state: np.ndarray | None = None
        self._sent: tuple[float, np.ndarray] | None = None
        if self.adapter is not None:
            self.adapter.reset()

    # -- reference and warm start -------------------------------------------------------
    def _reference(self, t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n, dt = self.problem.N, self.problem.dt
        if self._table is None:
            t_end = getattr(self.trajectory, "duration", t) + (n + 1) * dt
            # lazy: a flight reads its nodes' rows only (a tenth of the grid at 100 Hz)
            self._table = ReferenceTable(self.trajectory, self.airframe, dt / REFERENCE_GRID,
                                         max(t_end, t + (n + 1) * dt), lazy=True)
        Yx, Yu = self._table.at_nodes(t, dt, n + 1)
        # q and -q are the same attitude: take the reference in the measured hemisphere (the
        # rows are read-only views of the table where none flips: every use copies them)
        flip = Yx[:, 3:7] @ x[3:7] < 0
        if np.count_nonzero(flip):
            Yx = Yx.copy()
            Yx[flip, 3:7] *= -1
        return Yx, Yu[:n]

    def _shifted(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The last plan resampled at t + k dt (held at its end), or None if unusable."""
        plan = self._plan
        n, dt = self.problem.N, self.problem.dt
        if plan is None or not 0 <= t - plan.t0 < n * dt:
            return None
        s = (t - plan.t0) / dt
        i = math.floor(s + 1e-9)
        frac = max(s - i, 0.0)
        rows = self._shift_rows.get(i)
        if rows is None:  # the node indices of a shift by i nodes, made once per i
            idx = np.minimum(np.arange(i, i + n + 1), n)
            rows = self._shift_rows[i] = (idx, np.minimum(idx + 1, n),
                                          np.minimum(idx[:n], n - 1))
        idx, nxt, uidx = rows
        # take: fancy indexing's rows at a third of its cost
        X = (1 - frac) * plan.X.take(idx, axis=0) + frac * plan.X.take(nxt, axis=0)
        return X, plan.U.take(uidx, axis=0)

    # -- the control law -----------------------------------------------------------------
    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape != (NX,):
            raise ShapeError("x", x.shape, f"({NX},)")
        u = self._control(t, x)
        if self.adapter is not None:
            self.adapter.record(t, x, u)
        if self._tau > 0.0:
            self._sent = (float(t), u.copy())
        return u

    def _with_actuator(self, t: float, x: np.ndarray, Yx: np.ndarray, Yu: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
        """The model's state [x, a] and the reference over it: the thrusts a from the lag
        run over the last command since it was sent (exact for a held command), the
        reference's thrusts the feed-forward (weight 0 in the cost)."""
        a = self.actuator_state
        if self._sent is None or a is None:
            a = Yu[0].copy()  # nothing sent yet: the motors hold the feed-forward
        else:
            t0, c = self._sent
            a = c + np.exp(-max(t - t0, 0.0) / self._tau) * (a - c)
        self.actuator_state = a
        Ya = np.vstack([Yu, Yu[-1:]])
        return np.concatenate([x, a]), np.hstack([Yx, Ya])

    def _control(self, t: float, x: np.ndarray) -> np.ndarray:
        self.model.set_time(t)
        step, self._step = self._step, self._step + 1
        injected = self.fault_injector(step) if self.fault_injector else None
        start = time.perf_counter()
        Yx, Yu = self._reference(t, x)
        z = x
        if self._tau > 0.0:
            z, Yx = self._with_actuator(t, x, Yx, Yu)
        shifted = self._shifted(t)
        X_guess, U_guess = shifted if shifted is not None else (Yx.copy(), Yu.copy())
        X_guess[0] = z
        fault = None
        if not all(map(math.isfinite, x.tolist())):
            fault = "nonfinite_state"
        adapter = self.adapter if fault is None else None
        linearized = fault is None and (self.backend.needs_linearization or injected == "model")
        hybrid = linearized and getattr(self.backend, "linearization", "full") == "correction"
        lin = None
        if linearized:
            linearize = self.model.linearize_correction if hybrid else self.model.linearize
            lin = linearize(X_guess[:-1], U_guess)
            if injected == "model":
                lin = Linearization(lin.F * np.nan, lin.A, lin.B)
            if not lin.is_finite() or lin.max_abs_jacobian() > MAX_JACOBIAN:
                fault = "model_fault"
        offset = None
        if adapter is not None:
            # a network's features at the stages come with its linearisation (last-layer)
            feats = None if lin is None else lin.features
            offset = adapter.observe_correction(t, x, X_guess[:-1], U_guess, feats)
            if lin is not None:  # the correction enters the affine stages' values F0
                lin.F = lin.F + offset
                offset = None
        sol = None
        if fault is None:
            sol = (self.backend.solve(z, X_guess, U_guess, Yx, Yu, lin) if offset is None else
                   self.backend.solve(z, X_guess, U_guess, Yx, Yu, lin, offset=offset))
            self.last_solution = sol
            elapsed_ms = 1e3 * (time.perf_counter() - start)
            budget = self.settings.time_budget_ms
            if injected == "status" or sol.status != 0:
                fault = "solver_status"
            elif injected == "nan" or not sol.all_finite():
                fault = "nonfinite_solution"
            elif injected == "timeout" or (budget is not None and elapsed_ms > budget):
                fault = "time_budget"
        if fault is None:
            self._plan = _Plan(t, sol.X, sol.U)
            self.last_fallback = FALLBACK_NONE
            # np.clip's arithmetic (the values are finite), without its cost
            return np.minimum(np.maximum(sol.U[0], self.problem.u_min), self.problem.u_max)
        self.fallback_reasons[fault] += 1
        if shifted is not None:
            self.last_fallback = FALLBACK_SHIFTED_PLAN
            return np.clip(shifted[1][0], self.problem.u_min, self.problem.u_max)
        self.last_fallback = FALLBACK_HOVER
        return self._hover.copy()

    def series(self) -> dict[str, np.ndarray]:
        """Per-step series of the flight so far: ``"adapt"`` (K, n), the adaptation's
        estimates (:meth:`Adapter.estimate`, names in ``describe()["adaptation"]``)."""
        if self.adapter is None or not self.adapter.history:
            return {}
        return {"adapt": np.array(self.adapter.history)}

    def describe(self) -> dict:
        d = {"controller": self.name, "backend": self.backend.name,
             "mpc": self.settings.to_dict(), "model": self.model.describe()}
        if self.adapter is not None:
            d["adaptation"] = self.adapter.summary()
        return d
