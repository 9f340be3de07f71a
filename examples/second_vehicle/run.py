"""A vehicle far from the Hummingbird, end to end: its airframe file, a flight log in a real
logger's layout, ``rampnet import``, all three learned models, every controller flown.

    python examples/second_vehicle/run.py [--out runs/second_vehicle] [--quick]

1. ``x_frame.toml``: 2.5 kg, 0.17 m arms in an X, the front-left rotor spinning clockwise,
   15 N rotors (:func:`rampnet.quadrotor.load_airframe`; ``--airframe FILE`` flies another).
2. ``log.csv``: training flights of that vehicle on a disturbed plant it does not know
   (:data:`PLANT`: rotor and parasitic drag, a steady wind, two weaker motors, thrust noise),
   flown by a nominal MPC with thrust excitation at 20 Hz and logged at 100 Hz the way a
   flight controller logs: motor commands ``m0..m3`` in [0, 1] (thrust = 0.92 T_max c^2, a
   battery below full charge), quaternions ``q0..q3`` in ``[x, y, z, w]`` order, and a clock
   that runs 0.1 % fast with 0.2 ms of jitter.
3. ``rampnet import --airframe x_frame.toml --quat-order xyzw`` resamples the log onto the
   0.05 s grid, fits the thrust map's scale from the log's own hover, and writes D.
4. ``rampnet train pinn|knode|gp`` on D (for the dataset's airframe, all of it: an imported
   dataset), then flights of nominal, ideal, PID, RAMP-Net, KNODE and GP MPC on the same
   plant, whose thrust commands go through the fitted map as a flight stack's would (the
   rotors deliver true scale / fitted scale of each commanded thrust), on a circle and a
   lemniscate; ``results.md`` has the table of RMSE.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import logging
from pathlib import Path

import numpy as np

from rampnet.cli import main as rampnet
from rampnet.collect import ExcitedController
from rampnet.flight import fly
from rampnet.flightspec import FlightSpec, run_flight
from rampnet.quadrotor import load_airframe
from rampnet.sim import Disturbances
from rampnet.warnsummary import held_log_warnings, said_once

HERE = Path(__file__).resolve().parent
log = logging.getLogger("second_vehicle")

#: the vehicle's true plant: what the nominal model (Eq. 8 on the airframe file) does not know
PLANT = Disturbances(drag_linear=(0.35, 0.35, 0.15), drag_quadratic=(0.05, 0.05, 0.02),
                     wind_mean=(1.2, -0.6, 0.0), motor_efficiency=(1.0, 0.94, 1.0, 0.96),
                     thrust_noise_std=0.15)
PLANT_LABEL = "x-frame-outdoors"
#: the logger's truth: thrust = THRUST_SCALE * T_max * command^2
THRUST_SCALE = 0.92
CLOCK_DRIFT, CLOCK_JITTER_S = 1e-3, 2e-4
LOG_RATE, CONTROL_RATE = 100.0, 20.0
#: what the checks say of these logs by their design, with why: the logger's clock runs
#: CLOCK_DRIFT fast, so the 0.05 s steps of the import slide across the held commands
EXPECTED = {"the thrusts change inside a step":
            f"expected of these logs (their clock runs {100 * CLOCK_DRIFT:g} % fast, so the "
            "dataset's steps slide across the commands the controller held)"}


@contextlib.contextmanager
def said_at_the_end(kind: str, rows: list):
    """Hold the warnings rampnet logs during one step (an import, a training, a flight) and
    keep them as a row of ``rows``: :func:`say_warnings` says each distinct one once."""
    with held_log_warnings() as held:
        yield
    rows.append({"kind": kind, "warnings": held.to_dict(), "warning_text": held.examples})


def say_warnings(rows: list) -> None:
    """Each distinct warning of the steps once, with its count of steps; those the logs'
    design causes (:data:`EXPECTED`) as information, with why."""
    def of(keep):
        return [{**r, "warnings": {k: n for k, n in r["warnings"].items()
                                   if keep(r["warning_text"].get(k, ""))}} for r in rows]

    for needle, why in EXPECTED.items():
        text = said_once(of(lambda t, needle=needle: needle in t), "the steps", None)
        if text:
            log.info("%s: %s", why, text)
    text = said_once(of(lambda t: not any(needle in t for needle in EXPECTED)), "the steps",
                     None)
    if text:
        log.warning("%s", text)


class HeldCommands:
    """A controller run at ``CONTROL_RATE`` inside a ``LOG_RATE`` loop: its command is held for
    LOG_RATE / CONTROL_RATE log rows, as a flight controller's outer loop would."""

    def __init__(self, controller, every: int) -> None:
        self.controller, self.every, self.k, self.u = controller, every, 0, None

    def reset(self) -> None:
        self.controller.reset()
        self.k, self.u = 0, None

    def describe(self) -> dict:
        return {**self.controller.describe(), "held_for_rows": self.every}

    @property
    def last_fallback(self) -> int:
        return self.controller.last_fallback

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        if self.k % self.every == 0:
            self.u = self.controller(t, x)
        self.k += 1
        return self.u


