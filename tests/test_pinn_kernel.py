"""The compiled PINN network pass (models/pinn_kernel) against the NumPy pass it replaces,
torch autograd and libm's tanh; its fallback where it cannot be built."""
from __future__ import annotations

import shutil

import numpy as np
import pytest
from test_pinn import AF, T, _random_net

from rampnet.errors import ConfigError
from rampnet.learning import synthetic_dataset
from rampnet.models import pinn_kernel
from rampnet.models.pinn import PinnModel

needs_kernel = pytest.mark.skipif(pinn_kernel.kernel() is None,
                                  reason=f"compiled pass not built here: {pinn_kernel.failure()}")


@needs_kernel
def test_tanh_matches_numpy_within_a_few_ulp():
    """The kernel's tanh: <= 4 ulp from NumPy's over 12 decades, exact at the special values
    (+-0, +-inf, NaN stays NaN, saturation at 20)."""
    lib = pinn_kernel.kernel()[0]
    rng = np.random.default_rng(0)
    v = np.concatenate([rng.normal(0, s, 20000) for s in (1e-9, 1e-4, 0.1, 1, 5, 50)])
    w = v.copy()
    lib.rampnet_tanh(w.ctypes.data, w.size)
    ref = np.tanh(v)
    assert np.all(np.abs(w - ref) <= 4 * np.spacing(np.abs(ref)))
    special = np.array([0.0, -0.0, np.inf, -np.inf, 20.0, -25.0, 1e-310, np.nan])
    w = special.copy()
    lib.rampnet_tanh(w.ctypes.data, w.size)
    np.testing.assert_array_equal(w, np.tanh(special))
    assert np.array_equal(np.signbit(w[:2]), [False, True])


@needs_kernel
@pytest.mark.parametrize("position_input,hidden,ansatz", [
    (False, (64, 48, 64, 32), "nominal"), (True, (40, 40), "taylor"), (False, (24,), "nominal"),
    (True, (32, 16, 24), "increment")])
def test_compiled_pass_equals_the_numpy_pass(position_input, hidden, ansatz):
    """N, J and z of the compiled pass against the NumPy pass (``network_pass="numpy"``): N
    within 1e-13 of its scale, J float64 1e-13, float32 2 float32 ulp of the largest entry
    (the tanh differs by ulps), z exactly; unequal widths, one hidden layer, any stage count;
    fresh arrays each call (a second call leaves the first result alone)."""
    net = _random_net(seed=41, hidden=hidden, position_input=position_input, ansatz=ansatz)
    for jd in ("float64", "float32"):
        fast = PinnModel(net, AF, T, jacobian_dtype=jd, network_pass="compiled")
        slow = PinnModel(net, AF, T, jacobian_dtype=jd, network_pass="numpy")
        assert fast.network_pass == "compiled" and slow.network_pass == "numpy"
        for n in (1, 3, 20):
            ds = synthetic_dataset(n, T, AF, seed=42 + n)
            F, J, z = fast._network_jac(ds.x, ds.u)
            Fr, Jr, zr = slow._network_jac(ds.x, ds.u)
            assert J.dtype == Jr.dtype == np.dtype(jd) and J.shape == Jr.shape
            np.testing.assert_array_equal(z, zr)
            np.testing.assert_allclose(F, Fr, rtol=0, atol=1e-13 * np.abs(Fr).max())
            tol = (1e-13 if jd == "float64" else 2 * np.finfo(np.float32).eps) \
                * np.abs(Jr).max()
            np.testing.assert_allclose(J.astype(float), Jr.astype(float), rtol=0, atol=tol)
            keep = F.copy(), J.copy()
            fast._network_jac(ds.x + 0.1, ds.u)
            np.testing.assert_array_equal(F, keep[0])
            np.testing.assert_array_equal(J, keep[1])


@needs_kernel
def test_compiled_linearization_matches_autograd_and_flags_nan():
    """Through the public paths (``linearize``, ``linearize_correction``): the compiled pass
    is within 1e-10 (values) and 1e-9 (Jacobians, float64) of torch autograd; a NaN state
    gives a non-finite linearisation (the MPC's model-fault check)."""
    net = _random_net(seed=43, hidden=(64, 64, 64), position_input=False, ansatz="nominal")
    model = PinnModel(net, AF, T, jacobian_dtype="float64")
    assert model.network_pass == "compiled"
    ds = synthetic_dataset(12, T, AF, seed=44)
    lin, ref = model.linearize(ds.x, ds.u), model.linearize_autograd(ds.x, ds.u)
    assert np.abs(lin.F - ref.F).max() < 1e-10
    assert np.abs(lin.A - ref.A).max() < 1e-9 and np.abs(lin.B - ref.B).max() < 1e-9
    x = ds.x.copy()
    x[5, 4] = np.nan
    assert not model.linearize_correction(x, ds.u).is_finite()
    assert model.linearize_correction(ds.x, ds.u).is_finite()


