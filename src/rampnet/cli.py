"""The ``rampnet`` command line.

Exit codes: 0 success; 1 ``rampnet verify`` found tasks that a re-run would run again; 2 bad
input, an unflyable reference or an unusable environment (message on stderr, no traceback);
3 work that failed: a flight that crashed or was aborted (its log and plot are still
written), a training that did not finish by its stop rule, a sweep with failed tasks, an
unexpected internal error (one line; ``-vv`` logs the traceback); 128 + N a run stopped by
signal N (130 SIGINT, 143 SIGTERM).
"""
from __future__ import annotations

import argparse
import copy
import logging
import math
import signal
import sys
import textwrap
import threading
import time
from pathlib import Path

# every module below is read by the parser (build_parser) anyway, or adds < 3 ms to the
# start-up of every command (none of torch, scipy, casadi, matplotlib: tests/test_startup.py);
# those that cost more are imported by the command that needs them, the reason beside each
from rampnet.collect import DATASETS, CollectConfig, collect
from rampnet.errors import (FLIGHT_DURATION_MAX, MESSAGE_MAX, SEED_MAX, THREADS_MAX, ConfigError,
                            RampnetError, TrainingIncomplete, shorten)
from rampnet.experiments import SWEEP_FILES, load_results, reproduce, write_report
from rampnet.experiments.calibrate import (CALIBRATION_FILES, METHODS, CalibrationConfig, calibrate,
                                           quick_config)
from rampnet.experiments.cost import plan_table
from rampnet.experiments.executors import default_workers, verify_sweep
from rampnet.experiments.paper import (ALIASES, EXPERIMENTS, MAX_OVERRIDES_BYTES, MAX_SEEDS,
                                       MAX_TASKS, MAX_TASKS_CEILING, build_plan, check_sweep_config,
                                       make_config, read_overrides)
from rampnet.experiments.store import RESULTS_JSONL, SweepLock
from rampnet.fileio import check_no_links, json_text, read_text
from rampnet.flightspec import (FLIGHT_OUTPUTS, FlightSpec, default_flight_folder, flight_notes,
                                on_plant,
                                refuse_overwrite, run_flight, same_airframe, summary_table,
                                user_plant)
from rampnet.importspec import user_factory
from rampnet.learning.check_profiles import PROFILES, chosen_checks
from rampnet.learning.dataset import TransitionDataset
from rampnet.pathcheck import check_distinct, check_input, check_output
from rampnet.presets import describe_fields, parse_assignments, plain_text
from rampnet.quadrotor import hummingbird, load_airframe
from rampnet.quadrotor.airframe_file import airframe_mapping
from rampnet.registry import (CONTROLLERS, KINDS, MODEL_OF_CONTROLLER, controller_help, method,
                              remarks, train, train_config)
from rampnet.sim.disturbances import PRESET_NOTES, PRESETS
from rampnet.trajectories import TRAJECTORIES

# the names tests and scripts import from here: the checks before any work and the flight's
# folder rules live in the library now (rampnet.pathcheck, rampnet.flightspec,
# rampnet.experiments.paper)
__all__ = ["main", "build_parser", "configure_logging", "check_input", "check_output",
           "check_distinct", "check_solver_cache", "check_sweep_config",
           "default_flight_folder", "refuse_overwrite", "flight_notes"]

log = logging.getLogger("rampnet")

EXIT_OK, EXIT_BAD_INPUT, EXIT_CRASHED = 0, 2, 3
EXIT_WOULD_RERUN = 1  # rampnet verify: a re-run would run tasks again

#: loggers whose INFO lines every command shows (a first acados build takes ~15 s)
NOTICE_LOGGERS = ("rampnet.control.acados.build",)


# ------------------------------------------------------------------ checks before any work
def check_solver_cache(backend: str) -> str:
    """The backend to use given the acados cache folder: ``backend`` when the cache (and the
    home folder it defaults to) is writable; ``casadi`` with a warning for ``auto`` when not;
    a ConfigError for ``acados``."""
    if backend == "casadi":
        return backend
    # the acados package: read only by commands that may fly an MPC (~25 ms of start-up)
    from rampnet.control.acados import default_cache_root

    try:
        root = default_cache_root()
        check_output(root, "acados cache ($RAMPNET_CACHE or ~/.cache)", folder=True)
    except (ConfigError, RuntimeError, KeyError) as exc:  # Path.home() raises without HOME
        if backend == "acados":
            raise ConfigError("--backend", backend, f"a backend that can work here: {exc}; "
                              "set RAMPNET_CACHE to a writable folder") from None
        log.warning("the acados solver cache is not usable (%s); using the casadi backend",
                    exc)
        return "casadi"
    return backend


def _checked(name: str, convert, accept, what: str):
    """An argparse ``type``: ``convert(text)`` (int or float) if ``accept`` takes it, else an
    error that names the option and says ``what`` it must be."""
    kind = "an integer" if convert is int else "a number"

    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be {kind}, got {text!r}") from None
        if not accept(value):
            raise argparse.ArgumentTypeError(f"{name} must be {what}, got {text}")
        return value

    return parse


def _positive_float(name: str):
    return _checked(name, float, lambda v: 0 < v < float("inf"), "a finite number > 0")


def _bounded_float(name: str, top: float):
    return _checked(name, float, lambda v: 0 < v <= top, f"a number in (0, {top:g}]")


def _int_in(name: str, lo: int, hi: int):
    return _checked(name, int, lambda v: lo <= v <= hi, f"in [{lo}, {hi}]")


def _seed(name: str):
    # derived seeds stay below 2**32 (issue 14)
    return _checked(name, int, lambda v: 0 <= v <= SEED_MAX, f"in [0, {SEED_MAX}]")


def _trajectory_help() -> str:
    return (f"{', '.join(TRAJECTORIES)}, or your own as an import spec 'module:Class' / "
            "'module:function' (importable: installed or on PYTHONPATH; it gets speed, "
            "height, radius, duration and, if it takes one, seed)")


def _add_airframe_argument(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--airframe", type=Path, metavar="FILE",
                   help=f"{what}: a TOML or JSON airframe file (mass, inertia, rotor "
                        "positions or layout + arm_length, spins, thrust-to-torque ratio, "
                        "max thrust; rampnet.quadrotor.airframe_file); default the Hummingbird")


def _airframe_of(args: argparse.Namespace):
    """The Airframe of ``--airframe FILE``, or None when the option was not given."""
    if getattr(args, "airframe", None) is None:
        return None
    check_input(args.airframe, "--airframe", max_bytes=1 << 20)
    return load_airframe(args.airframe)


def _as_option(exc: ConfigError, option: str) -> ConfigError:
    """The library's refusal of a value, named as the command-line option that gave it."""
    return ConfigError(option, exc.value, exc.allowed)


