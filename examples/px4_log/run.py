"""A PX4 flight log end to end: ``rampnet import --ulog``, all four learned models trained,
their open-loop errors on the flight against the nominal model.

    python examples/px4_log/run.py [--out runs/px4_log] [--log FILE.ulg] [--max-epochs N]

1. ``rampnet import --ulog sitl-takeoff-land.ulg --airframe sitl_iris.toml --dt 0.1
   --velocity positions``: the airborne part (16.7-28.1 s), 113 transitions (D.npz). 0.1 s
   is the finest step this log supports (its motors and positions are logged at 10 Hz);
   PX4 SITL's estimator velocity is 1.135 x its own positions' derivative, so the velocity
   is taken from the positions.
2. ``rampnet train pinn|pinn-id|knode|gp --preset quick`` on D.
3. ``rampnet evaluate --data D.npz --model pinn.safetensors ... --horizon 0.5``: the open-loop
   errors of nominal and of each model at every step up to 5 steps (0.5 s), per state
   group (position, velocity, attitude as a geodesic angle, rates), as RMSE and mean error
   norm (``evaluate/evaluate.json``, ``evaluate/evaluate.png``). The errors are
   **in-sample**: the log has one 11 s flight and every trainer needs at least 100
   transitions, so at 0.1 s nothing is left to hold out (``--window`` cuts a held-out part
   from a longer log). ``results.md`` has the table.

The log is a format and pipeline test, not a dynamics data set: a simulated quadrotor that
climbs to 2.2 m and lands (about 10 s airborne, almost only vertical motion).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import logging
from pathlib import Path

from rampnet.cli import main as rampnet

HERE = Path(__file__).resolve().parent
LOG = HERE.parents[1] / "tests" / "data" / "px4" / "sitl-takeoff-land.ulg"
KINDS = ("pinn", "pinn-id", "knode", "gp")
STEP = 0.1
log = logging.getLogger("px4_log")


def _run(argv: list[str]) -> None:
    code = rampnet(argv)
    if code != 0:
        raise SystemExit(f"rampnet {' '.join(argv)} failed (exit {code})")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("runs/px4_log"))
    p.add_argument("--log", type=Path, default=LOG, help="the PX4 log (.ulg)")
    p.add_argument("--airframe", type=Path, default=HERE / "sitl_iris.toml")
    p.add_argument("--preset", default="quick")
    p.add_argument("--max-epochs", type=int, help="cap on pinn / pinn-id / knode epochs "
                                                   "(default the preset's)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    common = ["--ulog", str(args.log), "--dt", str(STEP), "--airframe", str(args.airframe),
              "--velocity", "positions"]
    _run(["import", *common, "--out", str(out / "D.npz")])
    for kind in KINDS:
        extra = []
        if args.max_epochs is not None and kind != "gp":
            extra = ["--set", f"max_epochs={args.max_epochs}"]
        _run(["train", kind, "--data", str(out / "D.npz"), "--out",
              str(out / f"{kind}.safetensors"), "--preset", args.preset, *extra])

    table = io.StringIO()
    with contextlib.redirect_stdout(table):
        _run(["evaluate", "--data", str(out / "D.npz"), "--horizon", "0.5",
              "--out", str(out / "evaluate"),
              *(a for kind in KINDS for a in ("--model", str(out / f"{kind}.safetensors")))])
    (out / "results.md").write_text(
        f"# Open-loop errors on {args.log.name}, in-sample (the models were trained on these "
        f"transitions)\n\n{table.getvalue()}")
    log.info("%s", table.getvalue())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
