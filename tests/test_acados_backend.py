"""acados backend: environment, cached builds, the MPC recipe on the quadrotor, torch coexistence.

Independent checks: the plant step of the nominal model (dynamics at the nodes), CasADi + IPOPT
on the same NLP (solution and cost convention), the symbolic vs the affine-parametric solver,
and fresh subprocesses for the cache and the library-loading claims.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from helpers import TESTS, child_env

from rampnet.control import acados as ab
from rampnet.errors import ConfigError, ShapeError
from rampnet.models import NominalModel
from rampnet.quadrotor import hover_input, hover_state, hummingbird

OK, WHY = ab.acados_available()
pytestmark = pytest.mark.skipif(not OK, reason=f"acados unavailable: {WHY}")

NX, NU, N, HORIZON, DT = 13, 4, 20, 1.0, 0.05
Q = np.diag([0.5] * 3 + [0.1] * 4 + [0.05] * 3 + [0.01] * 3)
R = np.diag([0.1] * 4)
AIRFRAME = hummingbird()
MODEL = NominalModel(AIRFRAME, dt=DT)
U_MIN, U_MAX = np.zeros(NU), np.full(NU, AIRFRAME.max_thrust)
X0, XREF, UREF = hover_state((0, 0, 1)), hover_state((0.5, 0, 1)), hover_input(AIRFRAME)


def quad_ocp(kind: str, nlp_solver_type: str = "SQP_RTI"):
    dyn = MODEL.casadi_step() if kind == "sym" else None
    return ab.make_tracking_ocp(f"rq_{kind}", NX, NU, N, HORIZON, Q, R, Q, U_MIN, U_MAX, dyn,
                                nlp_solver_type=nlp_solver_type)


@pytest.fixture(scope="module")
def cache_root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("acados_cache")


@pytest.fixture(scope="module")
def solvers(cache_root):
    sym = ab.build_solver(quad_ocp("sym"), cache_root)
    aff = ab.build_solver(quad_ocp("aff"), cache_root)
    assert not sym.rampnet_cache_hit and not aff.rampnet_cache_hit
    return {"sym": sym, "aff": aff}


def setup(solver, x0, xref=XREF, uref=UREF, guess=None):
    for k in range(N):
        solver.set(k, "yref", np.r_[xref, uref])
        solver.set(k, "lbu", U_MIN)
        solver.set(k, "ubu", U_MAX)
    solver.set(N, "yref", xref)
    solver.set(0, "lbx", x0)
    solver.set(0, "ubx", x0)
    xs, us = guess if guess is not None else (np.tile(x0, (N + 1, 1)), np.tile(uref, (N, 1)))
    ab.set_iterate(solver, xs, us)
    # reset multipliers so that repeated tests start from the same point
    for k in range(N):
        solver.set(k, "pi", np.zeros(NX))


def feed_linearization(solver):
    """Affine model: linearise the nominal model at the solver's current iterate."""
    xs, us = ab.get_iterate(solver)
    lin = MODEL.linearize(xs[:N], us)
    ab.set_stage_params(solver, ab.pack_affine_params(lin.F, lin.A, lin.B, xs[:N], us))


def rti(solver, kind):
    if kind == "aff":
        feed_linearization(solver)
    return solver.solve()


# ------------------------------------------------------------------------------------------
def test_environment_and_casadi_version():
    import casadi

    assert casadi.__version__ == "3.8.2"
    root = ab.setup_environment()
    assert ab.setup_environment() == root
    assert (root / "include" / "acados_c" / "ocp_nlp_interface.h").is_file()
    assert os.environ["ACADOS_SOURCE_DIR"] == str(root)
    assert Path(os.environ["TERA_PATH"]).is_file()
    assert (Path(os.environ["ACADOS_PYTHON_INTERFACE_PATH"]) / "acados_ocp.py").is_file()


