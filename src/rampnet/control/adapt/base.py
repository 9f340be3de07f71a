"""The adapter every method shares, and what a method supplies (:class:`Method`).

:class:`Adapter` holds the window, the counters, the limits and the history, and runs a
control step either as its method's one C call (:meth:`Method.native_step`) or on the
method's Python path, its reference. A method supplies its estimator: ``names``,
``reset``, ``update(point, x) -> code``, ``acceleration(X, U, h)`` and ``estimate(a0)``;
where it has a faster form, ``offsets``, ``update_offsets`` and ``native_step`` too.

``settings`` is an :class:`~rampnet.control.settings.AdaptSettings` throughout, not imported
here: that module validates a method's name against this package's table, and an import
back (even for a type) would close a circle.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Callable

import numpy as np

from rampnet.control.adapt.window import (COUNTED, COUNTS, REJECTED_GATE, REJECTED_NONFINITE,
                                          Ring)
from rampnet.models.base import DynamicsModel, ModelForm
from rampnet.quadrotor.dynamics import NX

__all__ = ["Adapter", "Method", "Prediction", "state_offsets"]

_COUNT_INDEX = {name: i for i, name in enumerate(COUNTS)}
_CLIPPED = _COUNT_INDEX["clipped"]
#: the names of the angular estimates (``settings.angular``)
ANGULAR_NAMES = ("a_wx", "a_wy", "a_wz")


@dataclass(frozen=True)
class Prediction:
    """The model's one-step prediction ``S(x, u) + c(x, u)`` as the adapter takes it.

    Attributes:
        symbolic: S, the model's symbolic step (or its base step B of F = B + c), a CasADi
            function (x[13], u[4]) -> x+; None: S = 0 (the prediction is c alone).
        numeric: c as a NumPy function ((1, 13), (1, 4)) -> (1, 13): the value of a hybrid
            model's learned correction, or the whole step of a model with no symbolic one;
            None: c = 0.
        hybrid: S is the base of a hybrid model (its correction entry computes c).
    """

    symbolic: object = None
    numeric: Callable | None = None
    hybrid: bool = False

    @classmethod
    def of(cls, model: DynamicsModel, form: ModelForm) -> "Prediction":
        if form.symbolic is not None:
            return cls(form.symbolic)
        return cls(form.base, model.correction_value if form.hybrid else model.step,
                   form.hybrid)

    def numeric_at(self, point) -> np.ndarray | None:
        """c (13) at ``point`` = (x_old (13), u_bar (4)), or None (c = 0)."""
        if self.numeric is None:
            return None
        x_old, u_bar = point
        return self.numeric(x_old[None], u_bar[None])[0]


def state_offsets(a: np.ndarray, dt: float, limits: np.ndarray):
    """``(D (n, 13), clipped, a0 (6))``: the per-stage state offsets of the correction a
    (n, 6) clipped to ``limits`` (6), ``x+ += [dt^2/2 a_lin, 0 (q), dt a_lin, dt a_ang]``,
    whether any component was clipped, and the clipped correction at stage 0."""
    clipped = bool((np.abs(a) > limits).any())
    if clipped:
        a = np.clip(a, -limits, limits)
    out = np.zeros((a.shape[0], NX))
    out[:, 0:3] = 0.5 * dt * dt * a[:, :3]
    out[:, 7:10] = dt * a[:, :3]
    out[:, 10:13] = dt * a[:, 3:]
    return out, clipped, a[0]


class Method:
    """What one adaptation method supplies to :class:`Adapter` (one row of
    :data:`rampnet.control.adapt.ADAPTERS`).

    The methods ``update``, ``acceleration``, ``estimate`` and ``reset`` are its Python
    reference; ``offsets`` and ``update_offsets`` default to it; ``native_step`` (default
    None) is its C step, which must give the reference's results (to 1e-12).

    Attributes:
        names: the names of its linear estimates (the angular ones follow where
            ``settings.angular``).
    """

    names: tuple[str, ...] = ()

    def __init__(self, settings, model: DynamicsModel,
                 prediction: Prediction) -> None:
        self.settings, self.model, self.prediction = settings, model, prediction
        self.dt = float(model.dt)
        s = settings
        #: the bounds of the correction's components (m/s^2 x 3, rad/s^2 x 3)
        self.limits = np.array([s.max_acceleration] * 3 + [s.max_angular] * 3)

    # -- what every method supplies ----------------------------------------------------
    def reset(self) -> None:
        """Back to the prior, in place (a C step holds the arrays)."""
        raise NotImplementedError

    def update(self, point, x: np.ndarray) -> int:
        """Update from the measured transition ``point`` = (x_old (13), u_bar (4)) -> x (13);
        the update code (:mod:`~rampnet.control.adapt.window`)."""
        raise NotImplementedError

    def acceleration(self, X: np.ndarray, U: np.ndarray, h: np.ndarray | None = None
                     ) -> np.ndarray:
        """The estimated residual acceleration (n, 6) at (n, 13), (n, 4), unclipped; ``h``
        (n, H): the model's last features there, where the caller has them, else None."""
        raise NotImplementedError

    def estimate(self, a0: np.ndarray) -> np.ndarray:
        """The current estimates, one per name; ``a0`` (6) the clipped correction at stage 0
        of the last step."""
        raise NotImplementedError

    # -- what a method may supply ------------------------------------------------------
    def offsets(self, X: np.ndarray, U: np.ndarray, h: np.ndarray | None = None):
        """``(D (n, 13), clipped, a0 (6))`` (:func:`state_offsets`) at the stage points."""
        return state_offsets(self.acceleration(X, U, h), self.dt, self.limits)

    def update_offsets(self, point, x: np.ndarray, X: np.ndarray, U: np.ndarray,
                       h: np.ndarray | None = None):
        """:meth:`update` then :meth:`offsets`: ``(code, D, clipped, a0)``."""
        code = self.update(point, x)
        return (code, *self.offsets(X, U, h))

    def native_step(self, n: int, ring: Ring, counts: np.ndarray, entry):
        """The C step over n stages on the window ``ring`` and the counters ``counts``
        (``entry``: the model's compiled correction, on a hybrid model), or None (the
        Python path runs). It offers ``step(t, x, X, U, h) -> D``, ``a0``, ``record`` and
        ``intact()``."""
        return None

    # -- helpers of a Python update ----------------------------------------------------
    def residual(self, x: np.ndarray, pred: np.ndarray) -> np.ndarray:
        """The measured residual y ((x - pred) / dt at v, and at w where
        ``settings.angular``: (3,) or (6,))."""
        r = (x - pred) / self.dt
        return np.concatenate([r[7:10], r[10:13]]) if self.settings.angular else r[7:10]

    def rejected(self, y: np.ndarray) -> int | None:
        """The code of a residual that is rejected (non-finite, beyond the gate), or None."""
        if not np.isfinite(y).all():
            return REJECTED_NONFINITE
        if np.abs(y).max() > self.settings.gate:
            return REJECTED_GATE
        return None


