"""RAMP-Net with identified physics: the physics family, the model over it, its file, the
identification against a plant whose parameters are known."""
from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest
import torch

from rampnet.errors import ConfigError, ModelFileError
from rampnet.learning import synthetic_dataset
from rampnet.learning.pinn_id_train import IdTrainConfig, identify_physics, train_pinn_id
from rampnet.learning.pinn_train import TrainConfig
from rampnet.models.pinn import PinnModel
from rampnet.models.pinn_id import IdPinnModel
from rampnet.models.pinn_net import PinnNet
from rampnet.quadrotor.dynamics import nominal_ode
from rampnet.quadrotor.idphysics import (NOMINAL_THETA, THETA_NAMES, PhysicsParams, family_ode,
                                         theta_bounds)
from rampnet.quadrotor.params import hummingbird, layout_positions
from rampnet.sim import Disturbances
from rampnet.sim.plant import plant_ode

T = 0.05
AF = hummingbird()
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _states(n=64, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 13)) * np.r_[[3] * 3, [1] * 4, [4] * 3, [2] * 3]
    x[:, 3:7] /= np.linalg.norm(x[:, 3:7], axis=1, keepdims=True)
    return x, rng.uniform(0.0, 6.0, (n, 4))


def _plant(**kw):
    base = dict(drag_linear=(0.2, 0.25, 0.4), drag_quadratic=(0.03, 0.02, 0.05),
                motor_efficiency=(1.0, 0.9, 0.97, 1.0), wind_mean=(0.6, -0.3, 0.1),
                mass_scale=1.2, inertia_scale=0.8)
    return Disturbances(**{**base, **kw})


def _truth(d: Disturbances) -> PhysicsParams:
    return PhysicsParams.from_physical(d.mass_scale, d.inertia_scale, d.motor_efficiency,
                                       d.drag_linear, d.drag_quadratic, d.wind_mean)


# ------------------------------------------------------------------ the family
def test_family_at_nominal_is_nominal_ode_in_numpy_torch_and_casadi():
    x, u = _states()
    ref = nominal_ode(x, u, AF)
    assert np.abs(family_ode(x, u, AF, NOMINAL_THETA) - ref).max() <= 1e-12
    th = torch.tensor(NOMINAL_THETA, requires_grad=True)  # a trainable theta: every term on
    out = family_ode(torch.tensor(x), torch.tensor(u), AF, th)
    assert np.abs(out.detach().numpy() - ref).max() <= 1e-12
    xs, us, ts = ca.SX.sym("x", 13), ca.SX.sym("u", 4), ca.SX.sym("t", 15)
    f = ca.Function("f", [xs, us, ts], [family_ode(xs, us, AF, ts)])
    got = np.array(f.map(len(x))(x.T, u.T, np.tile(NOMINAL_THETA[:, None], len(x)))).T
    assert np.abs(got - ref).max() <= 1e-12


@pytest.mark.parametrize("frame", [AF, dataclasses.replace(
    AF, rotor_positions=layout_positions("x", 0.2), inertia_products=(0.0005, 0.0, 0.0))])
def test_family_equals_the_simulators_plant_at_its_parameters(frame):
    """A second implementation: ``sim.plant.plant_ode`` (noise off) with mass, inertia,
    motor efficiencies, drag and wind set is the family at ``from_physical`` of the same
    numbers (the mass gauge included), in NumPy and CasADi."""
    d = _plant()
    theta = _truth(d)
    x, u = _states(seed=1)
    ref = plant_ode(x, u, frame, d)
    got = theta.ode(x, u, frame)
    assert np.abs(got - ref).max() <= 1e-9 * np.abs(ref).max()
    xs, us = ca.SX.sym("x", 13), ca.SX.sym("u", 4)
    f = ca.Function("f", [xs, us], [theta.ode(xs, us, frame)])
    assert np.abs(np.array(f(x[0], u[0])).ravel() - ref[0]).max() <= 1e-9 * np.abs(ref).max()
    # and it is not the nominal ODE (the comparison can fail)
    assert np.abs(nominal_ode(x, u, frame) - ref).max() > 1e-2


