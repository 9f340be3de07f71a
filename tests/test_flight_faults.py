"""Faults mid-flight: bad models, diverging plants, crashes - flights end cleanly and are counted."""
import numpy as np
import pytest

from rampnet.control import FALLBACK_HOVER, FALLBACK_SHIFTED_PLAN, MpcController, MpcSettings
from rampnet.flight import CrashLimits, fly
from rampnet.collect import CollectConfig, collect
from rampnet.models import Linearization, NominalModel
from rampnet.quadrotor import hummingbird
from rampnet.sim import Disturbances, Plant
from rampnet.trajectories import circle

AF = hummingbird()


class FlakyModel(NominalModel):
    """Nominal model whose linearisation goes bad on chosen calls (NaN, inf or absurd)."""

    def __init__(self, bad: dict[int, str]) -> None:
        super().__init__(AF, 0.05)
        self.bad, self.calls = bad, 0
        self.casadi_step = lambda: None  # force the per-stage (learned-model) path

    def linearize(self, x, u):
        lin = super().linearize(x, u)
        kind, self.calls = self.bad.get(self.calls), self.calls + 1
        if kind == "nan":
            return Linearization(lin.F * np.nan, lin.A, lin.B)
        if kind == "inf":
            return Linearization(lin.F, np.where(lin.A != 0, np.inf, 0.0), lin.B)
        if kind == "absurd":
            return Linearization(lin.F, lin.A * 1e9, lin.B)
        return lin


def test_bad_model_outputs_never_reach_the_solver():
    traj = circle(duration=6.0)
    bad = {k: kind for k, kind in zip(range(200, 215), ["nan", "inf", "absurd"] * 5)}
    model = FlakyModel(bad)
    ctrl = MpcController(model, traj, MpcSettings())
    sent = []
    solve = ctrl.backend.solve

    def spy(x0, X, U, Yx, Yu, lin):
        sent.append(lin)
        return solve(x0, X, U, Yx, Yu, lin)

    ctrl.backend.solve = spy
    log = fly(ctrl, Plant(AF, Disturbances.preset("none")), traj)
    assert log.status == "ok"
    assert ctrl.fallback_reasons == {"model_fault": 15}
    assert set(log.fallback[200:215]) == {FALLBACK_SHIFTED_PLAN}
    assert log.failures == 15
    assert all(lin.is_finite() and np.abs(lin.A).max() < 1e6 for lin in sent)
    assert log.config["fallback_reasons"] == {"model_fault": 15}


def test_always_failing_model_hovers_and_flight_ends_cleanly():
    traj = circle(duration=5.0)
    model = FlakyModel({k: "nan" for k in range(10_000)})
    log = fly(MpcController(model, traj), Plant(AF, Disturbances.preset("none")), traj)
    assert set(log.fallback) == {FALLBACK_HOVER}
    assert log.status in ("ok", "crashed")  # hover thrust on a circle drifts, never raises


class Sabotage:
    """A controller that turns the rotors off at t_off: the quadrotor falls."""

    def __init__(self, inner, t_off):
        self.inner, self.t_off = inner, t_off

    def __call__(self, t, x):
        return np.zeros(4) if t >= self.t_off else self.inner(t, x)


def test_ground_contact_ends_the_flight_as_crashed():
    traj = circle(duration=8.0)
    ctrl = Sabotage(MpcController(NominalModel(AF, 0.05), traj), t_off=2.0)
    log = fly(ctrl, Plant(AF, Disturbances.preset("none")), traj)
    assert log.status == "crashed" and log.event == "ground contact"
    # free fall from 1 m: ground after sqrt(2 h / g) = 0.45 s (plus the time to stop climbing)
    assert 2.4 < log.event_time < 2.6
    assert len(log.t) == round(log.event_time * 100)


def test_tilt_limit_and_divergence_are_crashes():
    traj = circle(duration=6.0)

    def flip(t, x):  # full differential thrust: the airframe rolls over
        return np.array([0.0, 0.0, 6.0, 6.0])

    log = fly(flip, Plant(AF, Disturbances.preset("none")), traj,
              limits=CrashLimits(ground_height=-100.0))
    assert log.status == "crashed" and log.event.startswith("attitude beyond")

    def wild(t, x):
        return np.full(4, 6.0)  # full thrust: climbs away from the reference

    log = fly(wild, Plant(AF, Disturbances.preset("none")), traj)
    assert log.status == "crashed" and log.event.startswith("position error beyond")


def test_nan_controller_output_is_a_clean_crash():
    traj = circle(duration=5.0)
    log = fly(lambda t, x: np.full(4, np.nan) if t > 1 else np.full(4, AF.hover_thrust),
              Plant(AF, Disturbances.preset("none")), traj)
    assert log.status == "aborted" and "finite thrusts" in log.event
    assert log.event_time == pytest.approx(1.01)


def test_same_seed_same_dataset():
    cfg = CollectConfig(radii=(3.0,), speeds=(1.0,), seed=3)
    a, b = collect(cfg), collect(cfg)
    assert a.sha256 == b.sha256
    assert collect(CollectConfig(radii=(3.0,), speeds=(1.0,), seed=4)).sha256 != a.sha256


@pytest.mark.parametrize("budget_ms", [1e-6])
def test_time_budget_overrun_is_a_counted_fault(budget_ms):
    traj = circle(duration=5.0)
    ctrl = MpcController(NominalModel(AF, 0.05), traj, MpcSettings(time_budget_ms=budget_ms))
    log = fly(ctrl, Plant(AF, Disturbances.preset("none")), traj)
    assert ctrl.fallback_reasons["time_budget"] == len(log.t)


def test_same_training_seed_same_model():
    import torch

    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.learning.knode_train import KnodeTrainConfig, train_knode
    from rampnet.learning.pinn_train import TrainConfig, train_pinn

    data = synthetic_dataset(300, 0.05, AF, seed=1)
    cfg = TrainConfig.preset("quick", n_points=400, hidden=(16, 16), max_epochs=15,
                             progress=False, seed=2)
    a, b = (train_pinn(cfg, AF, data).net.state_dict() for _ in range(2))
    assert all(torch.equal(a[k], b[k]) for k in a)
    c = train_pinn(TrainConfig.preset("quick", n_points=400, hidden=(16, 16), max_epochs=15,
                                 progress=False, seed=3), AF, data).net.state_dict()
    assert not all(torch.equal(a[k], c[k]) for k in a)
    kcfg = KnodeTrainConfig(hidden=8, max_epochs=5, patience=5, progress=False, threads=1, seed=2)
    ka, kb = (train_knode(kcfg, data).model.weights for _ in range(2))
    assert all(np.array_equal(ka[k], kb[k]) for k in ka)


def test_atomic_write_leaves_the_old_file_on_error_and_no_temp_files(tmp_path):
    from rampnet.fileio import atomic_write, atomic_write_text

    target = tmp_path / "sub" / "f.txt"
    atomic_write_text(target, "first\n")
    with pytest.raises(RuntimeError):
        with atomic_write(target, "w") as fh:
            fh.write("half")
            raise RuntimeError("killed mid-write")
    assert target.read_text() == "first\n"
    with atomic_write(target, "w", newline="") as fh:
        fh.write("a\r\nb\n")
    assert target.read_bytes() == b"a\r\nb\n"
    assert sorted(p.name for p in target.parent.iterdir()) == ["f.txt"]