def _same_airframe(given, recorded, what: str) -> None:
    """Refuse a vehicle ``given`` (--airframe) that is not the one ``what`` was made for."""
    try:
        same_airframe(given, recorded, what)
    except ConfigError as exc:
        raise _as_option(exc, "--airframe") from None


def _add_disturbances_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--disturbances", default="paper", choices=PRESETS, metavar="PRESET",
                   help="the plant: one of the presets listed below")


def _presets_epilog() -> str:
    """One line per plant preset (``--disturbances``): its name and what the plant is."""
    pad = max(map(len, PRESET_NOTES)) + 4
    lines = ["plant presets (--disturbances PRESET; docs/deviations-sim.md, the changes: "
             "docs/adaptation.md):"]
    for name, note in PRESET_NOTES.items():
        lines += textwrap.wrap(note, 100, initial_indent=f"  {name:<{pad - 2}}",
                               subsequent_indent=" " * pad, break_on_hyphens=False)
    return "\n".join(lines)


def _add_flight_arguments(p: argparse.ArgumentParser) -> None:
    _add_airframe_argument(p, "the vehicle that flies (with --model: default the model's)")
    p.add_argument("--plant", help="your own plant: an import spec 'module:factory' of a "
                                   "function seed -> plant (rampnet.sim.PlantProtocol), "
                                   "flown instead of rampnet's with --disturbances")

    p.add_argument("--controller", default="nominal-mpc", choices=CONTROLLERS, help=controller_help())
    p.add_argument("--model", type=Path, help="model file of a learned controller (ramp-net, "
                   "knode-mpc, gp-mpc: rampnet train ... --out FILE); for pid a gains JSON "
                   "(default: the committed pid_gains.json)")
    p.add_argument("--trajectory", default="circle", help=_trajectory_help())
    p.add_argument("--radius", type=_positive_float("--radius"), default=3.0, help="m")
    p.add_argument("--speed", type=_positive_float("--speed"), default=1.0, help="max speed, m/s")
    p.add_argument("--height", type=_positive_float("--height"), default=1.0, help="m")
    p.add_argument("--duration", type=_bounded_float("--duration", FLIGHT_DURATION_MAX),
                   help=f"s, at most {FLIGHT_DURATION_MAX:g} (default: the trajectory's)")
    _add_disturbances_argument(p)
    p.add_argument("--seed", type=_seed("--seed"), default=0,
                   help="seed of the plant's noise")
    p.add_argument("--trajectory-seed", type=_seed("--trajectory-seed"),
                   help="seed of a seeded reference (random): default --seed, as before; "
                        "refused for a reference without a seed")
    p.add_argument("--control-rate", type=_positive_float("--control-rate"), default=100.0, help="Hz")
    p.add_argument("--sim-rate", type=_positive_float("--sim-rate"), default=500.0, help="Hz")
    p.add_argument("--horizon", type=_positive_float("--horizon"), default=1.0, help="s")
    p.add_argument("--nodes", type=int, help="shooting intervals N (default 20, or with "
                                             "--model the N whose step is the model's T)")
    p.add_argument("--backend", default="auto", choices=("auto", "acados", "casadi"))
    p.add_argument("--allow-infeasible", action="store_true",
                   help="fly a reference that needs more thrust than the rotors give")