def test_physics_params_validation_and_round_trip():
    p = _truth(_plant())
    assert PhysicsParams.from_dict(p.to_dict()) == p
    assert PhysicsParams.from_vector(p.vector()) == p
    assert PhysicsParams().is_nominal and not p.is_nominal
    assert np.array_equal(PhysicsParams().vector(), NOMINAL_THETA)
    with pytest.raises(ConfigError, match="thrust_scale"):
        PhysicsParams(thrust_scale=-1.0)
    with pytest.raises(ConfigError, match="drag_linear"):
        PhysicsParams(drag_linear=(0.1, 0.2))
    with pytest.raises(ConfigError, match="k1x"):
        PhysicsParams(drag_linear=(5.0, 0.0, 0.0)).check_bounds(AF)
    with pytest.raises(ConfigError, match="PhysicsParams.mass"):
        PhysicsParams.from_dict({"mass": 1.0})
    lo, hi = theta_bounds(AF)
    assert (lo <= NOMINAL_THETA).all() and (NOMINAL_THETA <= hi).all()


# ------------------------------------------------------------------ the model
def _net(seed=0):
    torch.manual_seed(seed)
    ds = synthetic_dataset(200, T, AF, seed=seed)
    net = PinnNet(T, (16, 16), position_input=False, ansatz="nominal", airframe=AF)
    net.fit_normalisation(np.full(200, T), ds.x, ds.u, AF)
    with torch.no_grad():
        for lin in net.linears:
            lin.bias.normal_(0.0, 0.2)
    return net


def test_model_at_nominal_theta_is_the_paper_ramp_net():
    net = _net()
    x, u = _states(20, seed=2)
    ref = PinnModel(_copy(net), AF, T, jacobian_dtype="float64")
    model = IdPinnModel(_copy(net), AF, T, jacobian_dtype="float64")
    assert np.abs(model.step(x, u) - ref.step(x, u)).max() <= 1e-12
    a, b = model.linearize(x, u), ref.linearize(x, u)
    for p, q in ((a.F, b.F), (a.A, b.A), (a.B, b.B)):
        assert np.abs(p - q).max() <= 1e-12


def _copy(net):
    out = PinnNet(net.T, net.hidden, net.position_input, ansatz=net.ansatz, airframe=AF)
    out.load_state_dict(net.state_dict())
    return out


def test_model_base_is_the_family_in_every_path():
    """step (NumPy), the torch flow map, linearize (autograd reference) and the base the
    acados MPC compiles all use the identified family."""
    phys = _truth(_plant())
    model = IdPinnModel(_net(3), AF, T, physics=phys, jacobian_dtype="float64")
    x, u = _states(8, seed=4)
    F = model.step(x, u)
    Ft = model.step_torch(torch.tensor(x), torch.tensor(u)).detach().numpy()
    assert np.abs(F - Ft).max() <= 1e-10
    lin, ref = model.linearize(x, u), model.linearize_autograd(x, u)
    assert np.abs(lin.A - ref.A).max() <= 1e-8 and np.abs(lin.B - ref.B).max() <= 1e-8
    base = model.casadi_base_step()
    corr = model.linearize_correction(x, u)
    got = np.array(base.map(len(x))(x.T, u.T)).T + corr.F
    assert np.abs(got - F).max() <= 1e-10
    nominal = IdPinnModel(_net(3), AF, T, jacobian_dtype="float64")
    assert np.abs(nominal.step(x, u) - F).max() > 1e-4  # theta matters


def test_model_file_keeps_theta_and_refuses_the_other_format(tmp_path):
    phys = _truth(_plant())
    model = IdPinnModel(_net(5), AF, T, physics=phys)
    path = model.save(tmp_path / "m.pinnid")
    back = IdPinnModel.load(path, AF, T)
    assert back.physics == phys
    assert back.describe()["physics"] == phys.to_dict()
    x, u = _states(5, seed=6)
    assert np.array_equal(back.step(x, u), model.step(x, u))
    with pytest.raises(ModelFileError, match="format"):
        PinnModel.load(path, AF, T)
    paper = PinnModel(_net(5), AF, T).save(tmp_path / "m.pinn")
    with pytest.raises(ModelFileError, match="format"):
        IdPinnModel.load(paper, AF, T)


# ------------------------------------------------------------------ training
def test_config_presets_and_validation():
    cfg = IdTrainConfig.preset("paper")
    paper = TrainConfig.preset("paper")
    assert {f: v for f, v in cfg.to_dict().items() if f in paper.to_dict()} == paper.to_dict()
    assert IdTrainConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ConfigError, match="id_prior"):
        IdTrainConfig(id_prior=-1.0)
    with pytest.raises(ConfigError, match="id_substeps"):
        IdTrainConfig(id_substeps=0)


