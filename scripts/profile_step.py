"""Where the time of one RAMP-Net / KNODE MPC step goes (acados SQP-RTI, N = 20, one core).

Wraps the pieces of a controller call with timers (network values + Jacobians, base
Jacobian, parameter packing (dense or reduced) and setting, tracking data, iterate copies, the acados solve)
and reports per-call medians over open-loop calls near a circle reference; the remainder of
the whole call is "Python overhead".

    python scripts/profile_step.py [--calls 600] [--repeats 3] [--horizon-steps 20]
"""
from __future__ import annotations

import argparse
import statistics
import time
from collections import defaultdict

import numpy as np


def _timed(obj, attr, acc, label):
    fn = getattr(obj, attr)

    def wrapper(*a, **k):
        t0 = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            acc[label][-1] += time.perf_counter() - t0

    setattr(obj, attr, wrapper)


def profile(model, calls: int = 600, N: int = 20) -> dict[str, float]:
    """Median ms per call of each piece and of the whole call (horizon N x dt)."""
    import rampnet.control.acados.backend as rti_mod
    from rampnet.control import MpcController, MpcSettings
    from rampnet.quadrotor import hummingbird
    from rampnet.trajectories import circle

    af = hummingbird()
    traj = circle(radius=3.0, speed=1.0)
    ctrl = MpcController(model, traj, MpcSettings(horizon=N * model.dt, N=N))
    acc: dict[str, list[float]] = defaultdict(list)
    labels = []
    for obj, attr, label in ((model, "_network_jac", "network values + Jacobians"),
                             (model, "_base_jac", "base Jacobian (CasADi buffer)"),
                             (model, "linearize_correction", "network correction (hybrid)"),
                             (model, "linearize", "model.linearize total"),
                             (rti_mod, "pack_affine_params", "pack parameters"),
                             (rti_mod, "pack_reduced_params", "pack parameters (reduced)"),
                             (rti_mod, "set_stage_params", "set stage parameters"),
                             (rti_mod, "set_tracking_data", "set tracking data"),
                             (rti_mod, "set_iterate", "set iterate"),
                             (rti_mod, "get_iterate", "get iterate"),
                             (ctrl.backend.solver, "solve", "acados solve (QP + model C code)")):
        if hasattr(obj, attr):
            _timed(obj, attr, acc, label)
            labels.append(label)
    rng = np.random.default_rng(0)
    times = np.arange(calls) * 0.01 + 2.0
    ref = traj.sample(times, af).state()
    total = []
    for t, x in zip(times, ref):
        for label in labels:
            acc[label].append(0.0)
        x = x + np.concatenate([rng.normal(0, 0.02, 3), np.zeros(4), rng.normal(0, 0.05, 6)])
        t0 = time.perf_counter()
        ctrl(float(t), x)
        total.append(time.perf_counter() - t0)
    out = {label: 1e3 * float(np.median(acc[label])) for label in labels
           if max(acc[label]) > 0}
    out["whole call"] = 1e3 * float(np.median(total))
    return out


def main() -> None:
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "bench"))
    from bench_mpc import _pin_one_core, model_zoo

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=600)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--models", default="ramp-net,knode-mpc,nominal-mpc")
    parser.add_argument("--horizon-steps", type=int, default=20, help="N (horizon N x 0.05 s)")
    args = parser.parse_args()
    _pin_one_core()
    from rampnet.quadrotor import hummingbird

    zoo = model_zoo(hummingbird())
    for name in args.models.split(","):
        runs = [profile(zoo[name], args.calls, args.horizon_steps) for _ in range(args.repeats)]
        keys = list(runs[0])
        sys.stdout.write(f"\n{name}: median of {args.repeats} runs x {args.calls} calls "
                         f"(ms per call), N = {args.horizon_steps}\n")
        for k in keys:
            med = statistics.median(r[k] for r in runs)
            sys.stdout.write(f"  {k:40s} {med:.3f}\n")


if __name__ == "__main__":
    main()