def test_no_download_of_renderer(monkeypatch):
    import acados.acados_template.utils as utils

    ab.setup_environment()
    from rampnet.control.acados import env

    assert utils.get_tera is env._no_download_get_tera
    monkeypatch.setenv("TERA_PATH", "/nonexistent/t_renderer")
    with pytest.raises(ab.AcadosUnavailableError, match="never downloads"):
        utils.get_tera()


def test_available_reports_instead_of_raising(monkeypatch, tmp_path):
    from rampnet.control.acados import env

    monkeypatch.setattr(env, "_package_dir", lambda: tmp_path)
    ok, why = ab.acados_available()
    assert not ok and "missing" in why


def test_pack_affine_params_layout():
    rng = np.random.default_rng(0)
    F, A, B = rng.normal(size=(3, NX)), rng.normal(size=(3, NX, NX)), rng.normal(size=(3, NX, NU))
    xb, ub = rng.normal(size=(3, NX)), rng.normal(size=(3, NU))
    P = ab.pack_affine_params(F, A, B, xb, ub)
    assert P.shape == (3, ab.affine_param_size(NX, NU)) == (3, 251)
    i, j = 4, 7
    assert P[2, NX + i + NX * j] == A[2, i, j]  # column-major
    assert P[2, NX + NX * NX + i + NX * 2] == B[2, i, 2]
    np.testing.assert_array_equal(P[:, -NX - NU:-NU], xb)


def test_pack_reduced_params_is_pack_affine_params_of_the_dense_form():
    """The hybrid's packing from (F, J, z) (J in z = [x[cols], u], float32 as the PINN gives
    it) is, bit for bit, pack_affine_params of the dense A, B with the same columns; into a
    given buffer too; wrong shapes are refused."""
    rng = np.random.default_rng(1)
    cols = np.arange(3, NX)
    k = len(cols)
    F, z = rng.normal(size=(5, NX)), rng.normal(size=(5, k + NU))
    J = rng.normal(size=(5, NX, k + NU)).astype(np.float32)
    A = np.zeros((5, NX, NX))
    A[:, :, cols] = J[:, :, :k]
    xb = rng.normal(size=(5, NX))
    xb[:, cols] = z[:, :k]
    ref = ab.pack_affine_params(F, A, J[:, :, k:], xb, z[:, k:], cols)
    np.testing.assert_array_equal(ab.pack_reduced_params(F, J, z), ref)
    out = np.full_like(ref, np.nan)
    assert ab.pack_reduced_params(F, J, z, out=out) is out
    np.testing.assert_array_equal(out, ref)
    with pytest.raises(ShapeError):
        ab.pack_reduced_params(F, J[:, :, 1:], z)
    with pytest.raises(ShapeError):
        ab.pack_reduced_params(F, J, z, out=out[:, 1:])


def test_bad_settings_name_the_field():
    with pytest.raises(ConfigError, match="Q"):
        ab.make_tracking_ocp("bad", NX, NU, N, HORIZON, np.eye(3), R, Q, U_MIN, U_MAX, None)
    with pytest.raises(ConfigError, match="u_min"):
        ab.make_tracking_ocp("bad", NX, NU, N, HORIZON, Q, R, Q, U_MAX, U_MIN, None)
    with pytest.raises(ConfigError, match="horizon"):
        ab.make_tracking_ocp("bad", NX, NU, N, -1.0, Q, R, Q, U_MIN, U_MAX, None)


@pytest.mark.parametrize("kind", ["sym", "aff"])
def test_closed_loop_reaches_hover_target(solvers, kind):
    solver = solvers[kind]
    setup(solver, X0)
    x = X0.copy()
    for _ in range(200):
        solver.set(0, "lbx", x)
        solver.set(0, "ubx", x)
        assert rti(solver, kind) == 0
        u = solver.get(0, "u")
        assert np.all(u >= U_MIN - 1e-9) and np.all(u <= U_MAX + 1e-9)
        x = MODEL.step(x, u)
    assert np.linalg.norm(x[:3] - XREF[:3]) < 1e-3
    assert np.linalg.norm(x[7:]) < 1e-3
    assert abs(abs(x[3]) - 1) < 1e-6


