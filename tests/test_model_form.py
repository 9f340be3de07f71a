"""A model's :class:`~rampnet.models.base.ModelForm`: one value, derived from its hooks by one
rule, that the solver backend and the adapter both take (issue 33)."""
import numpy as np
import pytest

from rampnet.control.mpc import MpcController
from rampnet.errors import ConfigError
from rampnet.models.base import ModelForm
from rampnet.models.ideal import IdealModel
from rampnet.models.knode import KnodeModel, zero_weights
from rampnet.models.nominal import NominalModel
from rampnet.quadrotor.params import hummingbird
from rampnet.sim import Disturbances
from rampnet.trajectories import circle

AF = hummingbird()


def _pinn():
    import torch

    from rampnet.models.pinn import PinnModel
    from rampnet.models.pinn_net import PinnNet

    torch.manual_seed(0)
    return PinnModel(PinnNet(0.05, (16, 16), False, airframe=AF), AF, 0.05)


def _expected(model) -> str:
    """The rule, written from the hooks independently of ``form()``."""
    if model.solver_form == "compiled" and (model.casadi_step_parametric() is not None
                                            or model.casadi_step() is not None):
        return "compiled"
    return "hybrid" if model.casadi_base_step() is not None else "affine"


@pytest.mark.parametrize("make", [
    lambda: NominalModel(AF, 0.05),
    lambda: KnodeModel(AF, 0.05, zero_weights(16)),
    lambda: IdealModel(AF, 0.05, Disturbances.preset("paper")),
    _pinn,
], ids=["nominal", "knode", "ideal", "pinn"])
def test_the_form_follows_the_hooks(make):
    model = make()
    form = model.form()
    assert isinstance(form, ModelForm)
    assert form.solver == _expected(model)
    assert (form.nx, form.nu) == (13, 4)
    assert form.needs_linearization == (form.solver != "compiled")
    if form.hybrid:
        assert form.x_cols == tuple(model.correction_x_cols) and form.base is not None
        x = np.r_[0, 0, 1, 1, 0, 0, 0, 0.5, 0, 0, 0, 0.1, 0]
        u = np.full(4, 1.7)
        # F = B + c at a point: the base in the form is the model's split
        np.testing.assert_allclose(np.asarray(form.base(x, u)).ravel()
                                   + model.correction_value(x[None], u[None])[0],
                                   model.step(x, u), atol=1e-5)
    if form.solver == "compiled":
        assert form.solver_step is not None and form.base is None


def test_a_controller_computes_the_form_once_and_hands_it_on(monkeypatch):
    calls = []
    model = NominalModel(AF, 0.05)
    original = type(model).form

    def counted(self):
        calls.append(1)
        return original(self)

    monkeypatch.setattr(type(model), "form", counted)
    ctrl = MpcController(model, circle(radius=2.0, speed=1.0))
    assert len(calls) == 1 and ctrl.form.solver == "compiled"


def test_a_bad_solver_form_is_named():
    model = NominalModel(AF, 0.05)
    model.solver_form = "fancy"
    with pytest.raises(ConfigError, match="solver_form"):
        model.form()
