"""Bring your own plant: collect dataset D on it, train RAMP-Net, KNODE and GP, fly them all.

The plant below is not rampnet's: it is the paper's rigid body (Eq. 8) plus a quadratic drag
law of its own and a little thrust noise, in a few lines. Anything with ``reset(x0)``,
``step(u, duration) -> x``, ``x`` and ``airframe`` works (``rampnet.sim.PlantProtocol``).

    python examples/own_plant.py [--out runs/own-plant] [--preset quick]

Small on purpose (one circle radius, two speeds in D; quick training presets): a few minutes
on a laptop. Prints one row per controller, flown on the user's plant.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from rampnet.flight import fly
from rampnet.collect import CollectConfig, collect
from rampnet.metrics import flight_metrics
from rampnet.quadrotor import hummingbird, nominal_ode
from rampnet.registry import make_controller, train
from rampnet.sim import PlantProtocol
from rampnet.trajectories import circle


class QuadraticDragPlant:
    """Eq. (8) + drag -c |v| v (world velocity, c in kg/m) + thrust noise (std N), RK4 at 500 Hz.

    State x (13): p (world, m), q ([w, x, y, z], body to world), v (world, m/s), w (body,
    rad/s); u (4): rotor thrusts in N.
    """

    def __init__(self, seed: int = 0, drag: float = 0.12, noise_std: float = 0.05,
                 sim_rate: float = 500.0) -> None:
        self.airframe = hummingbird()
        self.drag, self.noise_std, self.h = drag, noise_std, 1.0 / sim_rate
        self.rng = np.random.default_rng(seed)
        self.x = np.array([0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0], dtype=float)

    def f(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        d = nominal_ode(x, u, self.airframe)
        v = x[7:10]
        d[7:10] -= self.drag / self.airframe.mass * np.linalg.norm(v) * v
        return d

    def reset(self, x0: np.ndarray) -> None:
        self.x = np.array(x0, dtype=float)

    def step(self, u: np.ndarray, duration: float) -> np.ndarray:
        t_max = self.airframe.max_thrust
        u = np.clip(np.clip(u, 0, t_max) + self.rng.normal(0, self.noise_std, 4), 0, t_max)
        h = self.h
        for _ in range(int(round(duration / h))):  # RK4, thrusts held over the call
            x = self.x
            k1 = self.f(x, u)
            k2 = self.f(x + 0.5 * h * k1, u)
            k3 = self.f(x + 0.5 * h * k2, u)
            k4 = self.f(x + h * k3, u)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            x[3:7] /= np.linalg.norm(x[3:7])
            self.x = x
        return self.x.copy()


def say(line: str) -> None:
    """The example's output (a table for the reader, not logging)."""
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="folder for D and the models (default: a "
                                                 "temporary folder)")
    parser.add_argument("--preset", default="quick", help="training preset (quick, paper)")
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="rampnet-own-plant-"))
    out.mkdir(parents=True, exist_ok=True)
    assert isinstance(QuadraticDragPlant(), PlantProtocol)

    # 1. dataset D on the user's plant (flight i gets plant seed 1000 + i)
    config = CollectConfig(radii=(3.0,), speeds=(1.0, 1.75))
    data = collect(config, plant_factory=lambda seed: QuadraticDragPlant(seed=seed))
    data_path = data.save(out / "D.npz")
    say(f"D: {len(data)} transitions over T = {data.dt:g} s -> {data_path}")

    # 2. the three learned models, quick presets
    models = {}
    for controller, kind in (("ramp-net", "pinn"), ("knode-mpc", "knode"), ("gp-mpc", "gp")):
        trained = train(kind, data_path, out / f"{kind}.safetensors", preset=args.preset,
                        threads=1)
        say(trained.line)
        models[controller] = trained.path

    # 3. fly each controller on the user's plant, same reference, same plant seed
    trajectory = circle(radius=3.0, speed=1.5)
    rows = []
    for name in ("nominal-mpc", "ramp-net", "knode-mpc", "gp-mpc"):
        controller = make_controller(name, hummingbird(), trajectory,
                                     model_file=models.get(name))
        log = fly(controller, QuadraticDragPlant(seed=7), trajectory)
        rows.append({"controller": name, **flight_metrics(log), "status": log.status})
    say(f"\n{'controller':>12}  {'RMSE m':>8}  {'% nominal':>9}  {'solve ms':>8}  status")
    for r in rows:
        pct = 100 * r["rmse"] / rows[0]["rmse"]
        say(f"{r['controller']:>12}  {r['rmse']:8.4f}  {pct:9.1f}  "
              f"{r['solve_ms_median']:8.3f}  {r['status']}")
    return rows


if __name__ == "__main__":
    main()
