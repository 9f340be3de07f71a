"""Open-loop prediction errors of nominal, Ideal and every learned model on held-out flights.

For each plant regime: dataset D (``rampnet collect``'s default flights in that regime), the
three learned models trained on it with the given preset (``rampnet train``'s trainers),
and held-out whole flights that D never saw (another seed; circles r = 3.5 m at 1.25 and
2.5 m/s, a lemniscate). Prints, per model, the one-step and 20-step (the MPC's horizon)
open-loop RMSE per state group (p, q, v, w; :func:`rampnet.learning.evaluate.prediction_errors`)
as a Markdown table, for docs/pinn.md, and the physics that RAMP-Net (identified) found beside
the plant's (``PhysicsParams.from_physical`` of the regime's preset).

    python scripts/prediction_table.py --regimes paper,paper-deterministic --preset paper
        [--pinn-set max_epochs=300 --pinn-set sigma=0]
"""
from __future__ import annotations

import argparse
import logging
import sys
import tempfile
from pathlib import Path

from rampnet.collect import CollectConfig, collect
from rampnet.learning.dataset import TransitionDataset
from rampnet.learning.evaluate import compare_models, format_table
from rampnet.models.ideal import IdealModel
from rampnet.models.nominal import NominalModel
from rampnet.presets import parse_assignments
from rampnet.quadrotor.idphysics import THETA_NAMES, PhysicsParams
from rampnet.quadrotor.params import hummingbird
from rampnet.registry import KINDS, make_model, method_of_kind, train, train_config
from rampnet.sim import Disturbances


def held_out(regime: str) -> TransitionDataset:
    parts = [collect(CollectConfig(radii=(3.5,), speeds=(1.25, 2.5), disturbances=regime,
                                   seed=97)),
             collect(CollectConfig(trajectory="lemniscate", radii=(3.0,), speeds=(1.5,),
                                   disturbances=regime, seed=98))]
    return TransitionDataset.concatenate(parts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--regimes", default="paper,paper-deterministic")
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pinn-set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a setting of both PINN trainings (pinn, pinn-id), e.g. max_epochs=300")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    af = hummingbird()
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for regime in args.regimes.split(","):
            data = collect(CollectConfig(disturbances=regime, seed=args.seed))
            d_path = data.save(Path(tmp) / f"D-{regime}.npz")
            test = held_out(regime)
            models = {"nominal": NominalModel(af, data.dt),
                      "ideal (oracle)": IdealModel(af, data.dt, Disturbances.preset(regime))}
            for kind in KINDS:
                method = method_of_kind(kind)
                m_path = Path(tmp) / f"{regime}.{kind}"
                # --pinn-set: every method trained with the PINN's config or one derived from it
                cls = train_config(kind)[0]
                sets = (parse_assignments(cls, args.pinn_set)
                        if issubclass(cls, train_config("pinn")[0]) else {})
                train(kind, d_path, m_path, preset=args.preset, seed=args.seed, threads=1,
                      progress=False, config=sets)
                models[method.label] = make_model(method.name, af, data.dt, m_path)
            out += [f"### `{regime}` plant: D {len(data)} transitions, held out {len(test)} "
                    f"(preset `{args.preset}`, seed {args.seed}"
                    + (f", PINNs: {' '.join(args.pinn_set)}" if args.pinn_set else "") + ")", "",
                    format_table(compare_models(models, test, horizons=(1, 20))), ""]
            ident = next((m for m in models.values() if hasattr(m, "physics")), None)
            if ident is not None:
                d = Disturbances.preset(regime)
                truth = PhysicsParams.from_physical(d.mass_scale, d.inertia_scale,
                                                    d.motor_efficiency, d.drag_linear,
                                                    d.drag_quadratic, d.wind_mean)
                out += ["| theta | identified | plant |", "|---|---|---|"]
                out += [f"| {n} | {a:.4g} | {b:.4g} |" for n, a, b in
                        zip(THETA_NAMES, ident.physics.vector(), truth.vector())] + [""]
    sys.stdout.write("\n".join(out) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
