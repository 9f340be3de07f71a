"""Nominal MPC step time (acados and CasADi backends) and the wall time of a whole flight.

Runs on one core (CPU affinity pinned, one BLAS/torch thread), repeats every measurement
``--repeats`` times and reports medians, plus ratios to the acados nominal step measured in
the same run (the machine is shared and noisy: compare ratios, not absolute numbers).

    python bench/bench_mpc.py [--repeats 3] [--horizons 10,20,40,80] [--round-robin]
                              [--write docs/performance.md]

The step time per model against the horizon N (``--horizons``) comes with its least-squares
fit time = a + b N: a regression of the fixed part (per call) or of the per-stage part shows
in a or b. ``--only-horizons`` runs that table alone; ``--round-robin`` calls the models in
turn at every state instead of one model after the other (on a loaded machine the load then
hits every column alike; the caches are colder for all).
"""
from __future__ import annotations

import argparse
import copy
import os
import statistics
import sys
import time

import numpy as np


#: the BLAS limit of the whole run (kept referenced: threadpoolctl restores on collection)
_BLAS_LIMIT = None


def _pin_one_core() -> None:
    """One core, one torch thread, one BLAS thread per library (before this limit, the
    benches pinned the core but left OpenBLAS at its default: two threads on one core,
    which stalled the adapter's small products; docs/performance.md, log: the adaptation cost)."""
    global _BLAS_LIMIT
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    import scipy.linalg  # noqa: F401 - load scipy's BLAS before limiting it
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    _BLAS_LIMIT = threadpool_limits(limits=1, user_api="blas")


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
    position input), seeded, its output layer scaled down to keep it near the nominal model
    (a random network's predictions would have the adapters reject most measurements at
    their gate: another path than a flight's), KNODE a zero-residual 1 x 64 MLP, GP fitted on synthetic data;
    RAMP-Net (identified) the same network over the physics family at a non-nominal theta
    (every term of the family compiled: drag, wind, efficiencies, inertia).
    """
    from rampnet.learning.pinn_train import TrainConfig
    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.models.pinn_net import PinnNet
    from rampnet.models import NominalModel
    from rampnet.learning.gp_fit import GpConfig, fit_gp
    from rampnet.models.ideal import IdealModel
    from rampnet.models.knode import KnodeModel, zero_weights
    from rampnet.models.pinn import PinnModel
    from rampnet.models.pinn_id import IdPinnModel
    from rampnet.quadrotor.idphysics import PhysicsParams
    from rampnet.sim import Disturbances

    gp = fit_gp(GpConfig(n_restarts=0), synthetic_dataset(2000, 0.05, af)).model
    cfg = TrainConfig()
    d = Disturbances.preset("paper")
    theta = PhysicsParams.from_physical(1.1, 1.2, d.motor_efficiency, d.drag_linear,
                                        d.drag_quadratic, d.wind_mean)

    import torch

    torch.manual_seed(0)

    def net():
        out = PinnNet(0.05, cfg.hidden, cfg.position_input, ansatz=cfg.ansatz, airframe=af)
        with torch.no_grad():  # near the nominal model: adapters see a flight's residuals
            out.linears[-1].weight.mul_(0.01)
        return out
    return {
        "nominal-mpc": NominalModel(af, 0.05),
        "ideal-mpc": IdealModel(af, 0.05, Disturbances.preset("paper")),
        "ramp-net": PinnModel(net(), af, 0.05),
        "knode-mpc": KnodeModel(af, 0.05, zero_weights(64)),
        "gp-mpc": gp,
        "ramp-net-id": IdPinnModel(net(), af, 0.05, physics=theta),
    }


def horizon_zoo(zoo: dict) -> dict:
    """The models of the table against N: the zoo, and RAMP-Net on the NumPy network pass
    (its fallback where the compiled pass cannot be built, and the path before it), for the
    compiled pass's gain in the same run. Add a model here to give it a column."""
    from rampnet.models.pinn import PinnModel

    pinn = zoo["ramp-net"]
    numpy_pass = PinnModel(pinn.net, pinn.airframe, pinn.dt, network_pass="numpy")
    return {**zoo, "ramp-net (NumPy pass)": numpy_pass}


def round_robin_step_times(models: dict, calls: int = 600, N: int = 20, adapt: str = "off",
                           block: int = 1, states: tuple | None = None,
                           qp_iterations: dict | None = None) -> dict:
    """Controller call times (ms) at states near a circle reference (independent of how well
    the model tracks: an untrained network costs the same as a trained one), horizon
    N x 0.05 s, one controller per model, each called in turn at every state (so a change
    of the machine's load hits all alike): {name: (wall ms, CPU ms of this thread)}.
    ``adapt``: the online adaptation (``MpcSettings.adapt``), updated on every call; a
    value of ``models`` may be a (model, adapt) pair of its own. ``block``: each controller
    takes ``block`` consecutive states in its turn (the same states for all), so its caches
    are as warm as in a flight of its own while load changes still fall on all alike.
    ``states``: (times (calls,), states (calls, 13)) to call at instead (e.g. a flight's,
    :func:`flight_states`); ``qp_iterations``: filled with each controller's QP iterations
    per call (acados), where given."""
    from rampnet.control import MpcController, MpcSettings
    from rampnet.quadrotor import hummingbird
    from rampnet.trajectories import circle

    af = hummingbird()
    traj = circle(radius=3.0, speed=1.0)
    pairs = {name: (m + ({},))[:3] if isinstance(m, tuple) else (m, adapt, {})
             for name, m in models.items()}
    ctrls = {name: MpcController(m, traj, MpcSettings(horizon=N * m.dt, N=N, adapt=a, **more))
             for name, (m, a, more) in pairs.items()}
    if states is None:
        rng = np.random.default_rng(0)
        times = np.arange(calls) * 0.01 + 2.0
        states = [x + np.concatenate([rng.normal(0, 0.02, 3), np.zeros(4),
                                      rng.normal(0, 0.05, 6)])
                  for x in traj.sample(times, af).state()]
    else:
        times, states = states[0][:calls], list(states[1][:calls])
        calls = len(times)
    out = {name: (np.empty(calls), np.empty(calls)) for name in models}
    iters = {name: np.zeros(calls) for name in models}
    for first in range(0, calls, block):
        for name, ctrl in ctrls.items():
            wall, cpu = out[name]
            for k in range(first, min(first + block, calls)):
                start, start_cpu = time.perf_counter(), time.thread_time()
                ctrl(float(times[k]), states[k])
                cpu[k] = 1e3 * (time.thread_time() - start_cpu)
                wall[k] = 1e3 * (time.perf_counter() - start)
                if qp_iterations is not None and hasattr(ctrl.backend, "solver"):
                    iters[name][k] = np.sum(ctrl.backend.solver.get_stats("qp_iter"))
    if qp_iterations is not None:
        qp_iterations.update(iters)
    return out


def flight_states(calls: int, start: float = 2.0):
    """(times, states) of a flight: the frozen nominal MPC on the ``paper-payload`` plant
    (noise, wind, the payload at 8 s) along the benches' circle, at its control steps from
    ``start`` s on. An adapter called there sees the transitions of a flight (its estimates
    those it would have), where the benches' noisy reference states give transitions no
    plant makes: estimates driven by noise, clipped corrections, QPs with more active
    bounds."""
    from rampnet.control import MpcController, MpcSettings
    from rampnet.flight import fly
    from rampnet.models import NominalModel
    from rampnet.quadrotor import hummingbird
    from rampnet.sim import Disturbances, Plant
    from rampnet.trajectories import circle

    af = hummingbird()
    traj = circle(radius=3.0, speed=1.0)
    ctrl = MpcController(NominalModel(af, 0.05), traj, MpcSettings())
    log = fly(ctrl, Plant(af, Disturbances.preset("paper-payload"), seed=0), traj,
              duration=start + calls * 0.01)
    keep = log.t >= start - 1e-9
    return log.t[keep][:calls], log.x[keep][:calls]


def open_loop_step_times(model, calls: int = 600, N: int = 20, cpu: bool = False,
                         adapt: str = "off"):
    """:func:`round_robin_step_times` of one model: wall ms (and, with ``cpu``, CPU ms)."""
    out, out_cpu = round_robin_step_times({"model": model}, calls, N, adapt)["model"]
    return (out, out_cpu) if cpu else out


def fit_fixed_per_stage(ns, ms) -> tuple[float, float]:
    """Least squares of time = a + b N over the horizons ``ns``: (a, b), ms and ms per stage."""
    b, a = np.polyfit(np.asarray(ns, float), np.asarray(ms, float), 1)
    return float(a), float(b)


def horizon_table(zoo: dict, horizons: list[int], repeats: int, calls: int = 600,
                  round_robin: bool = False) -> list[str]:
    """Markdown lines: the median controller call (wall and CPU) per model against N, and the
    fitted fixed and per-stage parts. Repeats outermost (every model and N once per round),
    so that a change of the machine's load spreads over all cells; ``round_robin``: the
    models called in turn at every state (:func:`round_robin_step_times`), not one after
    the other (for a loaded machine)."""
    for model in zoo.values():  # warm-up: build or load each cached solver
        for n in horizons:
            open_loop_step_times(model, calls=20, N=n)
    wall = {(m, n): [] for m in zoo for n in horizons}
    cpu = {(m, n): [] for m in zoo for n in horizons}
    for _ in range(repeats):
        for n in horizons:
            groups = [zoo] if round_robin else [{name: m} for name, m in zoo.items()]
            for group in groups:
                for name, (w, c) in round_robin_step_times(group, calls, n).items():
                    wall[name, n].append(float(np.median(w)))
                    cpu[name, n].append(float(np.median(c)))
    med = {k: statistics.median(v) for k, v in wall.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu.items()}
    names = list(zoo)
    lines = [
        f"Median controller call (ms) against the horizon N x 0.05 s: {calls} calls at states "
        f"near a circle reference, median of {repeats} rounds (each round every model and N"
        + ("; the models called in turn at every state), " if round_robin else "), ")
        + "one core; the fit is least squares of time = a + b N over these N (a: fixed part, "
        "b: per shooting stage). Wall time, the CPU time of the calls in brackets.",
        "",
        "| N | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for n in horizons:
        lines.append(f"| {n} | " + " | ".join(f"{med[m, n]:.3f} ({med_cpu[m, n]:.3f})"
                                              for m in names) + " |")
    fits = {m: fit_fixed_per_stage(horizons, [med[m, n] for n in horizons]) for m in names}
    fits_cpu = {m: fit_fixed_per_stage(horizons, [med_cpu[m, n] for n in horizons])
                for m in names}
    lines.append("| fixed a, ms | " + " | ".join(f"{fits[m][0]:.3f} ({fits_cpu[m][0]:.3f})"
                                                  for m in names) + " |")
    lines.append("| per stage b, ms | " + " | ".join(
        f"{fits[m][1]:.4f} ({fits_cpu[m][1]:.4f})" for m in names) + " |")
    nominal = names[0]
    for n in horizons:
        lines.append(f"| ratio to {nominal} at N = {n} | " + " | ".join(
            f"{med[m, n] / med[nominal, n]:.2f} ({med_cpu[m, n] / med_cpu[nominal, n]:.2f})"
            for m in names) + " |")
    return lines


#: the models each adaptation applies to (last-layer: the networks)
ADAPTATIONS = {"observer": ("nominal-mpc", "ramp-net", "knode-mpc", "gp-mpc"),
               "params": ("nominal-mpc", "ramp-net", "knode-mpc", "gp-mpc"),
               "last-layer": ("ramp-net", "knode-mpc")}


def adapter_cpu_ms(model, method: str, calls: int = 600, N: int = 20) -> float:
    """Median CPU time (ms, this thread) of the adapter's own work per control step
    (``observe_correction`` over N stages + ``record``, as the MPC calls them: with the
    stages' features from the model's linearisation, computed outside the timing, where the
    MPC has them) at states near a circle reference: the extra cost without the solver,
    which a loaded machine blurs less."""
    from rampnet.control.adapt import Adapter
    from rampnet.control.settings import AdaptSettings
    from rampnet.quadrotor import hummingbird
    from rampnet.trajectories import circle

    af = hummingbird()
    traj = circle(radius=3.0, speed=1.0)
    ad = Adapter(AdaptSettings(method=method), model)
    times = np.arange(calls + N + 1) * 0.01 + 2.0
    ref = traj.sample(times, af)
    X, U = ref.state(), ref.u
    rng = np.random.default_rng(0)
    out = np.empty(calls)
    hybrid = model.casadi_step() is None and model.casadi_base_step() is not None
    for k in range(calls):
        x = X[k] + np.concatenate([rng.normal(0, 0.02, 3), np.zeros(4), rng.normal(0, 0.05, 6)])
        feats = (model.linearize_correction(X[k:k + N], U[k:k + N]).features if hybrid
                 else None)
        start = time.thread_time()
        ad.observe_correction(float(times[k]), x, X[k:k + N], U[k:k + N], feats)
        ad.record(float(times[k]), x, U[k])
        out[k] = 1e3 * (time.thread_time() - start)
    return float(np.median(out))


#: consecutive calls of one controller in the adaptation table's round robin
ADAPT_BLOCK = 50


def adaptation_table(zoo: dict, repeats: int, calls: int = 600) -> list[str]:
    """Markdown lines: the median controller call (N = 20) of each model frozen and with each
    online adaptation, and the extra cost. Per model, the frozen and the adaptive
    controllers take turns of :data:`ADAPT_BLOCK` consecutive states
    (:func:`round_robin_step_times`), so the machine's load falls on all alike and each runs
    with its own caches as in a flight; the extra cost is the median of the paired
    differences (adaptive minus frozen at the same state). The states are a flight's
    (:func:`flight_states`), so each adapter's estimates are those of a flight; the QP
    iterations per call are in their own table (a correction changes the QP the solver
    meets, which is not the adapter's overhead)."""
    models = ("nominal-mpc", "ramp-net", "knode-mpc", "gp-mpc")
    cells = [(m, a) for m in models for a in ("off", *ADAPTATIONS)
             if a == "off" or m in ADAPTATIONS[a]]
    wall = {c: [] for c in cells}
    cpu = {c: [] for c in cells}
    extra = {c: [] for c in cells}
    extra_cpu = {c: [] for c in cells}
    iters = {c: [] for c in cells}
    states = flight_states(calls)
    for r in range(repeats + 1):  # round 0: warm-up (build or load each cached solver)
        for m in models:
            group = {a: (zoo[m], a) for mm, a in cells if mm == m}
            qp: dict = {}
            res = round_robin_step_times(group, 20 if r == 0 else calls, block=ADAPT_BLOCK,
                                         states=states, qp_iterations=qp)
            if r == 0:
                continue
            for a, it in qp.items():
                iters[m, a].append(float(np.mean(it)))
            for a, (w, c) in res.items():
                wall[m, a].append(float(np.median(w)))
                cpu[m, a].append(float(np.median(c)))
                extra[m, a].append(float(np.median(w - res["off"][0])))
                extra_cpu[m, a].append(float(np.median(c - res["off"][1])))
    med = {c: statistics.median(v) for c, v in wall.items()}
    med_cpu = {c: statistics.median(v) for c, v in cpu.items()}
    med_x = {c: statistics.median(v) for c, v in extra.items()}
    med_xc = {c: statistics.median(v) for c, v in extra_cpu.items()}
    lines = [f"Median controller call (ms, N = 20, acados), {calls} calls at the states of a "
             "flight (frozen nominal MPC, `paper-payload` plant, circle r = 3 m at 1 m/s, from "
             f"t = 2 s: the payload lands at 8 s; the estimate updated on every call), median "
             f"of {repeats} "
             f"rounds, one core; per model the frozen and the adaptive controllers take turns "
             f"of {ADAPT_BLOCK} consecutive states (the same for all): wall time, then the CPU "
             "time of the calls (this thread); "
             "in brackets the extra cost over the frozen model, the median of the paired "
             "differences at the same states.", "",
             "| model | frozen | " + " | ".join(ADAPTATIONS) + " |",
             "|---|---|" + "---|" * len(ADAPTATIONS)]
    for m in models:
        row = [f"{med[m, 'off']:.3f} / {med_cpu[m, 'off']:.3f}"]
        for a in ADAPTATIONS:
            row.append(f"{med[m, a]:.3f} (+{med_x[m, a]:.3f}) / "
                       f"{med_cpu[m, a]:.3f} (+{med_xc[m, a]:.3f})"
                       if (m, a) in med else "refused")
        lines.append(f"| {m} | " + " | ".join(row) + " |")
    lines += ["", "QP iterations per call (HPIPM, the mean over the calls, median of the rounds):",
              "", "| model | frozen | " + " | ".join(ADAPTATIONS) + " |",
              "|---|---|" + "---|" * len(ADAPTATIONS)]
    for m in models:
        lines.append(f"| {m} | " + " | ".join(
            f"{statistics.median(iters[m, a]):.2f}" if (m, a) in iters else "refused"
            for a in ("off", *ADAPTATIONS)) + " |")
    own = {(m, a): min(adapter_cpu_ms(zoo[m], a, calls) for _ in range(repeats))
           for m, a in cells if a != "off"}
    lines += ["", "The adapter's own work per control step (observe + correction over 20 "
              "stages + record), CPU ms, the least of the rounds' medians:", "",
              "| model | " + " | ".join(ADAPTATIONS) + " |", "|---|" + "---|" * len(ADAPTATIONS)]
    for m in ("nominal-mpc", "ramp-net", "knode-mpc", "gp-mpc"):
        lines.append(f"| {m} | " + " | ".join(f"{own[m, a]:.3f}" if (m, a) in own else
                                               "refused" for a in ADAPTATIONS) + " |")
    lines += ["", "Targets (issue 21): observer and params <= +0.1 ms median, last-layer of "
              "the 4 x 128 PINN <= +0.3 ms."]
    return lines


#: the rotor lag of the actuator-state table (s)
ACTUATOR_TAU = 0.03


def actuator_table(zoo: dict, repeats: int, calls: int = 600) -> list[str]:
    """Markdown lines: the median controller call (N = 20) of each model without and with the
    rotor thrusts as states (tau = :data:`ACTUATOR_TAU`), the two taking turns of
    :data:`ADAPT_BLOCK` consecutive states of a flight, median of ``repeats`` rounds; the
    ratio is of the medians (target, issue 30: <= 1.3x per model)."""
    names = [m for m in zoo if m != "ideal-mpc"]
    states = flight_states(calls)
    wall = {(m, v): [] for m in names for v in ("off", "lag")}
    for r in range(repeats + 1):  # round 0: warm-up (build or load each cached solver)
        for m in names:
            group = {"off": (zoo[m], "off"),
                     "lag": (zoo[m], "off", {"motor_time_constant": ACTUATOR_TAU})}
            res = round_robin_step_times(group, 20 if r == 0 else calls, block=ADAPT_BLOCK,
                                         states=states)
            if r:
                for v, (w, _) in res.items():
                    wall[m, v].append(float(np.median(w)))
    lines = [f"Median controller call (ms, N = 20, acados), {calls} calls at a flight's states, "
             f"median of {repeats} rounds, one core; without and with the rotor thrusts as "
             f"states (tau = {1e3 * ACTUATOR_TAU:g} ms: 17 states, the models at the step's "
             "mean thrust), taking turns of "
             f"{ADAPT_BLOCK} states:", "", "| model | 13 states | 17 states | ratio |",
             "|---|---|---|---|"]
    for m in names:
        off, lag = (statistics.median(wall[m, v]) for v in ("off", "lag"))
        lines.append(f"| {m} | {off:.3f} | {lag:.3f} | {lag / off:.2f} |")
    lines += ["", "Target (issue 30): at most 1.3x per model at N = 20."]
    return lines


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
    parser.add_argument("--horizons", default="10,20,40,80",
                        help="comma-separated N of the step-time-against-N table")
    parser.add_argument("--calls", type=int, default=600,
                        help="controller calls per model and N in the table against N")
    parser.add_argument("--round-robin", action="store_true",
                        help="table against N: call the models in turn at every state")
    parser.add_argument("--only-horizons", action="store_true",
                        help="only the table against N (no flights, no old paths)")
    parser.add_argument("--only-adaptation", action="store_true",
                        help="only the table of online adaptation's extra cost")
    parser.add_argument("--only-actuator", action="store_true",
                        help="only the table of the rotor thrusts as states (issue 30)")
    args = parser.parse_args()
    _pin_one_core()
    from rampnet.benchreport import machine_line, update_section
    from rampnet.quadrotor import hummingbird

    horizons = [int(n) for n in args.horizons.split(",")]
    if args.only_actuator:
        text = "\n".join([f"One core; {machine_line()}.", ""]
                         + actuator_table(model_zoo(hummingbird()), args.repeats))
        sys.stdout.write(text + "\n")
        if args.write:
            update_section(args.write, "bench_actuator",
                           "## The rotor thrusts as MPC states: step cost\n\n" + text)
        return
    if args.only_adaptation:
        lines = [f"One core; {machine_line()}.", ""]
        lines += adaptation_table(model_zoo(hummingbird()), args.repeats)
        text = "\n".join(lines)
        sys.stdout.write(text + "\n")
        if args.write:
            update_section(args.write, "bench_adapt",
                           "## Online adaptation: extra cost per control step\n\n" + text)
        return
    if args.only_horizons:
        lines = [f"One core; {machine_line()}.", ""]
        lines += horizon_table(horizon_zoo(model_zoo(hummingbird())), horizons, args.repeats,
                               args.calls, args.round_robin)
        sys.stdout.write("\n".join(lines) + "\n")
        return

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
    zoo = model_zoo(hummingbird())
    lines += horizon_table(horizon_zoo(zoo), horizons, args.repeats, args.calls,
                           args.round_robin) + [""]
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
           "gp-mpc": "compiled, GP constants as runtime parameters",
           "ramp-net-id": "hybrid: identified physics family compiled (theta as constants), "
                          "network correction as per-stage affine parameters"}
    for name, (med, p99) in steps.items():
        lines.append(f"| {name} | {how[name]} | {med:.3f} ms | {p99:.3f} ms | "
                     f"{med / nominal:.2f} |")
    lines += ["", "Goals: RAMP-Net <= 0.5 ms and KNODE <= 0.6 ms (issue 13); GP <= 0.5 ms "
              "(issue 4); RAMP-Net (identified) <= 1.15 x RAMP-Net (issue 20: "
              f"{steps['ramp-net-id'][0] / steps['ramp-net'][0]:.2f} x in this run). "
              "See the notes below."]
    text = "\n".join(lines)
    sys.stdout.write(text + "\n")
    adapt_text = "\n".join(adaptation_table(model_zoo(hummingbird()), args.repeats))
    sys.stdout.write(adapt_text + "\n")
    if args.write:
        update_section(args.write, "bench_mpc", "## MPC step and flight time\n\n" + text)
        update_section(args.write, "bench_adapt",
                       "## Online adaptation: extra cost per control step\n\n" + adapt_text)


if __name__ == "__main__":
    main()
