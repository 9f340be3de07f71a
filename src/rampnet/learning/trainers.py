"""One entry point for every learned model: ``train_model(kind, data, out, ...)``.

Used by ``rampnet train`` and by the experiment sweeps, so that a model trained from the CLI
and one trained inside ``rampnet reproduce`` go through the same code.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from rampnet.errors import ConfigError

KINDS = ("pinn", "knode", "gp")


@dataclass
class Trained:
    """What a training produced: the model file, a summary row and the loss curves."""

    kind: str
    path: Path
    summary: dict
    line: str
    curves: dict[str, list[float]] | None = field(default=None)


def _knode_n_data(n_points: int | None, data_ratio: float | None) -> dict:
    """KNODE sees only data: the |D| of a PINN with |P| + |D| = n_points and |D|/|P| = r."""
    if n_points is None:
        return {}
    r = 1.0 if data_ratio is None else data_ratio
    return {"n_data": int(round(n_points * r / (1.0 + r)))}


def train(kind: str, data_path: str | Path, out_path: str | Path, *, preset: str = "paper",
          seed: int = 0, n_points: int | None = None, data_ratio: float | None = None,
          threads: int | None = None, progress: bool = False, **opts) -> Trained:
    """Train model ``kind`` ("pinn", "knode", "gp") on dataset file ``data_path``.

    Args:
        preset: training preset of that kind ("paper", "quick").
        n_points, data_ratio: |P| + |D| and |D|/|P| (paper Fig. 4); KNODE gets the same |D|,
            GP ignores them (it selects ~20 support points per axis).
        opts: further settings of the kind's config (e.g. ``sigma``, ``mode`` for ablations).
    """
    from rampnet.learning.dataset import TransitionDataset
    from rampnet.quadrotor.params import hummingbird

    if kind not in KINDS:
        raise ConfigError("kind", kind, f"one of {', '.join(KINDS)}")
    airframe = hummingbird()
    data = TransitionDataset.load(data_path, airframe=airframe)
    out = Path(out_path)
    common = {"seed": seed, **({} if threads is None else {"threads": threads})}
    if kind == "pinn":
        from rampnet.learning.pinn_train import TrainConfig
        from rampnet.learning.pinn_train import train_pinn
        from rampnet.models.pinn import PinnModel

        sizes = {k: v for k, v in (("n_points", n_points), ("data_ratio", data_ratio))
                 if v is not None}
        cfg = TrainConfig.preset(preset, progress=progress, **common, **sizes, **opts)
        result = train_pinn(cfg, airframe, data)
        path = PinnModel.from_training(result, airframe).save(out)
        h = result.history
        curves = {"total": h["loss"], "physics": h["physics"], "data": h["data"], "val": h["val"]}
        summary = {"wall_s": result.wall_s, "epochs_run": result.epochs_run,
                   "stopped_reason": result.stopped_reason, "best_val": result.best_val,
                   "best_epoch": result.best_epoch}
        final = (f"final loss {h['loss'][-1]:.3e} (physics {h['physics'][-1]:.3e}, "
                 f"data {h['data'][-1]:.3e})" if h["loss"] else "no epochs")
    elif kind == "knode":
        from rampnet.learning.knode_train import KnodeTrainConfig, train_knode

        cfg = KnodeTrainConfig.preset(preset, progress=progress, **common,
                                      **_knode_n_data(n_points, data_ratio), **opts)
        result = train_knode(cfg, data, airframe)
        path = result.model.save(out)
        h = result.history
        curves = {"total": h["loss"], "val": h["val"]}
        summary = {"wall_s": result.wall_s, "epochs_run": result.epochs_run,
                   "stopped_reason": result.stopped_reason, "best_val": result.best_val,
                   "best_epoch": result.best_epoch}
        final = f"final loss {h['loss'][-1]:.3e}" if h["loss"] else "no epochs"
    else:
        from rampnet.learning.gp_fit import GpConfig, fit_gp

        result = fit_gp(GpConfig.preset(preset, seed=seed, **opts), data)
        path = result.model.save(out)
        fmt = lambda v: "/".join(f"{a:.3f}" for a in v)  # noqa: E731
        n_support = "/".join(str(len(g.support)) for g in result.model.gps)
        line = (f"gp: fitted in {result.wall_s:.1f} s ({n_support} support points); val "
                f"residual RMSE x/y/z {fmt(result.val_rmse)} m/s^2 (nominal "
                f"{fmt(result.nominal_val_rmse)})")
        summary = {"wall_s": result.wall_s, "val_rmse": list(map(float, result.val_rmse)),
                   "nominal_val_rmse": list(map(float, result.nominal_val_rmse))}
        return Trained(kind, Path(path), summary, line)
    line = (f"{kind}: trained in {result.wall_s:.1f} s, {result.epochs_run} epochs "
            f"({result.stopped_reason}); {final}; best val {result.best_val:.3e} at epoch "
            f"{result.best_epoch}")
    return Trained(kind, Path(path), summary, line, curves)


def train_model(kind: str, data_path: str | Path, out_path: str | Path, **opts) -> dict:
    """:func:`train`, returning its summary row (the sweeps' entry point)."""
    return train(kind, data_path, out_path, **opts).summary
