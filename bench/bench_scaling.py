"""The same reproduction plan on 1 and 2 local workers and on a two-node Ray cluster on this
machine (each node 1 CPU, ``rampnet.experiments.loopback``): wall time and speed-up.

    python bench/bench_scaling.py [--only fig4,fig5] [--mode quick] [--write docs/performance.md]

Every configuration runs the plan into a fresh folder after one warm-up run (the acados
solvers are then built and cached, so each run is "warm"). The ratios are against the
one-worker run of the same invocation (the machine is shared and noisy: compare ratios).
A speed-up near 2 on 2 workers means the plan's tasks are independent enough; Ray's
overhead shows as the two-node run against the 2-worker local one.
"""
from __future__ import annotations

import argparse
import logging
import os
import tempfile
import time
from pathlib import Path


def run(mode: str, only: str | None, out: Path, **executor) -> tuple[float, int]:
    """(wall s, tasks run) of one reproduction into ``out``."""
    from rampnet.experiments import reproduce

    t0 = time.perf_counter()
    result, _ = reproduce(mode, only, 1, out=out, progress=False, report=False, **executor)
    return time.perf_counter() - t0, result.ran


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mode", default="quick", choices=("quick", "full"))
    ap.add_argument("--only", default=None, help="comma-separated experiments (default: all)")
    ap.add_argument("--no-ray", action="store_true", help="skip the two-node Ray cluster")
    ap.add_argument("--write", default=None, help="markdown file to update (section scaling)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    from rampnet.benchreport import machine_line, update_section

    rows = []
    with tempfile.TemporaryDirectory(prefix="rampnet-scaling-") as tmp:
        tmp = Path(tmp)
        warm_s, n = run(args.mode, args.only, tmp / "warmup", workers=2)
        rows.append(("warm-up (local, 2 workers; builds the solvers)", warm_s, n))
        for label, kw in (("local, 1 worker", {"workers": 1}),
                          ("local, 2 workers", {"workers": 2})):
            wall, n = run(args.mode, args.only, tmp / label.replace(" ", "_"), **kw)
            rows.append((label, wall, n))
        if not args.no_ray:
            from rampnet.experiments.loopback import LoopbackCluster

            with LoopbackCluster(nodes=2, cpus_per_node=1) as cluster:
                wall, n = run(args.mode, args.only, tmp / "ray", executor="ray",
                              address=cluster.address, workers=2)
                import ray

                if ray.is_initialized():
                    ray.shutdown()
            rows.append(("Ray, two nodes on 127.0.0.1 (1 CPU each)", wall, n))
    base = rows[1][1]
    lines = [f"`python bench/bench_scaling.py --mode {args.mode}"
             + (f" --only {args.only}" if args.only else "") + f"` ({machine_line()}, "
             f"load average {os.getloadavg()[0]:.1f} at the end)", "",
             "| run | tasks | wall (s) | speed-up against 1 worker |", "|---|---|---|---|"]
    lines += [f"| {label} | {n} | {wall:.1f} | {base / wall:.2f}x |" for label, wall, n in rows]
    text = "\n".join(lines)
    print(text)
    if args.write:
        update_section(args.write, "bench_scaling", "## Scaling: workers and a two-node Ray "
                       "cluster (issue 32, item 5)\n\n" + text)


if __name__ == "__main__":
    main()
