"""A stand-in trainer for the sweep's warnings tests (``$RAMPNET_TRAIN_MODEL`` =
``warning_trainer:train_model``): it writes a model file and logs the overfitting warning
the real trainers log (rampnet.registry), with a number that differs per task, and raises one
Python warning; importable in the sweep's worker processes (tests/ is on their sys.path)."""
from __future__ import annotations

import logging
import warnings
from pathlib import Path


def train_model(kind, data_path, out_path, **opts):
    config = opts["config"]  # the config object (a dict before the sweep rebuilt it)
    seed = int(config["seed"] if isinstance(config, dict) else config.seed)
    log = logging.getLogger("rampnet.registry")
    log.warning("the %s training: the validation loss rose %d %% after its best epoch %d",
                kind, 40 + seed, 10 + seed)
    log.info("an info line, not held")
    warnings.warn(f"a python warning of task {seed}", RuntimeWarning, stacklevel=1)
    Path(out_path).write_text("model")
    return {"epochs": 1}
