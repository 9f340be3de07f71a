"""Collect the transition dataset D by flying the disturbed plant (``rampnet collect``).

Each training flight is a nominal MPC tracking a circle (paper: radii 3 m and 4 m) at one of
several speeds covering the evaluation range (0.5-1.75 m/s), with Gaussian excitation added
to the thrust commands so the data also span inputs away from the tracking feed-forward.
The controller runs at 1/T (T = the model step, 0.05 s), so each command is held for exactly
one model step and every consecutive pair of logged states is a transition
``(x_k, u_k) -> x_{k+1}`` of the true plant over T.

Any plant that satisfies :class:`rampnet.sim.PlantProtocol` can stand in for rampnet's
own: ``collect(config, plant_factory=lambda seed: MyPlant(seed=seed))``, or from the CLI
``rampnet collect --plant mymod:make_plant``.
"""
from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass

import numpy as np

from rampnet.errors import ConfigError, check_seed
from rampnet.learning.dataset import TransitionDataset
from rampnet.progress import track
from rampnet.flightspec import FlightSpec, MAX_EXTENT_M, MAX_SPEED, resolve_values
from rampnet.trajectories import trajectory_factory, trajectory_parameters
from rampnet.quadrotor.params import Airframe
from rampnet.sim import PlantProtocol

log = logging.getLogger(__name__)


#: the largest excitation std, as a share of the weakest rotor's max thrust: beyond it most
#: excited commands clip at 0 or T_max (the data no longer span what was commanded)
EXCITATION_MAX_SHARE = 0.5

#: named datasets: overrides of :class:`CollectConfig` (``rampnet collect --dataset NAME``)
DATASETS: dict[str, dict] = {
    # the paper's D: circles r = 3, 4 m at the Fig. 5 speeds
    "D": {},
    # D's circles also flown at Fig. 6's feasible evaluation speeds (2.5, 5, 7.5 m/s)
    "D-wide": {"speeds": (0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.5, 5.0, 7.5)},
}


