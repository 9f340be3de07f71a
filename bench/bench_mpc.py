"""Nominal MPC step time (acados and CasADi backends) and the wall time of a whole flight.

Runs on one core (CPU affinity pinned, one BLAS/torch thread), repeats every measurement
``--repeats`` times and reports medians, plus ratios to the acados nominal step measured in
the same run (the machine is shared and noisy: compare ratios, not absolute numbers).

    python bench/bench_mpc.py [--repeats 3] [--write docs/performance.md]
"""
from __future__ import annotations

import argparse
import copy
import os
import statistics
import time

import numpy as np


def _pin_one_core() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    import torch

    torch.set_num_threads(1)


def step_times(backend: str, steps: int = 1500):
    """Per-step controller times (ms) over a disturbed circle flight at 100 Hz."""
    from rampnet.control import MpcController, MpcSettings
    from rampnet.flight import fly
    from rampnet.models import NominalModel
    from rampnet.quadrotor import hummingbird
    from rampnet.sim import Disturbances, Plant
    from rampnet.trajectories import circle

    af = hummingbird()
    traj = circle(radius=3.0, speed=1.0)
    ctrl = MpcController(NominalModel(af, 0.05), traj, MpcSettings(backend=backend))
    log = fly(ctrl, Plant(af, Disturbances.preset("paper")), traj, duration=steps / 100.0)
    return log.solve_ms


def model_zoo(af):
    """One model per MPC controller, with the architectures the experiments train.

    Step cost depends on the architecture, not on the weights: the PINN is an untrained
    4 x 128 network with the trainer's default layout (``TrainConfig``: "nominal" ansatz, no
    position input), KNODE a zero-residual 1 x 64 MLP, GP fitted on synthetic data.
    """
    from rampnet.learning.pinn_train import TrainConfig
    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.models.pinn_net import PinnNet
    from rampnet.models import NominalModel
    from rampnet.learning.gp_fit import GpConfig, fit_gp
    from rampnet.models.ideal import IdealModel
    from rampnet.models.knode import KnodeModel, zero_weights
    from rampnet.models.pinn import PinnModel
    from rampnet.sim import Disturbances

    gp = fit_gp(GpConfig(n_restarts=0), synthetic_dataset(2000, 0.05, af)).model
    cfg = TrainConfig()
    return {
        "nominal-mpc": NominalModel(af, 0.05),
        "ideal-mpc": IdealModel(af, 0.05, Disturbances.preset("paper")),
        "ramp-net": PinnModel(PinnNet(0.05, cfg.hidden, cfg.position_input, ansatz=cfg.ansatz,
                                      airframe=af), af, 0.05),
        "knode-mpc": KnodeModel(af, 0.05, zero_weights(64)),
        "gp-mpc": gp,
    }


def open_loop_step_times(model, calls: int = 600) -> np.ndarray:
    """Controller call times (ms) at states near a circle reference (independent of how well
    the model tracks: an untrained network costs the same as a trained one)."""
    from rampnet.control import MpcController
    from rampnet.quadrotor import hummingbird
    from rampnet.trajectories import circle

    af = hummingbird()
    traj = circle(radius=3.0, speed=1.0)
    ctrl = MpcController(model, traj)
    rng = np.random.default_rng(0)
    times = np.arange(calls) * 0.01 + 2.0
    ref = traj.sample(times, af).state()
    out = np.empty(calls)
    for k, (t, x) in enumerate(zip(times, ref)):
        x = x + np.concatenate([rng.normal(0, 0.02, 3), np.zeros(4), rng.normal(0, 0.05, 6)])
        start = time.perf_counter()
        ctrl(float(t), x)
        out[k] = 1e3 * (time.perf_counter() - start)
    return out


