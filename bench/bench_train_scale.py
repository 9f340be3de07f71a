"""Training at the scale of real data (issue 31 item 5): full batch (the presets' L-BFGS)
against minibatch Adam (``optimizer=adam``, ``batch_size``), validation loss and wall time,
each minibatch run's ratios to its full-batch run printed beside it (same process, same box).

Parts (``--parts``, comma-separated):
  * ``grid``: the quick reproduction's PINN trainings (the train tasks of ``rampnet reproduce
    --preset quick``: their configs and datasets, collected here as the plan collects them),
    each as planned (full-batch L-BFGS) and with minibatch Adam, every other field the task's;
  * ``paper``: preset ``paper`` on all of the quick grid's main dataset (``--budget all``'s
    n_points: |D| = the training split, |P| = |D|);
  * ``scale``: preset ``paper`` on ~22 500 transitions of the quick grid's plant (its collect
    config with radii 2..10 m and six speeds 0.5..1.75 m/s), n_points = 2 x the training
    split (~18 000 + 18 000): full batch with a time budget (``--full-budget``) against
    minibatch Adam with its own early stopping, capped at ``--budget``.

The validation loss is the trainer's (full batch, the held-out transitions; ratio < 1:
minibatch better), beside the nominal model's on the same transitions.

    python bench/bench_train_scale.py [--parts grid,paper,scale] [--batch-size 1024]
        [--grid-batch-size 128] [--lr 1e-3] [--budget 300] [--full-budget 600]
        [--mini-patience N] [--json F]
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import time
from dataclasses import replace

from rampnet.benchreport import machine_line

log = logging.getLogger("bench_train_scale")

#: the scale part's circles (m, m/s): ~22 500 transitions of the quick grid's plant
SCALE_RADII = (2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0)
SCALE_SPEEDS = (0.5, 0.75, 1.0, 1.25, 1.5, 1.75)


def _load() -> str:
    try:
        return "load average %.2f %.2f %.2f" % os.getloadavg()
    except OSError:
        return "load average unknown"


def _collect(params: dict, **changes):
    from rampnet.collect import CollectConfig, collect

    cfg = replace(CollectConfig(**params), **changes)
    t0 = time.perf_counter()
    data = collect(cfg)
    return data, time.perf_counter() - t0


def _row(what: str, r) -> dict:
    return {"what": what, "best_val": float(r.best_val), "val_nominal": r.val_nominal,
            "best_epoch": int(r.best_epoch), "epochs": int(r.epochs_run),
            "stopped": r.stopped_reason, "wall_s": float(r.wall_s),
            "s_per_epoch": float(r.wall_s) / max(1, int(r.epochs_run)),
            "loss_evals": int(r.loss_evals), "n_data": int(r.n_data),
            "n_colloc": int(r.n_colloc), "n_batches": r.extra.get("n_batches", 1)}


def _pair(label: str, cfg, data, minibatch: dict) -> list[dict]:
    """``cfg`` full batch as it is, then with ``minibatch``'s fields; rows with the ratios."""
    from rampnet.learning.pinn_train import TrainConfig, train_pinn

    full = train_pinn(cfg, data.airframe, data)
    mini_cfg = TrainConfig.from_dict({**cfg.to_dict(), **minibatch})
    mini = train_pinn(mini_cfg, data.airframe, data)
    a, b = _row(f"{label} full batch", full), _row(f"{label} minibatch", mini)
    b["val_ratio"] = b["best_val"] / a["best_val"]
    b["wall_ratio"] = b["wall_s"] / a["wall_s"]
    for r in (a, b):
        log.info("%s", json.dumps(r))
    return [a, b]


