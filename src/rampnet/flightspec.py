"""One flight, fully described by a :class:`FlightSpec`: build everything, fly, measure, save.

The spec is the unit of every sweep: it is JSON-serialisable, and its hash names its results.
It carries *values*: the airframe, the plant's disturbances and the MPC settings are resolved
once, when the spec is made (:func:`resolve_values`), so its key changes exactly when what
flies changes; the preset name ``disturbances`` stays as the report's label.
:meth:`FlightSpec.build` is the one place a flight's controller, plant and reference are
composed (``run_flight``, ``collect``, the PID tuner, the calibration and the PID-gap study
all go through it).
"""
from __future__ import annotations

import hashlib
import json
import logging
import math
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

from rampnet.control.settings import MpcSettings
from rampnet.errors import (FLIGHT_DURATION_MAX, ConfigError, InfeasibleReferenceError, check_seed,
                            same_step)
from rampnet.fileio import atomic_write_text, json_text
from rampnet.importspec import user_factory
from rampnet.quadrotor.params import Airframe, airframe_differences, hummingbird
from rampnet.registry import make_controller, method
from rampnet.safefile import header_of, trained_lag
from rampnet.sim.disturbances import PRESETS, Disturbances
from rampnet.sim.protocol import PlantProtocol
from rampnet.trajectories import (check_feasibility, make_trajectory, trajectory_factory,
                                  trajectory_parameters)

log = logging.getLogger(__name__)

#: largest radius / hover height (m) and speed (m/s) of a flight
MAX_EXTENT_M = 1e4
MAX_SPEED = 100.0


