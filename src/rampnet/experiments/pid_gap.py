"""PID against MPC, explained: how much of the PID-vs-Ideal-MPC gap each factor accounts for.

One row per controller variant, one column per plant regime: RMSE (m) averaged over the
flights of :data:`FLIGHTS`, and that RMSE as a multiple of the default PID's in the same regime.
Factors: the MPC weights (Table I vs a stiffer set: position and velocity weights x100), the
MPC's model step against the 500 Hz noise (control at 500 Hz instead of 100 Hz; model step
T = 0.02 s instead of 0.05 s), Ideal MPC's oracle feed-forward, the PID's oracle feed-forward
(on / off), and the plant regime (the columns).

    python -m rampnet.experiments.pid_gap [--regimes paper,calibrated] [--out FILE.md]
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass

from rampnet.control.settings import TABLE_I_Q
from rampnet.flightspec import FlightSpec
from rampnet.progress import track
from rampnet.sim import Disturbances

#: (trajectory, max speed m/s) flown for every cell, r = 3 m, seed 0
FLIGHTS = (("circle", 2.5), ("circle", 5.0), ("lemniscate", 2.5))
#: position and velocity weights x100 (docs/deviations.md M1)
STIFF_Q = tuple(w * 100 if i < 3 or 7 <= i < 10 else w for i, w in enumerate(TABLE_I_Q))


@dataclass(frozen=True)
class Variant:
    label: str
    controller: str               # "ideal-mpc" or "pid"
    Q: tuple = TABLE_I_Q
    N: int = 20                   # model step = 1 s / N
    control_rate: float = 100.0
    oracle_feedforward: bool = True


VARIANTS = (
    Variant("Ideal MPC, Table I weights, T = 0.05 s, 100 Hz (default)", "ideal-mpc"),
    Variant("Ideal MPC, no oracle feed-forward (u_ref nominal)", "ideal-mpc",
            oracle_feedforward=False),
    Variant("Ideal MPC, stiff weights (p, v x100)", "ideal-mpc", Q=STIFF_Q),
    Variant("Ideal MPC, control at 500 Hz", "ideal-mpc", control_rate=500.0),
    Variant("Ideal MPC, T = 0.02 s (N = 50)", "ideal-mpc", N=50),
    Variant("Ideal MPC, stiff + 500 Hz + T = 0.02 s", "ideal-mpc", Q=STIFF_Q, N=50,
            control_rate=500.0),
    Variant("Nominal MPC, stiff + 500 Hz + T = 0.02 s", "nominal-mpc", Q=STIFF_Q, N=50,
            control_rate=500.0),
    Variant("PID, oracle feed-forward (default)", "pid"),
    Variant("PID, no oracle", "pid", oracle_feedforward=False),
)


def fly_variant(v: Variant, regime, trajectory: str, speed: float, seed: int = 0) -> float:
    """RMSE (m) of one flight of variant ``v`` on plant ``regime`` (a preset name or a
    :class:`rampnet.sim.Disturbances`)."""
    # the closed loop imports casadi: only a run that flies pays
    from rampnet.flight import fly
    from rampnet.metrics import flight_metrics

    label, plant = (regime, None) if isinstance(regime, str) else ("custom", regime.to_dict())
    spec = FlightSpec(controller=v.controller, trajectory=trajectory, speed=speed, radius=3.0,
                      height=1.0, seed=seed, control_rate=v.control_rate, N=v.N,
                      mpc={"Q": v.Q}, disturbances=label, plant=plant,
                      oracle_feedforward=v.oracle_feedforward, allow_infeasible=True)
    built = spec.build()
    log = fly(built.controller, built.plant, built.trajectory, control_rate=v.control_rate)
    m = flight_metrics(log)
    return float(m["rmse"]) if m["status"] == "ok" else float("nan")


def gap_table(regimes=("paper", "calibrated"), variants=VARIANTS, flights=FLIGHTS,
              progress: bool = False) -> dict:
    """``{variant label: {regime: mean RMSE (m)}}`` over ``flights``."""
    cells = [(v, r) for v in variants for r in regimes]

    out: dict = {}
    for v, r in track(cells, progress, "pid-gap", "cell"):
        rmse = [fly_variant(v, r, t, s) for t, s in flights]
        out.setdefault(v.label, {})[r] = sum(rmse) / len(rmse)
    return out


def oracle_bound(regimes=("paper", "calibrated"), flights=FLIGHTS) -> dict:
    """What knowing the gust and voltage *states* could buy Ideal MPC at most:
    ``{regime: (rmse with them, rmse with gusts and voltage noise off)}`` (m, mean over
    ``flights``), thrust noise and everything deterministic unchanged.  A plant without those
    processes is what an oracle that knew their whole future realisation would face."""
    from dataclasses import replace

    base = Variant("ideal", "ideal-mpc")
    out = {}
    for r in regimes:
        d = Disturbances.preset(r)
        quiet_plant = replace(d, wind_gust_std=0.0, voltage_noise_std=0.0)
        full = [fly_variant(base, d, t, s) for t, s in flights]
        quiet = [fly_variant(base, quiet_plant, t, s) for t, s in flights]
        out[r] = (sum(full) / len(full), sum(quiet) / len(quiet))
    return out


def table_markdown(table: dict, regimes) -> str:
    pid = table["PID, oracle feed-forward (default)"]
    head = ("| variant | " + " | ".join(f"{r}: RMSE m | {r}: x PID" for r in regimes) + " |")
    lines = [head, "|---|" + "---|---|" * len(regimes)]
    for label, row in table.items():
        cells = " | ".join(f"{row[r]:.4f} | {row[r] / pid[r]:.1f}" for r in regimes)
        lines.append(f"| {label} | {cells} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--regimes", default="paper,calibrated")
    p.add_argument("--out", help="also write the table to this markdown file")
    args = p.parse_args(argv)
    regimes = tuple(r.strip() for r in args.regimes.split(",") if r.strip())
    started = time.perf_counter()
    table = gap_table(regimes, progress=True)
    text = table_markdown(table, regimes)
    flights = ", ".join(f"{t} {s:g} m/s" for t, s in FLIGHTS)
    text += f"\nMean over {flights} (r = 3 m, seed 0); {time.perf_counter() - started:.0f} s.\n"
    bound = oracle_bound(regimes)
    text += ("\nIdeal MPC with the gust and voltage processes on / off (the most that knowing "
             "their states could buy):\n\n| regime | on: RMSE m | off: RMSE m |\n|---|---|---|\n")
    text += "".join(f"| {r} | {a:.4f} | {b:.4f} |\n" for r, (a, b) in bound.items())
    sys.stdout.write(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
