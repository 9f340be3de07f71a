"""Cost of one PINN training loss evaluation (forward, time tangent, physics residual, data
loss, backward) at the paper preset's sizes, one thread.

Variants, timed alternately in one process (medians; ratios to the first, measured in the
same run):
  * ``autograd tangent (before)``: the previous fused pass, the hand-written time tangent
    differentiated by autograd (copied here as the baseline);
  * ``hand-written backward (now)``: :meth:`PinnNet.raw_and_dt_stacked`, the trainer's pass;
  * ``torch.compile (before)`` with ``--compile``: the baseline through inductor (the first
    call's time is reported as the compile time; the on-disk cache is inductor's default).

``--lbfgs`` also times the L-BFGS optimiser's own work per epoch (two-loop recursion and line
search bookkeeping) for several history sizes, on a tiny loss with the same 4 x 128 weights.
``--train`` also runs whole ``paper``-preset trainings on the data, with the paper's patience
500 (the old default) and the default 200: wall time, epochs, best epoch and validation loss;
and the same training of RAMP-Net with identified physics (``ramp-net-id``, its
identification included), with its time per epoch and ratio to the paper RAMP-Net's.

    python bench/bench_train.py [--repeats 30] [--compile] [--lbfgs] [--train]
        [--data D.npz] [--write docs/performance.md]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from rampnet.benchreport import machine_line, update_section


def _autograd_raw_and_dt(net, z_t, z_v):
    """The fused MLP pass before the hand-written backward (autograd through the tangent)."""
    lins = net.linears
    w0s = lins[0].weight / net.in_std
    b0s = lins[0].bias - w0s @ net.in_mean
    h = torch.tanh(torch.addmm(b0s, z_t, w0s.T))
    dh = (1.0 - h * h) * w0s[:, 0]
    hv = torch.tanh(torch.addmm(b0s, z_v, w0s.T))
    for lin in lins[1:-1]:
        wt = lin.weight.T
        a = torch.tanh(torch.addmm(lin.bias, h, wt))
        dh = (1.0 - a * a) * (dh @ wt)
        h = a
        hv = torch.tanh(torch.addmm(lin.bias, hv, wt))
    wt, b = lins[-1].weight.T, lins[-1].bias
    return torch.addmm(b, h, wt), dh @ wt, torch.addmm(b, hv, wt)


def _baseline_loss(net, P, D, z_fused, f_hat, phys_w, data_w, w_p, w_d, airframe):
    from rampnet.models.pinn_net import physics_residual

    nP = P[0].shape[0]
    rawP, draw, rawD = _autograd_raw_and_dt(net, z_fused[:nP], z_fused[nP:])
    phi, dphi = net.compose_and_dt(P[0], P[1], P[2], net.out_mean + net.out_scale * rawP,
                                   net.out_scale * draw, f0=P[3])
    r = physics_residual(phi, dphi, P[2], airframe, f_hat) * phys_w
    r2 = (net.out_mean + net.out_scale * rawD - D[2]) * data_w
    return w_p * (r * r).sum(dim=-1).mean() + w_d * (r2 * r2).sum(dim=-1).mean()


def _evaluation(params, loss_fn):
    def run():
        for p in params:
            p.grad = None
        loss = loss_fn()
        loss.backward()
        return float(loss.detach())
    return run


def _alternate(fns: dict, repeats: int) -> dict:
    """Median wall and CPU time of each ``fns`` entry, called in turn (order reversed every
    round) after two warm-up calls each."""
    names = list(fns)
    for f in fns.values():
        f()
        f()
    wall = {k: [] for k in names}
    cpu = {k: [] for k in names}
    for i in range(repeats):
        for k in (names if i % 2 == 0 else names[::-1]):
            t0, c0 = time.perf_counter(), time.process_time()
            fns[k]()
            cpu[k].append(time.process_time() - c0)
            wall[k].append(time.perf_counter() - t0)
    return {k: (float(np.median(wall[k])), float(np.median(cpu[k]))) for k in names}


def _lbfgs_overhead(airframe, dataset, histories, epochs) -> dict:
    """Per-epoch time of L-BFGS minus its closure calls (history full), on a tiny problem
    with the paper's 4 x 128 weights: the optimiser's own work (two-loop recursion, line
    search bookkeeping). Returns {history_size: (median CPU s per epoch, directions stored, weights)}."""
    from rampnet.learning.loop import CachedClosure, make_optimizer, optimizer_step
    from rampnet.learning.pinn_train import TrainConfig, build_problem

    class Timed:
        def __init__(self, inner):
            self.inner, self.params, self.spent = inner, inner.params, 0.0

        def __call__(self):
            t0 = time.process_time()
            loss = self.inner()
            self.spent += time.process_time() - t0
            return loss

    out = {}
    for m in histories:
        prob = build_problem(TrainConfig.preset("paper", n_points=40, progress=False),
                             airframe, dataset)
        closure = Timed(CachedClosure(list(prob.net.parameters()),
                                      lambda prob=prob: (prob.loss()[0], None)))
        opt = make_optimizer("lbfgs", closure.params, 1.0, m)
        for _ in range(m + 1):  # fill the history
            optimizer_step("lbfgs", opt, closure)
        per = []
        for _ in range(epochs):
            closure.spent, t0 = 0.0, time.process_time()
            optimizer_step("lbfgs", opt, closure)
            per.append(time.process_time() - t0 - closure.spent)
        stored = len(opt.state[closure.params[0]]["old_dirs"])
        out[m] = (float(np.median(per)), stored, prob.net.n_params())
    return out


def _whole_training(af, ds, args, patience: int):
    from rampnet.learning.pinn_train import TrainConfig, train_pinn

    cfg = TrainConfig.preset("paper", n_points=args.n_points, hidden=tuple(args.hidden),
                             progress=False, patience=patience, max_epochs=args.train_epochs)
    return train_pinn(cfg, af, ds)


def _whole_id_training(af, ds, args):
    from rampnet.learning.pinn_id_train import IdTrainConfig, train_pinn_id

    cfg = IdTrainConfig.preset("paper", n_points=args.n_points, hidden=tuple(args.hidden),
                               progress=False, max_epochs=args.train_epochs)
    return train_pinn_id(cfg, af, ds)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--n-points", type=int, default=5000)
    ap.add_argument("--hidden", type=int, nargs="+", default=[128, 128, 128, 128])
    ap.add_argument("--data", default=None, help="a TransitionDataset .npz (default: synthetic)")
    ap.add_argument("--compile", action="store_true", help="also time torch.compile")
    ap.add_argument("--lbfgs", action="store_true", help="also time L-BFGS's own work")
    ap.add_argument("--lbfgs-epochs", type=int, default=10)
    ap.add_argument("--train", action="store_true",
                    help="also time whole paper-preset trainings (patience 500 and default)")
    ap.add_argument("--train-epochs", type=int, default=2000, help="max epochs of --train")
    ap.add_argument("--write", help="markdown file to update (section bench_train)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)

    from rampnet.learning.dataset import TransitionDataset, synthetic_dataset
    from rampnet.learning.pinn_train import TrainConfig, build_problem
    from rampnet.quadrotor.params import hummingbird

    af = hummingbird()
    ds = (TransitionDataset.load(args.data) if args.data
          else synthetic_dataset(max(2 * args.n_points, 50), 0.05, af, seed=0))
    cfg = TrainConfig.preset("paper", n_points=args.n_points, hidden=tuple(args.hidden),
                             progress=False)
    prob = build_problem(cfg, af, ds)
    net, params = prob.net, list(prob.net.parameters())

    def baseline():
        return _baseline_loss(net, prob.P, prob.D, prob.z_fused, prob.f_hat, prob.phys_w,
                              prob.data_w, cfg.w_physics, cfg.w_data, af)

    fns = {"autograd tangent (before)": _evaluation(params, baseline),
           "hand-written backward (now)": _evaluation(params, lambda: prob.loss()[0])}
    # ramp-net-id: the same pass with the residual against the physics family (drag, wind,
    # efficiencies and inertia all on) instead of the nominal ODE
    from rampnet.models.pinn_id import family
    from rampnet.quadrotor.idphysics import PhysicsParams

    theta = PhysicsParams(0.95, (1.02, 0.98, 1.0, 1.0), (0.2, 0.2, 0.4), (0.03, 0.03, 0.05),
                          (0.5, 0.3, 0.0), 1.1)
    prob_id = build_problem(cfg, af, ds, ode=family(af, theta))
    fns["ramp-net-id: family residual"] = _evaluation(list(prob_id.net.parameters()),
                                                      lambda: prob_id.loss()[0])
    ref = fns["autograd tangent (before)"]()
    now = fns["hand-written backward (now)"]()
    compile_s = None
    if args.compile:
        compiled = torch.compile(_baseline_loss)

        def comp():
            return compiled(net, prob.P, prob.D, prob.z_fused, prob.f_hat, prob.phys_w,
                            prob.data_w, cfg.w_physics, cfg.w_data, af)
        fns["torch.compile (before)"] = _evaluation(params, comp)
        t0 = time.perf_counter()
        fns["torch.compile (before)"]()
        compile_s = time.perf_counter() - t0
    res = _alternate(fns, args.repeats)
    base_w, base_c = res["autograd tangent (before)"]
    lines = [f"One loss evaluation + backward, {prob.P[0].shape[0]} collocation + "
             f"{prob.D[0].shape[0]} data points, {' x '.join(map(str, args.hidden))} tanh, "
             f"float32, one thread; {machine_line()}. Medians of {args.repeats} alternating "
             f"calls; ratios to the baseline in the same run. Loss now / before - 1 = "
             f"{now / ref - 1:.1e}.", "",
             "| variant | wall median | CPU median | wall ratio | CPU ratio |",
             "|---|---|---|---|---|"]
    for k, (w, c) in res.items():
        lines.append(f"| {k} | {w * 1e3:.1f} ms | {c * 1e3:.1f} ms | {w / base_w:.2f} | "
                     f"{c / base_c:.2f} |")
    if compile_s is not None:
        lines += ["", f"torch.compile: first call (compile + run) {compile_s:.1f} s."]
    if args.lbfgs:
        lb = _lbfgs_overhead(af, ds, (10, 100), args.lbfgs_epochs)
        n_w = next(iter(lb.values()))[2]
        lines += ["", "L-BFGS's own work per epoch (CPU time of an epoch minus its closure "
                  f"calls, {n_w} weights (4 x 128), history full, median of "
                  f"{args.lbfgs_epochs} epochs):", "",
                  "| history_size | per epoch |", "|---|---|"]
        lines += [f"| {m} ({n} stored) | {s * 1e3:.2f} ms |" for m, (s, n, _) in lb.items()]
    if args.train:
        lines += ["", "Whole trainings, preset `paper` on the same data (one thread, "
                  f"{'the given dataset' if args.data else 'synthetic data'}, "
                  f"{cfg.n_data} data + {cfg.n_colloc} collocation points):", "",
                  "| patience | wall | epochs | best epoch | best validation loss |",
                  "|---|---|---|---|---|"]
        for patience in (500, TrainConfig().patience):
            r = _whole_training(af, ds, args, patience)
            lines.append(f"| {patience} | {r.wall_s:.1f} s | {r.epochs_run} | {r.best_epoch} | "
                         f"{r.best_val:.6g} |")
        ri = _whole_id_training(af, ds, args)
        id_s = ri.identification.get("wall_s", 0.0)
        lines += ["", "RAMP-Net with identified physics (`ramp-net-id`, preset `paper`, patience "
                  f"{TrainConfig().patience}) against the paper RAMP-Net's training above "
                  "(target: at most 2x):", "",
                  "| method | wall | identification | epochs | loss evaluations | per evaluation "
                  "| best validation loss | wall ratio |",
                  "|---|---|---|---|---|---|---|---|"]
        for name, res, ident in (("ramp-net", r, 0.0), ("ramp-net-id", ri, id_s)):
            per = (res.wall_s - ident) / max(res.loss_evals, 1)
            lines.append(f"| {name} | {res.wall_s:.1f} s | {ident:.1f} s | {res.epochs_run} | "
                         f"{res.loss_evals} | {per * 1e3:.1f} ms | {res.best_val:.4g} | "
                         f"{res.wall_s / r.wall_s:.2f} |")
    text = "\n".join(lines)
    print(text)
    if args.write:
        update_section(args.write, "bench_train",
                       "## PINN training: one loss evaluation\n\n" + text)
    return res


if __name__ == "__main__":
    main()
