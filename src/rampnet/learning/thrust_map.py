"""One thrust map per vehicle: fitted on the training flights, stored with the dataset, applied
unchanged to held-out flights (``rampnet import --holdout`` / ``--thrust-map FROM``).

A map ``T_i = scale * T_max,i * (curve c_i^2 + (1 - curve) c_i)`` turns motor commands c in
[0, 1] into rotor thrusts. Fitted on one flight (:func:`fit_thrust_map`), the scale absorbs
whatever that flight's vertical motion needs: on a held-out flight that is the leak of
issue 31 (a held-out 12 m/s wind flight fitted 0.575 against 0.66-0.70 on the training
flights, hiding a 4.8 N vertical force a model was meant to predict). So the vehicle's map
is fitted once, on the training flights together (:func:`fit_vehicle_map`: the vertical
impulse balance of fit_thrust_map summed over them), and every flight, held out or not, gets
it. Each flight's own scale is kept as a diagnostic
(``thrust_scale_flight`` in its metadata), warned of where it departs from the map by more
than :data:`MAP_DEPARTURE`.
"""
from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from rampnet.errors import ConfigError
from rampnet.fileio import read_json
from rampnet.quadrotor.params import Airframe
from rampnet.learning.dataset import TransitionDataset

log = logging.getLogger(__name__)

#: a flight's own scale departing from the vehicle's map by more than this share is warned
#: of: the two simulated flights of tests/test_thrust_map.py (true scale 0.9) fit 0.8915 and,
#: their 20 % payload taken out, 0.875 (0.7295 x 1.2): within 2 %, so 5 % is 2.5 x the fit's
#: own spread; the payload itself moves the scale by 17 %
MAP_DEPARTURE = 0.05
LAW = "T_i = scale * T_max_i * (curve * c^2 + (1 - curve) * c)"


#: a fitted thrust map may need at most this factor on T_max at full command: 10 % covers the
#: fit's own error over a minute of hover (its residual) and a fresh battery; beyond it, the
#: log's hover cannot be held within the rotors' max thrust (wrong range or airframe)
MAX_MAP_SCALE = 1.1


def thrust_impulse(t: np.ndarray, x: np.ndarray, c: np.ndarray, airframe: Airframe,
                   curve: float = 1.0) -> tuple[float, float, np.ndarray]:
    """The two sides of :func:`fit_thrust_map`'s balance over one flight: ``need = m
    (v_z,end - v_z,start + g duration)`` (N s), ``have = sum_i dt_i R33_i sum_r T_max,r
    f(c_ir)`` (N s per unit scale), and the per-row lift (K,) (N per unit scale)."""
    if not 0.0 <= curve <= 1.0:
        raise ConfigError("--thrust-curve", curve, "a number in [0, 1] (1: T ~ c^2, 0: T ~ c)")
    r33 = 1.0 - 2.0 * (x[:, 4] ** 2 + x[:, 5] ** 2)
    lift = r33 * ((curve * c**2 + (1.0 - curve) * c) @ airframe.max_thrusts)
    need = airframe.mass * (x[-1, 9] - x[0, 9] + airframe.gravity * (t[-1] - t[0]))
    return float(need), float(np.sum(lift[:-1] * np.diff(t))), lift


def fit_thrust_map(t: np.ndarray, x: np.ndarray, c: np.ndarray, airframe: Airframe,
                   curve: float = 1.0) -> dict:
    """Fit the scale of the thrust map ``T_i = scale * T_max,i * (curve c_i^2 + (1 - curve)
    c_i)`` (c in [0, 1]; ``curve`` = 1: thrust quadratic in the command, as thrust ~ rotor
    speed^2 with speed ~ command; 0: linear) so that the log's vertical motion is the nominal
    ODE's: over the whole log, ``m (v_z,end - v_z,start + g duration) = scale * sum_i dt_i
    R33_i sum_r T_max,r f(c_ir)`` (the commands held between rows, R33 the body z axis's
    vertical component). Integrating v_z instead of differentiating it makes the fit immune to
    velocity noise; drag and wind average out over a flight that ends near where it began.

    Returns ``{"scale", "curve", "residual_mps2", "full_command_N"}``: residual = RMS over
    log rows of the vertical acceleration (from consecutive velocities) the fitted map leaves
    unexplained. ConfigError when the map cannot hold the log's hover within the rotors' max
    thrust (scale beyond :data:`MAX_MAP_SCALE`), naming the row that needs the most thrust,
    or when the commands never lift.
    """
    tmax = airframe.max_thrusts
    dt = np.diff(t)
    need, have, lift = thrust_impulse(t, x, c, airframe, curve)
    if not have > 0:
        raise ConfigError("thrust map", "the commands never lift (sum of f(c) = 0)",
                          "motor commands that hold the flight up")
    scale = need / have
    a_meas = np.diff(x[:, 9]) / dt
    a_pred = scale * lift[:-1] / airframe.mass - airframe.gravity
    residual = float(np.sqrt(np.mean((a_meas - a_pred) ** 2)))
    if not (np.isfinite(scale) and 0 < scale <= MAX_MAP_SCALE):
        row = int(np.argmax(c.max(axis=1)))
        raise ConfigError("thrust map", f"scale {scale:.4g} (full command = {scale:.3g} x "
                          f"T_max = {scale * float(tmax.max()):.4g} N)",
                          f"a map that holds the log's hover within the rotors' max thrust "
                          f"T_max = {float(tmax.max()):.4g} N (scale in (0, {MAX_MAP_SCALE:g}]; "
                          f"row {row} commands {c[row].round(4).tolist()}): is --command-range "
                          "or the airframe right?")
    return {"scale": float(scale), "curve": float(curve), "residual_mps2": residual,
            "full_command_N": (scale * tmax).tolist(),
            "law": "T_i = scale * T_max_i * (curve * c^2 + (1 - curve) * c)"}


