"""The making of models: datasets D (collect, dataset), collocation sets P, PINN and KNODE
training (one loop: ``loop``), GP fitting, PID tuning, prediction errors. The networks and
model files live with the models (``rampnet.models``); ``PinnNet`` is re-exported here.

The names below are imported on first use (:mod:`rampnet.lazy`): reading a dataset or a
training config (``train_configs``) does not import torch."""
from rampnet.lazy import lazy_exports

_EXPORTS = {
    **dict.fromkeys(("CollocationSet", "StateRanges", "default_ranges", "ranges_from_dataset",
                     "sample_collocation"), ".collocation"),
    **dict.fromkeys(("TransitionDataset", "synthetic_dataset"), ".dataset"),
    **dict.fromkeys(("compare_models", "prediction_errors"), ".evaluate"),
    "TrainConfig": ".train_configs",
    **dict.fromkeys(("PRESETS", "TrainResult", "train_pinn"), ".pinn_train"),
    **dict.fromkeys(("PinnNet", "flow_residual", "physics_residual", "time_jvp"),
                    "..models.pinn_net"),
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = [
    "CollocationSet", "StateRanges", "default_ranges", "ranges_from_dataset",
    "sample_collocation", "TransitionDataset", "synthetic_dataset", "PinnNet", "flow_residual",
    "physics_residual", "time_jvp", "PRESETS", "TrainConfig", "TrainResult", "train_pinn",
    "prediction_errors", "compare_models",
]