@dataclass(frozen=True)
class FlightSpec:
    """Everything that defines one flight (units: m, m/s, s, Hz).

    ``trajectory``: a built-in or registered name
    (:func:`rampnet.trajectories.register_trajectory`) or an import spec ``"module:Class"`` /
    ``"module:function"`` of your own (imported in the process that flies; never evaluated).
    ``seed`` seeds the plant's noise; ``trajectory_seed`` seeds a seeded reference (one whose
    factory takes ``seed``, e.g. ``random``): None (the default) = the plant's ``seed``, as
    before trajectory seeds existed; given for a reference without a seed, it is refused.
    ``trajectory_params`` are extra parameters of the trajectory (e.g. an ellipse's
    ``centre`` and ``aspect``), checked against its signature.

    Values, resolved when the spec is made (:func:`resolve_values`; a spec's dict always holds
    them in full, so its key hashes what flies): ``airframe`` (an ``Airframe.to_dict()``;
    None = the Hummingbird), ``plant`` (a ``Disturbances.to_dict()``; None = the preset named
    ``disturbances``, which otherwise is only the plant's label), ``mpc`` (``MpcSettings``
    fields beyond ``horizon``, ``N`` and ``backend``, e.g. ``Q``). ``oracle_feedforward``:
    Ideal MPC tracks the oracle's reference and the PID gets the oracle's feed-forward
    (False: the nominal reference / no oracle).
    """

    controller: str = "nominal-mpc"
    trajectory: str = "circle"
    radius: float = 3.0
    speed: float = 1.0
    height: float = 1.0
    duration: float | None = None
    disturbances: str = "paper"
    seed: int = 0
    control_rate: float = 100.0
    sim_rate: float = 500.0
    horizon: float = 1.0
    N: int = 20
    backend: str = "auto"
    model_file: str | None = None
    allow_infeasible: bool = False
    trajectory_seed: int | None = None
    trajectory_params: dict | None = None
    airframe: dict | None = None
    plant: dict | None = None
    mpc: dict | None = None
    oracle_feedforward: bool = True

    def __post_init__(self) -> None:
        row = method(self.controller)  # a known controller
        trajectory_factory(self.trajectory)  # a known name or an importable spec
        check_flight_scalars(self.to_dict())
        substeps = self.sim_rate / self.control_rate
        if abs(substeps - round(substeps)) > 1e-9 * substeps or round(substeps) < 1:
            raise ConfigError("control_rate", self.control_rate,
                              f"a rate that divides sim_rate = {self.sim_rate:g} Hz (the plant "
                              f"takes whole sim steps per control step; got "
                              f"{substeps:.6g} steps)")
        if self.duration is not None and not (math.isfinite(self.duration)
                                              and 0 < self.duration <= FLIGHT_DURATION_MAX):
            raise ConfigError("duration", self.duration,
                              f"None or a time in (0, {FLIGHT_DURATION_MAX:g}] s")
        check_seed("seed", self.seed)
        if self.trajectory_seed is not None:
            check_seed("trajectory_seed", self.trajectory_seed)
        if self.trajectory_params is not None and not isinstance(self.trajectory_params, dict):
            raise ConfigError("trajectory_params", self.trajectory_params,
                              "None or a dict of the trajectory's own parameters")
        if not isinstance(self.oracle_feedforward, bool):
            raise ConfigError("oracle_feedforward", self.oracle_feedforward, "true or false")
        for name, value in resolve_values(self.to_dict()).items():
            object.__setattr__(self, name, value)
        if not row.has_model and self.adapt_method != "off":  # no option ignored
            raise ConfigError("adapt", self.adapt_method, f"off for {self.controller} (online "
                              "adaptation adapts an MPC's model; it has none)")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def for_model(cls, model_file: str | Path, controller: str, horizon: float = 1.0,
                  N: int | None = None, airframe=None, **fields) -> "FlightSpec":
        """A flight of ``controller`` with the learned model ``model_file``, following the
        model: its airframe (a given ``airframe``, an :class:`~rampnet.quadrotor.Airframe`,
        must be the one the model was made for), the N whose step ``horizon / N`` is the
        model's T (a given N must agree), and the rotor lag it was trained behind (the
        MPC's ``motor_time_constant``). ConfigError names what disagrees; ``fields``: the
        spec's other fields. A file without a model header is passed on unread (loading it
        when the flight is built says why)."""
        mpc = dict(fields.pop("mpc", None) or {})
        try:
            header = header_of(model_file)
            recorded, T = Airframe.from_dict(header["airframe"]), float(header["T"])
        except Exception:  # noqa: BLE001 - not a model file: building the flight says why
            return cls(controller=controller, model_file=str(model_file), horizon=horizon,
                       N=20 if N is None else N, mpc=mpc or None,
                       airframe=None if airframe is None else airframe.to_dict(), **fields)
        if airframe is not None:
            same_airframe(airframe, recorded, f"model {model_file}")
        N = nodes_for_step(horizon, T, N, f"the model's step ({model_file})")
        lag = trained_lag(header)
        if lag and "motor_time_constant" not in mpc:
            mpc["motor_time_constant"] = lag
        return cls(controller=controller, model_file=str(model_file), horizon=horizon, N=N,
                   airframe=recorded.to_dict(), mpc=mpc or None, **fields)

    # --- the resolved values ---------------------------------------------------------------
    @property
    def airframe_value(self):
        """The :class:`rampnet.quadrotor.Airframe` that flies (and that the model is for)."""
        return Airframe.from_dict(self.airframe)

    @property
    def disturbance_value(self):
        """The plant's :class:`rampnet.sim.Disturbances` (what Ideal MPC's oracle knows)."""
        return Disturbances.from_dict(self.plant)

    @property
    def adapt_method(self) -> str:
        """The MPC's online adaptation method (``off``, ``observer``, ...)."""
        adapt = (self.mpc or {}).get("adapt")
        return "off" if not adapt else str(adapt.get("method", "off") if isinstance(adapt, dict)
                                           else adapt)

    @property
    def settings(self):
        """The :class:`rampnet.control.MpcSettings` of an MPC controller."""
        return MpcSettings(**_settings_kwargs(self.mpc))

    def build(self, plant=None, gains=None) -> "BuiltFlight":
        """The controller, plant and reference of this flight: the one composition.

        ``plant``: a plant of your own (:class:`rampnet.sim.PlantProtocol`) instead of
        rampnet's with :attr:`disturbance_value`; ``gains``: a :class:`rampnet.control.pid.
        PidGains` for the PID instead of ``model_file``. Raises InfeasibleReferenceError
        before building a reference the airframe cannot fly, unless ``allow_infeasible``.
        """
        from rampnet.sim import Plant  # the plant's module imports casadi: only a flight pays

        airframe = self.airframe_value
        trajectory = self.build_trajectory()
        feasibility = check_feasibility(trajectory, airframe)
        if not feasibility.feasible and not self.allow_infeasible:
            raise InfeasibleReferenceError(
                feasibility.message + " (pass --allow-infeasible to fly it anyway)")
        if self.model_file is not None:
            note = thrust_limits_note(self.model_file, airframe)
            if note:
                log.warning("%s", note)
        dist = self.disturbance_value
        extra = {"gains": gains} if gains is not None else {}
        # the oracle methods know the spec's plant; oracle_feedforward=False is read by the
        # method's builder (the PID: no oracle; Ideal MPC: the nominal flatness reference)
        controller = make_controller(self.controller, airframe, trajectory, self.settings,
                                     model_file=self.model_file, oracle=dist,
                                     oracle_feedforward=self.oracle_feedforward, **extra)
        if plant is None:
            plant = Plant(airframe, dist, sim_rate=self.sim_rate, seed=self.seed)
        return BuiltFlight(controller, plant, trajectory, feasibility.feasible)

    def key(self) -> str:
        """Short stable hash of the spec (names result files; same spec -> same key)."""
        blob = json.dumps(self.to_dict(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:12]

    def reference_seed(self) -> int:
        """The seed of a seeded reference: ``trajectory_seed``, else the plant's ``seed``."""
        return self.seed if self.trajectory_seed is None else self.trajectory_seed

    def feasibility(self, dt: float = 0.01):
        """:func:`rampnet.trajectories.check_feasibility` of :meth:`build_trajectory` on
        :attr:`airframe_value`, the reference sampled every ``dt`` s."""
        return check_feasibility(self.build_trajectory(), self.airframe_value, dt=dt)

    def build_trajectory(self):
        """The reference: ``speed``, ``height``, ``radius``, ``duration`` go to the factory's
        parameters of those names (one it lacks must keep FlightSpec's default, else
        ConfigError), ``seed`` to a factory that takes one, then ``trajectory_params``."""
        named, any_kw = trajectory_parameters(self.trajectory)
        params = {}
        defaults = {f.name: f.default for f in fields(FlightSpec)}
        for name in ("speed", "height", "radius", "duration"):
            value = getattr(self, name)
            if name in named or any_kw:
                params[name] = value
            elif value != defaults[name]:
                raise ConfigError(name, value, f"its default {defaults[name]!r}: trajectory "
                                  f"{self.trajectory!r} has no parameter {name!r}")
        if "seed" in named:
            params["seed"] = self.reference_seed()
        elif self.trajectory_seed is not None:
            raise ConfigError("trajectory_seed", self.trajectory_seed,
                              f"None: trajectory {self.trajectory!r} takes no seed")
        return make_trajectory(self.trajectory, **{**params, **(self.trajectory_params or {})})


@dataclass
class BuiltFlight:
    """What :meth:`FlightSpec.build` composes: fly it with ``rampnet.flight.fly``."""

    controller: object
    plant: object
    trajectory: object
    feasible: bool


def check_flight_scalars(spec: dict) -> None:
    """ConfigError for a number of a flight spec's dict outside its range: ``radius``,
    ``speed``, ``height``, ``control_rate``, ``sim_rate``, ``horizon`` finite and > 0, the
    extents and the speed bounded. Cheap: what a sweep checks of every flight at planning,
    before any work starts (``--overrides`` speeds [1e300] trained 4 models before every
    flight failed)."""
    for name in ("radius", "speed", "height", "control_rate", "sim_rate", "horizon"):
        value = spec.get(name)
        finite = (isinstance(value, float) and math.isfinite(value)) or (
            isinstance(value, int) and not isinstance(value, bool) and abs(value) < 10**300)
        if not (finite and value > 0):
            raise ConfigError(name, value, "a finite number > 0")
    # beyond these, float64 positions lose the mm resolution a tracking error needs
    # (--height 1e300 flew "ok" with a z error of exactly 0)
    for name, top, unit in (("radius", MAX_EXTENT_M, "m"), ("height", MAX_EXTENT_M, "m"),
                            ("speed", MAX_SPEED, "m/s")):
        if spec[name] > top:
            raise ConfigError(name, spec[name], f"a number in (0, {top:g}] {unit}")


def nodes_for_step(horizon: float, T: float, N: int | None, what: str) -> int:
    """The N with ``horizon / N == T`` (:func:`same_step`); a given N must be it."""
    if N is None:
        n = horizon / T
        if abs(n - round(n)) > 1e-9 * n or round(n) < 2:
            raise ConfigError("horizon", horizon, f"a multiple of {what} T = {T:g} s, or "
                              "give N (--nodes)")
        return int(round(n))
    if not same_step(horizon / N, T):
        raise ConfigError("N", N, f"N with horizon / N = {what} T = {T:g} s; horizon "
                          f"{horizon:g} s / N = {horizon / N:g} s")
    return int(N)


def thrust_limits_note(model_file, airframe) -> str | None:
    """The warning of :func:`rampnet.learning.thrust_map.limits_note` for the thrust map a
    model's training data were imported with (its header's ``training.thrust_map``) against
    the flight's ``airframe``; None without one (or for a file without a model header, which
    loading the model judges)."""
    # the thrust map's module: read only by a flight of a model file (start-up of the parser)
    from rampnet.learning.thrust_map import limits_note

    try:
        vehicle = (header_of(model_file).get("training") or {}).get("thrust_map")
    except Exception:  # noqa: BLE001 - not a model file: building the controller says why
        return None
    return limits_note(vehicle, airframe, f"the flights model {model_file} was trained on")


def same_airframe(given, recorded, what: str) -> None:
    """Refuse a vehicle ``given`` that is not the one ``what`` was made for, naming what
    differs (:func:`rampnet.quadrotor.params.airframe_differences`)."""
    diffs = airframe_differences(recorded, given)
    if diffs:
        raise ConfigError("airframe", given.name, f"the airframe {what} was made for "
                          f"({recorded.name!r}); it differs in " + "; ".join(diffs))


def user_plant(spec: str, seed: int, field: str = "plant"):
    """The plant of your own factory ``spec`` (an import spec ``'module:factory'`` of a
    function seed -> plant) for ``seed``; ConfigError naming ``field`` unless it is a
    :class:`rampnet.sim.PlantProtocol` (reset(x0), step(u, duration), x, airframe)."""
    plant = user_factory(spec, "plant factory", field)(seed)
    if not isinstance(plant, PlantProtocol):
        raise ConfigError(field, spec, "a factory seed -> plant with reset(x0), "
                          "step(u, duration), x and airframe (rampnet.sim.PlantProtocol)")
    return plant


def on_plant(spec: FlightSpec, plant, what: str, *, adopt: bool) -> FlightSpec:
    """``spec`` flown on a plant of your own: ``adopt`` - the flight takes the plant's
    airframe (none was chosen for it); else the spec's airframe must be the plant's
    (ConfigError ``airframe`` naming what differs; ``what`` names the plant in it)."""
    if adopt:
        return replace(spec, airframe=plant.airframe.to_dict())
    same_airframe(spec.airframe_value, plant.airframe, what)
    return spec


#: the files whose presence marks a folder as holding a flight
FLIGHT_OUTPUTS = ("summary.json", "flight.npz", "flight.png")


def default_flight_folder(spec: FlightSpec, plant: str | None = None) -> Path:
    """``runs/fly-CONTROLLER-TRAJECTORY-KEY``: KEY hashes the spec (its ``key()``, as a
    sweep's flight folders do) and a plant's import spec ``plant``, so two flights of
    different specs never share a default folder."""
    folder = spec.trajectory.replace(":", "-").replace(".", "-")[:60]
    key = spec.key() if not plant else hashlib.sha256(
        f"{spec.key()}|plant={plant}".encode()).hexdigest()[:12]
    return Path("runs") / f"fly-{spec.controller}-{folder}-{key}"


def refuse_overwrite(out: str | Path, force: bool) -> None:
    """A ConfigError (``--out``) when the folder ``out`` already holds a flight (one of
    :data:`FLIGHT_OUTPUTS`), unless ``force``: runs never overwrite runs."""
    out = Path(out)
    held = [n for n in FLIGHT_OUTPUTS if (out / n).exists()]
    if held and not force:
        raise ConfigError("--out", str(out), f"a folder without a flight ({', '.join(held)} "
                          "already there, from an earlier flight): pass --force to replace "
                          "it, or another --out")


def _settings_kwargs(mpc: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in mpc.items()}


def resolve_airframe(frame: dict | None) -> dict:
    """An airframe value in full (``Airframe.to_dict()``), from a dict of its fields or None
    (the Hummingbird, the one default of every run)."""
    return (hummingbird() if frame is None else Airframe.from_dict(dict(frame))).to_dict()


def reference_feasibility(spec: dict):
    """The feasibility of the reference of the flight spec dict ``spec`` exactly as its flight
    builds it (trajectory_seed, trajectory_params, a user's trajectory, on the spec's
    airframe); its controller and model are not looked at."""
    return FlightSpec(**{**spec, "controller": "nominal-mpc", "model_file": None}).feasibility()


def resolve_values(spec: dict) -> dict:
    """The value fields of a FlightSpec's dict, resolved: ``airframe`` (None: the Hummingbird)
    as a full :meth:`Airframe.to_dict`; ``plant`` (None: the preset named ``disturbances``) as
    a full :meth:`Disturbances.to_dict`; ``mpc`` as every :class:`MpcSettings` field, from
    ``horizon``, ``N``, ``backend`` and the given ``mpc`` entries (which must agree with them).
    ConfigError names a bad value. Idempotent."""
    label = spec.get("disturbances", "paper")
    if spec.get("plant") is None:
        if label not in PRESETS:
            raise ConfigError("disturbances", label, f"one of {', '.join(PRESETS)} (or give "
                              "the plant's values as plant=Disturbances(...).to_dict())")
        plant = Disturbances.preset(label).to_dict()
    else:
        if not isinstance(label, str) or not label.strip():
            raise ConfigError("disturbances", label, "a non-empty label for the plant")
        plant = Disturbances.from_dict(dict(spec["plant"])).to_dict()
    airframe = resolve_airframe(spec.get("airframe"))
    mpc = dict(spec.get("mpc") or {})
    for name in ("horizon", "N", "backend"):
        if name in spec:
            if name in mpc and mpc[name] != spec[name]:
                raise ConfigError(f"mpc.{name}", mpc[name], f"the spec's {name} = "
                                  f"{spec[name]!r} (give it once)")
            mpc[name] = spec[name]
    known = set(MpcSettings.__dataclass_fields__) - {"extra"}
    bad = sorted(set(mpc) - known)
    if bad:
        raise ConfigError(f"mpc.{bad[0]}", mpc[bad[0]], f"a field of MpcSettings: "
                          f"{', '.join(sorted(known))}")
    settings = MpcSettings(**_settings_kwargs(mpc)).to_dict()
    return {"airframe": airframe, "plant": plant,
            "mpc": {k: list(v) if isinstance(v, tuple) else v for k, v in settings.items()}}


@dataclass
class FlightResult:
    """What :func:`run_flight` returns.

    Attributes:
        summary: the flight's numbers (``summary.json``'s content): the spec's fields, ``key``,
            ``status``, ``rmse`` / ``dtw`` (m), ``solve_ms_*`` (ms), ``failures`` (fallback
            steps), ``wall_s`` (s), adaptation counts and change metrics where they apply.
        log: the :class:`rampnet.flightlog.FlightLog` (t, x, u, x_ref, ... per control step).
        log_path, plot_path: ``flight.npz`` / ``flight.png`` written, None when not written.
    """

    summary: dict
    log: object
    log_path: Path | None
    plot_path: Path | None

    def __repr__(self) -> str:
        """One line: controller, reference, status, RMSE, fallbacks, wall time, folder."""
        s = self.summary
        rmse = s.get("rmse")
        folder = None if self.log_path is None else Path(self.log_path).parent
        return (f"FlightResult({s.get('controller')} on {s.get('trajectory')} at "
                f"{s.get('speed')} m/s: {s.get('status')}, rmse "
                + (f"{rmse:.4g} m" if isinstance(rmse, (int, float)) else "n/a")
                + f", {s.get('failures')} fallbacks, {s.get('wall_s', float('nan')):.1f} s"
                + (f", in {folder}" if folder is not None else ", not saved") + ")")


def run_flight(spec: FlightSpec, out_dir: str | Path | None = None, progress: bool = False,
               plot: bool = True, plant=None, plant_label: str | None = None) -> FlightResult:
    """Fly ``spec``; write ``flight.npz``, ``flight.png`` and ``summary.json`` into ``out_dir``.

    ``plant``: a plant of your own (:class:`rampnet.sim.PlantProtocol`, on the spec's
    airframe) instead of rampnet's with the spec's disturbances; the log's config and the
    summary say so: their ``disturbances`` is ``plant_label`` (default ``custom: module.Class``
    of the plant) and the summary's ``plant`` (the disturbance values of rampnet's plant,
    which did not fly) is None. ``summary.json`` is strict JSON (a missing value is null,
    its reason in ``null_reasons``).
    Raises InfeasibleReferenceError before flying a reference the airframe cannot fly, unless
    ``spec.allow_infeasible``.

    Returns:
        :class:`FlightResult`: ``summary`` (the numbers of ``summary.json``: ``rmse``, ``dtw``
        in m, ``solve_ms_*``, ``failures``, ...), ``log`` (the :class:`FlightLog`), and the
        paths written (``log_path``, ``plot_path``; None without ``out_dir`` or ``plot``).
    """
    # casadi (flight) and the metrics' DTW (~0.1 s): paid by a flight, not by who plans one
    from rampnet.flight import fly
    from rampnet.metrics import change_metrics, flight_metrics

    if out_dir is not None:  # the summary marks a finished flight: written last, gone first
        (Path(out_dir) / "summary.json").unlink(missing_ok=True)
    started = time.perf_counter()
    custom = plant is not None
    built = spec.build(plant=plant)
    controller, plant, trajectory, feasible = (built.controller, built.plant, built.trajectory,
                                               built.feasible)
    source = (f"custom: {type(plant).__module__}.{type(plant).__qualname__}" if custom
              else "rampnet")
    label = (plant_label or source) if custom else spec.disturbances
    config = {"controller": spec.controller, "trajectory": trajectory.label,
              "disturbances": label, "spec": spec.to_dict(), "key": spec.key(),
              "trajectory_config": trajectory.to_dict(),
              "disturbance_config": None if custom else spec.plant,
              "plant": source, "airframe": spec.airframe,
              "feasible": feasible}
    log = fly(controller, plant, trajectory, control_rate=spec.control_rate,
              duration=spec.duration, config=config, progress=progress)
    changes = spec.disturbance_value.change_times() if not custom else []
    summary = {**spec.to_dict(), "key": spec.key(),
               **({"disturbances": label, "plant": None, "plant_source": source}
                  if custom else {}),
               "adapt": spec.adapt_method,
               **flight_metrics(log),
               **adaptation_counts(log), "feasible": feasible,
               **({"change_time": float(changes[0][0]), **change_metrics(log, changes[0][0])}
                  if changes else {}),
               "backend": getattr(getattr(controller, "backend", None), "name", ""),
               "event": log.event, "wall_s": time.perf_counter() - started}
    log_path = plot_path = None
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        log_path = log.save(out / "flight.npz")
        if plot:
            from rampnet.plots import plot_flight  # matplotlib: ~0.5 s, only to draw

            plot_path = plot_flight(log, out / "flight.png")
        atomic_write_text(out / "summary.json", json_text(summary, indent=2))
    return FlightResult(summary=summary, log=log, log_path=log_path, plot_path=plot_path)


def adaptation_counts(log) -> dict:
    """``adapt_updates``, ``adapt_resets``, ``adapt_rejected``, ``adapt_clipped`` of a flight
    with online adaptation (its safe fallbacks, counted); {} without adaptation."""
    info = (log.config.get("controller_config") or {}).get("adaptation")
    if not info:
        return {}
    c = info.get("counts", {})
    return {"adapt_updates": c.get("updates", 0), "adapt_resets": c.get("resets", 0),
            "adapt_rejected": c.get("rejected_nonfinite", 0) + c.get("rejected_gate", 0),
            "adapt_clipped": c.get("clipped", 0)}


SUMMARY_COLUMNS = (
    ("controller", "controller", "{}"), ("trajectory", "trajectory", "{}"),
    ("speed", "speed m/s", "{:.2f}"), ("disturbances", "plant", "{}"),
    ("rmse", "RMSE m", "{:.4f}"), ("dtw", "DTW", "{:.2f}"),
    ("solve_ms_median", "solve ms med", "{:.3f}"), ("solve_ms_p99", "p99", "{:.3f}"),
    ("failures", "failures", "{}"), ("wall_s", "wall s", "{:.2f}"), ("status", "status", "{}"),
)


def summary_table(rows: list[dict]) -> str:
    """Plain-text table of flight summaries."""
    header = [title for _, title, _ in SUMMARY_COLUMNS]
    body = [[fmt.format(row.get(key, "")) if row.get(key) is not None else "-"
             for key, _, fmt in SUMMARY_COLUMNS] for row in rows]
    widths = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(header)]
    line = lambda cells: "  ".join(c.rjust(w) for c, w in zip(cells, widths))  # noqa: E731
    return "\n".join([line(header), line(["-" * w for w in widths]), *map(line, body)])