def _print(rows: list[dict]) -> None:
    print("| run | |D| + |P| | batches | val | nominal | val ratio | best / epochs (stop) | "
          "wall s | s/epoch | wall ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        nom = f"{r['val_nominal']:.4g}" if r["val_nominal"] is not None else "-"
        print(f"| {r['what']} | {r['n_data']} + {r['n_colloc']} | {r['n_batches']} | "
              f"{r['best_val']:.4g} | {nom} | {r.get('val_ratio', 1.0):.3f} | "
              f"{r['best_epoch']} / {r['epochs']} ({r['stopped']}) | {r['wall_s']:.1f} | "
              f"{r['s_per_epoch']:.3f} | {r.get('wall_ratio', 1.0):.2f} |", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--parts", default="grid,paper,scale")
    p.add_argument("--batch-size", type=int, default=1024, help="paper and scale parts")
    p.add_argument("--grid-batch-size", type=int, default=128, help="grid part (1000 points)")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam's learning rate")
    p.add_argument("--budget", type=float, default=300.0, help="minibatch cap, s (scale)")
    p.add_argument("--full-budget", type=float, default=600.0, help="full batch cap, s (scale)")
    p.add_argument("--mini-patience", type=int, default=None,
                   help="patience of the minibatch runs (default: the full-batch run's)")
    p.add_argument("--json", default=None, help="write the rows here")
    p.add_argument("--limit", type=int, default=None,
                   help="the first N trainings of the grid part only (a smoke run)")
    p.add_argument("--max-epochs", type=int, default=None,
                   help="cap every training at N epochs (a smoke run; not a measurement)")
    args = p.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    parts = set(args.parts.split(","))

    from rampnet.experiments.paper import build_plan, make_config, plan_tasks
    from rampnet.learning.pinn_train import TrainConfig

    tasks = plan_tasks(build_plan(make_config("quick")))
    collects = {t.key: t for t in tasks if t.kind == "collect"}
    trains = [t for t in tasks if t.kind == "train" and t.params["model"] == "pinn"]
    main_key = max((t.params["data"] for t in trains if t.params["data"]),
                   key=lambda k: sum(t.params["data"] == k for t in trains))
    print(f"# bench_train_scale: {machine_line()}; {_load()} at the start", flush=True)
    rows: list[dict] = []
    datasets: dict = {}

    def data_of(key):
        if key not in datasets:
            datasets[key], took = _collect(collects[key].params["config"])
            log.info("collected %s: %d transitions in %.1f s", key, len(datasets[key]), took)
        return datasets[key]

    mb = dict(optimizer="adam", lr=args.lr)
    if args.limit is not None:
        trains = trains[:args.limit]
    if args.mini_patience is not None:
        mb["patience"] = args.mini_patience
    if "grid" in parts:
        for t in trains:
            cfg = TrainConfig.from_dict(t.params["config"])
            if args.max_epochs is not None:
                cfg = replace(cfg, max_epochs=args.max_epochs)
            dep = t.params["data"] or t.deps[0]
            opts = {k: v for k, v in t.labels.get("opts", {}).items() if k != "seed"}
            label = f"grid {dep[:6]} {opts}"
            rows += _pair(label, cfg, data_of(dep), {**mb, "batch_size": args.grid_batch_size})
    if "paper" in parts:
        data = data_of(main_key)
        n = 2 * int(round((1 - 0.2) * len(data)))
        cfg = TrainConfig.preset("paper", n_points=n, progress=False)
        rows += _pair(f"paper, all of {main_key[:6]}", cfg, data,
                      {**mb, "batch_size": args.batch_size})
    if "scale" in parts:
        big, took = _collect(collects[main_key].params["config"], radii=SCALE_RADII,
                             speeds=SCALE_SPEEDS)
        log.info("collected the scale dataset: %d transitions in %.1f s", len(big), took)
        n = 2 * int(round((1 - 0.2) * len(big)))
        cfg = TrainConfig.preset("paper", n_points=n, progress=False,
                                 time_budget_s=args.full_budget)
        rows += _pair(f"paper, {len(big)} transitions", cfg, big,
                      {**mb, "batch_size": args.batch_size, "time_budget_s": args.budget})
    print(f"# {_load()} at the end", flush=True)
    _print(rows)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
