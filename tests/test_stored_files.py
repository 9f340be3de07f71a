"""Files written by an older rampnet (commit ce247b3, before the module moves) still load.

The fixtures in ``tests/fixtures/`` and the predictions in ``expected.json`` were written by
that commit's code (see ``tests/fixtures/README.md``); the stored formats are named by version
strings, not module paths, so the moved modules must read them and predict the same numbers.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rampnet.flightlog import FlightLog
from rampnet.learning.dataset import TransitionDataset
from rampnet.metrics import flight_metrics
from rampnet.quadrotor.params import hummingbird

FIXTURES = Path(__file__).parent / "fixtures"
EXPECTED = json.loads((FIXTURES / "expected.json").read_text())


def test_dataset_loads_with_same_checksum():
    data = TransitionDataset.load(FIXTURES / "dataset.npz", airframe=hummingbird(),
                                  dt=EXPECTED["dt"])
    assert data.sha256 == EXPECTED["dataset_sha256"]
    np.testing.assert_array_equal(data.x[:3], np.array(EXPECTED["x"]))


@pytest.mark.parametrize("kind", ["pinn", "knode", "gp"])
def test_model_file_loads_and_predicts_as_before(kind):
    from rampnet.models.gp import GpModel
    from rampnet.models.knode import KnodeModel
    from rampnet.models.pinn import PinnModel

    cls = {"pinn": PinnModel, "knode": KnodeModel, "gp": GpModel}[kind]
    model = cls.load(FIXTURES / f"{kind}.safetensors", airframe=hummingbird(), dt=EXPECTED["dt"])
    x, u = np.array(EXPECTED["x"]), np.array(EXPECTED["u"])
    np.testing.assert_allclose(model.step(x, u), np.array(EXPECTED[kind]), rtol=0, atol=1e-12)


def test_flight_log_loads_with_same_metrics():
    log = FlightLog.load(FIXTURES / "flightlog.npz")
    assert len(log.t) == EXPECTED["flightlog_len"]
    assert flight_metrics(log)["rmse"] == pytest.approx(EXPECTED["flightlog_rmse"], rel=1e-12)