class Adapter:
    """The online correction of one MPC's model by one :class:`Method` (the package
    docstring of :mod:`rampnet.control.adapt`).

    Call :meth:`observe` with the measured state at the start of each control step, then
    :meth:`correction` for the per-stage offsets, then :meth:`record` with the command
    applied; or :meth:`observe_correction` for the first two in one call (the method's C
    step where it builds). :attr:`history` holds one row of :meth:`estimate` per
    :meth:`record` (one per control step).

    Args:
        settings: the adaptation (:class:`~rampnet.control.settings.AdaptSettings`).
        model: the MPC's model.
        method: the method's class (``Method`` subclass).
        form: the model's :class:`~rampnet.models.base.ModelForm` (the controller's;
            ``model.form()`` when not given).
    """

    def __init__(self, settings, model: DynamicsModel, method: type[Method],
                 form: ModelForm | None = None) -> None:
        self.settings, self.model = settings, model
        form = model.form() if form is None else form
        self.dt = model.dt
        self.prediction = Prediction.of(model, form)
        #: the method's estimator (its state, reference maths and compiled form)
        self.method = method(settings, model, self.prediction)
        ang = ANGULAR_NAMES if settings.angular else ()
        self.names = [*self.method.names, *ang]
        self.reset()

    def reset(self) -> None:
        self.method.reset()
        if not hasattr(self, "_buffer"):
            self._buffer = Ring()
            self._counts = np.zeros(len(COUNTS))  # by COUNTS (the C step's array too)
            self._native: dict = {}  # the C step per stage count (None: the Python path)
            self._record_native = None
        else:  # in place: a C step holds these arrays
            self._buffer.clear()
            self._counts[:] = 0.0
        self.history: list[np.ndarray] = []
        self._a0 = np.zeros(6)  # the correction at stage 0 of the last step (m/s^2, rad/s^2)

    # -- the measurement -----------------------------------------------------------------
    def measurement(self, t: float, x: np.ndarray):
        """The start (x_old (13), u_bar (4)) of the model step ending at the measured (t, x),
        or None (no such step recorded; a non-finite x is counted as rejected)."""
        if not np.isfinite(x).all():
            self._count(REJECTED_NONFINITE)
            return None
        return self._buffer.window(t - self.dt)

    def observe(self, t: float, x: np.ndarray) -> None:
        """Update the estimate from the transition ending at (t, x)."""
        point = self.measurement(t, x)
        if point is not None:
            self._count(self.method.update(point, x))

    def observe_correction(self, t: float, x: np.ndarray, X: np.ndarray, U: np.ndarray,
                           h_stages: np.ndarray | None = None) -> np.ndarray:
        """:meth:`observe` (t, x), then :meth:`correction` (X, U) (``h_stages``: see
        :meth:`update_correction`). Where the method's C step builds, both run in it (the
        offsets then a view, valid until the adapter's next call), else on the Python
        path."""
        n = X.shape[0]
        nat = self._native.get(n, False)
        if nat is False:
            entry = self.model.correction_entry() if self.prediction.hybrid else None
            nat = self._native[n] = self.method.native_step(n, self._buffer, self._counts,
                                                            entry)
            if nat is not None and self._record_native is None:
                self._record_native = nat.record
        if nat is not None and nat.intact():
            D = nat.step(t, x, X, U, h_stages)
            self._a0 = nat.a0
            return D
        return self.update_correction(self.measurement(t, x), x, X, U, h_stages=h_stages)

    def update_correction(self, point, x: np.ndarray, X: np.ndarray, U: np.ndarray,
                          h_stages: np.ndarray | None = None) -> np.ndarray:
        """The update from the transition ``point`` (:meth:`measurement`, or None: no
        update) -> x, then the per-stage offsets (n, 13) at X (n, 13), U (n, 4);
        ``h_stages`` (n, H): the model's last features at the stages where the caller has
        them (the MPC's batched linearisation of a network's correction gives them), else
        None (computed where needed). The offsets may be a view of a compiled output
        buffer, valid until the adapter's next call."""
        if point is None:
            return self.correction(X, U, h_stages)
        code, D, clipped, self._a0 = self.method.update_offsets(point, x, X, U, h_stages)
        self._count(code)
        if clipped:
            self._counts[_CLIPPED] += 1
        return D

    @property
    def counts(self) -> Counter:
        """Updates, resets, rejected measurements (non-finite, beyond the gate) and clipped
        corrections so far."""
        return Counter({k: int(v) for k, v in zip(COUNTS, self._counts) if v})

    def _count(self, code: int) -> None:
        """Count an update code by :data:`~rampnet.control.adapt.window.COUNTS`, as the C
        steps do."""
        for name in COUNTED[code]:
            self._counts[_COUNT_INDEX[name]] += 1

    # -- the correction ------------------------------------------------------------------
    def acceleration(self, X: np.ndarray, U: np.ndarray, h: np.ndarray | None = None
                     ) -> np.ndarray:
        """The estimated residual acceleration (n, 6) at (n, 13), (n, 4), unclipped; ``h``
        (last-layer): the model's last features there, where the caller has them."""
        return self.method.acceleration(X, U, h)

    def correction(self, X: np.ndarray, U: np.ndarray, h: np.ndarray | None = None
                   ) -> np.ndarray:
        """Per-stage additive state offsets (n, 13) at the stage points (n, 13), (n, 4);
        ``h``: as :meth:`acceleration`'s."""
        D, clipped, self._a0 = self.method.offsets(X, U, h)
        if clipped:
            self._counts[_CLIPPED] += 1
        return D

    def record(self, t: float, x: np.ndarray, u: np.ndarray) -> None:
        """The command ``u`` (4,) applied from time t at the measured state x (and one row of
        :meth:`estimate` in :attr:`history`: one per control step)."""
        self.history.append(self.estimate())
        if self._record_native is not None:
            self._record_native(t, x, u)
        else:
            self._buffer.append(float(t), x, u)

    # -- what it knows -------------------------------------------------------------------
    def estimate(self) -> np.ndarray:
        """The current estimates, one per :attr:`names`."""
        return self.method.estimate(self._a0)

    def summary(self) -> dict:
        """Counts and the estimate names (what a flight's config records)."""
        return {"method": self.settings.method, "names": list(self.names),
                "counts": dict(self.counts)}
