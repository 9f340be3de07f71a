"""A PX4 flight log end to end: ``rampnet import --ulog``, all four learned models trained,
their open-loop errors on the flight against the nominal model.

    python examples/px4_log/run.py [--out runs/px4_log] [--log FILE.ulg] [--max-epochs N]

1. ``rampnet import --ulog sitl-takeoff-land.ulg --airframe sitl_iris.toml --dt 0.1
   --velocity positions``: the airborne part (16.7-28.1 s), 113 transitions (D.npz). 0.1 s
   is the finest step this log supports (its motors and positions are logged at 10 Hz);
   PX4 SITL's estimator velocity is 1.135 x its own positions' derivative, so the velocity
   is taken from the positions.
2. ``rampnet train pinn|pinn-id|knode|gp --preset quick`` on D.
3. The open-loop 1-step and 5-step (0.5 s) errors of nominal and of each model on D:
   rampnet has no ``evaluate`` command yet, so this uses the library's
   :func:`rampnet.learning.evaluate.compare_models` (RMS of each state group's error norm).
   The errors are **in-sample**: the log has one 11 s flight and every trainer needs at
   least 100 transitions, so at 0.1 s nothing is left to hold out (``--window`` cuts a
   held-out part from a longer log). ``results.md`` has the table.

The log is a format and pipeline test, not a dynamics data set: a simulated quadrotor that
climbs to 2.2 m and lands (about 10 s airborne, almost only vertical motion).
"""
from __future__ import annotations

import argparse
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


def load_models(out: Path, data) -> dict:
    """Nominal and the four trained models of ``out`` for the dataset's airframe and step."""
    from rampnet.models.gp import GpModel
    from rampnet.models.knode import KnodeModel
    from rampnet.models.nominal import NominalModel
    from rampnet.models.pinn import PinnModel
    from rampnet.models.pinn_id import IdPinnModel

    classes = {"pinn": PinnModel, "pinn-id": IdPinnModel, "knode": KnodeModel, "gp": GpModel}
    models = {"nominal": NominalModel(data.airframe, data.dt)}
    for kind in KINDS:
        models[kind] = classes[kind].load(out / f"{kind}.safetensors", airframe=data.airframe,
                                          dt=data.dt)
    return models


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

    from rampnet.learning.dataset import TransitionDataset
    from rampnet.learning.evaluate import compare_models, format_table

    data = TransitionDataset.load(out / "D.npz")
    results = compare_models(load_models(out, data), data, horizons=(1, 5))
    table = format_table(results)
    (out / "results.md").write_text(
        f"# Open-loop errors on {args.log.name}, in-sample ({len(data)} transitions over "
        f"T = {data.dt:g} s; H = steps; the models were trained on these)\n\n{table}\n")
    log.info("%s", table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