def _perturbed_guess(seed=1):
    rng = np.random.default_rng(seed)
    x0 = X0.copy()
    x0[7:10] = [0.3, -0.2, 0.1]
    x0[10:] = [0.2, 0.1, -0.3]
    us = UREF + rng.uniform(-0.3, 0.3, size=(N, NU))
    xs = [x0]
    for k in range(N):
        xs.append(MODEL.step(xs[-1], us[k]) + rng.normal(scale=1e-2, size=NX))  # not feasible
    return x0, (np.array(xs), us)


def test_symbolic_and_affine_give_same_rti_step(solvers):
    x0, guess = _perturbed_guess()
    out = {}
    for kind in ("sym", "aff"):
        setup(solvers[kind], x0, guess=guess)
        assert rti(solvers[kind], kind) == 0
        out[kind] = ab.get_iterate(solvers[kind])
    np.testing.assert_allclose(out["aff"][1][0], out["sym"][1][0], atol=1e-6, rtol=0)
    np.testing.assert_allclose(out["aff"][0], out["sym"][0], atol=1e-6, rtol=0)
    np.testing.assert_allclose(out["aff"][1], out["sym"][1], atol=1e-6, rtol=0)


def _ipopt_reference(x0, u_max):
    """The same NLP (acados conventions: stage cost scaled by dt) solved by CasADi + IPOPT."""
    import casadi as ca

    F = MODEL.casadi_step()
    X, U = ca.MX.sym("X", NX, N + 1), ca.MX.sym("U", NU, N)
    W = np.zeros((NX + NU, NX + NU))
    W[:NX, :NX], W[NX:, NX:] = Q, R
    cost, g = 0, [X[:, 0] - x0]
    for k in range(N):
        e = ca.vertcat(X[:, k] - XREF, U[:, k] - UREF)
        cost += DT * 0.5 * ca.mtimes([e.T, W, e])
        g.append(X[:, k + 1] - F(X[:, k], U[:, k]))
    e = X[:, N] - XREF
    cost += 0.5 * ca.mtimes([e.T, Q, e])
    z = ca.vertcat(ca.vec(X), ca.vec(U))
    solver = ca.nlpsol("ref", "ipopt", {"x": z, "f": cost, "g": ca.vertcat(*g)},
                       {"ipopt.print_level": 0, "print_time": 0, "ipopt.tol": 1e-12,
                        "ipopt.sb": "yes"})
    lbz = np.r_[np.full(NX * (N + 1), -np.inf), np.tile(U_MIN, N)]
    ubz = np.r_[np.full(NX * (N + 1), np.inf), np.tile(u_max, N)]
    z0 = np.r_[np.tile(x0, N + 1), np.tile(UREF, N)]
    sol = solver(x0=z0, lbx=lbz, ubx=ubz, lbg=0, ubg=0)
    assert solver.stats()["success"]
    z = np.asarray(sol["x"]).ravel()
    return (z[:NX * (N + 1)].reshape(N + 1, NX), z[NX * (N + 1):].reshape(N, NU),
            float(sol["f"]))