def write_logger_csv(path: Path, airframe, flight, seed: int = 0) -> int:
    """Fly one training ``flight`` ((radius, speed, duration)) and write it as a CSV in a
    logger's layout (module docstring); returns the number of rows."""
    rng = np.random.default_rng(seed)
    radius, speed, duration = flight
    spec = FlightSpec(controller="nominal-mpc", radius=radius, speed=speed, duration=duration,
                      seed=seed + 100, control_rate=LOG_RATE, airframe=airframe.to_dict(),
                      disturbances=PLANT_LABEL, plant=PLANT.to_dict())
    built = spec.build()
    excited = ExcitedController(built.controller, 0.6, airframe.max_thrusts, seed)
    every = int(round(LOG_RATE / CONTROL_RATE))
    log_ = fly(HeldCommands(excited, every), built.plant, built.trajectory,
               control_rate=LOG_RATE)
    u = np.clip(log_.u, 0.0, airframe.max_thrusts)
    command = np.sqrt(u / (THRUST_SCALE * airframe.max_thrusts))  # the logger's motor command
    x = log_.x
    t = log_.t * (1.0 + CLOCK_DRIFT) + rng.normal(0.0, CLOCK_JITTER_S, len(log_.t))
    table = np.column_stack([t, x[:, 0:3], x[:, [4, 5, 6, 3]], x[:, 7:10], x[:, 10:13],
                             command])
    header = "t,px,py,pz,q0,q1,q2,q3,vx,vy,vz,wx,wy,wz,m0,m1,m2,m3"
    np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.9g")
    return len(table)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("runs/second_vehicle"))
    p.add_argument("--quick", action="store_true", help="fewer, shorter flights (a smoke run)")
    p.add_argument("--preset", default="quick", help="training preset of the three models")
    p.add_argument("--airframe", type=Path, default=HERE / "x_frame.toml",
                   help="the vehicle's airframe file (default: x_frame.toml beside this file)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    frame_file = args.airframe
    airframe = load_airframe(frame_file)
    speeds = (1.0, 2.0) if args.quick else (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
    radii = (3.0,) if args.quick else (3.0, 4.0)
    flights = [(r, v, 12.0 if args.quick else 25.0) for r in radii for v in speeds]

    # one CSV per flight, as a logger writes them (a gap inside one log is refused)
    datasets, steps = [], []  # steps: the warnings of each step, said once at the end
    for i, flight in enumerate(flights):
        csv = out / f"log_{i}.csv"
        n = write_logger_csv(csv, airframe, flight, seed=i)
        part = out / f"D_{i}.npz"
        with said_at_the_end("import", steps):
            code = rampnet(["import", "--csv", str(csv), "--dt", "0.05", "--airframe",
                            str(frame_file), "--quat-order", "xyzw", "--out", str(part)])
        if code != 0:
            raise SystemExit(f"rampnet import failed on {csv} (exit {code})")
        log.info("log %s: %d rows at %g Hz -> %s", csv.name, n, LOG_RATE, part.name)
        datasets.append(part)
    from rampnet.learning.dataset import TransitionDataset

    data = TransitionDataset.concatenate([TransitionDataset.load(d) for d in datasets])
    # the flight stack turns the MPC's thrusts into motor commands with the map fitted from
    # the logs (scale s_fit), the motors answer with the true map (THRUST_SCALE): the rotors
    # deliver THRUST_SCALE / s_fit of each commanded thrust, on top of their efficiencies
    fits = [f["thrust_map"]["scale"] for f in data.flights if f.get("thrust_map")]
    s_fit = float(np.mean(fits))
    flown = Disturbances.from_dict({**PLANT.to_dict(), "motor_efficiency": [
        e * THRUST_SCALE / s_fit for e in PLANT.motor_efficiency]})
    log.info("thrust map: fitted scale %.4f (true %.4f) over %d logs", s_fit, THRUST_SCALE,
             len(fits))
    data_path = data.save(out / "D.npz")
    log.info("D: %d transitions of %d flights, airframe %s", len(data), len(datasets),
             data.airframe.name)

    models = {}
    for kind, controller in (("pinn", "ramp-net"), ("knode", "knode-mpc"), ("gp", "gp-mpc")):
        model = out / f"{kind}.safetensors"
        # behind the airframe's rotor lag, if it has one (docs/actuator.md; none: a no-op)
        with said_at_the_end("train", steps):
            code = rampnet(["train", kind, "--data", str(data_path), "--out", str(model),
                            "--preset", args.preset, "--motor-time-constant", "airframe"])
        if code != 0:
            raise SystemExit(f"rampnet train {kind} failed (exit {code})")
        models[controller] = model

    results = []
    refs = [("circle", 3.0, 2.0), ("lemniscate", 3.0, 2.0)]
    for trajectory, radius, speed in refs:
        for controller in ("nominal-mpc", "ideal-mpc", "pid", "ramp-net", "knode-mpc",
                           "gp-mpc"):
            # the nominal MPC with the learned models' knowledge of the lag (the airframe's)
            lag = airframe.motor_time_constant if controller == "nominal-mpc" else 0.0
            spec = FlightSpec(controller=controller, trajectory=trajectory, radius=radius,
                              speed=speed, duration=20.0, seed=7,
                              model_file=str(models[controller]) if controller in models else None,
                              airframe=airframe.to_dict(), disturbances=PLANT_LABEL,
                              plant=flown.to_dict(),
                              mpc={"motor_time_constant": lag} if lag else None)
            with said_at_the_end("fly", steps):
                res = run_flight(spec, out / "flights" / f"{trajectory}-{controller}",
                                 plot=False)
            s = res.summary
            results.append({"trajectory": trajectory, "controller": controller,
                            "rmse": s["rmse"], "status": s["status"], "failures": s["failures"]})
            log.info("%-10s %-12s RMSE %.4f m (%s)", trajectory, controller, s["rmse"],
                     s["status"])
    say_warnings(steps)
    nominal = {r["trajectory"]: r["rmse"] for r in results if r["controller"] == "nominal-mpc"}
    lines = [f"# Second vehicle: {airframe.name}", "",
             f"{len(data)} transitions from {len(datasets)} imported logs; plant "
             f"{PLANT_LABEL} (`examples/second_vehicle/run.py`, PLANT) flown through the "
             f"thrust map fitted from the logs (scale {s_fit:.4f}, true {THRUST_SCALE}); "
             f"training preset {args.preset}.", "",
             "| reference | controller | RMSE m | % of nominal | status |", "|---|---|---|---|---|"]
    for r in results:
        pct = 100.0 * r["rmse"] / nominal[r["trajectory"]]
        lines.append(f"| {r['trajectory']} | {r['controller']} | {r['rmse']:.4f} | {pct:.0f} | "
                     f"{r['status']} |")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    print("\n".join(lines))  # noqa: T201 - the example's output
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