def apply_map(fit: dict, c: np.ndarray, airframe: Airframe) -> np.ndarray:
    """Rotor thrusts (K, 4) N of commands ``c`` (K, 4) in [0, 1] by the map ``fit``."""
    a = fit["curve"]
    return fit["scale"] * airframe.max_thrusts * (a * c**2 + (1.0 - a) * c)


def fit_vehicle_map(flights: list, airframe: Airframe, curve: float = 1.0) -> dict:
    """The vehicle's map from ``flights`` ``[(name, t (K,), x (K, 13), c (K, 4)), ...]``
    together: ``scale = sum_f need_f / sum_f have_f`` (:func:`thrust_impulse`; one flight:
    :func:`fit_thrust_map` itself).
    Returns ``{"scale", "curve", "residual_mps2", "full_command_N", "law", "fitted_on"}``
    (residual: RMS over every row of the vertical acceleration the map leaves unexplained).
    ConfigError when the commands never lift or the map needs more than
    :data:`MAX_MAP_SCALE` T_max to hold the flights up."""
    if len(flights) == 1:
        name, t, x, c = flights[0]
        return {**fit_thrust_map(t, x, c, airframe, curve), "law": LAW, "fitted_on": [name]}
    need = have = 0.0
    rows = []
    for _, t, x, c in flights:
        n_f, h_f, lift = thrust_impulse(t, x, c, airframe, curve)
        need, have = need + n_f, have + h_f
        rows.append((t, x, lift))
    if not have > 0:
        raise ConfigError("thrust map", "the commands never lift (sum of f(c) = 0)",
                          "motor commands that hold the flights up")
    scale = need / have
    tmax = airframe.max_thrusts
    if not (math.isfinite(scale) and 0 < scale <= MAX_MAP_SCALE):
        raise ConfigError("thrust map", f"scale {scale:.4g} over {len(flights)} training "
                          f"flights (full command = {scale * float(tmax.max()):.4g} N)",
                          f"a map that holds the flights up within the rotors' max thrust "
                          f"T_max = {float(tmax.max()):.4g} N (scale in (0, {MAX_MAP_SCALE:g}]):"
                          " is --command-range or the airframe right?")
    err = np.concatenate([np.diff(x[:, 9]) / np.diff(t)
                          - (scale * lift[:-1] / airframe.mass - airframe.gravity)
                          for t, x, lift in rows])
    return {"scale": float(scale), "curve": float(curve),
            "residual_mps2": float(np.sqrt(np.mean(err**2))),
            "full_command_N": (scale * tmax).tolist(), "law": LAW,
            "fitted_on": [f[0] for f in flights]}


def flight_scale(t: np.ndarray, x: np.ndarray, c: np.ndarray, airframe: Airframe,
                 curve: float) -> float | None:
    """The scale this flight alone would fit (need / have; a diagnostic, never refused);
    None where its commands never lift."""
    need, have, _ = thrust_impulse(t, x, c, airframe, curve)
    return float(need / have) if have > 0 else None


def warn_departures(vehicle: dict, names: list[str], flights: list[dict]) -> None:
    """One warning naming the flights whose own scale (``thrust_scale_flight``) departs from
    the vehicle's map by more than :data:`MAP_DEPARTURE`."""
    departing = [f"{n} ({f['thrust_scale_flight']:.4g})" for n, f in zip(names, flights)
                 if f.get("thrust_scale_flight") is not None
                 and abs(f["thrust_scale_flight"] / vehicle["scale"] - 1.0) > MAP_DEPARTURE]
    if departing:
        origin = vehicle.get("from") or f"fitted on {len(vehicle.get('fitted_on', []))} " \
                                        "training flight(s)"
        log.warning("thrust map: %d flight(s) alone would fit a scale more than %g %% from the "
                    "vehicle's %.4g (%s): %s; the vehicle's map is applied to every flight "
                    "(a payload, a battery, wind or a climb the flight's own vertical motion "
                    "would hide)", len(departing), 100 * MAP_DEPARTURE, vehicle["scale"],
                    origin, ", ".join(departing))