def test_iterated_rti_converges_to_feasible_optimum(solvers):
    """RTI repeated at a fixed x0 (= full-step Gauss-Newton SQP) with active thrust bounds."""
    solver = solvers["sym"]
    x0 = X0.copy()
    x0[7:10] = [-1.0, 0.5, 0.0]
    # tight: bounds become active. (With [-2, 1, 0] and 1.15 x hover, full-step Gauss-Newton
    # ends in a limit cycle with 55 active bounds: RTI/SQP without globalisation, as expected.)
    u_max = np.full(NU, 1.2 * AIRFRAME.hover_thrust)
    setup(solver, x0)
    for k in range(N):
        solver.set(k, "ubu", u_max)
    for _ in range(60):
        assert solver.solve() == 0
    xs, us = ab.get_iterate(solver)
    # dynamics hold at the nodes (checked with the plant-side NumPy step) and x0 is fixed
    np.testing.assert_allclose(xs[0], x0, atol=1e-10)
    np.testing.assert_allclose(xs[1:], MODEL.step(xs[:-1], us), atol=1e-8, rtol=0)
    assert np.all(us >= U_MIN - 1e-8) and np.all(us <= u_max + 1e-8)
    assert np.sum(np.isclose(us, u_max, atol=1e-6) | np.isclose(us, U_MIN, atol=1e-6)) >= 4
    # the same optimum as IPOPT on the same NLP, and the same cost (acados' dt scaling)
    xr, ur, fr = _ipopt_reference(x0, u_max)
    np.testing.assert_allclose(us, ur, atol=1e-5, rtol=0)
    np.testing.assert_allclose(xs, xr, atol=1e-5, rtol=0)  # body rates: weakly weighted
    assert solver.get_cost() == pytest.approx(fr, rel=1e-8, abs=1e-12)


def test_param_setter_matches_acados_set(solvers):
    solver = solvers["aff"]
    x0, guess = _perturbed_guess(seed=3)
    lin = MODEL.linearize(guess[0][:N], guess[1])
    P = ab.pack_affine_params(lin.F, lin.A, lin.B, guess[0][:N], guess[1])
    results = []
    for use_ours in (True, False):
        setup(solver, x0, guess=guess)
        if use_ours:
            ab.set_stage_params(solver, P)
        else:
            for k in range(N):
                solver.set(k, "p", P[k])
        assert solver.solve() == 0
        results.append(ab.get_iterate(solver))
    np.testing.assert_array_equal(results[0][1], results[1][1])


@pytest.mark.parametrize("batched", [True, False])
def test_fast_copies_match_acados_own_set_and_get(solvers, monkeypatch, batched):
    """set/get_iterate, set_tracking_data and set_stage_params - through the compiled loops
    (rampnet.control.acados.batch) or the per-stage ctypes calls - write and read exactly what
    acados' own ``solver.set`` / ``solver.get`` do."""
    from rampnet.control.acados import access

    solver = solvers["aff"]
    for attr in ("_rampnet_out_access", "_rampnet_in_access", "_rampnet_param_setter"):
        monkeypatch.delattr(solver, attr, raising=False)  # rebuilt below, batched or not
    if not batched:
        monkeypatch.setattr(access, "batch_lib", lambda: None)
    else:
        assert access.batch_lib() is not None  # gcc is here: it builds
    rng = np.random.default_rng(5)
    X, U = rng.normal(size=(N + 1, NX)), rng.normal(size=(N, 4))
    ab.set_iterate(solver, X, U)
    for k in range(N + 1):
        np.testing.assert_array_equal(solver.get(k, "x"), X[k])
    for k in range(N):
        np.testing.assert_array_equal(solver.get(k, "u"), U[k])
    X2, U2 = rng.normal(size=(N + 1, NX)), rng.normal(size=(N, 4))
    for k in range(N + 1):
        solver.set(k, "x", X2[k])
    for k in range(N):
        solver.set(k, "u", U2[k])
    got = ab.get_iterate(solver)
    np.testing.assert_array_equal(got[0], X2)
    np.testing.assert_array_equal(got[1], U2)
    # references and parameters: the same solve as with acados' own setters
    x0, guess = _perturbed_guess(seed=4)
    lin = MODEL.linearize(guess[0][:N], guess[1])
    P = ab.pack_affine_params(lin.F, lin.A, lin.B, guess[0][:N], guess[1])
    Y = np.hstack([rng.normal(scale=0.1, size=(N, NX)) + hover_state(), np.tile(UREF, (N, 1))])
    results = []
    for ours in (True, False):
        setup(solver, x0, guess=guess)
        if ours:
            ab.set_tracking_data(solver, x0, Y, Y[-1, :NX])
            ab.set_stage_params(solver, P)
        else:
            for k in range(N):
                solver.set(k, "yref", Y[k])
                solver.set(k, "p", P[k])
            solver.set(N, "yref", Y[-1, :NX])
        assert solver.solve() == 0
        results.append(ab.get_iterate(solver))
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])


