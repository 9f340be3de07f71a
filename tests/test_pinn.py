"""RAMP-Net PINN: flow map, physics residual, training, model files, model protocol."""
from __future__ import annotations

import math
import os
import signal

import numpy as np
import pytest
import torch

from rampnet.control.acados import acados_available
from rampnet.errors import ConfigError, ModelFileError
from rampnet.integrators import rk4
from rampnet.learning import (
    PinnNet, StateRanges, TrainConfig, TransitionDataset, flow_residual, physics_residual,
    ranges_from_dataset, sample_collocation, synthetic_dataset, time_jvp, train_pinn)
from rampnet.learning.collocation import Envelope, sample_envelope, sample_mixture
from rampnet.models.nominal import NominalModel
from rampnet.models.pinn import PinnModel
from rampnet.models.pinn_net import load_pinn, rk4_flow, save_pinn
from rampnet.quadrotor.dynamics import nominal_ode
from rampnet.quadrotor.params import Airframe, hummingbird

T = 0.05
AF = hummingbird()


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _random_net(seed=0, hidden=(32, 32, 32), position_input=True, n=300,
                ansatz="taylor") -> PinnNet:
    """An untrained net with realistic normalisation and non-zero biases."""
    torch.manual_seed(seed)
    ds = synthetic_dataset(n, T, AF, seed=seed)
    net = PinnNet(T, hidden, position_input, ansatz=ansatz)
    net.fit_normalisation(np.random.default_rng(seed).uniform(0, T, n), ds.x, ds.u, AF)
    with torch.no_grad():
        for lin in net.linears:
            lin.bias.normal_(0.0, 0.2)
    return net


def _tensors(ds):
    return torch.as_tensor(ds.x), torch.as_tensor(ds.u)


# ------------------------------------------------------------------ flow map and residual
def test_time_jvp_matches_central_difference():
    net = _random_net()
    ds = synthetic_dataset(50, T, AF, seed=3)
    x0, u = _tensors(ds)
    t = torch.linspace(0.1 * T, 0.9 * T, 50, dtype=torch.float64)
    with torch.no_grad():
        phi, dphi = time_jvp(net, t, x0, u)
        h = 1e-6
        fd = (net(t + h, x0, u) - net(t - h, x0, u)) / (2 * h)
        assert torch.equal(phi, net(t, x0, u))
    scale = fd.abs().max(dim=0).values + 1e-3
    err = ((dphi - fd).abs() / scale).max().item()
    assert err < 1e-6, err


def test_phi_at_zero_is_x0_exactly():
    net = _random_net(seed=1)
    ds = synthetic_dataset(100, T, AF, seed=4)
    x0, u = _tensors(ds)
    with torch.no_grad():
        phi = net(torch.zeros(100, dtype=torch.float64), x0, u)
    assert torch.equal(phi, x0)


def test_physics_residual_of_exact_solution_is_zero():
    ds = synthetic_dataset(40, T, AF, seed=5)
    x0, u = _tensors(ds)
    t = torch.linspace(0.0, T, 40, dtype=torch.float64)
    exact = rk4_flow(AF, substeps=30)
    r = flow_residual(exact, t, x0, u, AF)
    f_scale = nominal_ode(x0, u, AF).abs().max().item()
    assert r.abs().max().item() < 1e-9 * f_scale
    # f_hat enters with the right sign: a flow map of f + c is exact for f_hat = c
    c = torch.full((40, 13), 0.3, dtype=torch.float64)
    with torch.no_grad():
        phi, dphi = time_jvp(exact, t, x0, u)
    assert physics_residual(phi, dphi + c, u, AF, f_hat=c).abs().max() < 1e-9 * f_scale
    # and the residual is not trivially zero: an explicit Euler "flow" is caught
    def euler(tt, xx, uu):
        return xx + tt.unsqueeze(-1) * nominal_ode(xx, uu, AF)

    r_bad = flow_residual(euler, t, x0, u, AF)
    assert r_bad.abs().max().item() > 1e-3 * f_scale


