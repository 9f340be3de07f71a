"""Where a flight's time goes (issue 32, item 1): one nominal flight (default the 20 s circle),
flown twice in this process after a warm-up flight (the solver built and loaded):

  * unprofiled: the flight loop's wall time (``rampnet.flight.fly``) against the summed time
    of the acados solve calls (``AcadosOcpSolver.solve``, timed by a wrapper) and of the
    controller calls (the flight log's ``solve_ms``);
  * under cProfile: the same shares, and the functions with the largest own time outside
    the solver (cProfile's per-call overhead inflates Python code against the C solver, so
    its shares are lower bounds of the solver's).

    python bench/profile_flight.py [--controller nominal-mpc] [--duration 20] [--top 15]
"""
from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import numpy as np


def _flight(controller: str, duration: float | None):
    """(spec, its built controller, plant and reference)."""
    from rampnet.flightspec import FlightSpec

    spec = FlightSpec(controller=controller, duration=duration)
    return spec, spec.build()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="nominal-mpc")
    ap.add_argument("--duration", type=float, default=None, help="s (default: the reference's)")
    ap.add_argument("--top", type=int, default=15)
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

    def one(profile: cProfile.Profile | None):
        spec, built = _flight(args.controller, args.duration)
        solve_s.clear()
        t0 = time.perf_counter()
        if profile is not None:
            profile.enable()
        log = fly(built.controller, built.plant, built.trajectory,
                  control_rate=spec.control_rate, duration=spec.duration)
        if profile is not None:
            profile.disable()
        wall = time.perf_counter() - t0
        return wall, float(np.sum(solve_s)), float(np.sum(log.solve_ms)) / 1e3, len(log.t)

    one(None)  # warm-up: the solver's build or load, first calls
    wall, solver, ctrl, steps = one(None)
    print(f"{args.controller}, {steps} steps: flight loop {wall:.3f} s; acados solve "
          f"{solver:.3f} s ({100 * solver / wall:.1f} %); controller calls {ctrl:.3f} s "
          f"({100 * ctrl / wall:.1f} %); loop / solver = {wall / solver:.2f}x")
    prof = cProfile.Profile()
    pwall, psolver, pctrl, _ = one(prof)
    print(f"under cProfile: flight loop {pwall:.3f} s; acados solve {psolver:.3f} s "
          f"({100 * psolver / pwall:.1f} %); controller calls {pctrl:.3f} s "
          f"({100 * pctrl / pwall:.1f} %)")
    stats = pstats.Stats(prof)
    rows = []
    for (file, line, name), (_cc, nc, tt, ct, _callers) in stats.stats.items():
        rows.append((tt, ct, nc, f"{file.split('site-packages/')[-1].split('src/')[-1]}:{line}"
                     f"({name})"))
    print(f"largest own times (cumulative in brackets), of {pwall:.3f} s:")
    for tt, ct, nc, where in sorted(rows, reverse=True)[:args.top]:
        print(f"  {tt:7.3f} s own ({ct:7.3f} s cum) {nc:7d} calls  {where}")
    print("largest cumulative times:")
    for tt, ct, nc, where in sorted(rows, key=lambda r: -r[1])[:args.top]:
        print(f"  {ct:7.3f} s cum ({tt:7.3f} s own) {nc:7d} calls  {where}")


if __name__ == "__main__":
    main()