def test_physics_only_training_keeps_nominal_theta_exactly():
    """No data: nothing to identify; theta is nominal to the bit (the paper's RAMP-Net)."""
    cfg = IdTrainConfig.preset("quick", mode="physics", n_points=200, hidden=(8, 8),
                               max_epochs=2)
    res = train_pinn_id(cfg, AF, None, T=T)
    assert res.physics.is_nominal and res.identification == {"skipped": True}
    # and the network is the paper RAMP-Net's training, weight for weight
    from rampnet.learning.pinn_train import train_pinn

    plain = {f.name for f in dataclasses.fields(TrainConfig)}  # the identification's fields off
    paper = train_pinn(TrainConfig.from_dict({k: v for k, v in cfg.to_dict().items()
                                              if k in plain}), AF, None, T=T)
    for (k, a), (_, b) in zip(res.net.state_dict().items(), paper.net.state_dict().items()):
        assert torch.equal(a, b), k


@pytest.fixture(scope="module")
def known_plant_data():
    """A noise-free plant with known mass, inertia, efficiencies, drag and wind: two circles
    (1 and 2.5 m/s) with the collection's thrust excitation."""
    from rampnet.collect import CollectConfig, collect

    d = _plant()
    data = collect(CollectConfig(plant=d.to_dict(), disturbances="known", radii=(3.0,),
                                 speeds=(1.0, 2.5)))
    return d, data


def test_identification_recovers_the_plants_parameters(known_plant_data):
    """Tolerances: the plant is noise-free and the family contains its dynamics exactly, so
    what is left is the base's one RK4 step over T = 0.05 s against the plant's 25 RK4 steps
    (measured: < 0.1 % on thrust scale, efficiencies and inertia, < 1 % on linear drag,
    <~ 2 % on the quadratic drag, which these speeds excite least), and the 1e-3 ridge
    toward nominal. The bounds are ~3x those errors and far below the distance from nominal
    (nominal theta fails every line)."""
    d, data = known_plant_data
    truth = _truth(d).vector()
    got, info = identify_physics(data, AF)
    got = got.vector()
    assert info["train_error"] < 1e-3 * info["train_error_nominal"]
    tol = {"thrust_scale": 3e-3, "eff": 3e-3, "k1": 0.03 * 0.4, "k2": 0.1 * 0.05,
           "wind": 0.02, "inertia_scale": 5e-3}
    for name, g, t, n in zip(THETA_NAMES, got, truth, NOMINAL_THETA):
        key = next(k for k in tol if name.startswith(k))
        assert abs(g - t) <= tol[key], (name, g, t)
        if abs(t - n) > 0.01:
            assert abs(n - t) > tol[key], name  # nominal would fail this line


def test_training_through_the_registry_prints_and_stores_theta(known_plant_data, tmp_path):
    from rampnet.registry import make_model, train

    d, data = known_plant_data
    path = data.save(tmp_path / "D.npz")
    trained = train("pinn-id", path, tmp_path / "m.pinnid", preset="quick",
                    config={"max_epochs": 3, "hidden": (16, 16), "n_points": 400})
    assert "identified physics: thrust_scale=" in trained.line
    model = make_model("ramp-net-id", AF, T, trained.path)
    assert isinstance(model, IdPinnModel)
    assert abs(model.physics.thrust_scale - _truth(d).thrust_scale) < 0.01
    assert trained.summary["physics"] == model.physics.to_dict()
    # flat numbers for a sweep's results row (which keeps a summary's scalars)
    assert trained.summary["theta_thrust_scale"] == model.physics.thrust_scale
    assert trained.summary["identification_fallback"] is False


@pytest.mark.slow
def test_identification_on_the_default_dataset_of_a_noise_free_preset():
    """The default D (circles r = 3, 4 m at 0.5-1.75 m/s, 2500 training rows) of the
    noise-free `paper-deterministic` plant: measured errors < 0.05 % (thrust, efficiencies,
    inertia), < 0.1 % (k1), 3 % (k2z, the least excited), 1e-4 m/s (wind); bounds ~3x."""
    from rampnet.collect import CollectConfig, collect

    d = Disturbances.preset("paper-deterministic")
    data = collect(CollectConfig(disturbances="paper-deterministic"))
    train, val = data.split(0.2, 0)
    got, info = identify_physics(train.subset(2500, 0), data.airframe, val=val)
    assert not info["fallback"] and info["val_error"] < 1e-3 * info["val_error_nominal"]
    truth = _truth(d).vector()
    tol = {"thrust_scale": 2e-3, "eff": 2e-3, "k1": 3e-3, "k2": 0.1 * 0.05, "wind": 3e-3,
           "inertia_scale": 2e-3}
    for name, g, t in zip(THETA_NAMES, got.vector(), truth):
        key = next(k for k in tol if name.startswith(k))
        assert abs(g - t) <= tol[key], (name, g, t)
