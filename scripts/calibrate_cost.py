"""The cost model's constants (rampnet.experiments.cost) measured on a run's rows, beside the
ones the model uses: per controller the median of a flight's measured core s over its
estimate; per (model, preset) the s per epoch at 5000 points; the median collect and Table III
task.

    python scripts/calibrate_cost.py RUN_FOLDER   # a rampnet reproduce --out folder
"""
from __future__ import annotations

import argparse
import sys

from rampnet.experiments import load_results
from rampnet.experiments.cost import EPOCH_S, REFERENCE_POINTS, fit_constants


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="the folder of a rampnet reproduce run (its results.jsonl)")
    args = ap.parse_args(argv)
    fit = fit_constants(load_results(args.run))
    lines = ["| controller | flights | measured / estimated core s (median) |", "|---|---|---|"]
    lines += [f"| {c} | {v['n']} | {v['scale']:.2f}x |" for c, v in sorted(fit["flight"].items())]
    lines += ["", f"| model, preset | trainings | s per epoch at {REFERENCE_POINTS} points "
              "(median) | the model's |", "|---|---|---|---|"]
    lines += [f"| {m}, {p} | {v['n']} | {v['s']:.3f} | {EPOCH_S.get((m, p), float('nan')):.3f} |"
              for (m, p), v in sorted(fit["epoch"].items())]
    for kind in ("collect", "latency"):
        if fit[kind]["n"]:
            lines.append(f"\nmedian {kind} task: {fit[kind]['s']:.2f} s ({fit[kind]['n']} tasks)")
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