def _lag_seconds(text: str) -> float:
    """A rotor lag in s, [0, 1]."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (0.0 <= value <= 1.0):
        raise argparse.ArgumentTypeError(f"a time in [0, 1] s, got {text!r}")
    return value


def _lag_or_source(text: str) -> float | str:
    """A rotor lag in s, or where it comes from: 'airframe' or 'identified'."""
    return text if text in ("airframe", "identified") else _lag_seconds(text)


def _flight_spec(args: argparse.Namespace, airframe) -> FlightSpec:
    """The flight of ``rampnet fly``'s options; with a learned model's file, one that
    follows the model (its airframe, the N of its step, its rotor lag:
    :meth:`FlightSpec.for_model`), its refusals named as the options."""
    fields = dict(
        controller=args.controller, trajectory=args.trajectory, radius=args.radius,
        speed=args.speed, height=args.height, duration=args.duration,
        disturbances=args.disturbances, seed=args.seed, control_rate=args.control_rate,
        sim_rate=args.sim_rate, horizon=args.horizon, backend=args.backend,
        allow_infeasible=args.allow_infeasible, trajectory_seed=args.trajectory_seed,
        mpc={**({"adapt": args.adapt} if args.adapt != "off" else {}),
             **({"motor_time_constant": args.motor_time_constant}
                if args.motor_time_constant else {})} or None)
    if args.model is None or args.controller not in MODEL_OF_CONTROLLER:
        return FlightSpec(**fields, N=20 if args.nodes is None else args.nodes,
                          model_file=str(args.model) if args.model else None,
                          airframe=None if airframe is None else airframe.to_dict())
    try:
        return FlightSpec.for_model(args.model, N=args.nodes, airframe=airframe, **fields)
    except ConfigError as exc:
        option = {"airframe": "--airframe", "N": "--nodes", "horizon": "--horizon"}
        raise _as_option(exc, option.get(exc.field, exc.field)) from None


def _cmd_fly(args: argparse.Namespace) -> int:
    row = method(args.controller)
    if args.adapt != "off" and not row.has_model:  # no option silently ignored
        raise ConfigError("--adapt", args.adapt, f"off with --controller {args.controller} "
                          "(online adaptation adapts an MPC's model; it has none)")
    if args.model is not None and not row.takes_file:
        raise ConfigError("--model", str(args.model), f"absent with --controller "
                          f"{args.controller} (it flies no model file; --model is for "
                          f"{', '.join(MODEL_OF_CONTROLLER)} and pid's gains)")
    if args.model:
        check_input(args.model, "--model")
    if args.out is not None:
        check_output(args.out, "--out", folder=True)
    args.backend = check_solver_cache(args.backend)
    given = _airframe_of(args)
    spec = _flight_spec(args, given)
    plant = None
    if args.plant:  # the user's plant, on the flight's airframe (PlantProtocol)
        plant = user_plant(args.plant, args.seed, "--plant")
        # the flight's airframe was chosen by --airframe or the model, else it is the plant's
        chosen = given is not None or (args.model is not None
                                       and args.controller in MODEL_OF_CONTROLLER)
        try:
            spec = on_plant(spec, plant, f"plant {args.plant}", adopt=not chosen)
        except ConfigError as exc:
            raise _as_option(exc, "--airframe") from None
    out = args.out or default_flight_folder(spec, args.plant)
    check_output(out, "--out", folder=True, files=FLIGHT_OUTPUTS)
    if args.model:
        check_distinct({"--model": args.model}, {"--out": out}, {"--out": out})
    check_no_links(out, "--out")
    with SweepLock(out, "flight"):  # a second flight into --out is refused, not mixed in
        refuse_overwrite(out, args.force)
        result = run_flight(spec, out_dir=out, plant=plant,
                            plant_label=f"custom: {args.plant}" if args.plant else None,
                            progress=not args.json and sys.stderr.isatty())
    if args.json:
        sys.stdout.write(json_text(result.summary, indent=None))
    else:
        sys.stdout.write(summary_table([result.summary]) + "\n")
        for line in flight_notes(result.summary):
            sys.stdout.write(line + "\n")
        sys.stdout.write(f"log:  {result.log_path}\nplot: {result.plot_path}\n")
        sys.stdout.write("".join(f"note: {r}\n" for r in remarks([spec.controller])))
    return EXIT_CRASHED if result.summary["status"] in ("crashed", "aborted") else EXIT_OK


def _float_list(name: str):
    def parse(text: str) -> tuple[float, ...]:
        return tuple(_positive_float(name)(v) for v in text.split(",") if v.strip())

    return parse


def _cmd_collect(args: argparse.Namespace) -> int:
    check_output(args.out, "--out", folder=False)
    args.backend = check_solver_cache(args.backend)
    given = {k: v for k, v in (("radii", args.radii), ("speeds", args.speeds)) if v is not None}
    airframe = _airframe_of(args)
    config = CollectConfig.named(args.dataset, trajectory=args.trajectory, **given,
                                 disturbances=args.disturbances,
                                 excitation_std=args.excitation, seed=args.seed,
                                 backend=args.backend, trajectory_seed=args.trajectory_seed,
                                 horizon=args.horizon, N=args.nodes, height=args.height,
                                 airframe=None if airframe is None else airframe.to_dict())
    factory = None
    if args.plant:
        factory = user_factory(args.plant, "plant factory", "--plant")
    data = collect(config, progress=True, plant_factory=factory)
    path = data.save(args.out)
    sys.stdout.write(f"{len(data)} transitions over T = {config.dt:g} s from "
                     f"{len(data.meta['flights'])} flights -> {path}\n")
    return EXIT_OK


def _train_settings(args: argparse.Namespace) -> tuple[dict, dict]:
    """(train() keywords, config fields) from --seed/--threads and the --set assignments."""
    cls, _ = train_config(args.kind)
    sets = parse_assignments(cls, args.set or [])
    keywords = {"seed": 0 if args.seed is None else args.seed, "threads": args.threads,
                "progress": True}
    for name in ("seed", "threads", "progress"):
        if name in sets:
            flag = getattr(args, name, None)
            if flag is not None and flag != sets[name]:
                raise ConfigError(f"--set {name}", sets[name], f"the value of --{name} "
                                  f"({flag}), or only one of them")
            keywords[name] = sets.pop(name)
    # validated here, before the data is read: an unknown field or bad value stops at once
    cls.preset(args.preset, **sets, **({"seed": keywords["seed"]}))
    return keywords, sets


def _cmd_train(args: argparse.Namespace) -> int:
    check_input(args.data, "--data")
    check_output(args.out, "--out", folder=False)
    from rampnet.learning.loop import partial_path  # imports torch: only train pays it

    outputs = {"--out": args.out,
               "--out (its loss curves)": Path(args.out).with_suffix(".loss.png"),
               "--out (its partial weights)": partial_path(args.out)}
    check_distinct({"--data": args.data}, outputs)
    for flag, path in outputs.items():  # each file it may write, before the training
        check_output(path, flag, folder=False)
    keywords, sets = _train_settings(args)
    given = _airframe_of(args)
    if given is not None:  # the model is for the dataset's vehicle: a given one must be it
        _same_airframe(given, TransitionDataset.load(args.data).airframe,
                       f"dataset {args.data}")
    checks, _ = chosen_checks(args.checks, args.check)
    trained = train(args.kind, args.data, args.out, preset=args.preset, **keywords,
                    config=sets, budget=args.budget, checks=checks,
                    motor_time_constant=args.motor_time_constant,
                    announce=lambda line: sys.stdout.write(line + "\n"))
    sys.stdout.write(f"{trained.line} -> {trained.path}\n")
    if trained.curves is not None:
        from rampnet.plots import plot_loss_curves  # matplotlib: ~0.5 s, only here

        png = Path(args.out).with_suffix(".loss.png")
        try:
            plot_loss_curves(trained.curves, png, title=f"{args.kind} training loss")
            sys.stdout.write(f"loss curves: {png}\n")
        except ValueError as exc:
            log.warning("no loss-curve plot: %s", exc)
    return EXIT_OK


def _pair(text: str | None, flag: str) -> tuple[float, float] | None:
    """``"LO,HI"`` -> (LO, HI) floats with HI > LO (None stays None)."""
    if text is None:
        return None
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(flag, text, "LO,HI (two numbers)") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
        raise ConfigError(flag, text, "LO,HI with finite HI > LO")
    return lo, hi


def _cmd_import(args: argparse.Namespace) -> int:
    # the import's modules cost ~25 ms of every command's start-up: only import pays
    from rampnet.learning.log_import import import_logs, import_notes, import_tables
    from rampnet.learning.thrust_map import load_thrust_map

    csvs, ulogs = args.csv or [], args.ulog or []
    if not csvs and not ulogs:
        raise ConfigError("import", "no log", "--csv FILE or --ulog FILE (each repeatable)")
    if csvs and ulogs:
        raise ConfigError("--ulog", "with --csv", "logs of one kind per import (import them "
                          "separately; datasets of one airframe concatenate in training)")
    for csv in csvs:
        check_input(csv, "--csv")
    for path in ulogs:
        check_input(path, "--ulog")
    if args.holdout_out is not None and not args.holdout:  # no option silently ignored
        raise ConfigError("--holdout-out", str(args.holdout_out), "given only with --holdout "
                          "KEY=VALUE (without it no flight is held out)")
    hold_out = None
    if args.holdout:
        hold_out = args.holdout_out or args.out.with_name(args.out.stem + ".holdout.npz")
        check_output(hold_out, "--holdout-out", folder=False)
    check_output(args.out, "--out", folder=False)
    inputs = {**{f"--csv {c}": c for c in csvs}, **{f"--ulog {u}": u for u in ulogs}}
    check_distinct(inputs, {"--out": args.out, "--holdout-out": hold_out})
    window = _pair(args.window, "--window")
    if csvs and window is not None:
        raise ConfigError("--window", args.window, "an option of --ulog logs (cut a CSV "
                          "before import)")
    airframe = _airframe_of(args)
    if ulogs and airframe is None:
        raise ConfigError("--airframe", None, "an airframe file with the vehicle's mass and "
                          "inertia: a PX4 log has neither (its rotor geometry, spins and thrust "
                          "coefficients come from the log's CA_ROTOR parameters where it has "
                          "them; README: Your own vehicle)")
    if airframe is None:  # a log is read against a vehicle: say which one was assumed
        airframe = hummingbird()
        log.warning("no --airframe: the logs are read as the %s's (mass %.3g kg, max thrust "
                    "%.3g N per rotor); give your vehicle's file (README: Your own vehicle)",
                    airframe.name, airframe.mass, airframe.max_thrust)
    rng = _pair(args.command_range, "--command-range")
    holdout = None
    if args.holdout:
        key, sep, value = args.holdout.partition("=")
        if not sep or not key:
            raise ConfigError("--holdout", args.holdout, "KEY=VALUE (a flight metadata field)")
        holdout = (key.strip(), value.strip())
    rules, settings = chosen_checks(args.checks or "default", args.check)
    options = dict(thrust_curve=args.thrust_curve, rules=rules, velocity=args.velocity,
                   settings=settings, holdout=holdout)
    if ulogs:
        # ulog_import: read only by an import of PX4 logs (start-up of every other command)
        from rampnet.learning.ulog_import import read_ulogs

        read = read_ulogs(ulogs, args.dt, airframe, field="--ulog", window=window,
                          command_range=rng, max_gap=args.max_gap,
                          airframe_keys=set(airframe_mapping(args.airframe)),
                          velocity=args.velocity)
        airframe = read.airframe
    if args.thrust_map is not None:
        check_input(args.thrust_map, "--thrust-map")
        options["thrust_map"] = load_thrust_map(args.thrust_map, airframe)
    # read, cleaned, resampled, and the physical checks every trainer runs, in one pass
    # over every file (a short log may still be concatenated later: no minimum count here)
    if ulogs:  # the flights are on the grid already: the clock rules have nothing to judge
        data, seen = import_tables(read.tables, args.dt, airframe, source="import", **options)
    else:
        data, seen = import_logs(csvs, args.dt, airframe, quat_order=args.quat_order,
                                 rate_frame=args.rate_frame, command_range=rng,
                                 step_tol=args.step_tol, max_gap=args.max_gap, **options)
    outputs = [(data, args.out)]
    if holdout:
        rest, held = data.split_by(*holdout)
        outputs = [(rest, args.out), (held, hold_out)]
    for line in import_notes(data):
        sys.stdout.write(line + "\n")
    for part, path in outputs:
        path = part.save(path)
        sys.stdout.write(f"{len(part)} transitions over T = {args.dt:g} s from "
                         f"{len(set(part.flight.tolist()))} flight(s) -> {path}\n")
    sys.stdout.write(f"implied step {seen['implied_step_s'] or float('nan'):.5g} s, thrust "
                     f"scale {seen['thrust_scale']:.3g}, residual accel p99 "
                     f"{seen['residual_accel_p99']:.3g} m/s^2\n")
    return EXIT_OK


def _cmd_evaluate(args: argparse.Namespace) -> int:
    # the evaluation's modules cost ~11 ms of every command's start-up: only evaluate pays
    from rampnet.evaluation import evaluate_files, write_outputs
    from rampnet.learning.evaluate import format_evaluation

    out = args.out or Path("runs") / f"evaluate-{args.data.stem}"
    check_output(out, "--out", folder=True)
    check_input(args.data, "--data")
    for m in args.model:
        check_input(m, "--model")
    check_distinct({"--data": args.data, **{f"--model {m}": m for m in args.model}},
                   {}, {"--out": out})
    check_no_links(out, "--out")
    ev, kinds = evaluate_files(args.data, args.model, args.horizon, args.by)
    js, png = write_outputs(ev, out, kinds, {"data": str(args.data),
                                             "models": [str(m) for m in args.model]})
    sys.stdout.write(f"open-loop RMSE of each state group's error norm on {args.data}: "
                     f"{ev.n_windows} windows of {ev.horizon_steps} steps of {ev.dt:g} s in "
                     f"{len(ev.flights)} flight{'s' * (len(ev.flights) != 1)}; (P %) = P % of "
                     f"nominal's. {js.name} also has every step, the mean error norm, per flight"
                     + (f" and per {args.by}" if args.by else "") + "\n")
    sys.stdout.write(format_evaluation(ev) + "\n")
    sys.stdout.write(f"json: {js}\nplot: {png}\n")
    return EXIT_OK


def _cmd_tune_pid(args: argparse.Namespace) -> int:
    from rampnet.pid_tune import tune_pid  # imports casadi: only tune-pid pays it

    check_output(args.out, "--out", folder=False)
    airframe = _airframe_of(args)
    result = tune_pid(budget=args.budget, seed=args.seed, out=args.out,
                      progress=True,
                      airframe=None if airframe is None else airframe.to_dict())
    sys.stdout.write(result.line(args.out) + "\n")
    return EXIT_OK


def _preset_list(text: str) -> tuple[str, ...]:
    names = tuple(v.strip() for v in text.split(",") if v.strip())
    bad = [n for n in names if n not in PRESETS]
    if not names or bad:
        raise argparse.ArgumentTypeError(
            f"--regimes: {bad[0] if bad else text!r} is not a plant preset; one or more of "
            + ", ".join(PRESETS))
    return names


def _print_plan(args: argparse.Namespace, overrides: dict | None) -> int:
    """``reproduce --plan``: the plan's tasks and estimated core time per experiment and kind
    (:func:`rampnet.experiments.cost.plan_table`), written to stdout; nothing runs."""
    cfg = make_config("full" if args.full else "quick", args.only, args.seeds, overrides)
    plan = build_plan(cfg, args.max_tasks)
    workers = default_workers() if args.workers is None else max(1, args.workers)
    measured, note = None, ""
    if (args.out / RESULTS_JSONL).is_file():  # a run's folder: its finished tasks beside
        measured = {r["key"]: float(r["wall_s"]) for r in load_results(args.out)
                    if r.get("status") == "ok" and isinstance(r.get("wall_s"), (int, float))}
        note = f"; measured: the finished tasks of {args.out / RESULTS_JSONL}"
    sys.stdout.write(f"plan of rampnet reproduce --{cfg['mode']} --seeds {args.seeds} "
                     f"({', '.join(cfg['experiments'])}); estimated on the 2026-12-22 "
                     f"calibration (rampnet.experiments.cost){note}:\n\n"
                     + plan_table(plan, workers, measured))
    return EXIT_OK


def _cmd_reproduce(args: argparse.Namespace) -> int:
    check_output(args.out, "--out", folder=True, files=SWEEP_FILES)
    check_no_links(args.out, "--out")
    if args.address is not None and args.executor != "ray":  # no option silently ignored
        raise ConfigError("--address", args.address, "given only with --executor ray (the "
                          f"{args.executor} executor connects to no cluster)")
    if args.report_only and not (args.out / "config.json").is_file():
        raise ConfigError("--out", str(args.out), "the folder of a sweep (it has no "
                                                  "config.json: run rampnet reproduce first)")
    if args.plan and args.report_only:
        raise ConfigError("--plan", "given", "absent with --report-only (--plan prints what "
                          "a run would do; --report-only runs nothing)")
    if not args.report_only and not args.plan:
        check_solver_cache("auto")  # warns now, not after the first training
    if args.report_only:
        check_sweep_config(args.out / "config.json")
        path, line = write_report(args.out), ""
    else:
        overrides = None
        if args.overrides is not None:
            check_input(args.overrides, "--overrides", MAX_OVERRIDES_BYTES)
            check_distinct({"--overrides": args.overrides}, {}, {"--out": args.out})
            overrides = read_overrides(args.overrides)
        airframe = _airframe_of(args)
        if airframe is not None:  # every collect and flight of the sweep on this vehicle
            if "airframe" in (overrides or {}):
                raise ConfigError("--airframe", str(args.airframe), "absent when --overrides "
                                  f"{args.overrides} sets 'airframe' (give the vehicle once)")
            overrides = {**(overrides or {}), "airframe": airframe.to_dict()}
        # plant regimes: every experiment but table3 and the generalization suite in each
        if args.regimes:
            overrides = {**(overrides or {}), "regimes": list(args.regimes)}
        if args.plan:  # the tasks and their estimated cost; nothing runs, nothing written
            return _print_plan(args, overrides)

        from rampnet.experiments.report import REPORT_MD  # ~16 ms of start-up: only here

        sys.stdout.write(f"report:  {args.out / REPORT_MD} (written when the run ends; "
                         "progress on stderr)\n")
        sys.stdout.flush()
        result, path = reproduce("full" if args.full else "quick", args.only, args.seeds,
                                 out=args.out, executor=args.executor, workers=args.workers,
                                 address=args.address, progress=True,
                                 overrides=overrides, max_tasks=args.max_tasks)
        line = f"{result.line()}\nresults: {args.out / 'results.jsonl'}\n"
    headline = path.parent / "headline.md"  # the key tables, ours beside the paper's
    if headline.exists():
        sys.stdout.write(read_text(headline, "headline.md") + "\n")
    sys.stdout.write(f"{line}report:  {path}\n")
    if not args.report_only and result.statuses.get("error"):
        sys.stderr.write(f"rampnet reproduce: {result.statuses['error']} task(s) failed (see "
                         "'Task status' in the report); a re-run tries them again\n")
        return EXIT_CRASHED
    return EXIT_OK


def _cmd_verify(args: argparse.Namespace) -> int:
    folder = args.dir
    if not folder.is_dir():
        raise ConfigError("DIR", str(folder), "the folder of a sweep (rampnet reproduce --out)")
    total, rerun, described = verify_sweep(folder)
    for key, why in rerun.items():
        sys.stdout.write(f"would run again: {described[key]} [{key}]: {why}\n")
    unverifiable = sum(why.startswith("unverifiable") for why in rerun.values())
    sys.stdout.write(f"{folder}: {total} tasks, {total - len(rerun)} verified, {len(rerun)} "
                     f"would run again ({unverifiable} of them unverifiable)\n"
                     if unverifiable else f"{folder}: {total} tasks, {total - len(rerun)} "
                     f"verified, {len(rerun)} would run again\n")
    return EXIT_OK if not rerun else EXIT_WOULD_RERUN


def _cmd_calibrate(args: argparse.Namespace) -> int:
    check_output(args.out, "--out", folder=True, files=CALIBRATION_FILES)
    args.backend = check_solver_cache(args.backend)
    airframe = _airframe_of(args)
    opts = {"seed": args.seed, "method": args.method, "backend": args.backend,
            "max_passes": args.max_passes,
            "airframe": None if airframe is None else airframe.to_dict()}
    cfg = quick_config(**opts) if args.quick else CalibrationConfig(**opts)
    result = calibrate(cfg, out=args.out, progress=True)
    sys.stdout.write(read_text(args.out / "calibration.md", "calibration.md") + "\n")
    sys.stdout.write(f"{result.line()}\n-> {args.out / 'calibration.json'}\n")
    return EXIT_OK


_IMPORT_EPILOG = """\
CSV layout (one flight per file): a header line naming the columns (any order, each once),
then one row per sample; lines starting with # are comments, '# key = value' is flight
metadata (e.g. '# condition = 100wind', for --holdout):
  t                 time, s (increasing; a drifting/jittered clock is resampled, gaps over
                    --max-gap refused)
  px,py,pz          position, m, world frame, z up
  qw,qx,qy,qz       attitude, unit quaternion body to world, named (any order), or
  q0,q1,q2,q3       the same in the order --quat-order gives (wxyz default, or xyzw)
  vx,vy,vz          velocity, m/s, world frame
  wx,wy,wz          angular rates, rad/s, body frame (--rate-frame world: world frame)
  T0,T1,T2,T3       rotor thrusts, N, held from this row's t to the next, or
  m0,m1,m2,m3       motor commands in --command-range (default 0,1; e.g. 1000,2000 PWM),
                    mapped by T_i = s T_max,i (a c^2 + (1 - a) c), a = --thrust-curve,
                    the scale s fitted so the log's vertical motion is the nominal ODE's
