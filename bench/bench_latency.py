"""Latency of one model step (paper Table III): RAMP-Net PINN vs Euler, RK4 and RK45.

All integrators integrate the nominal ODE (paper Eq. 8) over the same T in NumPy float64;
Euler and RK4 take ``--substeps`` fixed steps (default 1: one step over T, like the PINN's one
forward pass), RK45 is scipy's adaptive ``solve_ivp`` (rtol 1e-6, atol 1e-9). The PINN is the
4 x 128 tanh network (paper size; untrained weights take exactly as long as trained ones), one
state, NumPy float64 forward, in the default "taylor" form (x + T f(x, u) + MLP'(x, u); the
nominal f through a CasADi FunctionBuffer) and the first "increment" form (x + MLP'(x, u)).
Also timed: the batched value + Jacobian pass for N stages (the MPC's per-iteration cost),
analytic reverse mode in NumPy and in torch with float32 or float64 Jacobian GEMMs, and
torch.func autograd for reference. One thread everywhere (torch.set_num_threads(1), BLAS
limited by threadpoolctl).

    python bench/bench_latency.py [--repeats 2000] [--N 20] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import platform
import sys

import numpy as np
import torch

from rampnet.benchreport import time_call


def _limit_threads():
    torch.set_num_threads(1)
    try:
        from threadpoolctl import threadpool_limits

        return threadpool_limits(1)
    except ImportError:  # pragma: no cover
        return None


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2000)
    ap.add_argument("--N", type=int, default=20, help="stages of the batched linearisation")
    ap.add_argument("--T", type=float, default=0.05, help="step in s (MPC horizon 1 s / 20)")
    ap.add_argument("--substeps", type=int, default=1)
    ap.add_argument("--hidden", type=int, nargs="+", default=[128, 128, 128, 128])
    ap.add_argument("--json", type=str, default=None, help="also write the results here")
    ap.add_argument("--write", help="markdown file to update (section bench_latency)")
    args = ap.parse_args(argv)
    limiter = _limit_threads()

    from scipy.integrate import solve_ivp

    from rampnet.integrators import euler_step, rk4_step
    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.models.pinn_net import PinnNet
    from rampnet.models.pinn import PinnModel
    from rampnet.quadrotor.dynamics import nominal_ode
    from rampnet.quadrotor.params import hummingbird

    af = hummingbird()
    T, n_sub = args.T, args.substeps
    ds = synthetic_dataset(max(args.N, 200), T, af, seed=0)
    x, u = ds.x[0].copy(), ds.u[0].copy()

    def f(xx, uu):
        return nominal_ode(xx, uu, af)

    def euler():
        xx, h = x, T / n_sub
        for _ in range(n_sub):
            xx = euler_step(f, xx, u, h)
        return xx

    def rk4():
        xx, h = x, T / n_sub
        for _ in range(n_sub):
            xx = rk4_step(f, xx, u, h)
        return xx

    def rk45():
        return solve_ivp(lambda t, xx: f(xx, u), (0.0, T), x, method="RK45", rtol=1e-6,
                         atol=1e-9).y[:, -1]

    torch.manual_seed(0)
    net = PinnNet(T, tuple(args.hidden), ansatz="taylor")
    net.fit_normalisation(np.full(len(ds), T), ds.x, ds.u, af)
    model = PinnModel(net, af, T)                               # float32 Jacobians (auto)
    model_t = PinnModel(net, af, T, backend="torch")
    model_64 = PinnModel(net, af, T, jacobian_dtype="float64")
    model_t64 = PinnModel(net, af, T, backend="torch", jacobian_dtype="float64")
    torch.manual_seed(0)
    net_inc = PinnNet(T, tuple(args.hidden), ansatz="increment")
    net_inc.fit_normalisation(np.full(len(ds), T), ds.x, ds.u, af)
    model_inc = PinnModel(net_inc, af, T)                       # float64 Jacobians (auto)
    xs, us = ds.x[: args.N], ds.u[: args.N]

    def pinn_torch_step():
        with torch.inference_mode():
            return model.step_torch(torch.from_numpy(x[None]), torch.from_numpy(u[None]))

    rows = {
        "ramp-net": time_call(lambda: model.step(x, u), args.repeats),
        "ramp-net (increment ansatz)": time_call(lambda: model_inc.step(x, u), args.repeats),
        "ramp-net (torch fwd)": time_call(pinn_torch_step, args.repeats),
        "euler": time_call(euler, args.repeats),
        "rk4": time_call(rk4, args.repeats),
        "rk45": time_call(rk45, max(50, args.repeats // 10)),
    }
    N = args.N
    lin = {
        f"pinn linearize N={N} (numpy, f32 J)": time_call(lambda: model.linearize(xs, us),
                                                      args.repeats),
        f"pinn linearize N={N} (torch, f32 J)": time_call(lambda: model_t.linearize(xs, us),
                                                      args.repeats),
        f"pinn linearize N={N} (numpy, f64 J)": time_call(lambda: model_64.linearize(xs, us),
                                                      args.repeats),
        f"pinn linearize N={N} (torch, f64 J)": time_call(lambda: model_t64.linearize(xs, us),
                                                      args.repeats),
        f"pinn linearize N={N} (increment, numpy f64)": time_call(
            lambda: model_inc.linearize(xs, us), args.repeats),
        f"nominal base Jacobian N={N} (casadi map)": time_call(
            lambda: model._base_jac(xs, us), args.repeats),
        f"pinn linearize N={N} (torch.func autograd)": time_call(
            lambda: model.linearize_autograd(xs, us), max(20, args.repeats // 20)),
        f"pinn step N={N} (numpy)": time_call(lambda: model.step(xs, us), args.repeats),
    }
    ref = rows["rk4"]["median_s"]
    print(f"One forward step over T = {T} s (substeps {n_sub}), one thread, "
          f"{platform.processor() or platform.machine()}")
    print(f"{'method':<48}{'mean (s)':>12}{'median (s)':>12}{'median/RK4':>12}")
    for name, r in {**rows, **lin}.items():
        print(f"{name:<48}{r['mean_s']:>12.3e}{r['median_s']:>12.3e}"
              f"{r['median_s'] / ref:>12.2f}")
    paper = {"ramp-net": (4.14e-4, 2.67e-4), "euler": (5.25e-3, 5.09e-3),
             "rk4": (2.6e-3, 2.52e-3), "rk45": (9.4e-3, 5.4e-3)}
    print("paper Table III (mean, median; RAMP-Net on an RTX 2080 Ti):",
          ", ".join(f"{k} {m:.2e}/{md:.2e}" for k, (m, md) in paper.items()))
    out = {"T": T, "substeps": n_sub, "N": args.N, "hidden": args.hidden, "rows": rows,
           "linearize": lin, "paper_table_iii": paper, "python": sys.version.split()[0],
           "torch": torch.__version__, "numpy": np.__version__}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    if args.write:
        from rampnet.benchreport import machine_line, update_section

        md = ["## Latency of one model step (paper Table III)", "",
              f"One step over T = {T} s, one thread, {args.repeats} repeats; {machine_line()}. "
              "Ratios are to RK4 measured in the same run; the paper's RAMP-Net column ran on "
              "an RTX 2080 Ti (TensorFlow), its integrators on an unstated CPU.", "",
              "| method | mean (s) | median (s) | median / RK4 | paper mean / median (s) |",
              "|---|---|---|---|---|"]
        for name, r in {**rows, **lin}.items():
            pm = paper.get(name)
            md.append(f"| {name} | {r['mean_s']:.3e} | {r['median_s']:.3e} | "
                      f"{r['median_s'] / ref:.2f} | "
                      + (f"{pm[0]:.2e} / {pm[1]:.2e} |" if pm else "- |"))
        update_section(args.write, "bench_latency", "\n".join(md))
    del limiter
    return out


if __name__ == "__main__":
    main()