def _tiny_ocp(r: float, name: str = "tiny"):
    import casadi as ca

    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    f = ca.Function("f", [x, u], [ca.vertcat(x[0] + 0.1 * x[1], x[1] + 0.1 * u)])
    return ab.make_tracking_ocp(name, 2, 1, 10, 1.0, np.eye(2), np.full((1, 1), r), np.eye(2),
                                [-10.0], [10.0], f)


def _tiny_u0(solver) -> float:
    solver.set(0, "lbx", np.array([1.0, 0.0]))
    solver.set(0, "ubx", np.array([1.0, 0.0]))
    assert solver.solve() == 0
    return float(solver.get(0, "u")[0])


def test_quiet_builds_and_same_name_solvers_coexist(tmp_path, capfd):
    """Two OCPs with one model name but other weights: two entries, two libraries, no mixing."""
    cheap, dear = ab.build_solver(_tiny_ocp(0.01), tmp_path), ab.build_solver(_tiny_ocp(100.0), tmp_path)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    assert cheap.rampnet_cache_dir != dear.rampnet_cache_dir
    u_cheap, u_dear = _tiny_u0(cheap), _tiny_u0(dear)
    assert u_cheap < u_dear < 0  # expensive input: a smaller push back towards 0
    again = ab.build_solver(_tiny_ocp(0.01), tmp_path)
    assert again.rampnet_cache_hit and _tiny_u0(again) == u_cheap
    assert capfd.readouterr() == ("", "")


def test_incomplete_cache_entry_is_rebuilt(tmp_path):
    first = ab.build_solver(_tiny_ocp(2.0), tmp_path)
    u0 = _tiny_u0(first)
    (first.rampnet_cache_dir / "rampnet_build.json").unlink()  # as if someone deleted files
    again = ab.build_solver(_tiny_ocp(2.0), tmp_path)
    assert not again.rampnet_cache_hit and again.rampnet_cache_dir == first.rampnet_cache_dir
    assert _tiny_u0(again) == u0
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".")) == [
        first.rampnet_cache_dir.name]  # (the entry's build lock file is kept)


def test_compile_failure_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "/bin/false")
    with pytest.raises(ab.AcadosUnavailableError, match="compiling the acados solver 'tiny'"):
        ab.build_solver(_tiny_ocp(1.0), tmp_path)
    assert [p for p in tmp_path.iterdir() if not p.name.endswith(".lock")] == []  # build folder gone


def test_default_cache_root(monkeypatch, tmp_path):
    monkeypatch.setenv("RAMPNET_CACHE", str(tmp_path))
    assert ab.default_cache_root() == tmp_path / "acados"
    monkeypatch.delenv("RAMPNET_CACHE")
    assert ab.default_cache_root() == Path.home() / ".cache" / "rampnet" / "acados"


# ------------------------------------------------------------------------------------------
# fresh processes: cache reuse, concurrent builds, torch coexistence
# ------------------------------------------------------------------------------------------
_QUAD_SCRIPT = """
import json, sys, time
t0 = time.perf_counter()
import numpy as np
from rampnet.control import acados as ab
from rampnet.control.acados import build
def _no_compile(*a, **k):
    raise SystemExit("compiler called")
if {forbid_compile}:
    build._generate_and_compile = _no_compile
from test_acados_backend import quad_ocp
t1 = time.perf_counter()
s = ab.build_solver(quad_ocp({kind!r}), {cache!r})
t2 = time.perf_counter()
s.set(0, "lbx", np.r_[0, 0, 1, 1, np.zeros(9)]); s.set(0, "ubx", np.r_[0, 0, 1, 1, np.zeros(9)])
print(json.dumps({{"hit": s.rampnet_cache_hit, "dir": str(s.rampnet_cache_dir),
                  "build_s": t2 - t1, "status": int(s.solve())}}))
"""