States are interpolated at the grid times t0 + k T; u_k is the thrust held over most of
step k. The airframe is --airframe FILE (default the Hummingbird, paper Table I).
The dataset then passes the physical checks every trainer runs (rampnet.learning.validate),
per flight on the grid: a quaternion order, rate frame or rate unit the attitude steps
contradict, thrusts that are not N, velocities or a step the positions contradict are refused
(exit 2), every failing file and rule at once, with the file's line and time. Real-sensor
faults pass, counted: held samples are bridged (up to max_held_gap), rows past a row limit
dropped (up to max_bad_fraction of a flight), idle commands below --command-range clipped to
zero thrust. --checks and --check set every limit (docs/data-checks.md).
Motor commands get one thrust map per vehicle, fitted on the training flights (not the
--holdout ones) and applied to all; --thrust-map FROM applies a stored one.
PX4 logs: --ulog FILE.ulg --airframe FILE (mass, inertia; the rotors come from the log's
CA_ROTOR parameters where it has them): each airborne part a flight, NED/FRD converted,
topics resampled to the grid; docs/ulog.md."""


class _ReadOnUse:
    """argparse ``choices`` from a table read when an option is parsed (or refused), not when
    the parser is built nor for ``--help`` (issue 32: the adaptation methods' table imports
    casadi and scipy). ``load() -> iterable``."""

    def __init__(self, load) -> None:
        self._load, self._values = load, None

    def _get(self) -> tuple:
        if self._values is None:
            self._values = tuple(self._load())
        return self._values

    def __contains__(self, value) -> bool:
        return value in self._get()

    def __iter__(self):
        return iter(self._get())

    def __len__(self) -> int:
        return len(self._get())


def _adapt_methods() -> tuple[str, ...]:
    # read on use (issue 32): ADAPT_METHODS reads the adaptation table, casadi and scipy
    from rampnet.control.settings import ADAPT_METHODS

    return ADAPT_METHODS


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Every option's help ends with its default (``(default: X)``) unless the default is
    None or a flag's False; descriptions and epilogs keep their line breaks."""

    @staticmethod
    def default_text(action: argparse.Action) -> str | None:
        """How the help shows ``action``'s default; None when it shows none."""
        default = action.default
        if (default is None or default is argparse.SUPPRESS or isinstance(default, bool)
                or not action.option_strings):
            return None
        if isinstance(default, (list, tuple)):
            return ",".join(map(str, default))
        return str(default)

    def _get_help_string(self, action: argparse.Action) -> str:
        text, shown = action.help or "", self.default_text(action)
        if shown is None or "%(default)" in text or getattr(action, "default_shown", False):
            return text
        return f"{text} (default: {shown.replace('%', '%%')})".lstrip()

    def _split_lines(self, text: str, width: int) -> list[str]:
        # never at a hyphen: an option named in a help (--motor-time-constant) stays whole

        return textwrap.wrap(self._whitespace_matcher.sub(" ", text).strip(), width,
                             break_on_hyphens=False)

    def _expand_help(self, action: argparse.Action) -> str:
        if isinstance(action.choices, _ReadOnUse):  # argparse lists choices for %(choices)s
            action = copy.copy(action)
            action.choices = None
        return super()._expand_help(action)

    def _format_action(self, action: argparse.Action) -> str:
        shown = self.default_text(action)
        if not action.help and shown is not None:  # argparse shows no line for help=None
            action = copy.copy(action)
            action.help = f"(default: {shown.replace('%', '%%')})"
            action.default_shown = True
        return super()._format_action(action)


