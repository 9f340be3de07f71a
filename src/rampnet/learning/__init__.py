"""The making of models: datasets D (collect, dataset), collocation sets P, PINN and KNODE
training (one loop: ``loop``), GP fitting, PID tuning, prediction errors. The networks and
model files live with the models (``rampnet.models``); ``PinnNet`` is re-exported here."""
from rampnet.learning.collocation import (
    CollocationSet, StateRanges, default_ranges, ranges_from_dataset, sample_collocation)
from rampnet.learning.dataset import TransitionDataset, synthetic_dataset
from rampnet.learning.evaluate import compare_models, prediction_errors
from rampnet.learning.pinn_train import PRESETS, TrainConfig, TrainResult, train_pinn
from rampnet.models.pinn_net import PinnNet, flow_residual, physics_residual, time_jvp

__all__ = [
    "CollocationSet", "StateRanges", "default_ranges", "ranges_from_dataset",
    "sample_collocation", "TransitionDataset", "synthetic_dataset", "PinnNet", "flow_residual",
    "physics_residual", "time_jvp", "PRESETS", "TrainConfig", "TrainResult", "train_pinn",
    "prediction_errors", "compare_models",
]