def test_without_the_compiled_pass_the_numpy_pass_runs(monkeypatch):
    """Where the pass cannot be built: "auto" falls back to the NumPy pass (same numbers as
    asking for it; counted by reason), "compiled" refuses with a ConfigError naming the
    field."""
    net = _random_net(seed=45, hidden=(16, 16), position_input=False, ansatz="nominal")
    ds = synthetic_dataset(5, T, AF, seed=46)
    ref = PinnModel(net, AF, T, network_pass="numpy").linearize_correction(ds.x, ds.u)
    monkeypatch.setattr(pinn_kernel, "kernel", lambda: None)
    monkeypatch.setattr(pinn_kernel, "failure", lambda: "no compiler (test)")
    before = pinn_kernel.FALLBACKS["no compiler (test)"]
    model = PinnModel(net, AF, T)
    assert model.network_pass == "numpy"
    assert pinn_kernel.FALLBACKS["no compiler (test)"] == before + 1
    lin = model.linearize_correction(ds.x, ds.u)
    np.testing.assert_array_equal(lin.F, ref.F)
    np.testing.assert_array_equal(lin.J, ref.J)
    with pytest.raises(ConfigError, match="network_pass"):
        PinnModel(net, AF, T, network_pass="compiled")
    with pytest.raises(ConfigError, match="network_pass"):
        PinnModel(net, AF, T, network_pass="fast")


def test_a_failed_build_is_logged_once_and_remembered(monkeypatch, caplog, tmp_path):
    """A build failure (here: no compiler) makes :func:`kernel` None with the reason, logged
    once; later calls do not retry; a working compiler after it builds (the failure is
    remembered for that environment only, not latched for the process)."""
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.setenv("RAMPNET_CACHE", str(tmp_path))
    with caplog.at_level("WARNING", logger="rampnet.models.pinn_kernel"):
        assert pinn_kernel.kernel() is None
        assert pinn_kernel.kernel() is None
    assert "not found" in pinn_kernel.failure()
    assert sum("compiled PINN network pass" in r.message for r in caplog.records) == 1
    monkeypatch.delenv("CC")
    if shutil.which("cc"):
        assert pinn_kernel.kernel() is not None and pinn_kernel.failure() is None


@needs_kernel
def test_pickle_and_deepcopy_rebuild_the_compiled_pass():
    """A PinnModel pickles and deep-copies as before the compiled pass (its C pointers are
    rebuilt, not copied): the copy runs the compiled pass with the same numbers."""
    import copy
    import pickle

    net = _random_net(seed=47, hidden=(16, 16), position_input=False, ansatz="nominal")
    model = PinnModel(net, AF, T)
    ds = synthetic_dataset(6, T, AF, seed=48)
    ref = model.linearize_correction(ds.x, ds.u)
    for other in (pickle.loads(pickle.dumps(model)), copy.deepcopy(model)):  # noqa: S301
        assert other.network_pass == "compiled" and other._pass is not model._pass
        lin = other.linearize_correction(ds.x, ds.u)
        np.testing.assert_array_equal(lin.F, ref.F)
        np.testing.assert_array_equal(lin.J, ref.J)


@needs_kernel
@pytest.mark.parametrize("position_input,hidden,ansatz", [
    (False, (64, 48, 64, 32), "nominal"), (True, (40, 40), "taylor"), (False, (24,), "nominal")])
def test_the_forward_part_alone_and_the_pass_features_are_the_numpy_ones(position_input,
                                                                         hidden, ansatz):
    """``correction_value`` (the compiled forward part alone, for few points) and the last
    hidden features a correction linearisation carries, against the NumPy forward and
    ``last_features``: 1e-13 of their scale, on both passes, at 1, 2 and 20 points."""
    net = _random_net(seed=43, hidden=hidden, position_input=position_input, ansatz=ansatz)
    for network_pass in ("compiled", "numpy"):
        model = PinnModel(net, AF, T, network_pass=network_pass)
        for n in (1, 2, 20):
            ds = synthetic_dataset(n, T, AF, seed=50 + n)
            ref = model._forward(np.concatenate([ds.x, ds.u], axis=1))[0]
            np.testing.assert_allclose(model.correction_value(ds.x, ds.u), ref, rtol=0,
                                       atol=1e-13 * np.abs(ref).max())
            if ansatz == "increment":
                continue
            feats = model.linearize_correction(ds.x, ds.u).features
            np.testing.assert_allclose(feats, model.last_features(ds.x, ds.u), rtol=0,
                                       atol=1e-13)