def flight_wall_time() -> float:
    """Wall time (s) of `run_flight` for the default 20 s flight (100 Hz control, 500 Hz plant)."""
    from rampnet.flightspec import FlightSpec, run_flight

    start = time.perf_counter()
    run_flight(FlightSpec(), plot=False)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--write", help="markdown file to update (section bench_mpc)")
    args = parser.parse_args()
    _pin_one_core()
    from rampnet.benchreport import machine_line, update_section

    flight_wall_time()  # warm-up: builds/loads the cached acados solver
    rows = {}
    for backend in ("acados", "casadi"):
        medians, p99s = [], []
        for _ in range(args.repeats):
            ms = step_times(backend)
            medians.append(float(np.median(ms)))
            p99s.append(float(np.percentile(ms, 99)))
        rows[backend] = (statistics.median(medians), statistics.median(p99s))
    walls = [flight_wall_time() for _ in range(args.repeats)]
    base = rows["acados"][0]
    lines = [
        f"Nominal MPC (N = 20, horizon 1 s, SQP-RTI), one core; {machine_line()}.",
        f"Median of {args.repeats} runs of a 15 s disturbed circle flight (1500 steps each).",
        "",
        "| what | median | p99 | ratio to acados step |",
        "|---|---|---|---|",
    ]
    for backend, (med, p99) in rows.items():
        lines.append(f"| MPC step, {backend} backend | {med:.3f} ms | {p99:.3f} ms | "
                     f"{med / base:.2f} |")
    wall = statistics.median(walls)
    lines.append(f"| 20 s flight, 100 Hz control / 500 Hz plant (whole `run_flight`) | "
                 f"{wall:.2f} s | - | {wall * 1e3 / base:.0f} |")
    lines += ["", "Goals (issue 2): nominal step <= 0.3 ms median; 20 s flight <= 3 s.", ""]
    from rampnet.quadrotor import hummingbird

    zoo = model_zoo(hummingbird())
    # the path RAMP-Net took before the hybrid model (whole step as affine models), for the
    # before/after ratio in the same run
    old = copy.copy(zoo["ramp-net"])
    old.casadi_base_step = lambda: None
    # and KNODE's path before its analytic linearisation (the RK4 + MLP compiled into acados)
    knode_compiled = copy.copy(zoo["knode-mpc"])
    knode_compiled.solver_form = "compiled"
    zoo = {**{k: v for k, v in zoo.items() if k != "gp-mpc"}, "ramp-net (affine)": old,
           "knode-mpc (compiled)": knode_compiled, "gp-mpc": zoo["gp-mpc"]}
    for model in zoo.values():  # warm-up: build or load each cached solver
        open_loop_step_times(model, calls=20)
    steps = {}
    for name, model in zoo.items():
        runs = [open_loop_step_times(model) for _ in range(args.repeats)]
        steps[name] = (statistics.median(float(np.median(r)) for r in runs),
                       statistics.median(float(np.percentile(r, 99)) for r in runs))
    nominal = steps["nominal-mpc"][0]
    lines += [
        "MPC step per model (acados SQP-RTI, N = 20), 600 calls at states near a circle "
        f"reference, median of {args.repeats} runs, one core:",
        "",
        "| controller | how the model reaches the solver | median | p99 | ratio to nominal |",
        "|---|---|---|---|---|",
    ]
    how = {"nominal-mpc": "compiled (RK4 of Eq. 8)", "ideal-mpc": "compiled (RK4 of the plant)",
           "ramp-net": "hybrid: nominal base compiled, network correction as per-stage "
                       "affine parameters",
           "ramp-net (affine)": "old path: whole step (network + base Jacobian) as per-stage "
                                "affine models",
           "knode-mpc": "per-stage affine models: batched RK4 sensitivities, analytic MLP "
                        "Jacobian",
           "knode-mpc (compiled)": "old path: RK4 + MLP compiled, weights as runtime "
                                   "parameters",
           "gp-mpc": "compiled, GP constants as runtime parameters"}
    for name, (med, p99) in steps.items():
        lines.append(f"| {name} | {how[name]} | {med:.3f} ms | {p99:.3f} ms | "
                     f"{med / nominal:.2f} |")
    lines += ["", "Goals: RAMP-Net <= 0.5 ms and KNODE <= 0.6 ms (issue 13); GP <= 0.5 ms "
              "(issue 4). See the notes below."]
    text = "\n".join(lines)
    print(text)
    if args.write:
        update_section(args.write, "bench_mpc", "## MPC step and flight time\n\n" + text)


if __name__ == "__main__":
    main()