def _run(code: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter that can import this test module's helpers."""
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, timeout=timeout, env=child_env(TESTS, OMP_NUM_THREADS="1"))


def _snapshot(root: Path) -> dict:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("*")}


def test_second_build_in_fresh_process_loads_from_cache(solvers, cache_root):
    before = _snapshot(cache_root)
    code = _QUAD_SCRIPT.format(forbid_compile=True, test_dir=str(Path(__file__).parent),
                               kind="sym", cache=str(cache_root))
    res = _run(code)
    assert res.returncode == 0, res.stderr + res.stdout
    lines = res.stdout.strip().splitlines()
    assert len(lines) == 1, f"unexpected stdout: {res.stdout!r}"  # nothing printed by acados
    info = json.loads(lines[0])
    assert info["hit"] and info["status"] == 0
    assert info["dir"] == str(solvers["sym"].rampnet_cache_dir)
    assert info["build_s"] < 1.0
    assert _snapshot(cache_root) == before  # no new or rewritten files


def test_concurrent_builds_of_one_ocp(tmp_path):
    """Two processes build the same (tiny) OCP at once: both get one complete entry."""
    code = f"""
    import json, numpy as np, casadi as ca
    from rampnet.control import acados as ab
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    f = ca.Function("f", [x, u], [ca.vertcat(x[0] + 0.1 * x[1], x[1] + 0.1 * u)])
    ocp = ab.make_tracking_ocp("tiny", 2, 1, 10, 1.0, np.eye(2), np.eye(1), np.eye(2),
                               [-1.0], [1.0], f)
    s = ab.build_solver(ocp, {str(tmp_path)!r})
    s.set(0, "lbx", np.array([1.0, 0.0])); s.set(0, "ubx", np.array([1.0, 0.0]))
    print(json.dumps({{"dir": str(s.rampnet_cache_dir), "status": int(s.solve()),
                      "u0": float(s.get(0, "u")[0])}}))
    """
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    procs = [subprocess.Popen([sys.executable, "-c", textwrap.dedent(code)], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=180) for p in procs]
    infos = []
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err
        lines = out.strip().splitlines()
        assert len(lines) == 1, f"unexpected stdout: {out!r}"
        infos.append(json.loads(lines[0]))
    assert infos[0]["dir"] == infos[1]["dir"]
    assert infos[0]["status"] == infos[1]["status"] == 0
    assert infos[0]["u0"] == infos[1]["u0"] < 0
    entries = sorted(p.name for p in tmp_path.iterdir() if not p.name.endswith(".lock"))
    assert entries == [Path(infos[0]["dir"]).name]  # no half-built or temporary folders left


@pytest.mark.parametrize("order", ["acados_first", "torch_first"])
def test_torch_matmul_works_with_acados_loaded(solvers, cache_root, order):
    matmul = "import torch; assert float((torch.ones(64, 64) @ torch.ones(64, 64))[0, 0]) == 64"
    quad = _QUAD_SCRIPT.format(forbid_compile=True, test_dir=str(Path(__file__).parent),
                               kind="aff", cache=str(cache_root))
    code = quad + "\n" + matmul if order == "acados_first" else matmul + "\n" + quad
    code += "\nassert int(s.solve()) == 0\n" + matmul + "\nprint('ok')"
    res = _run(code)
    assert res.returncode == 0, f"rc={res.returncode}\n{res.stderr[-3000:]}"
    assert res.stdout.strip().splitlines()[-1] == "ok"