class _Parser(argparse.ArgumentParser):
    """Every parser of the command line: :class:`_HelpFormatter` unless told otherwise."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)


class _FieldsHelpParser(_Parser):
    """``--help`` of ``rampnet train KIND``: the fields of KIND's training config, read only
    when help is asked for (importing the trainers costs a second)."""

    fields_kind: str | None = None

    def format_help(self) -> str:
        if self.fields_kind is not None and self.epilog is None:
            cls, presets = train_config(self.fields_kind)
            preset = self._option_string_actions["--preset"].default  # what a run gets
            self.epilog = (f"fields of {cls.__name__} (--set FIELD=VALUE): type and allowed "
                           f"values; default: the value under --preset\n{preset}, then the "
                           "other presets' values where they differ; below it, the field's "
                           "meaning:\n"
                           + describe_fields(cls, presets, default_preset=preset))
        return super().format_help()


def _add_check_arguments(p: argparse.ArgumentParser, trainer: bool = False) -> None:
    """--checks PROFILE and --check RULE=VALUE (docs/data-checks.md), alike in import and
    every trainer."""
    p.add_argument("--checks", choices=tuple(PROFILES),
                   help="the data checks' profile (docs/data-checks.md): strict, default or "
                        "lenient" + ("; default: the settings the dataset was imported with, "
                                     "else default" if trainer else "; default: default"))
    p.add_argument("--check", action="append", metavar="RULE=VALUE",
                   help="one limit of the data checks after the profile (repeatable), e.g. "
                        "max_bad_fraction=0.2, max_held_gap=0.2, thrust_scale_range=0.4,2.5")


def build_parser() -> argparse.ArgumentParser:
    # the exit codes: the module's docstring after its first line, as plain text
    parser = _Parser(prog="rampnet", description="RAMP-Net (Sanyal & Roy, ICRA 2023): train "
                     "physics-informed dynamics models of a\nquadrotor, fly them in a "
                     "real-time MPC and reproduce the paper's experiments (README.md).\n"
                     "rampnet COMMAND --help lists the command's options.",
                     epilog=plain_text(__doc__.split("\n\n", 1)[1]).strip())
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="-v: info, -vv: debug log lines")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    fly = sub.add_parser("fly", help="fly one closed-loop flight and report its tracking metrics",
                         epilog=_presets_epilog())
    _add_flight_arguments(fly)
    fly.add_argument("--out", type=Path,
                     help="output folder (default runs/fly-CONTROLLER-TRAJECTORY-KEY, KEY a "
                          "hash of the flight's spec; a folder holding a flight is refused "
                          "without --force)")
    fly.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    fly.add_argument("--force", action="store_true",
                     help="replace the flight already in --out (refused without it)")
    fly.add_argument("--adapt", default="off", choices=_ReadOnUse(_adapt_methods),
                     metavar="METHOD",
                     help="online adaptation of the MPC's model (docs/adaptation.md): off, "
                          "or a method of rampnet.control.adapt.ADAPTERS: observer (a "
                          "disturbance observer), params (RLS of physical parameters) or "
                          "last-layer (RLS of the network's last layer: ramp-net, knode-mpc)")
    fly.add_argument("--motor-time-constant", type=_lag_seconds, default=0.0, metavar="S",
                     help="the rotor lag (s) the MPC's model carries, the rotor thrusts as "
                          "states (docs/actuator.md); default 0: none, or the lag a learned "
                          "model was trained behind")
    fly.set_defaults(func=_cmd_fly)

    col = sub.add_parser("collect", help="fly training flights on the disturbed plant and save "
                                         "the transition dataset D", epilog=_presets_epilog())
    col.add_argument("--out", type=Path, default=Path("runs/data/D.npz"))
    col.add_argument("--trajectory", default="circle", help=_trajectory_help())
    col.add_argument("--trajectory-seed", type=_seed("--trajectory-seed"),
                     help="seeded references (random): flight i flies seed "
                          "TRAJECTORY_SEED + i (default: the reference's own default seed)")
    col.add_argument("--plant", help="your own plant: an import spec 'module:factory' of a "
                                     "function seed -> plant with reset(x0), step(u, duration), "
                                     "x and airframe (rampnet.sim.PlantProtocol); default "
                                     "rampnet's plant with --disturbances")

    col.add_argument("--dataset", default="D", choices=DATASETS,
                     help="named dataset: D (the paper's: circles r = 3, 4 m at 0.5-1.75 m/s) "
                          "or D-wide (also at 2.5, 5, 7.5 m/s); --radii/--speeds override it")
    col.add_argument("--radii", type=_float_list("--radii"), default=None,
                     help="comma-separated, m (paper: 3,4)")
    col.add_argument("--speeds", type=_float_list("--speeds"), default=None,
                     help="comma-separated, m/s (D: 0.5,0.75,1,1.25,1.5,1.75)")
    _add_disturbances_argument(col)
    col.add_argument("--excitation", type=float, default=0.25,
                     help="std of Gaussian thrust excitation, N")
    col.add_argument("--seed", type=_seed("--seed"), default=0)
    col.add_argument("--backend", default="auto", choices=("auto", "acados", "casadi"))
    col.add_argument("--height", type=_positive_float("--height"), default=1.0,
                     help="hover height of the training flights, m")
    col.add_argument("--horizon", type=_positive_float("--horizon"), default=1.0,
                     help="MPC horizon, s")
    col.add_argument("--nodes", type=int, default=20,
                     help="shooting intervals N; the dataset's step T = horizon / N")
    _add_airframe_argument(col, "the vehicle (rampnet's plant; with --plant, the plant's own)")
    col.set_defaults(func=_cmd_collect)

    tr = sub.add_parser("train", help="train a learned model (pinn, knode, gp) on dataset D",
                        description="train a learned model on dataset D; "
                                    "rampnet train KIND --help lists KIND's settings")
    kinds = tr.add_subparsers(dest="kind", required=True, metavar="KIND",
                              parser_class=_FieldsHelpParser)
    for kind in KINDS:
        k = kinds.add_parser(kind, help=f"train a {kind} model")
        k.fields_kind = kind
        k.add_argument("--data", type=Path, required=True, help="dataset D (rampnet collect "
                                                                "or rampnet import)")
        k.add_argument("--out", type=Path, required=True,
                       help="model file to write (.safetensors)")
        k.add_argument("--preset", default="paper",
                       help=f"{', '.join(train_config(kind)[1])}: settings by name, each "
                            "field's value below (paper: the paper's)")
        k.add_argument("--seed", type=_seed("--seed"), help="default 0")
        k.add_argument("--threads", type=_int_in("--threads", 1, THREADS_MAX),
                       help=f"torch threads (pinn, knode), 1 to {THREADS_MAX}")
        k.add_argument("--budget", default="auto", choices=("auto", "paper", "all"),
                       help="how much of the dataset to fit: paper = the preset's |D| "
                            "(n_points, data_ratio), all = every transition, auto = "
                            "all of an imported dataset, the paper's budget of a collected one")
        _add_airframe_argument(k, "a check: the vehicle the dataset must have been recorded "
                                  "with (the model is always for the dataset's airframe)")
        k.add_argument("--motor-time-constant", type=_lag_or_source, default=0.0,
                       metavar="S|airframe|identified",
                       help="learn behind a rotor lag (s): the steps' mean thrusts as inputs, "
                            "flown with the rotor thrusts as MPC states (docs/actuator.md); "
                            "'airframe': the dataset's airframe's; 'identified': from the "
                            "data; default 0: a flow map of the commands")
        k.add_argument("--set", action="append", metavar="FIELD=VALUE",
                       help="set one field of the training config (repeatable; see below): "
                            "numbers, true/false, none, comma-separated tuples")
        _add_check_arguments(k, trainer=True)
        k.set_defaults(func=_cmd_train)

    im = sub.add_parser("import", help="turn flight logs (CSV, PX4 ULog) into a dataset D over "
                                       "step T",
                        epilog=_IMPORT_EPILOG)
    im.add_argument("--csv", type=Path, action="append",
                    help="a flight log (layout below); repeat for several flights")
    im.add_argument("--ulog", type=Path, action="append",
                    help="a PX4 flight log (.ulg; each airborne part is a flight; needs "
                         "--airframe for mass and inertia; docs/ulog.md); repeatable")
    im.add_argument("--window", metavar="T0,T1",
                    help="--ulog: use only this part of each log, s from the log's start")
    im.add_argument("--dt", type=_positive_float("--dt"), required=True,
                    help="the model step T, s (0.05 for the paper's MPC): a multiple of the "
                         "log's step")
    im.add_argument("--out", type=Path, required=True, help="dataset file to write (.npz)")
    im.add_argument("--airframe", type=Path, help="airframe file (.toml/.json) of the "
                    "vehicle that flew the logs (default the Hummingbird, with a warning)")
    im.add_argument("--quat-order", choices=("wxyz", "xyzw"),
                    help="order of q0..q3 columns (default wxyz)")
    im.add_argument("--rate-frame", choices=("body", "world"), default="body",
                    help="frame of wx,wy,wz")
    im.add_argument("--command-range", metavar="LO,HI",
                    help="range of m0..m3 commands (default 0,1; refused for a log of thrusts "
                         "T0..T3); --ulog: the PWM of zero and full command of "
                         "actuator_outputs (default the log's PWM_MIN/MAX)")
    im.add_argument("--thrust-curve", type=float,
                    help="a in T ~ a c^2 + (1 - a) c for m0..m3 (default 1: quadratic; "
                         "refused for a log of thrusts T0..T3)")
    im.add_argument("--step-tol", type=float, help="how far T may be from a multiple of the "
                                                   "log's median step, in steps (default 0.02)")
    im.add_argument("--max-gap", type=_positive_float("--max-gap"),
                    help="longest allowed interval between rows, s (default 2.5 log steps)")
    im.add_argument("--velocity", choices=("logged", "positions"), default="logged",
                    help="the velocity columns as logged, or derived from the positions "
                         "(central differences: for an estimator whose velocity is off by a "
                         "scale)")
    _add_check_arguments(im)
    im.add_argument("--holdout", metavar="KEY=VALUE",
                    help="write the flights whose metadata KEY is VALUE to --holdout-out")
    im.add_argument("--holdout-out", type=Path,
                    help="held-out dataset file (default OUT.holdout.npz)")
    im.add_argument("--thrust-map", type=Path, metavar="FROM",
                    help="apply this vehicle's thrust map unchanged (a dataset .npz of an "
                         "earlier import, or a .json {scale, curve}) instead of fitting one: "
                         "for held-out flights imported on their own")
    im.set_defaults(func=_cmd_import)

    ev = sub.add_parser("evaluate", help="open-loop errors of model files on a (held-out) "
                                         "dataset against the nominal model: table and plot")
    ev.add_argument("--data", type=Path, required=True,
                    help="dataset (rampnet import / collect; e.g. the --holdout-out file)")
    ev.add_argument("--model", type=Path, action="append", required=True,
                    help="a model file of any kind (pinn, pinn-id, knode, gp) for the "
                         "dataset's airframe and step; repeatable. One trained behind a "
                         "rotor lag is given the dataset through the same lag")
    ev.add_argument("--horizon", type=_bounded_float("--horizon", 60.0), default=0.5,
                    help="longest open-loop prediction, s (every step up to it is evaluated)")
    ev.add_argument("--by", metavar="KEY",
                    help="also per value of this flight-metadata key (e.g. condition)")
    ev.add_argument("--out", type=Path,
                    help="folder for evaluate.json and evaluate.png (default "
                         "runs/evaluate-DATA)")
    ev.set_defaults(func=_cmd_evaluate)

    tp = sub.add_parser("tune-pid", help="tune the PID gains, from the committed ones (prints both scores)")
    tp.add_argument("--out", type=Path, default=Path("pid_gains.json"),
                    help="gains JSON to write, in the working folder unless a path is given "
                         "(the package's own gains file is read-only; fly them with "
                         "--controller pid --model FILE)")
    tp.add_argument("--budget", type=_int_in("--budget", 1, 100000), default=40,
                    help="evaluations (each flies the 8 training circles, ~5 s)")
    tp.add_argument("--seed", type=_seed("--seed"), default=0)
    _add_airframe_argument(tp, "the vehicle whose gains are tuned")
    tp.set_defaults(func=_cmd_tune_pid)

    rp = sub.add_parser("reproduce", help="run every experiment of the paper (resumable) and "
                                          "write report.md with the paper's values beside ours")
    size = rp.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="reduced grids, quick training "
                                                           "preset (the default)")
    size.add_argument("--full", action="store_true", help="the paper's grids and training")

    rp.add_argument("--only", help="comma-separated subset of "
                                   f"{', '.join(EXPERIMENTS + tuple(ALIASES))} (default: all)")

    rp.add_argument("--seeds", type=_int_in("--seeds", 1, MAX_SEEDS), default=1,
                    help=f"seeds per point (mean +- std), 1 to {MAX_SEEDS}")
    rp.add_argument("--executor", default="local", choices=("local", "ray"))
    rp.add_argument("--address", help="Ray cluster address (--executor ray)")
    rp.add_argument("--workers", type=_int_in("--workers", 0, THREADS_MAX),
                    help="tasks at once (default: CPUs, at most 8; 0 = in this process)")
    rp.add_argument("--out", type=Path, default=Path("runs/reproduce"))
    rp.add_argument("--regimes", type=_preset_list,
                    help="comma-separated plant presets (rampnet fly --help says what each "
                         "is), each experiment run in each (default: "
                         "--quick calibrated, --full paper,calibrated - docs/calibration.md)")
    rp.add_argument("--overrides", type=Path,
                    help="JSON object merged into the grids (docs/reproduce.md), e.g. "
                         '{"generalization": {"cases": [{"name": "mine", "trajectory": '
                         '"mymodule:MyTrajectory", "speed": 2.0}]}}')
    _add_airframe_argument(rp, "the vehicle of every flight and dataset (or \"airframe\" in "
                               "--overrides: an Airframe.to_dict())")

    rp.add_argument("--max-tasks", type=_checked("--max-tasks", int,
                                                 lambda v: 1 <= v <= MAX_TASKS_CEILING,
                                                 f"in [1, {MAX_TASKS_CEILING}]"),
                    default=MAX_TASKS,
                    help="refuse a grid of more tasks than this (docs/reproduce.md: the "
                         "task counts of --full)")
    rp.add_argument("--report-only", action="store_true",
                    help="only rewrite report.md from the results in --out")
    rp.add_argument("--plan", action="store_true",
                    help="print the tasks and estimated core time per experiment and kind, "
                         "and the wall on --workers, then stop (nothing runs or is written); "
                         "an --out that holds a run adds its measured core time beside")
    rp.set_defaults(func=_cmd_reproduce)

    ve = sub.add_parser("verify", help="check a sweep folder: every row against its own files "
                                       "and flight metrics; list what a re-run would run again "
                                       "(exit 0: nothing, 1: something)")
    ve.add_argument("dir", type=Path, metavar="DIR", help="the --out folder of rampnet reproduce")
    ve.set_defaults(func=_cmd_verify)

    ca = sub.add_parser("calibrate", help="search the plant quantities the paper leaves open "
                                          "against its Nominal-vs-Ideal rows (Nominal and Ideal "
                                          "MPC only; resumable)")
    ca.add_argument("--quick", action="store_true", help="two axes, one circle, short flights "
                                                         "(a smoke test, ~15 s)")
    ca.add_argument("--method", default="coordinate", choices=METHODS)
    ca.add_argument("--seed", type=_seed("--seed"), default=0, help="plant and random-trajectory seed")
    ca.add_argument("--max-passes", type=_int_in("--max-passes", 1, 1000), default=2,
                    help="coordinate-descent passes at most")
    ca.add_argument("--backend", default="auto", choices=("auto", "acados", "casadi"))
    ca.add_argument("--out", type=Path, default=Path("runs/calibrate"))
    _add_airframe_argument(ca, "the vehicle whose plant is calibrated")
    ca.set_defaults(func=_cmd_calibrate)
    return parser


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that every ``finally`` runs (workers stopped,
    locks released, finished rows kept) as for Ctrl-C."""

    signum = 15