def flight_notes(summary: dict) -> list[str]:
    """The lines under a flight's table (:func:`summary_table`): the plant when it is the
    user's, the adaptation's mode and counts, the tracking before and after a change of the
    plant (m, s)."""
    lines = []
    if summary.get("plant_source"):
        lines.append(f"plant: {summary['disturbances']} ({summary['plant_source']}; "
                     "not rampnet's --disturbances)")
    if summary.get("adapt", "off") != "off":
        lines.append(f"adaptation: {summary['adapt']} ({summary.get('adapt_updates', 0)} "
                     f"updates, {summary.get('adapt_resets', 0)} resets, "
                     f"{summary.get('adapt_rejected', 0)} rejected, "
                     f"{summary.get('adapt_clipped', 0)} clipped)")
    if "change_time" in summary:
        def m(key, unit="m"):
            v = summary.get(key)
            return "-" if v is None or v != v else f"{v:.4f} {unit}"
        rec = summary.get("recovery_s")
        recovered = ("not recovered by the end" if rec is None or rec != rec
                     else f"recovered {rec:.2f} s after it")
        lines.append(f"plant change at t = {summary['change_time']:g} s: RMSE before "
                     f"{m('rmse_pre_change')}, after {m('rmse_post_change')}, worst error "
                     f"{m('worst_transient')}, {recovered}")
    return lines
