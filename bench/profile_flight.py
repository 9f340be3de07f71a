"""Where a flight's time goes (issue 32, item 1): flights on the 20 s circle, each flown
after a warm-up flight of its own in this process (solver built and loaded, caches warm):

  * ``nominal``: the nominal MPC on the ``paper`` plant (the FlightSpec default);
  * ``lagged``: the nominal MPC with the rotor thrusts as states
    (``MpcSettings.motor_time_constant`` = 30 ms) on the ``paper-lag`` plant;
  * ``ramp-net``: RAMP-Net's MPC with the bench's seeded 4 x 128 PINN (``bench_mpc``'s
    recipe: untrained, output layer scaled by 0.01) on the ``paper`` plant.

For each, unprofiled, ``--repeats`` times (medians): the flight loop's wall time
(``rampnet.flight.fly``) against the summed time of the acados solve calls
(``AcadosOcpSolver.solve``, timed by a wrapper) and of the controller calls (the flight
log's ``solve_ms``): ``loop / solver`` and ``loop / controller``. ``--profile`` adds one
cProfile run of the first flight (its per-call overhead inflates Python code against the C
solver: its shares are lower bounds of the solver's).

``--save F.npz`` writes each flight's states and inputs; ``--compare F.npz`` prints the
largest difference to those of a saved run (a tree before a change: run this script with
``PYTHONPATH`` at that tree's ``src``).

    python bench/profile_flight.py [--flights nominal,lagged,ramp-net] [--repeats 3]
        [--duration 20] [--profile] [--top 15] [--save F.npz] [--compare F.npz]
"""
from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time

import numpy as np

FLIGHTS = ("nominal", "lagged", "ramp-net")


def _pinn(af):
    """bench_mpc's seeded RAMP-Net model (the trainer's default layout, output layer x 0.01)."""
    from rampnet.learning.pinn_train import untrained_pinn

    return untrained_pinn(af)


def build(flight: str, duration: float | None):
    """(controller, plant, reference, control rate, duration) of one flight, built anew."""
    from rampnet.control import MpcController, MpcSettings
    from rampnet.models import NominalModel
    from rampnet.quadrotor import hummingbird
    from rampnet.sim import Disturbances, Plant
    from rampnet.trajectories import circle

    if flight == "nominal":
        from rampnet.flightspec import FlightSpec

        spec = FlightSpec(controller="nominal-mpc", duration=duration)
        built = spec.build()
        return built.controller, built.plant, built.trajectory, spec.control_rate, spec.duration
    af = hummingbird()
    traj = circle(radius=3.0, speed=1.0, duration=duration)
    if flight == "lagged":
        ctrl = MpcController(NominalModel(af, 0.05), traj, MpcSettings(motor_time_constant=0.03))
        plant = Plant(af, Disturbances.preset("paper-lag"), seed=0)
    elif flight == "ramp-net":
        ctrl = MpcController(_pinn(af), traj, MpcSettings())
        plant = Plant(af, Disturbances.preset("paper"), seed=0)
    else:
        raise SystemExit(f"--flights: {flight!r} is not one of {', '.join(FLIGHTS)}")
    return ctrl, plant, traj, 100.0, duration


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", default="nominal,lagged,ramp-net",
                    help=f"comma-separated, of {', '.join(FLIGHTS)}")
    ap.add_argument("--duration", type=float, default=20.0, help="s")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--profile", action="store_true", help="one cProfile run of the first flight")
    ap.add_argument("--top", type=int, default=15)
    ap.add_argument("--save", help="npz file for the flights' states and inputs")
    ap.add_argument("--compare", help="npz file of a saved run to compare the flights with")
    args = ap.parse_args()
    from acados.acados_template import AcadosOcpSolver

    from rampnet.flight import fly

    solve_s = []
    real_solve = AcadosOcpSolver.solve

    def timed_solve(self):
        t0 = time.perf_counter()
        status = real_solve(self)
        solve_s.append(time.perf_counter() - t0)
        return status

    AcadosOcpSolver.solve = timed_solve

    def one(flight: str, profile: cProfile.Profile | None = None):
        ctrl, plant, traj, rate, duration = build(flight, args.duration)
        solve_s.clear()
        t0 = time.perf_counter()
        if profile is not None:
            profile.enable()
        log = fly(ctrl, plant, traj, control_rate=rate, duration=duration)
        if profile is not None:
            profile.disable()
        wall = time.perf_counter() - t0
        return wall, float(np.sum(solve_s)), float(np.sum(log.solve_ms)) / 1e3, log

    saved = {}
    flights = args.flights.split(",")
    for flight in flights:
        one(flight)  # warm-up: the solver's build or load, first calls
        runs = [one(flight) for _ in range(args.repeats)]
        wall, solver, ctrl = (float(np.median([r[i] for r in runs])) for i in range(3))
        loop_solver = float(np.median([r[0] / r[1] for r in runs]))
        loop_ctrl = float(np.median([r[0] / r[2] for r in runs]))
        log = runs[-1][3]
        saved[f"{flight}_x"], saved[f"{flight}_u"] = log.x, log.u
        print(f"{flight}: {len(log.t)} steps ({log.status}), median of {args.repeats}: flight "
              f"loop {wall:.3f} s; acados solve {solver:.3f} s; controller calls {ctrl:.3f} s; "
              f"loop / solver = {loop_solver:.2f}x, loop / controller = {loop_ctrl:.2f}x "
              f"(each run: {', '.join(f'{r[0] / r[1]:.2f}' for r in runs)} / "
              f"{', '.join(f'{r[0] / r[2]:.2f}' for r in runs)})")
        sys.stdout.flush()
    if args.save:
        np.savez(args.save, **saved)
    if args.compare:
        with np.load(args.compare) as old:
            for key, value in saved.items():
                if key not in old:
                    continue
                ref = old[key]
                diff = (float(np.max(np.abs(value - ref))) if ref.shape == value.shape
                        else float("inf"))
                print(f"{key}: {value.shape}, max |new - saved| = {diff:.3g}")
    if args.profile:
        prof = cProfile.Profile()
        pwall, psolver, pctrl, _ = one(flights[0], prof)
        print(f"under cProfile ({flights[0]}): flight loop {pwall:.3f} s; acados solve "
              f"{psolver:.3f} s ({100 * psolver / pwall:.1f} %); controller calls {pctrl:.3f} s "
              f"({100 * pctrl / pwall:.1f} %)")
        rows = []
        for (file, line, name), (_cc, nc, tt, ct, _callers) in pstats.Stats(prof).stats.items():
            rows.append((tt, ct, nc, f"{file.split('site-packages/')[-1].split('src/')[-1]}:"
                         f"{line}({name})"))
        print(f"largest own times (cumulative in brackets), of {pwall:.3f} s:")
        for tt, ct, nc, where in sorted(rows, reverse=True)[:args.top]:
            print(f"  {tt:7.3f} s own ({ct:7.3f} s cum) {nc:7d} calls  {where}")


if __name__ == "__main__":
    main()