def load_thrust_map(path: str | Path, airframe: Airframe) -> dict:
    """The map stored in a dataset (``.npz`` of ``rampnet import``: its ``thrust_map``) or a
    JSON file (``{"scale": s, "curve": a}``, optionally ``"full_command_N"``). ConfigError
    when there is none, a value is out of range, or the map was fitted for rotors of another
    T_max than ``airframe``'s (``full_command_N != scale * T_max``)."""
    path = Path(path)
    if path.suffix.lower() == ".npz":
        fit = TransitionDataset.load(path).meta.get("thrust_map")
        if not isinstance(fit, dict):
            raise ConfigError("--thrust-map", str(path), "a dataset imported from motor "
                              "commands (its metadata has no thrust_map)")
    elif path.suffix.lower() == ".json":
        try:
            fit = read_json(path, "--thrust-map", 1 << 20)  # the one opener: bounded
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise ConfigError("--thrust-map", str(path), f"a readable JSON file ({exc})") \
                from None
    else:
        raise ConfigError("--thrust-map", str(path), "a dataset (.npz) of rampnet import or "
                          "a .json map")
    if not isinstance(fit, dict):
        raise ConfigError("--thrust-map", str(path), 'a map {"scale": s, "curve": a}')
    scale, curve = fit.get("scale"), fit.get("curve", 1.0)
    for name, value, ok in (("scale", scale, lambda v: 0 < v <= MAX_MAP_SCALE),
                            ("curve", curve, lambda v: 0 <= v <= 1)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not -1e300 < value < 1e300 or not ok(value):  # nan fails; no int overflow
            raise ConfigError(f"--thrust-map {path}: {name}", value,
                              f"(0, {MAX_MAP_SCALE:g}]" if name == "scale" else "[0, 1]")
    full = fit.get("full_command_N")
    want = float(scale) * airframe.max_thrusts
    if full is not None and not np.allclose(np.asarray(full, dtype=np.float64), want,
                                            rtol=1e-9):
        raise ConfigError(f"--thrust-map {path}", f"full command {np.round(full, 4).tolist()} N",
                          f"a map for rotors of this airframe's T_max "
                          f"{np.round(airframe.max_thrusts, 4).tolist()} N (scale x T_max = "
                          f"{np.round(want, 4).tolist()} N)")
    return {"scale": float(scale), "curve": float(curve), "law": LAW,
            "full_command_N": want.tolist(), "from": str(path),
            **({"fitted_on": fit["fitted_on"]} if "fitted_on" in fit else {})}


def limits_note(vehicle: dict | None, airframe: Airframe, what: str = "the imported flights"
                ) -> str | None:
    """A warning's text when the thrust map ``vehicle`` (a dataset's ``meta["thrust_map"]``,
    recorded in a model file's ``training.thrust_map``) gives a full-command rotor thrust
    (``scale x T_max``) more than :data:`MAP_DEPARTURE` from ``airframe``'s ``T_max`` on any
    rotor: a simulated flight of ``airframe`` may command T_max per rotor, which the logged
    vehicle does not deliver (scale < 1) or exceeds (scale > 1). Both numbers are named, and
    the fix: ``max_thrust`` = the map's full command in the airframe file, then import again
    (the refitted scale is 1 and the imported thrusts the same). None: no map, or within."""
    if not isinstance(vehicle, dict) or not isinstance(vehicle.get("scale"), (int, float)):
        return None
    tmax = airframe.max_thrusts
    full = np.asarray(vehicle.get("full_command_N") or float(vehicle["scale"]) * tmax,
                      dtype=np.float64)
    if full.shape != tmax.shape or not np.isfinite(full).all():
        return None
    if np.max(np.abs(full / tmax - 1.0)) <= MAP_DEPARTURE:
        return None
    extra = tmax / full - 1.0  # what the simulated rotors may give beyond the logged ones
    worst = float(extra[np.argmax(np.abs(extra))])
    return (f"thrust limits: the thrust map of {what} (scale {float(vehicle['scale']):.4g}) "
            f"gives {_newtons(full)} N per rotor at full command, the airframe's max_thrust "
            f"is {_newtons(tmax)} N: a simulated flight of this airframe may command "
            f"{100 * abs(worst):.0f} % {'more' if worst > 0 else 'less'} thrust than the logged"
            f" vehicle has; to fly its limits, set max_thrust = {_newtons(full)} in the "
            "airframe file and import again (the map's scale is then 1, the thrusts the same)")


def _newtons(v: np.ndarray) -> str:
    v = np.round(np.asarray(v, dtype=np.float64), 4)
    return f"{v[0]:.4g}" if np.all(v == v[0]) else str(v.tolist())


__all__ = ["apply_map", "limits_note", "fit_thrust_map", "fit_vehicle_map", "flight_scale", "thrust_impulse",
           "warn_departures", "load_thrust_map", "MAP_DEPARTURE", "MAX_MAP_SCALE", "LAW"]
