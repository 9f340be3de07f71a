"""Calibrate the plant quantities the paper leaves open, on its learning-free rows only.

The paper quantifies one disturbance (a thrust-noise "std 1" of unclear unit) and states no
drag, wind, gust or motor-asymmetry sizes.  :func:`calibrate` searches them, flying **only**
Nominal MPC and Ideal MPC (learned models and the PID never enter), and picks the setting whose
Nominal-vs-Ideal numbers come closest to the paper's Table II nominal row (relative increase of
the speed-averaged RMSE over Ideal's, random / circle / lemniscate, r = 3 m; the speed-averaged
RMSE are Fig. 6's nominal and ideal curves, flown at 2.5, 5, 7.5 m/s - 10 and 12.5 m/s are
beyond the airframe's thrust).

Objective (lower is better): ``sqrt(mean_traj ln(rho_ours / (1 + r_paper))^2)`` with
``rho = nominal / ideal`` the ratio of the speed-averaged RMSE and ``r_paper`` the paper's
relative increase ``|nominal - ideal| / ideal`` (so ``1 + r_paper`` is its ratio, nominal being
worse in every paper row) - a log-ratio distance, equal for a factor too high or too low.  The
signed ratio is used rather than Table II's ``|.|``, so that an Ideal worse than Nominal does
not pass for an increase.

Search space (:data:`SPACE`): per axis a few physically plausible values (docs/calibration.md
says which and why); a setting is one value per axis, applied on top of the ``paper`` preset by
:func:`setting_disturbances`.  Search: coordinate descent over the axes from a start setting
(each axis: every value, the others held; repeated until a pass changes nothing or
``max_passes``), or the full grid (``method="grid"``).  Every flight of a setting uses the same
seeds (common random numbers), so two settings differ only by the plant.  Each evaluated
setting is appended to ``evaluations.jsonl`` in the output folder as it finishes, as the sweep's
results are (:class:`~rampnet.experiments.store.ResultStore`: checksummed, fsynced rows, a torn
tail repaired); a re-run with the same search configuration reuses them (resumable), flies
again any row that fails its checksum, and a second search on the same folder is locked out.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import logging
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from rampnet.errors import ConfigError
from rampnet.fileio import atomic_write_text, json_text
from rampnet.experiments.catalog.fig6 import PAPER_TABLE2
from rampnet.experiments.store import ROW_CHECKSUM, ResultStore, SweepLock
from rampnet.flightspec import FlightSpec, resolve_airframe
from rampnet.progress import progress as progress_of  # calibrate()'s flag is named progress
from rampnet.trajectories import TRAJECTORIES
from rampnet.sim import Disturbances

_logger = logging.getLogger(__name__)

#: paper Table II, Nominal row (relative increase over Ideal of the speed-averaged RMSE)
PAPER_NOMINAL_ROW = {k: PAPER_TABLE2["nominal-mpc"][k] for k in ("random", "circle", "lemniscate")}

#: search axes -> allowed values, in the order coordinate descent visits them (the processes
#: that set Ideal MPC's own error floor first).  ``noise``: (reading, std) of the rotor noise;
#: ``drag_scale`` multiplies the paper preset's linear and quadratic drag; ``wind_scale`` its
#: mean wind (0.6, 0.3, 0) m/s (0.67 m/s; x6 = 4.0 m/s); ``asymmetry``
#: scales the paper preset's efficiency deficits (1 - eff_i); ``gust_std`` in m/s;
#: ``voltage_std`` the relative std of the slow per-rotor voltage (efficiency) noise.
SPACE: dict[str, list] = {
    "gust_std": [0.0, 0.1, 0.3, 1.0],
    "voltage_std": [0.0, 0.02],
    "noise": [["thrust", 0.0], ["rotor-speed", 1.0], ["rotor-speed", 3.0],
              ["rotor-speed", 10.0], ["thrust", 0.1], ["thrust", 0.3], ["thrust", 1.0]],
    "drag_scale": [0.5, 1.0, 2.0],
    "wind_scale": [0.0, 1.0, 3.0, 6.0],
    "asymmetry": [0.0, 1.0, 2.0, 3.0],
}
#: the literal ``paper`` preset, as a setting (the default start of the search)
PAPER_SETTING = {"noise": ["thrust", 1.0], "gust_std": 0.3, "drag_scale": 1.0,
                 "wind_scale": 1.0, "asymmetry": 1.0, "voltage_std": 0.02}
#: allowed range of each axis (a value outside is a ConfigError)
RANGES = {"noise_thrust": (0.0, 2.0), "noise_rotor-speed": (0.0, 30.0), "gust_std": (0.0, 3.0),
          "drag_scale": (0.0, 4.0), "wind_scale": (0.0, 10.0), "asymmetry": (0.0, 4.0),
          "voltage_std": (0.0, 0.1)}
METHODS = ("coordinate", "grid")


@dataclass(frozen=True)
class CalibrationConfig:
    """What the search flies and over which values.

    Attributes:
        space: axis -> list of values (see :data:`SPACE`); every axis of :data:`SPACE` needed.
        start: the setting coordinate descent starts from (each value in ``space``).
        trajectories: which of random / circle / lemniscate enter the objective.
        speeds: max speeds in m/s (Fig. 6: 2.5 .. 12.5; above 7.5 unflyable on r = 3 m).
        radius: m.  duration: s per flight (None: the trajectory's own).
        seed: plant noise seed and random-trajectory seed of every flight.
        target: trajectory -> relative increase to match (default: the paper's nominal row).
        method: "coordinate" or "grid".  max_passes: coordinate-descent passes at most.
        backend: MPC backend ("auto", "acados", "casadi").
        airframe: the vehicle, an ``Airframe.to_dict()`` (None: the Hummingbird).
    """

    space: dict = field(default_factory=lambda: {k: list(v) for k, v in SPACE.items()})
    start: dict = field(default_factory=lambda: dict(PAPER_SETTING))
    trajectories: tuple = ("random", "circle", "lemniscate")
    speeds: tuple = (2.5, 5.0, 7.5)
    radius: float = 3.0
    duration: float | None = None
    seed: int = 0
    target: dict = field(default_factory=lambda: dict(PAPER_NOMINAL_ROW))
    method: str = "coordinate"
    max_passes: int = 2
    backend: str = "auto"
    airframe: dict | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "airframe", resolve_airframe(self.airframe))

        if not isinstance(self.space, dict) or set(self.space) != set(SPACE):
            raise ConfigError("space", sorted(self.space) if isinstance(self.space, dict)
                              else self.space, f"a mapping with exactly the axes {sorted(SPACE)}")
        for axis, values in self.space.items():
            if not isinstance(values, (list, tuple)) or not values:
                raise ConfigError(f"space.{axis}", values, "a non-empty list of values")
            for v in values:
                _check_value(axis, v)
        space = {k: [_canon(k, v) for v in vs] for k, vs in self.space.items()}
        object.__setattr__(self, "space", space)
        if not isinstance(self.start, dict) or set(self.start) != set(SPACE):
            raise ConfigError("start", self.start, f"one value per axis {sorted(SPACE)}")
        start = {k: _canon(k, v) for k, v in self.start.items()}
        for k, v in start.items():
            if v not in space[k]:
                raise ConfigError(f"start.{k}", v, f"one of space.{k} = {space[k]}")
        object.__setattr__(self, "start", start)
        trajs = tuple(self.trajectories)
        if not trajs or any(t not in TRAJECTORIES for t in trajs) or len(set(trajs)) != len(trajs):
            raise ConfigError("trajectories", self.trajectories,
                              f"distinct names among {', '.join(TRAJECTORIES)}")
        object.__setattr__(self, "trajectories", trajs)
        speeds = tuple(self.speeds)
        if not speeds or not all(_finite(v) and 0 < v <= 20 for v in speeds):
            raise ConfigError("speeds", self.speeds, "max speeds in (0, 20] m/s")
        object.__setattr__(self, "speeds", tuple(float(v) for v in speeds))
        if not (_finite(self.radius) and self.radius > 0):
            raise ConfigError("radius", self.radius, "a finite radius > 0 m")
        if self.duration is not None and not (_finite(self.duration) and self.duration > 0):
            raise ConfigError("duration", self.duration, "None or a time > 0 s")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError("seed", self.seed, "an integer >= 0")
        if not isinstance(self.target, dict) or not all(t in self.target for t in trajs):
            raise ConfigError("target", self.target, f"a relative increase for each of {trajs}")
        for t in trajs:
            if not (_finite(self.target[t]) and self.target[t] >= 0):
                raise ConfigError(f"target.{t}", self.target[t], "a finite number >= 0")
        if self.method not in METHODS:
            raise ConfigError("method", self.method, " or ".join(METHODS))
        if isinstance(self.max_passes, bool) or not isinstance(self.max_passes, int) \
                or self.max_passes < 1:
            raise ConfigError("max_passes", self.max_passes, "an integer >= 1")

    def flights_key(self) -> dict:
        """What an evaluation's numbers depend on besides the setting (names the cache)."""
        return {"trajectories": list(self.trajectories), "speeds": list(self.speeds),
                "radius": self.radius, "duration": self.duration, "seed": self.seed,
                "backend": self.backend, "ideal_reference": "oracle-flatness",
                "airframe": self.airframe}

    def to_dict(self) -> dict:
        return {"space": self.space, "start": self.start, **self.flights_key(),
                "target": self.target, "method": self.method, "max_passes": self.max_passes}


#: ``rampnet calibrate --quick``: two axes, one trajectory, one speed, short flights
def quick_config(**overrides) -> CalibrationConfig:
    space = {k: [PAPER_SETTING[k]] for k in SPACE}
    space["noise"] = [["thrust", 1.0], ["rotor-speed", 3.0]]
    space["asymmetry"] = [1.0, 3.0]
    params = dict(space=space, trajectories=("circle",), speeds=(2.5,), duration=6.0)
    params.update(overrides)
    return CalibrationConfig(**params)


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_value(axis: str, v) -> None:
    if axis == "noise":
        ok = isinstance(v, (list, tuple)) and len(v) == 2 and v[0] in ("thrust", "rotor-speed") \
            and _finite(v[1])
        if ok:
            lo, hi = RANGES[f"noise_{v[0]}"]
            ok = lo <= v[1] <= hi
        if not ok:
            raise ConfigError("space.noise", v, "[reading, std] with reading 'thrust' (std in "
                              "[0, 2] N) or 'rotor-speed' (std in [0, 30] rad/s)")
        return
    if axis not in RANGES:
        raise ConfigError("space", axis, f"an axis among {sorted(SPACE)}")
    lo, hi = RANGES[axis]
    if not (_finite(v) and lo <= v <= hi):
        raise ConfigError(f"space.{axis}", v, f"a number in [{lo:g}, {hi:g}]")


def _canon(axis: str, v):
    _check_value(axis, v)
    return [str(v[0]), float(v[1])] if axis == "noise" else float(v)


def setting_disturbances(setting: dict):
    """The :class:`rampnet.sim.Disturbances` of a setting: the ``paper`` preset with the
    setting's noise, gusts, drag scale, mean-wind scale, motor asymmetry and voltage noise."""
    s = {k: _canon(k, setting[k]) for k in SPACE}
    base = Disturbances.preset("paper")
    reading, std = s["noise"]
    wind = tuple(s["wind_scale"] * c for c in base.wind_mean)
    eff = tuple(1.0 - s["asymmetry"] * (1.0 - e) for e in base.motor_efficiency)
    return replace(base, thrust_noise_std=std, thrust_noise_reading=reading,
                   wind_gust_std=s["gust_std"], voltage_noise_std=s["voltage_std"],
                   drag_linear=tuple(k * s["drag_scale"] for k in base.drag_linear),
                   drag_quadratic=tuple(k * s["drag_scale"] for k in base.drag_quadratic),
                   wind_mean=wind, motor_efficiency=eff)


def setting_key(setting: dict, flights_key: dict) -> str:
    blob = json.dumps({"setting": {k: _canon(k, setting[k]) for k in SPACE},
                       "flights": flights_key}, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:12]


def distance(ratio: dict, target: dict, trajectories) -> float:
    """``sqrt(mean_t ln(ratio_t / (1 + target_t))^2)``: log-ratio distance between our
    nominal/ideal RMSE ratios and the paper's relative increases ``target`` (nan if a ratio is
    not a finite number > 0)."""
    terms = []
    for t in trajectories:
        r = ratio[t]
        if not (_finite(r) and r > 0):
            return float("nan")
        terms.append(math.log(r / (1.0 + target[t])) ** 2)
    return math.sqrt(sum(terms) / len(terms))


def score(rmse: dict, cfg: CalibrationConfig) -> dict:
    """``ratio`` (nominal/ideal of the speed-averaged RMSE), ``row`` (Table II's relative
    increase) and ``distance`` from the per-speed RMSE of an evaluation."""
    # the metrics (DTW) add ~80 ms: paid by a run that measures a flight
    from rampnet.metrics import relative_increase

    ratio, row = {}, {}
    for t in cfg.trajectories:
        nom = sum(rmse["nominal-mpc"][t]) / len(cfg.speeds)
        ide = sum(rmse["ideal-mpc"][t]) / len(cfg.speeds)
        ok = _finite(ide) and ide > 0 and _finite(nom)
        ratio[t] = nom / ide if ok else float("nan")
        row[t] = relative_increase(nom, ide) if ok else float("nan")
    return {"ratio": ratio, "row": row, "distance": distance(ratio, cfg.target, cfg.trajectories)}


def fly_rmse(controller: str, dist, trajectory: str, speed: float, cfg: CalibrationConfig
             ) -> float:
    """Position RMSE (m) of one flight of ``controller`` on the plant ``dist`` (nan when the
    flight did not finish)."""
    # the closed loop imports casadi: only a run that flies pays
    from rampnet.flight import fly
    from rampnet.metrics import flight_metrics

    spec = FlightSpec(controller=controller, trajectory=trajectory, speed=speed,
                      radius=cfg.radius, duration=cfg.duration, seed=cfg.seed,
                      backend=cfg.backend, disturbances="calibration", plant=dist.to_dict(),
                      airframe=cfg.airframe, allow_infeasible=True)
    built = spec.build()
    log = fly(built.controller, built.plant, built.trajectory)
    m = flight_metrics(log)
    return float(m["rmse"]) if m["status"] == "ok" else float("nan")


def evaluate(setting: dict, cfg: CalibrationConfig) -> dict:
    """Fly Nominal and Ideal MPC on every trajectory and speed of ``cfg`` on the setting's
    plant.  Returns ``rmse`` (controller -> trajectory -> per-speed list, m) and
    :func:`score`'s ``ratio``, ``row`` and ``distance`` to ``cfg.target``."""
    dist = setting_disturbances(setting)
    started = time.perf_counter()
    rmse: dict = {}
    for c in ("nominal-mpc", "ideal-mpc"):
        rmse[c] = {t: [fly_rmse(c, dist, t, v, cfg) for v in cfg.speeds]
                   for t in cfg.trajectories}
    return {"setting": {k: _canon(k, setting[k]) for k in SPACE}, "rmse": rmse,
            **score(rmse, cfg), "disturbances": dist.to_dict(), "wall_s": time.perf_counter() - started}


@dataclass
class CalibrationResult:
    best: dict                 # the chosen evaluation (setting, rmse, ratio, row, distance)
    evaluations: list[dict]    # every evaluation, in search order (cached ones included)
    config: CalibrationConfig
    wall_s: float
    flown: int                 # evaluations flown in this run (the rest came from the cache)

    def line(self) -> str:
        """One line: the settings evaluated (and flown), the wall time (s), the chosen
        setting's distance and its nominal row beside the paper's (RMSE ratios)."""
        best, cfg = self.best, self.config
        row = ", ".join(f"{t} {best['row'][t]:.2f} ({cfg.target[t]:g})"
                        for t in cfg.trajectories)
        return (f"calibrate: {len(self.evaluations)} settings ({self.flown} flown) in "
                f"{self.wall_s:.1f} s; chosen distance {best['distance']:.3f}; nominal row "
                f"(paper) {row}")


#: the search's evaluations, one checksummed row per setting (a ResultStore file)
EVALUATIONS_JSONL = "evaluations.jsonl"
#: the files :func:`calibrate` writes into its folder (checked before any work)
CALIBRATION_FILES = ("config.json", EVALUATIONS_JSONL, "calibration.json", "calibration.md")


def _load_cache(store: ResultStore) -> dict[str, dict]:
    """The evaluations already stored, by setting key; refused rows (checksum mismatch: edited
    or torn) are left out, so they are flown again."""
    return {rec["key"]: {k: v for k, v in rec.items() if k != ROW_CHECKSUM}
            for rec in store.load() if not str(rec.get("status", "")).startswith("refused")}


def _finite_distance(rec: dict) -> float:
    d = rec["distance"]
    return d if _finite(d) else float("inf")


def calibrate(cfg: CalibrationConfig | None = None, out: str | Path | None = None,
              progress: bool = False) -> CalibrationResult:
    """Run (or resume) the search of ``cfg``; write ``evaluations.jsonl``, ``calibration.json``
    and ``calibration.md`` into ``out`` (no files when ``out`` is None)."""
    cfg = cfg or CalibrationConfig()
    started = time.perf_counter()
    out_dir = Path(out) if out is not None else None
    if out_dir is None:
        return _search(cfg, None, progress, started)
    with SweepLock(out_dir, "calibration"):
        return _search(cfg, out_dir, progress, started)


def _search(cfg: CalibrationConfig, out_dir: Path | None, progress: bool, started: float
            ) -> CalibrationResult:
    cache: dict[str, dict] = {}
    store = None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        store = ResultStore(out_dir, EVALUATIONS_JSONL)
        cache = _load_cache(store)
        atomic_write_text(out_dir / "config.json", json_text(cfg.to_dict(), indent=1))
    fkey = cfg.flights_key()
    order: list[dict] = []
    flown = 0

    total = (math.prod(len(v) for v in cfg.space.values()) if cfg.method == "grid"
             else sum(len(v) for v in cfg.space.values()))
    bar = progress_of(progress, total, "calibrate", "setting")

    def run(setting: dict) -> dict:
        nonlocal flown
        key = setting_key(setting, fkey)
        rec = cache.get(key)
        if rec is None:
            rec = {"key": key, **evaluate(setting, cfg)}
            flown += 1
            cache[key] = rec
            if store is not None:
                store.append(rec)  # checksummed, fsynced; a torn tail is repaired
        else:  # same flights; the target may differ: re-score from the stored RMSE
            rec = cache[key] = {**rec, **score(rec["rmse"], cfg)}
        if all(r["key"] != key for r in order):
            order.append(rec)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(best=f"{min(map(_finite_distance, order)):.3f}")
        return rec

    if cfg.method == "grid":
        axes = list(SPACE)
        for values in itertools.product(*(cfg.space[a] for a in axes)):
            run(dict(zip(axes, values)))
        best = min(order, key=_finite_distance)
    else:
        current = dict(cfg.start)
        best = run(current)
        for n_pass in range(cfg.max_passes):
            changed = False
            for axis in SPACE:
                for value in cfg.space[axis]:
                    rec = run({**current, axis: value})
                    if _finite_distance(rec) < _finite_distance(best):
                        best, changed = rec, True
                current = dict(best["setting"])
            _logger.info("calibration pass %d: best distance %.4f", n_pass + 1, best["distance"])
            if not changed:
                break
            if bar is not None:  # the next pass may try settings the estimate left out
                bar.total = max(bar.total, bar.n + sum(len(v) for v in cfg.space.values()))
    if bar is not None:
        bar.close()
    result = CalibrationResult(best=best, evaluations=order, config=cfg,
                               wall_s=time.perf_counter() - started, flown=flown)
    if out_dir is not None:
        atomic_write_text(out_dir / "calibration.json", json_text(
            {"best": best, "config": cfg.to_dict(), "wall_s": result.wall_s,
             "evaluations": len(order), "flown": flown}, indent=1))
        atomic_write_text(out_dir / "calibration.md", result_markdown(result))
    return result


def _setting_text(s: dict) -> str:
    unit = "N" if s["noise"][0] == "thrust" else "rad/s"
    return (f"{s['noise'][0]} {s['noise'][1]:g} {unit} | {s['gust_std']:g} | "
            f"{s['drag_scale']:g} | {s['wind_scale']:g} | {s['asymmetry']:g} | "
            f"{s['voltage_std']:g}")


def result_markdown(result: CalibrationResult) -> str:
    """The search table (setting -> nominal row, distance) and the chosen setting's curves."""
    cfg = result.config
    trajs = cfg.trajectories
    head = ("| # | noise | gust m/s | drag x | wind x | asym x | volt std | "
            + " | ".join(trajs) + " | distance |")
    lines = [f"Search: {cfg.method}, {len(result.evaluations)} settings "
             f"({result.flown} flown now), {result.wall_s:.0f} s; target "
             + ", ".join(f"{t} {cfg.target[t]:g}" for t in trajs)
             + f"; speeds {', '.join(f'{v:g}' for v in cfg.speeds)} m/s, r = {cfg.radius:g} m,"
             f" seed {cfg.seed}.", "", head,
             "|" + "---|" * (8 + len(trajs))]
    for i, rec in enumerate(result.evaluations):
        mark = " **(chosen)**" if rec["key"] == result.best["key"] else ""
        lines.append(f"| {i + 1}{mark} | {_setting_text(rec['setting'])} | "
                     + " | ".join(f"{rec['row'][t]:.2f}" for t in trajs)
                     + f" | {rec['distance']:.3f} |")
    best = result.best
    lines += ["", ("Chosen setting, Fig. 6 curves (RMSE, m) and Table II nominal row "
                   "(paper in brackets):"), "",
              "| trajectory | " + " | ".join(f"nominal {v:g}" for v in cfg.speeds) + " | "
              + " | ".join(f"ideal {v:g}" for v in cfg.speeds) + " | nominal row |",
              "|" + "---|" * (2 + 2 * len(cfg.speeds))]
    for t in trajs:
        lines.append(f"| {t} | " + " | ".join(f"{v:.4f}" for v in best["rmse"]["nominal-mpc"][t])
                     + " | " + " | ".join(f"{v:.4f}" for v in best["rmse"]["ideal-mpc"][t])
                     + f" | {best['row'][t]:.2f} ({cfg.target[t]:g}) |")
    lines += ["", "Disturbances of the chosen setting:", "", "```json",
              json.dumps(best["disturbances"]), "```", ""]
    return "\n".join(lines)
