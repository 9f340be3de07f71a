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
from recorded import assert_matches_recorded

from rampnet.flightlog import FlightLog
from rampnet.learning.dataset import TransitionDataset
from rampnet.metrics import flight_metrics
from rampnet.quadrotor.params import hummingbird

FIXTURES = Path(__file__).parent / "fixtures"
EXPECTED = json.loads((FIXTURES / "expected.json").read_text())


def test_dataset_loads_with_same_checksum():
    data = TransitionDataset.load(FIXTURES / "dataset.npz", airframe=hummingbird(),
                                  dt=EXPECTED["dt"])
    assert data.sha256 == EXPECTED["dataset_sha256"]  # recorded-exact: checksum of stored bytes
    assert_matches_recorded(data.x[:3], EXPECTED["x"], ulps=0,
                            why="no arithmetic: float64 read back from the file, and JSON's "
                                "shortest repr round-trips float64 exactly")


@pytest.mark.parametrize("kind", ["pinn", "knode", "gp"])
def test_model_file_loads_and_predicts_as_before(kind):
    from rampnet.models.gp import GpModel
    from rampnet.models.knode import KnodeModel
    from rampnet.models.pinn import PinnModel

    cls = {"pinn": PinnModel, "knode": KnodeModel, "gp": GpModel}[kind]
    model = cls.load(FIXTURES / f"{kind}.safetensors", airframe=hummingbird(), dt=EXPECTED["dt"])
    x, u = np.array(EXPECTED["x"]), np.array(EXPECTED["u"])
    assert_matches_recorded(
        model.step(x, u), EXPECTED[kind], ulps=4096,
        why="recorded on another CPU; a step is an RK4 of a network (libm/SLEEF tanh, exp and "
            "the dot products' summation order differ by an ulp between CPUs) or of a GP's "
            "kernel sum exp(-d^2/2l^2) @ coef, whose terms cancel (coefficients of a solve with "
            "an ill-conditioned kernel matrix): 237 ulp measured on an AMD EPYC, 0 for the "
            "networks; 4096 ulp of |x| ~ 2.4 is 2e-12, where a changed model moves it > 1e-6")


def test_flight_log_loads_with_same_metrics():
    log = FlightLog.load(FIXTURES / "flightlog.npz")
    assert len(log.t) == EXPECTED["flightlog_len"]  # recorded-exact: an integer count
    assert_matches_recorded(
        flight_metrics(log)["rmse"], EXPECTED["flightlog_rmse"], ulps=256,
        why="a root mean square of 100 norms read back from the file: the summation order "
            "(SIMD width) differs between CPUs, changing the sum by at most ~n = 100 ulp")