@dataclass(frozen=True)
class CollectConfig:
    """Training flights of dataset D (units: m, m/s, N, s).

    ``airframe`` (an ``Airframe.to_dict()``; None: the Hummingbird) and ``plant`` (a
    ``Disturbances.to_dict()``; None: the preset named ``disturbances``, then only a label)
    are resolved to full values when the config is made, so a sweep's collect task is keyed
    by what flies. ``horizon`` / ``N`` set the MPC and the model step T = horizon / N.
    """

    trajectory: str = "circle"
    radii: tuple[float, ...] = (3.0, 4.0)
    speeds: tuple[float, ...] = (0.5, 0.75, 1.0, 1.25, 1.5, 1.75)
    disturbances: str = "paper"
    excitation_std: float = 0.25
    height: float = 1.0
    seed: int = 0
    horizon: float = 1.0
    N: int = 20
    backend: str = "auto"
    trajectory_seed: int | None = None
    airframe: dict | None = None
    plant: dict | None = None

    def __post_init__(self) -> None:
        trajectory_factory(self.trajectory)  # a known name or an importable spec
        if self.trajectory_seed is not None:
            if (isinstance(self.trajectory_seed, bool) or not isinstance(self.trajectory_seed, int)
                    or self.trajectory_seed < 0):
                raise ConfigError("trajectory_seed", self.trajectory_seed,
                                  "None or an integer >= 0")
            if "seed" not in trajectory_parameters(self.trajectory)[0]:
                raise ConfigError("trajectory_seed", self.trajectory_seed,
                                  f"None: trajectory {self.trajectory!r} takes no seed")
        values = resolve_values({"disturbances": self.disturbances, "plant": self.plant,
                                 "airframe": self.airframe})
        object.__setattr__(self, "airframe", values["airframe"])
        object.__setattr__(self, "plant", values["plant"])

        for name, top, unit in (("radii", MAX_EXTENT_M, "m"), ("speeds", MAX_SPEED, "m/s")):
            values = tuple(getattr(self, name))
            if not values or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                     and 0 < v <= top for v in values):  # nan fails too
                raise ConfigError(name, values, f"one or more numbers in (0, {top:g}] {unit}")
            object.__setattr__(self, name, tuple(float(v) for v in values))

        if not (isinstance(self.height, (int, float)) and math.isfinite(self.height)
                and 0 < self.height <= MAX_EXTENT_M):
            raise ConfigError("height", self.height, f"a hover height in (0, {MAX_EXTENT_M:g}] m")
        check_seed("seed", self.seed)
        from rampnet.control.settings import MpcSettings

        MpcSettings(horizon=self.horizon, N=self.N, backend=self.backend)  # their bounds
        self.check_flights(self.airframe)

    def check_flights(self, airframe: dict) -> None:
        """Refuse (ConfigError) settings that would not give training data on ``airframe``
        (an ``Airframe.to_dict()``), before any flight: the excitation beyond
        :data:`EXCITATION_MAX_SHARE` of the weakest rotor's thrust (most commands would clip
        at 0 or T_max), and a grid flight whose spec is refused (horizon, nodes, backend, ...:
        :class:`~rampnet.flightspec.FlightSpec`'s bounds) or whose reference the airframe
        cannot fly (:func:`~rampnet.trajectories.check_feasibility`: it would crash)."""
        from rampnet.quadrotor.params import Airframe

        frame = Airframe.from_dict(airframe)
        top = EXCITATION_MAX_SHARE * float(min(frame.max_thrusts))
        if (isinstance(self.excitation_std, bool)
                or not isinstance(self.excitation_std, (int, float))
                or not 0 <= self.excitation_std <= top):  # nan fails too
            raise ConfigError("excitation_std", self.excitation_std,
                              f"a thrust std in [0, {top:.3g}] N ({EXCITATION_MAX_SHARE:g} x the "
                              f"{frame.name}'s weakest rotor, {min(frame.max_thrusts):.3g} N)")
        for i, (radius, speed) in enumerate(self.grid):
            feasible, message = _reference_feasibility(self.flight_spec(i, radius, speed,
                                                                        airframe))
            if not feasible:
                raise ConfigError("radii, speeds", f"radius {radius:g} m at {speed:g} m/s",
                                  f"training flights the {frame.name} can fly ({message})")

    @property
    def grid(self) -> list[tuple[float, float]]:
        """The training flights' (radius, speed), radii outer, speeds inner."""
        return [(r, v) for r in self.radii for v in self.speeds]

    def flight_spec(self, i: int, radius: float, speed: float, airframe: dict):
        """The :class:`~rampnet.flightspec.FlightSpec` of grid flight ``i`` on ``airframe``."""
        base_seed = (self.trajectory_seed if self.trajectory_seed is not None
                     else _default_seed(self.trajectory))
        return FlightSpec(
            controller="nominal-mpc", trajectory=self.trajectory, radius=radius, speed=speed,
            height=self.height,
            seed=self.seed + 1000 + i, control_rate=1.0 / self.dt, horizon=self.horizon,
            N=self.N, backend=self.backend, disturbances=self.disturbances,
            plant=self.plant, airframe=airframe, allow_infeasible=True,
            trajectory_seed=None if base_seed is None else base_seed + i)

    @classmethod
    def named(cls, name: str, **overrides) -> "CollectConfig":
        """The named dataset ``name`` of :data:`DATASETS`, with field overrides."""
        if name not in DATASETS:
            raise ConfigError("dataset", name, f"one of {', '.join(DATASETS)}")
        return cls(**{**DATASETS[name], **overrides})

    @property
    def dt(self) -> float:
        return self.horizon / self.N

    def to_dict(self) -> dict:
        """The settings; ``trajectory_seed`` only when set (so the keys of sweeps stored before
        it existed still match)."""
        d = asdict(self)
        if d["trajectory_seed"] is None:
            del d["trajectory_seed"]
        return d


def _reference_feasibility(spec) -> tuple[bool, str]:
    """(feasible, message) of ``spec``'s reference on its airframe
    (:func:`~rampnet.trajectories.check_feasibility`), remembered by what the reference is
    made of: a plan checks the same training flights for every seed and plant."""
    import json

    from rampnet.trajectories import trajectory_parameters

    seeded = "seed" in trajectory_parameters(spec.trajectory)[0]
    made_of = {k: getattr(spec, k) for k in ("trajectory", "speed", "height", "radius",
                                             "duration", "trajectory_params")}
    made_of.update(seed=spec.reference_seed() if seeded else None,
                   airframe=spec.airframe_value.to_dict())
    return _feasibility_of(spec, json.dumps(made_of, sort_keys=True, default=str))


_FEASIBILITY: dict[str, tuple[bool, str]] = {}


def _feasibility_of(spec, key: str) -> tuple[bool, str]:
    if key not in _FEASIBILITY:
        if len(_FEASIBILITY) >= 4096:
            _FEASIBILITY.clear()
        # sampled every 0.02 s (a flight's check: 0.01 s): the ramped references are smooth,
        # and a plan checks dozens of training flights
        feas = spec.feasibility(dt=0.02)
        _FEASIBILITY[key] = (feas.feasible, feas.message)
    return _FEASIBILITY[key]


