"""Online adaptation of an MPC's prediction model from the flight's own transitions.

Generic over any :class:`~rampnet.models.base.DynamicsModel`: the model stays frozen, and an
estimated residual acceleration ``a(x, u)`` (6: world linear m/s^2, body angular rad/s^2) is
added to its step over the horizon, per stage k at the linearisation point::

    x+ = F(x, u) + [dt^2/2 a_lin, 0 (q), dt a_lin, dt a_ang]

(a constant acceleration over one model step; its effect on q within the step, second
order in dt, is left out: it enters through w at the next stage). The correction's Jacobian
is not passed to the QP: the solver sees per-stage values (an offset of F0), which reach
every solver path without new generated code (docs/adaptation.md).

Measurement: each control step at time t, the transition over one model step dt is
``x(t - dt) -> x(t)`` under the commands applied in between (their mean ``u_bar``, the
control period dividing dt); its residual ``y = (x(t) - F(x(t - dt), u_bar))[v, w] / dt``
(6) is what the model missed. The methods (``AdaptSettings.method``), one module each and
one row of :data:`ADAPTERS`:

* ``observer`` (:mod:`.observer`): ``a_lin = d`` constant, d a random walk, a Kalman filter
  per component (offset-free MPC's disturbance observer);
* ``params`` (:mod:`.params`): ``a_lin = Phi(x, u) theta``, theta = [thrust scale error,
  body linear drag (3), horizontal world force (2)], by recursive least squares;
* ``last-layer`` (:mod:`.last_layer`): ``a_lin = Theta^T [h(x, u), 1]``, h the network's
  last hidden features, Theta by RLS with one covariance shared by the three outputs
  (Neural-Fly's law).

The angular residual ``a_ang`` (with ``angular``) is, for every method, a constant with a
random-walk Kalman filter of its own measurement noise (:mod:`.kalman`; the rotor-thrust
noise makes one 0.05 s measurement of the body angular acceleration ~10 x noisier than the
linear one).

Each method's control step is one C call where it builds (observer and params:
:mod:`.symbolic`, generated from their CasADi expressions; last-layer: its own step), on a
hybrid model (RAMP-Net) with the network's compiled forward pass at the window's start
inside it (:meth:`~rampnet.models.base.DynamicsModel.correction_entry`). Where no C
compiler works, the Python path runs (the same results to 1e-12). The shared parts:
:mod:`.base` (the :class:`Adapter`, a method's protocol :class:`~.base.Method`),
:mod:`.window` (the window, the counters) and the C sources in ``c/``.

Safety: a measurement that is non-finite or beyond ``gate`` is rejected; an estimate that
becomes non-finite resets the estimator; the correction is clipped to ``max_acceleration`` /
``max_angular``. Each is counted (:attr:`Adapter.counts`) and reported in the flight's
summary.
"""
from __future__ import annotations

from rampnet.control.adapt import base
from rampnet.control.adapt.base import Method
from rampnet.control.adapt.kalman import RandomWalkKf
from rampnet.control.adapt.last_layer import LastLayer, SharedRls
from rampnet.control.adapt.observer import Observer
from rampnet.control.adapt.params import Params
from rampnet.errors import ConfigError
from rampnet.models.base import DynamicsModel, ModelForm

__all__ = ["ADAPTERS", "Adapter", "Method", "RandomWalkKf", "SharedRls", "make_adapter"]

#: the adaptation methods by name (``AdaptSettings.method``; with "off",
#: :data:`rampnet.control.settings.ADAPT_METHODS`): a :class:`~.base.Method` each
ADAPTERS: dict[str, type[Method]] = {"observer": Observer, "params": Params,
                                     "last-layer": LastLayer}


class Adapter(base.Adapter):
    """The :class:`~rampnet.control.adapt.base.Adapter` of the method
    ``settings.method`` names in :data:`ADAPTERS`."""

    def __init__(self, settings, model: DynamicsModel,
                 form: ModelForm | None = None) -> None:
        method = ADAPTERS.get(settings.method)
        if method is None:
            raise ConfigError("adapt.method", settings.method, ", ".join(ADAPTERS))
        super().__init__(settings, model, method, form)


def make_adapter(settings, model: DynamicsModel,
                 form: ModelForm | None = None) -> Adapter | None:
    """The adapter ``settings`` names for ``model`` (entering as ``form``), None when
    adaptation is off."""
    return Adapter(settings, model, form) if settings.on else None