# ------------------------------------------------------------------------ data sets
def test_split_holds_out_contiguous_blocks_of_flights():
    """Validation rows are whole blocks of consecutive transitions of one flight."""
    base = synthetic_dataset(130, T, AF, seed=5)
    x, x_next = base.x.copy(), base.x_next.copy()
    lengths = (50, 45, 35)  # three "flights": rows chained x_next[i] == x[i+1] inside each
    edges = np.cumsum((0,) + lengths)
    for a, b in zip(edges[:-1], edges[1:]):
        x[a + 1:b] = x_next[a:b - 1]
    ds = TransitionDataset(x, base.u, x_next, T, AF)
    train_ds, val_ds = ds.split(0.2, seed=3, block=10)
    assert len(train_ds) + len(val_ds) == 130 and 26 <= len(val_ds) < 36
    rows = {tuple(r) for r in val_ds.x}
    assert not rows & {tuple(r) for r in train_ds.x}
    idx = np.sort([int(np.flatnonzero((x == r).all(axis=1))[0]) for r in val_ds.x])
    # val is a union of whole blocks: rows flight_start + 10 j .. + 10 j + 9, cut at the
    # flight's end
    chosen = set(idx.tolist())
    for i in idx:
        flight = np.searchsorted(edges, i, side="right") - 1
        a = edges[flight] + 10 * ((i - edges[flight]) // 10)
        assert set(range(a, min(a + 10, edges[flight + 1]))) <= chosen
    again = ds.split(0.2, seed=3, block=10)[1]
    assert np.array_equal(again.x, val_ds.x)
    assert len(ds.split(0.2, seed=3, block=None)[1]) == 26
    with pytest.raises(ConfigError):
        ds.split(0.2, block=0)


def test_dataset_round_trip_and_refusals(tmp_path):
    ds = synthetic_dataset(64, T, AF, seed=6)
    path = ds.save(tmp_path / "d.npz")
    back = TransitionDataset.load(path, airframe=AF, dt=T)
    for k in ("x", "u", "x_next"):
        assert np.array_equal(getattr(back, k), getattr(ds, k))
    assert back.dt == T and back.airframe == AF and back.sha256 == ds.sha256
    train_ds, val_ds = ds.split(0.25, seed=1)
    assert len(train_ds) == 48 and len(val_ds) == 16
    assert len(ds.subset(10, seed=2)) == 10
    with pytest.raises(ModelFileError, match="airframe"):
        TransitionDataset.load(path, airframe=Airframe(mass=0.8))
    with pytest.raises(ModelFileError, match="dt"):
        TransitionDataset.load(path, dt=0.02)
    # same metadata, altered numbers: the checksum catches it
    import json
    with np.load(path, allow_pickle=False) as d:
        meta = str(d["meta"][()])
        arrays = {k: np.array(d[k]) for k in ("x", "u", "x_next")}
    arrays["x"][3, 0] += 1e-9
    bad = tmp_path / "bad.npz"
    np.savez(bad, meta=np.array(meta), **arrays)
    with pytest.raises(ModelFileError, match="checksum"):
        TransitionDataset.load(bad)
    other = json.loads(meta)
    other["state_layout"] = "p3,q4xyzw,v3,w3"
    np.savez(bad, meta=np.array(json.dumps(other)), **arrays)
    with pytest.raises(ModelFileError, match="layout"):
        TransitionDataset.load(bad)
    blob = path.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(blob[: len(blob) // 2])
    with pytest.raises(ModelFileError):
        TransitionDataset.load(tmp_path / "trunc.npz")
    flipped = bytearray(blob)
    flipped[len(blob) // 2] ^= 0x10
    (tmp_path / "flip.npz").write_bytes(bytes(flipped))
    with pytest.raises(ModelFileError):
        TransitionDataset.load(tmp_path / "flip.npz")


def test_collocation_points_cover_data_ranges():
    ds = synthetic_dataset(200, T, AF, seed=7)
    rng_ = ranges_from_dataset(ds, margin=0.1)
    for method in ("lhs", "sobol"):
        P = sample_collocation(500, T, rng_, seed=1, method=method)
        assert P.t.min() >= 0 and P.t.max() <= T
        assert np.allclose(np.linalg.norm(P.x0[:, 3:7], axis=1), 1.0, atol=1e-15)
        assert P.u.min() >= 0 and P.u.max() <= AF.max_thrust
        for sl, g in ((slice(0, 3), "p"), (slice(7, 10), "v"), (slice(10, 13), "w")):
            lo, hi = map(np.array, getattr(rng_, g))
            assert (P.x0[:, sl] >= lo).all() and (P.x0[:, sl] <= hi).all()
            # boxes contain the data
            assert (ds.x[:, sl] >= lo).all() and (ds.x[:, sl] <= hi).all()
    with pytest.raises(ConfigError):
        StateRanges(p=((0, 0, 0), (1, 1)), r=((0,) * 3,) * 2, v=((0,) * 3,) * 2,
                    w=((0,) * 3,) * 2, u=((0,) * 4,) * 2)


# ----------------------------------------------------------------------- training
def test_train_config_validation():
    cfg = TrainConfig.preset("paper")
    assert cfg.n_data == 2500 and cfg.n_colloc == 2500 and cfg.max_epochs == 2000
    assert TrainConfig.preset("paper", data_ratio=1 / 16).n_data == round(5000 / 17)
    assert TrainConfig(mode="physics").n_data == 0
    for bad in (dict(n_points=0), dict(mode="pde"), dict(lr=-1.0), dict(sigma=float("nan")),
                dict(patience=0), dict(hidden=()), dict(dtype="float16"),
                dict(w_data=0.0), dict(val_fraction=0.95), dict(max_epochs=1.5)):
        with pytest.raises(ConfigError):
            TrainConfig(**bad)
    with pytest.raises(ConfigError):
        TrainConfig.preset("nonexistent")
    with pytest.raises(ConfigError):
        TrainConfig.preset("quick", epochs=3)
    with pytest.raises(ConfigError):
        train_pinn(TrainConfig.preset("quick"), AF)  # mode 'both' needs a dataset


SMALL_RANGES = StateRanges(p=((-1, -1, 0.5), (1, 1, 1.5)), r=((-0.2,) * 3, (0.2,) * 3),
                           v=((-1,) * 3, (1,) * 3), w=((-0.5,) * 3, (0.5,) * 3),
                           u=((1.4,) * 4, (1.95,) * 4))


def test_physics_only_pinn_matches_rk4():
    """Physics-only PINN (no data, sigma = 0) against RK4 of the nominal ODE over T.

    ~5 s on one core (2000 collocation points, 2 x 64, 300 L-BFGS epochs), on 500 fresh
    points, mean |error| per group; measured with the "taylor" ansatz: position 2.2e-5 m,
    attitude 5.6e-5, velocity 7.8e-5 m/s, rates 3.9e-5 rad/s, max position error 1.8e-4 m
    (the "increment" ansatz, same settings: 5.3e-4, 1.7e-4, 1.0e-3, 5.8e-3, max 3.3e-3)."""
    # the "taylor" ansatz must learn the nominal second-order term from the physics loss
    # alone (the "nominal" ansatz starts there: see the envelope test below)
    cfg = TrainConfig.preset("quick", mode="physics", n_points=2000, hidden=(64, 64),
                             position_input=False, max_epochs=300, patience=300, sigma=0.0,
                             seed=0, ansatz="taylor", envelope_fraction=0.0)
    res = train_pinn(cfg, AF, T=T, ranges=SMALL_RANGES)
    assert res.n_colloc == 2000 and res.n_data == 0
    assert res.history["physics"][-1] < 1e-2 * res.history["physics"][0]
    model = PinnModel.from_training(res, AF)
    P = sample_collocation(500, T, SMALL_RANGES, seed=123)
    pred = model.step(P.x0, P.u)
    ref = rk4(lambda x, u: nominal_ode(x, u, AF), P.x0, P.u, T, 20)
    err, inc = np.abs(pred - ref), np.abs(ref - P.x0)
    for sl, tol in ((slice(0, 3), 1e-4), (slice(3, 7), 2.5e-4), (slice(7, 10), 4e-4),
                    (slice(10, 13), 2e-4)):
        assert err[:, sl].mean() < tol, (sl, err[:, sl].mean())
        assert err[:, sl].mean() < 0.02 * inc[:, sl].mean(), sl
    assert err[:, 0:3].max() < 1e-3


def _val_loss(net, ds):
    """The trainer's validation loss: ((phi(T) - x_next) / (c s))^2, c = T ("taylor") or 1."""
    x, u = _tensors(ds)
    c = T if net.ansatz in ("taylor", "nominal") else 1.0
    with torch.no_grad():
        phi = net(torch.full((len(ds),), T, dtype=torch.float64), x, u)
        r = (phi - torch.as_tensor(ds.x_next)) / (c * net.out_scale)
        return float((r * r).sum(dim=-1).mean())


def test_early_stopping_returns_best_weights():
    ds = synthetic_dataset(200, T, AF, seed=8)
    cfg = TrainConfig.preset("quick", mode="data", n_points=200, hidden=(16,), max_epochs=0)
    init = train_pinn(cfg, AF, ds, val_dataset=ds).net
    x, u = _tensors(ds)
    with torch.no_grad():
        phi0 = init(torch.full((200,), T, dtype=torch.float64), x, u).numpy()
    # validation targets half way between the initial prediction and the truth: the val loss
    # falls while the fit approaches them and rises again as it converges to the truth
    val = TransitionDataset(ds.x, ds.u, 0.5 * (phi0 + ds.x_next), T, AF)
    cfg = TrainConfig.preset("quick", mode="data", n_points=200, hidden=(16,),
                             max_epochs=300, patience=10)
    res = train_pinn(cfg, AF, ds, val_dataset=val, init_net=init)
    h = np.array(res.history["val"])
    assert res.stopped_reason == "early_stopping"
    assert res.best_epoch == int(np.argmin(h)) and res.best_epoch < res.epochs_run - 1
    assert h[-1] > h[res.best_epoch]
    assert math.isclose(_val_loss(res.net, val), h[res.best_epoch], rel_tol=1e-9)


def test_sigint_stops_training_cleanly(default_sigint):
    ds = synthetic_dataset(100, T, AF, seed=9)
    cfg = TrainConfig.preset("quick", n_points=100, hidden=(16,), max_epochs=500)

    def cb(epoch, rec):
        if epoch == 3:
            os.kill(os.getpid(), signal.SIGINT)

    res = train_pinn(cfg, AF, ds, callback=cb)
    assert res.stopped_reason == "interrupted" and res.epochs_run == 4
    assert 0 <= res.best_epoch <= 3
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


# ------------------------------------------------------------- model protocol and files
@pytest.mark.parametrize("ansatz", ["nominal", "taylor", "increment"])
def test_linearize_matches_autograd_and_finite_differences(ansatz):
    net = _random_net(seed=2, hidden=(64, 64, 64), ansatz=ansatz)
    model = PinnModel(net, AF, T, jacobian_dtype="float64")
    ds = synthetic_dataset(20, T, AF, seed=10)
    lin = model.linearize(ds.x, ds.u)
    ref = model.linearize_autograd(ds.x, ds.u)
    assert lin.F.shape == (20, 13) and lin.A.shape == (20, 13, 13) and lin.B.shape == (20, 13, 4)
    assert np.allclose(lin.F, model.step(ds.x, ds.u), rtol=0, atol=1e-12)
    assert np.abs(lin.F - ref.F).max() < 1e-10
    assert np.abs(lin.A - ref.A).max() < 1e-9 and np.abs(lin.B - ref.B).max() < 1e-9
    lt = PinnModel(model.net, AF, T, backend="torch", jacobian_dtype="float64").linearize(
        ds.x, ds.u)
    assert np.abs(lt.A - lin.A).max() < 1e-12 and np.abs(lt.B - lin.B).max() < 1e-12
    # float32 Jacobians (the default for "taylor", both backends): within 1e-6 of autograd
    tol32 = 1e-6 if ansatz in ("taylor", "nominal") else 2e-5
    for backend in ("numpy", "torch"):
        l32 = PinnModel(model.net, AF, T, backend=backend, jacobian_dtype="float32").linearize(
            ds.x, ds.u)
        assert np.array_equal(l32.F, lin.F) or np.abs(l32.F - lin.F).max() < 1e-12
        assert np.abs(l32.A - ref.A).max() < tol32 and np.abs(l32.B - ref.B).max() < tol32
    # central finite differences on every input component
    h = 1e-6
    z = np.concatenate([ds.x, ds.u], axis=1)
    jac = np.concatenate([lin.A, lin.B], axis=2)
    for j in range(17):
        zp, zm = z.copy(), z.copy()
        zp[:, j] += h
        zm[:, j] -= h
        fd = (model.step(zp[:, :13], zp[:, 13:]) - model.step(zm[:, :13], zm[:, 13:])) / (2 * h)
        assert np.abs(fd - jac[:, :, j]).max() < 1e-5, j
    # batched step over leading axes and broadcasting
    assert model.step(ds.x.reshape(4, 5, 13), ds.u.reshape(4, 5, 4)).shape == (4, 5, 13)
    assert model.casadi_step() is None and model.name == "ramp-net"


def test_position_free_inputs():
    model = PinnModel(_random_net(seed=3, position_input=False), AF, T, jacobian_dtype="float64")
    ds = synthetic_dataset(10, T, AF, seed=11)
    lin = model.linearize(ds.x, ds.u)
    assert np.array_equal(lin.A[:, :, 0:3], np.broadcast_to(np.eye(13)[:, 0:3], (10, 13, 3)))
    ref = model.linearize_autograd(ds.x, ds.u)
    assert np.abs(lin.A - ref.A).max() < 1e-9
    shifted = ds.x.copy()
    shifted[:, 0:3] += 10.0
    assert np.allclose(model.step(shifted, ds.u) - shifted, model.step(ds.x, ds.u) - ds.x,
                       rtol=0, atol=1e-12)


def test_model_file_round_trip_is_bit_exact(tmp_path):
    model = PinnModel(_random_net(seed=4), AF, T)
    path = model.save(tmp_path / "m.safetensors", training={"note": "test"}, data_sha256="ab")
    back = PinnModel.load(path, AF, T)
    ds = synthetic_dataset(30, T, AF, seed=12)
    assert np.array_equal(back.step(ds.x, ds.u), model.step(ds.x, ds.u))
    a, b = back.linearize(ds.x, ds.u), model.linearize(ds.x, ds.u)
    assert np.array_equal(a.A, b.A) and np.array_equal(a.B, b.B)
    for k, v in model.net.state_dict().items():
        assert torch.equal(v, back.net.state_dict()[k])
    assert back.header["data_sha256"] == "ab" and back.header["T"] == T
    assert back.header["airframe"]["mass"] == AF.mass
    assert back.header["state_layout"] == "p3,q4wxyz,v3,w3"
    assert "rampnet_version" in back.header


def test_model_file_refuses_mismatch_and_damage(tmp_path):
    net = _random_net(seed=5, hidden=(8,))
    path = save_pinn(tmp_path / "m.safetensors", net, AF)
    load_pinn(path, AF, T)
    with pytest.raises(ModelFileError, match="airframe"):
        load_pinn(path, Airframe(k_drag=0.02), T)
    with pytest.raises(ModelFileError, match="T ="):
        PinnModel.load(path, AF, 0.02)
    blob = path.read_bytes()
    (tmp_path / "t.safetensors").write_bytes(blob[:-7])
    with pytest.raises(ModelFileError):
        load_pinn(tmp_path / "t.safetensors")
    (tmp_path / "e.safetensors").write_bytes(b"")
    with pytest.raises(ModelFileError):
        load_pinn(tmp_path / "e.safetensors")
    rng = np.random.default_rng(0)
    n_header = int.from_bytes(blob[:8], "little") + 8
    positions = list(rng.integers(8, n_header, 40)) + list(rng.integers(n_header, len(blob), 40))
    positions += [0, 3, n_header - 1, len(blob) - 1]
    for pos in positions:
        for bit in (0, 5):
            flipped = bytearray(blob)
            flipped[pos] ^= 1 << bit
            bad = tmp_path / "f.safetensors"
            bad.write_bytes(bytes(flipped))
            with pytest.raises(ModelFileError):
                load_pinn(bad)


# ------------------------------------------------------------ manual forward-mode d/dt
@pytest.mark.parametrize("ansatz,hidden", [("nominal", (32, 32, 32)), ("taylor", (32, 32, 32)),
                                           ("increment", (32, 32, 32)), ("taylor", (24, 40, 8)),
                                           ("taylor", (16,))])
def test_phi_and_dt_matches_torch_func_jvp(ansatz, hidden):
    """The hand-written tangent pass (used in training) equals torch.func.jvp, values too, for
    layers of equal and of unequal widths (the backward reuses buffers only while widths agree)."""
    net = _random_net(seed=6, ansatz=ansatz, hidden=hidden)
    ds = synthetic_dataset(40, T, AF, seed=13)
    x0, u = _tensors(ds)
    t = torch.linspace(0.0, T, 40, dtype=torch.float64)
    phi, dphi = net.phi_and_dt(t, x0, u)
    phi_ref, dphi_ref = time_jvp(net, t, x0, u)
    assert torch.allclose(phi, phi_ref, rtol=0, atol=1e-13)
    assert torch.allclose(dphi, dphi_ref, rtol=1e-11, atol=1e-11)
    # tangent only for the first rows (training: collocation points first, then data)
    phi2, dphi2 = net.phi_and_dt(t, x0, u, n_dt=15)
    assert dphi2.shape == (15, 13) and torch.allclose(dphi2, dphi_ref[:15], atol=1e-11)
    assert torch.allclose(phi2, phi_ref, atol=1e-13)
    # gradients with respect to the weights agree as well
    ws = [lin.weight for lin in net.linears]
    g1 = torch.autograd.grad((dphi ** 2).sum() + phi.sum(), ws)
    g2 = torch.autograd.grad((time_jvp(net, t, x0, u)[1] ** 2).sum()
                             + net(t, x0, u).sum(), ws)
    for a, b in zip(g1, g2):
        assert torch.allclose(a, b, rtol=1e-9, atol=1e-9)


def _reference_loss(prob):
    """The trainer's loss by plain autograd: d/dt by torch.func.jvp through net.forward, the
    data term through net.correction (no hand-written tangent, no fused pass)."""
    net, (t, x0, u, _), D = prob.net, prob.P, prob.D
    phi, dphi = time_jvp(net, t, x0, u)
    r = physics_residual(phi, dphi, u, AF, prob.f_hat) * prob.phys_w
    p = (r * r).sum(dim=-1).mean()
    tD = torch.full(D[0].shape[:1], net.T, dtype=prob.dtype)
    r = (net.correction(tD, D[0], D[1]) - D[2]) * prob.data_w
    d = (r * r).sum(dim=-1).mean()
    return prob.cfg.w_physics * p + prob.cfg.w_data * d, p, d


@pytest.mark.parametrize("ansatz,dtype", [("nominal", "float64"), ("taylor", "float64"),
                                          ("increment", "float64"), ("nominal", "float32")])
def test_fused_loss_and_gradient_match_plain_autograd(ansatz, dtype):
    """One training loss evaluation (fused pass, hand-written tangent and backward) gives the
    loss and the gradient of every parameter of the plain autograd formulation."""
    from rampnet.learning.pinn_train import build_problem

    ds = synthetic_dataset(400, T, AF, seed=3)
    cfg = TrainConfig.preset("quick", n_points=300, hidden=(24, 24, 24), ansatz=ansatz,
                             dtype=dtype, noise="epoch")  # a draw of f_hat in the residual
    prob = build_problem(cfg, AF, ds)
    with torch.no_grad():  # off the initial weights: non-zero biases everywhere
        for lin in prob.net.linears:
            lin.bias.normal_(0.0, 0.2, generator=torch.Generator().manual_seed(1))
    params = list(prob.net.parameters())
    total, lp, ld = prob.loss()
    grads = torch.autograd.grad(total, params)
    ref, p_ref, d_ref = _reference_loss(prob)
    grads_ref = torch.autograd.grad(ref, params)
    tol = 1e-10 if dtype == "float64" else 2e-5
    assert prob.z_fused is not None and math.isfinite(lp) and math.isfinite(ld)
    assert abs(lp - float(p_ref.detach())) <= tol * abs(float(p_ref.detach()))
    assert abs(ld - float(d_ref.detach())) <= tol * abs(float(d_ref.detach()))
    assert abs(float(total.detach()) - float(ref.detach())) <= tol * abs(float(ref.detach()))
    for g, gr in zip(grads, grads_ref):
        assert float((g - gr).norm()) <= tol * 10 * float(gr.norm()) + 1e-30


@pytest.mark.parametrize("ansatz", ["nominal", "increment"])
def test_expected_noise_is_the_mean_of_the_redrawn_noise(ansatz):
    """``noise = "expected"``: its loss (the optimised noise-free part plus the reported
    constant) and its gradient are the means over f_hat draws of the ``"epoch"`` loss and
    gradient (Monte Carlo over 400 draws, within 4.5 of its own standard errors; the
    gradient's squared error within 25x its expectation sum(var) / K, where one fixed draw
    instead of the expectation would give ~K x)."""
    from rampnet.learning.pinn_train import build_problem

    ds = synthetic_dataset(300, T, AF, seed=5)
    kw = dict(n_points=240, hidden=(16, 16), ansatz=ansatz, dtype="float64", sigma=1.0)
    exp = build_problem(TrainConfig.preset("quick", noise="expected", **kw), AF, ds)
    mc = build_problem(TrainConfig.preset("quick", noise="epoch", **kw), AF, ds)
    mc.net.load_state_dict(exp.net.state_dict())
    assert exp.f_hat is None and exp.loss_floor > 0 and mc.loss_floor == 0.0
    total, lp, _ = exp.loss()
    w = exp.cfg.w_physics
    params = list(exp.net.parameters())
    g_exp = torch.cat([g.reshape(-1) for g in torch.autograd.grad(total, params)])
    losses, grads, phys = [], [], []
    for _ in range(400):
        mc.resample_noise()
        t, p, _ = mc.loss()
        losses.append(float(t.detach()))
        phys.append(p)
        grads.append(torch.cat([g.reshape(-1) for g in
                                torch.autograd.grad(t, list(mc.net.parameters()))]))
    losses, phys, G = np.array(losses), np.array(phys), torch.stack(grads).numpy()
    K = len(losses)
    assert abs(losses.mean() - (float(total.detach()) + w * exp.loss_floor)) \
        <= 4.5 * losses.std() / np.sqrt(K)
    assert abs(phys.mean() - lp) <= 4.5 * phys.std() / np.sqrt(K)
    err2 = float(((G.mean(axis=0) - g_exp.numpy()) ** 2).sum())
    assert err2 <= 25 * G.var(axis=0).sum() / K


def test_expected_noise_trains_the_weights_of_sigma_zero():
    """Under ``noise = "expected"`` the optimised loss is the noise-free one (the nominal
    ansatz's weights do not depend on sigma): sigma = 1 trains exactly sigma = 0's weights,
    and only its reported physics loss carries the constant."""
    ds = synthetic_dataset(200, T, AF, seed=2)
    kw = dict(n_points=160, hidden=(12, 12), max_epochs=15, dtype="float64")
    one = train_pinn(TrainConfig.preset("quick", sigma=1.0, **kw), AF, ds)
    zero = train_pinn(TrainConfig.preset("quick", sigma=0.0, **kw), AF, ds)
    for a, b in zip(one.net.parameters(), zero.net.parameters()):
        assert torch.equal(a, b)
    assert one.history["val"] == zero.history["val"]
    assert all(p1 > p0 for p1, p0 in zip(one.history["physics"], zero.history["physics"]))


def test_taylor_ansatz_first_order_term_is_exact():
    """phi(0) = x0 and dphi/dt(0) = f(x0, u) for any weights: the residual vanishes at t = 0."""
    net = _random_net(seed=7, ansatz="taylor")
    ds = synthetic_dataset(30, T, AF, seed=14)
    x0, u = _tensors(ds)
    t0 = torch.zeros(30, dtype=torch.float64)
    phi, dphi = net.phi_and_dt(t0, x0, u)
    assert torch.equal(phi, x0)
    assert torch.allclose(dphi, nominal_ode(x0, u, AF), rtol=0, atol=1e-14)
    assert physics_residual(phi, dphi, u, AF).abs().max() < 1e-12


def test_nominal_ansatz_with_zero_network_is_the_nominal_model():
    """"nominal": phi = RK4_t(x0, u) + t^2/T N; with N = 0 the MPC model is NominalModel
    exactly (values and Jacobians), and phi(0) = x0 for any weights."""
    net = _random_net(seed=11, ansatz="nominal")
    ds = synthetic_dataset(20, T, AF, seed=15)
    x0, u = _tensors(ds)
    assert torch.equal(net(torch.zeros(20, dtype=torch.float64), x0, u), x0)
    with torch.no_grad():
        net.linears[-1].weight.zero_()
        net.linears[-1].bias.zero_()
        net.out_mean.zero_()
    model = PinnModel(net, AF, T, jacobian_dtype="float64")
    ref = NominalModel(AF, T)
    assert np.abs(model.step(ds.x, ds.u) - ref.step(ds.x, ds.u)).max() < 1e-13
    lin, lin_ref = model.linearize(ds.x, ds.u), ref.linearize(ds.x, ds.u)
    for a, b in ((lin.F, lin_ref.F), (lin.A, lin_ref.A), (lin.B, lin_ref.B)):
        assert np.abs(a - b).max() < 1e-11


def test_physics_only_pinn_matches_rk4_over_the_flight_envelope():
    """Physics-only PINN (no data) with P over the whole flight envelope (speeds to 10 m/s,
    any heading, tilts to the level-flight limit, rates to 5 rad/s, thrusts 0..T_max): one step
    against nominal RK4 on fresh envelope points. Tolerance: 1e-3 of the mean one-step change
    of each group (the MPC's tracking errors are ~1e-2 of a step's change at the lowest)."""
    env = Envelope()
    cfg = TrainConfig.preset("quick", mode="physics", n_points=1000, hidden=(32, 32),
                             max_epochs=60, patience=60, sigma=0.0, envelope_fraction=1.0,
                             seed=0)
    res = train_pinn(cfg, AF, T=T)
    model = PinnModel.from_training(res, AF)
    P = sample_envelope(500, T, env, AF, seed=321)
    assert np.abs(P.x0[:, 7:10]).max() > 9.0 and P.u.max() > 0.95 * AF.max_thrust
    pred = model.step(P.x0, P.u)
    ref = rk4(lambda x, u: nominal_ode(x, u, AF), P.x0, P.u, T, 1)
    err, inc = np.abs(pred - ref), np.abs(ref - P.x0)
    for sl in (slice(0, 3), slice(3, 7), slice(7, 10), slice(10, 13)):
        assert err[:, sl].mean() < 1e-3 * inc[:, sl].mean(), (sl, err[:, sl].mean())


def test_envelope_sampling_covers_its_bounds():
    env = Envelope(speed=8.0, rate=3.0)
    P = sample_envelope(4000, T, env, AF, seed=1)
    assert np.allclose(np.linalg.norm(P.x0[:, 3:7], axis=1), 1.0, atol=1e-12)
    assert (P.x0[:, 3] >= 0).all()
    tilt = np.arccos(np.clip(1 - 2 * (P.x0[:, 4] ** 2 + P.x0[:, 5] ** 2), -1, 1))
    lim = env.max_tilt(AF)
    assert np.isclose(np.cos(lim), AF.hover_thrust / AF.max_thrust)
    assert tilt.max() <= np.sqrt(2) * lim + 1e-9 and tilt.max() > 0.9 * lim
    assert np.abs(P.x0[:, 7:10]).max() <= 8.0 and np.abs(P.x0[:, 7:10]).max() > 7.9
    assert np.abs(P.x0[:, 10:13]).max() <= 3.0 and (0 <= P.u).all() and (P.u <= AF.max_thrust).all()
    yaw = np.arctan2(2 * (P.x0[:, 3] * P.x0[:, 6] + P.x0[:, 4] * P.x0[:, 5]),
                     1 - 2 * (P.x0[:, 5] ** 2 + P.x0[:, 6] ** 2))
    assert yaw.min() < -3.0 and yaw.max() > 3.0
    mix = sample_mixture(100, T, SMALL_RANGES, env, 0.3, AF, seed=2)
    assert len(mix) == 100 and (np.abs(mix.x0[:70, 7:10]) <= 1.0 + 1e-12).all()
    with pytest.raises(ConfigError):
        Envelope(speed=-1.0)
    with pytest.raises(ConfigError):
        sample_mixture(10, T, SMALL_RANGES, env, 1.5, AF)


# ------------------------------------------------------------ prediction-error evaluation
class _Shift:
    """A toy model x+ = x + c (elementwise), for a hand-computed rollout."""

    def __init__(self, c):
        self.c, self.dt = np.asarray(c, dtype=np.float64), T

    def step(self, x, u):
        return np.asarray(x) + self.c + 0.0 * np.asarray(u)[..., :1]


def test_prediction_errors_by_hand():
    from rampnet.learning.evaluate import prediction_errors, window_starts

    # two flights of 4 and 3 transitions; the true plant adds 1 to p_x per step
    x = np.zeros((7, 13))
    x[:, 3] = 1.0
    x[:4, 0] = np.arange(4)            # flight 1: p_x = 0, 1, 2, 3
    x[4:, 0] = 10 + np.arange(3)       # flight 2: p_x = 10, 11, 12
    xn = x.copy()
    xn[:, 0] += 1.0
    u = np.ones((7, 4))
    ds = TransitionDataset(x, u, xn, T, AF)
    assert list(window_starts(ds, 1)) == list(range(7))
    assert list(window_starts(ds, 3)) == [0, 1, 4]      # none straddles the flight boundary
    assert list(window_starts(ds, 4)) == [0]
    assert len(window_starts(ds, 5)) == 0
    c = np.zeros(13)
    c[0], c[8] = 0.9, 0.2                                  # p_x short by 0.1 per step, v_y off
    r1 = prediction_errors(_Shift(c), ds, 1)
    assert r1["n_windows"] == 7 and r1["horizon_steps"] == 1
    assert math.isclose(r1["p"], 0.1, rel_tol=1e-12)
    assert math.isclose(r1["v"], 0.2, rel_tol=1e-12) and r1["q"] == 0 and r1["w"] == 0
    r3 = prediction_errors(_Shift(c), ds, 3)
    assert math.isclose(r3["p"], 0.3, rel_tol=1e-12) and math.isclose(r3["v"], 0.6, rel_tol=1e-12)
    # a 3-d error: the group RMSE is sqrt(mean ||e||^2)
    c2 = np.zeros(13)
    c2[0:3] = (1.0 + 0.3, 0.4, 0.0)
    assert math.isclose(prediction_errors(_Shift(c2), ds, 1)["p"], 0.5, rel_tol=1e-12)
    # q and -q are one attitude: a sign flip of the predicted quaternion costs nothing
    flip = _Shift(np.zeros(13))
    flip.step = lambda xx, uu: np.concatenate([xx[..., :3] + np.array([1.0, 0, 0]),
                                               -xx[..., 3:7], xx[..., 7:]], axis=-1)
    assert prediction_errors(flip, ds, 1)["q"] == 0.0
    with pytest.raises(ConfigError):
        prediction_errors(_Shift(c), ds, 5)
    with pytest.raises(ConfigError):
        prediction_errors(_Shift(c), ds, 0)


# ------------------------------------------------------------ the solver sees the network
@pytest.mark.skipif(not acados_available()[0], reason="acados does not load here")
def _assert_stage_is_the_network(ocp, net, ds, P, T, f_tol):
    """The acados stage model with parameters ``P`` (values and Jacobians in x, u) equals the
    torch network's at the dataset's states (autograd Jacobians)."""
    import casadi as ca
    from torch.func import jacrev, vmap

    m = ocp.model
    expr = m.disc_dyn_expr
    stage = ca.Function("stage", [m.x, m.u, m.p],
                        [expr, ca.jacobian(expr, m.x), ca.jacobian(expr, m.u)])
    n = ds.x.shape[0]
    xt, ut = torch.as_tensor(ds.x), torch.as_tensor(ds.u)
    tT = torch.full((n,), T, dtype=torch.float64)

    def one(xx, uu):
        return net(tT[:1], xx[None], uu[None])[0]

    with torch.no_grad():
        F_net = net(tT, xt, ut).numpy()
    A_net, B_net = (a.detach().numpy() for a in vmap(jacrev(one, argnums=(0, 1)))(xt, ut))
    for k in range(n):
        F_s, A_s, B_s = (np.asarray(v) for v in stage(ds.x[k], ds.u[k], P[k]))
        assert np.abs(F_s.ravel() - F_net[k]).max() < f_tol
        assert np.abs(A_s - A_net[k]).max() < 1e-6, k
        assert np.abs(B_s - B_net[k]).max() < 1e-6, k


def test_solver_stage_model_equals_network():
    """The affine stage model the acados solver is given (F0 + A (x - x_bar) + B (u - u_bar),
    parameters packed by ``pack_affine_params``, expression from ``make_tracking_ocp``) equals
    the torch network's value and autograd Jacobians at the linearisation points (1e-6)."""

    import rampnet.control.acados as ab

    from rampnet.quadrotor.dynamics import NU, NX

    net = _random_net(seed=8, hidden=(64, 64, 64, 64))
    model = PinnModel(net, AF, T)                 # the defaults the MPC uses (float32 J)
    N = 20
    ds = synthetic_dataset(N, T, AF, seed=15)
    lin = model.linearize(ds.x, ds.u)
    P = ab.pack_affine_params(lin.F, lin.A, lin.B, ds.x, ds.u)
    ocp = ab.make_tracking_ocp("stage_check", NX, NU, N, 1.0, np.eye(NX), np.eye(NU),
                               np.eye(NX), np.zeros(NU), np.full(NU, AF.max_thrust))
    _assert_stage_is_the_network(ocp, net, ds, P, T, f_tol=1e-6)


@pytest.mark.parametrize("ansatz,position_input",
                         [("nominal", False), ("nominal", True), ("taylor", False)])
def test_correction_plus_compiled_base_is_the_full_linearization(ansatz, position_input):
    """linearize_correction (network part) + the CasADi base step and its CasADi Jacobians
    == linearize (old path, 1e-12); both backends and dtypes; position columns exactly zero
    without position input; the base step is x + _base (one definition)."""
    import casadi as ca

    net = _random_net(seed=21, hidden=(64, 64, 64), position_input=position_input,
                      ansatz=ansatz)
    ds = synthetic_dataset(20, T, AF, seed=22)
    for backend in ("numpy", "torch"):
        for jd in ("float32", "float64"):
            model = PinnModel(net, AF, T, backend=backend, jacobian_dtype=jd)
            full, corr = model.linearize(ds.x, ds.u), model.linearize_correction(ds.x, ds.u)
            base = model.casadi_base_step()
            x, u = ca.SX.sym("x", 13), ca.SX.sym("u", 4)
            bj = ca.Function("bj", [x, u], [base(x, u), ca.jacobian(base(x, u), x),
                                            ca.jacobian(base(x, u), u)])
            for k in range(20):
                F_b, A_b, B_b = (np.asarray(v) for v in bj(ds.x[k], ds.u[k]))
                assert np.abs(F_b.ravel() + corr.F[k] - full.F[k]).max() < 1e-12
                assert np.abs(A_b + corr.A[k] - full.A[k]).max() < 1e-12
                assert np.abs(B_b + corr.B[k] - full.B[k]).max() < 1e-12
            np.testing.assert_allclose(np.asarray(bj(ds.x[0], ds.u[0])[0]).ravel(),
                                       ds.x[0] + model._base(ds.x[:1], ds.u[:1])[0],
                                       rtol=0, atol=1e-14)
            if not position_input:
                assert not corr.A[:, :, :3].any()
                assert list(model.correction_x_cols) == list(range(3, 13))
    with pytest.raises(ConfigError):
        PinnModel(_random_net(seed=23, ansatz="increment"), AF, T).linearize_correction(
            ds.x, ds.u)
    assert PinnModel(_random_net(seed=23, ansatz="increment"), AF, T).casadi_base_step() is None


@pytest.mark.parametrize("position_input,hidden", [(False, (64, 48, 64, 32)), (True, (40, 40))])
def test_reduced_correction_equals_the_torch_pass_and_autograd(position_input, hidden):
    """The fused NumPy correction (ReducedLinearization: F, J in z = [x[cols], u], z) against
    the torch backend's separate pass (F 1e-12; J float64 1e-12, float32 1e-6 relative to
    the largest entry) and torch autograd of the network (1e-6); z is the input exactly;
    unequal layer widths; any stage count (1, 7, 20)."""
    net = _random_net(seed=31, hidden=hidden, position_input=position_input, ansatz="nominal")
    for n in (1, 7, 20):
        ds = synthetic_dataset(n, T, AF, seed=32 + n)
        for jd in ("float64", "float32"):
            fast = PinnModel(net, AF, T, jacobian_dtype=jd).linearize_correction(ds.x, ds.u)
            ref = PinnModel(net, AF, T, backend="torch", jacobian_dtype=jd).linearize_correction(
                ds.x, ds.u)
            cols = np.arange(13) if position_input else np.arange(3, 13)
            assert type(fast).__name__ == "ReducedLinearization"
            np.testing.assert_array_equal(fast.x_cols, cols)
            np.testing.assert_array_equal(fast.z, np.hstack([ds.x[:, cols], ds.u]))
            assert fast.J.dtype == np.dtype(jd) and fast.J.shape == (n, 13, len(cols) + 4)
            np.testing.assert_allclose(fast.F, ref.F, rtol=0, atol=1e-12)
            scale = np.abs(ref.A).max()
            tol = 1e-12 if jd == "float64" else 1e-6 * scale
            np.testing.assert_allclose(fast.A, ref.A, rtol=0, atol=tol)
            np.testing.assert_allclose(fast.B, ref.B, rtol=0, atol=tol)
            assert not fast.A[:, :, np.setdiff1d(np.arange(13), cols)].any()
            assert fast.max_abs_jacobian() == max(np.abs(fast.A).max(), np.abs(fast.B).max())
        auto = PinnModel(net, AF, T).linearize_autograd(ds.x, ds.u)
        model = PinnModel(net, AF, T)
        full = model.linearize(ds.x, ds.u)
        np.testing.assert_allclose(full.A, auto.A, rtol=0, atol=1e-6)
        np.testing.assert_allclose(full.B, auto.B, rtol=0, atol=1e-6)
        np.testing.assert_allclose(full.F, auto.F, rtol=0, atol=1e-12)


def test_reduced_linearization_flags_non_finite_values():
    """A NaN or inf in F or J makes ``is_finite`` false (the MPC then falls back)."""
    from rampnet.models import ReducedLinearization

    net = _random_net(seed=33, hidden=(16, 16), position_input=False, ansatz="nominal")
    ds = synthetic_dataset(4, T, AF, seed=34)
    lin = PinnModel(net, AF, T).linearize_correction(ds.x, ds.u)
    assert lin.is_finite() and np.isfinite(lin.max_abs_jacobian())
    for field, bad in (("F", np.nan), ("J", np.inf), ("J", np.nan)):
        arrays = {"F": lin.F.copy(), "J": lin.J.copy()}
        arrays[field][2, 5, ...] = bad
        broken = ReducedLinearization(arrays["F"], arrays["J"], lin.z, lin.x_cols)
        assert not broken.is_finite()


def test_blas_limit_sets_and_restores_the_thread_count():
    """The BLAS limit (PinnModel's, the last-layer adapter's): at most n threads inside,
    the previous count after (also after an exception); a count already below the limit is
    left alone."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from rampnet.blas import BlasLimit as _BlasLimit

    def blas():
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    if not blas():
        pytest.skip("no BLAS library that threadpoolctl sees")
    with threadpool_limits(limits=2, user_api="blas"):
        start = blas()
        with _BlasLimit(1):
            assert blas() == [1] * len(start)
        assert blas() == start
        with pytest.raises(RuntimeError):
            with _BlasLimit(1):
                raise RuntimeError("inside")
        assert blas() == start
        with _BlasLimit(4):
            assert blas() == start


@pytest.mark.skipif(not acados_available()[0], reason="acados does not load here")
@pytest.mark.parametrize("ansatz,position_input", [("nominal", False), ("taylor", True)])
def test_hybrid_solver_stage_model_equals_network(ansatz, position_input):
    """The hybrid stage model the acados solver is given (compiled base step + F0 + A (x[cols]
    - x_bar) + B (u - u_bar), parameters from linearize_correction packed by
    ``pack_affine_params``) equals the torch network's value and autograd Jacobians (1e-6)."""

    import rampnet.control.acados as ab

    from rampnet.quadrotor.dynamics import NU, NX

    net = _random_net(seed=24, hidden=(64, 64, 64, 64), position_input=position_input,
                      ansatz=ansatz)
    model = PinnModel(net, AF, T)
    N = 20
    ds = synthetic_dataset(N, T, AF, seed=25)
    lin = model.linearize_correction(ds.x, ds.u)
    cols = model.correction_x_cols
    P = ab.pack_affine_params(lin.F, lin.A, lin.B, ds.x, ds.u, cols)
    assert P.shape == (N, ab.affine_param_size(NX, NU, len(cols)))
    ocp = ab.make_tracking_ocp("hyb_check", NX, NU, N, 1.0, np.eye(NX), np.eye(NU),
                               np.eye(NX), np.zeros(NU), np.full(NU, AF.max_thrust),
                               base_dyn=model.casadi_base_step(), x_cols=cols)
    _assert_stage_is_the_network(ocp, net, ds, P, T, f_tol=1e-10)
    with pytest.raises(ConfigError):
        ab.make_tracking_ocp("hyb_bad", NX, NU, N, 1.0, np.eye(NX), np.eye(NU), np.eye(NX),
                             np.zeros(NU), np.full(NU, AF.max_thrust), x_cols=[5, 3])


def test_model_files_keep_the_ansatz_and_old_files_load_as_increment(tmp_path, monkeypatch):
    ds = synthetic_dataset(20, T, AF, seed=16)
    for ansatz in ("nominal", "taylor", "increment"):
        net = _random_net(seed=9, hidden=(8, 8), ansatz=ansatz)
        path = save_pinn(tmp_path / f"{ansatz}.safetensors", net, AF)
        back, header = load_pinn(path, AF, T)
        assert back.ansatz == ansatz and header["architecture"]["ansatz"] == ansatz
        a, b = PinnModel(net, AF, T), PinnModel(back, AF, T)
        assert np.array_equal(a.step(ds.x, ds.u), b.step(ds.x, ds.u))
    # a file written before the ansatz existed has no "ansatz" key: it is the increment form
    net = _random_net(seed=10, hidden=(8, 8), ansatz="increment")
    old_arch = PinnNet.architecture

    def without_ansatz(self):
        d = old_arch(self)
        d.pop("ansatz")
        return d

    monkeypatch.setattr(PinnNet, "architecture", without_ansatz)
    path = save_pinn(tmp_path / "old.safetensors", net, AF)
    monkeypatch.undo()
    back, header = load_pinn(path)
    assert "ansatz" not in header["architecture"] and back.ansatz == "increment"
    assert np.array_equal(PinnModel(back, AF, T).step(ds.x, ds.u),
                          PinnModel(net, AF, T).step(ds.x, ds.u))


def test_the_time_derivative_raises_no_warning_of_torchs_own(tmp_path):
    """torch 2.13 warns (DeprecationWarning, torch.jit.script) inside its own jvp on a
    process's first call; rampnet's jvp keeps that out of the trainings' warning counts
    (a fresh process: the warning fires once per process). Any other warning still raises."""
    import subprocess
    import sys

    code = ("import warnings, torch; warnings.simplefilter('error');"
            "from rampnet.models.pinn_net import nominal_flow;"
            "from rampnet.quadrotor import hummingbird, hover_state, hover_input;"
            "af = hummingbird(); x = torch.tensor(hover_state())[None];"
            "u = torch.tensor(hover_input(af))[None];"
            "nominal_flow(torch.full((1,), 0.05, dtype=torch.float64), x, u, af)")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                   cwd=tmp_path)