class ExcitedController:
    """Wraps a controller, adding seeded Gaussian noise to its thrusts (clipped to [0, T_max]).

    Args:
        controller: a :class:`rampnet.control.ControllerProtocol` (an
            :class:`rampnet.control.MpcController`, a PID, ...).
        std: standard deviation of the added noise per rotor, N (drawn anew at every call).
        max_thrust: clip limit per rotor, N (``airframe.max_thrusts``, (4,) or a scalar).
        seed: seed of the noise (``reset`` does not restart it: a flight's calls are one stream).
    """

    def __init__(self, controller, std: float, max_thrust: float, seed: int) -> None:
        self.controller, self.std, self.max_thrust = controller, std, max_thrust
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        self.controller.reset()

    def describe(self) -> dict:
        return {**self.controller.describe(), "excitation_std": self.std}

    @property
    def last_fallback(self) -> int:
        return self.controller.last_fallback

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        u = self.controller(t, x) + self.rng.normal(0.0, self.std, 4)
        return np.clip(u, 0.0, self.max_thrust)


def default_plant_factory(config: CollectConfig):
    """``seed -> Plant``: rampnet's plant of ``config.airframe`` and ``config.plant``, 500 Hz."""
    # the plant's module imports casadi: only a run that flies pays
    from rampnet.sim import Disturbances, Plant

    airframe = Airframe.from_dict(config.airframe)
    disturbances = Disturbances.from_dict(config.plant)
    return lambda seed: Plant(airframe, disturbances, seed=seed)


def _default_seed(trajectory: str) -> int | None:
    """The ``seed`` default of a seeded reference's factory (None when it takes none)."""
    import inspect

    param = inspect.signature(trajectory_factory(trajectory)).parameters.get("seed")
    return None if param is None or param.default is inspect.Parameter.empty else param.default


def collect(config: CollectConfig = CollectConfig(), progress: bool = False,
            plant_factory=None) -> TransitionDataset:
    """Fly every (radius, speed) of ``config`` and return all transitions over T.

    Flight i of the grid (radii outer, speeds inner) flies a nominal MPC on
    ``plant.airframe`` with excitation seeded ``config.seed + i`` on the plant
    ``plant_factory(config.seed + 1000 + i)``; a seeded reference gets seed
    ``config.trajectory_seed + i`` (None: the factory's own default).

    Args:
        plant_factory: ``seed (int) -> plant`` satisfying :class:`rampnet.sim.PlantProtocol`
            (default: :func:`default_plant_factory`, rampnet's plant with
            ``config.disturbances``; with your own, ``config.disturbances`` is unused and the
            dataset's meta says ``"plant": "custom"``).
    """
    # the closed loop imports casadi: only a run that flies pays
    from rampnet.flight import fly

    custom = plant_factory is not None
    plant_factory = plant_factory if custom else default_plant_factory(config)
    grid = config.grid
    parts, flights = [], []
    airframe = None
    for i, (radius, speed) in track(enumerate(grid), progress, "collect", "flight",
                                    total=len(grid)):
        plant = plant_factory(config.seed + 1000 + i)
        if not isinstance(plant, PlantProtocol):
            raise ConfigError("plant_factory", plant_factory, "a function seed -> plant with "
                              "reset(x0), step(u, duration), x and airframe (PlantProtocol)")
        if airframe is None:
            airframe = plant.airframe
            if airframe.to_dict() != config.airframe:  # a plant's own vehicle: checked on it
                config.check_flights(airframe.to_dict())
        elif plant.airframe != airframe:
            raise ConfigError("plant_factory", plant_factory, "plants of one airframe")
        built = config.flight_spec(i, radius, speed, airframe.to_dict()).build(plant=plant)
        controller = ExcitedController(built.controller, config.excitation_std,
                                       airframe.max_thrusts, config.seed + i)
        flight = fly(controller, plant, built.trajectory, control_rate=1.0 / config.dt)
        if flight.status != "ok":
            log.warning("training flight r=%g v=%g %s (%s); keeping the %d steps before it",
                        radius, speed, flight.status, flight.event, len(flight.t))
        n = len(flight.t) - 1
        if n < 1:
            continue
        parts.append(TransitionDataset(flight.x[:-1], flight.u[:-1], flight.x[1:], config.dt,
                                       airframe))
        flights.append({"radius": radius, "speed": speed, "transitions": n,
                        "status": flight.status, "failures": flight.failures})
    if not parts:
        raise ConfigError("collect", config.to_dict(), "settings that give at least one transition")
    data = TransitionDataset.concatenate(parts)
    data.meta = {"collect": config.to_dict(), "flights": flights}
    if custom:
        data.meta["plant"] = "custom"
        data.meta["plant_type"] = f"{type(plant).__module__}.{type(plant).__qualname__}"
    else:
        data.meta["disturbance_config"] = config.plant
    return data