def _on_sigterm(signum, frame):
    raise _Terminated()


def configure_logging(verbose: int) -> None:
    """The command line's log lines on stderr: warnings, ``-v`` info, ``-vv`` debug; the INFO
    lines of :data:`NOTICE_LOGGERS` at every level (they say why a command is silent)."""
    level = logging.WARNING - 10 * min(verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    for name in NOTICE_LOGGERS:
        logging.getLogger(name).setLevel(min(level, logging.INFO))


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(args.verbose)
    started = time.perf_counter()
    old_term = None
    if threading.current_thread() is threading.main_thread():
        old_term = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        code = args.func(args)
    except TrainingIncomplete as exc:
        sys.stderr.write(f"rampnet {args.command}: error: {exc}\n")
        return 128 + exc.signum if exc.signum else EXIT_CRASHED
    except RampnetError as exc:
        sys.stderr.write(f"rampnet {args.command}: error: {exc}\n")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", 2)
        sys.stderr.write(f"rampnet {args.command}: interrupted "
                         f"({'SIGTERM' if signum == 15 else 'SIGINT'}); finished work is kept\n")
        return 128 + signum
    except BrokenPipeError:  # output piped into e.g. `head`, which closed early
        sys.stderr.close()
        return EXIT_OK
    except OSError as exc:  # the environment: a full disk, a file that vanished, permissions
        log.debug("rampnet %s failed", args.command, exc_info=True)
        sys.stderr.write(f"rampnet {args.command}: error: {shorten(exc, MESSAGE_MAX)}\n")
        return EXIT_BAD_INPUT
    except Exception as exc:  # noqa: BLE001 - a bug: one line, the traceback with -vv
        log.debug("rampnet %s failed", args.command, exc_info=True)
        sys.stderr.write(f"rampnet {args.command}: internal error: {type(exc).__name__}: "
                         f"{shorten(exc, MESSAGE_MAX)} "
                         "(rampnet -vv ... logs the traceback)\n")
        return EXIT_CRASHED
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
    log.info("done in %.1f s", time.perf_counter() - started)
    return code


if __name__ == "__main__":
    sys.exit(main())
