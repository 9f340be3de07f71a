"""An airframe from a small TOML or JSON file (``--airframe FILE`` of every command).

Keys (units: kg, m, N, s; body frame x forward, y left, z up):

    name = "x-frame"                      # required
    mass = 2.5                            # kg, required
    inertia = [0.03, 0.03, 0.05]          # kg m^2: the diagonal, or the 3 x 3 matrix
    layout = "x"                          # "x", "+" or "eq8c", with arm_length ...
    arm_length = 0.17                     # ... m, centre to rotor ("eq8c": offset along x, y)
    # rotor_positions = [[x0, y0], ...]   # ... or the 4 positions, m (any motor order)
    rotor_spin = [1, -1, 1, -1]           # +1 counter-clockwise seen from above
    thrust_to_torque = 0.016              # m (N m of yaw drag torque per N of thrust)
    max_thrust = 15.0                     # N per rotor, or a list of 4
    # rotor_constant, max_rotor_speed     # alternative to max_thrust (N/(rad/s)^2, rad/s)
    motor_time_constant = 0.03            # s, optional
    gravity = 9.81                        # optional

Every other field of :class:`~rampnet.quadrotor.params.Airframe` may be given by its own name
(``k_drag``, ``inertia_products``, ``rotor_max_thrust``).  An unknown key is refused with the
nearest known one; every value is checked by ``Airframe`` (ConfigError naming the field).
"""
from __future__ import annotations

import difflib
import json
import math
import os
from dataclasses import fields
from pathlib import Path

from rampnet.errors import ConfigError
from rampnet.filekind import loads_json, read_text, require_kind
from rampnet.quadrotor.params import Airframe, layout_positions

#: the largest airframe file read, bytes (a few hundred are plenty)
MAX_FILE_BYTES = 64 * 1024
_ALIASES = {"thrust_to_torque": "k_drag", "layout": None, "arm_length": None,
            "max_thrust": None}


def airframe_from_mapping(data: dict, source: str = "airframe") -> Airframe:
    """An :class:`Airframe` from a file's mapping (keys in the module docstring)."""
    if not isinstance(data, dict):
        raise ConfigError(source, type(data).__name__, "a table of airframe keys")
    names = {f.name for f in fields(Airframe)}
    known = names | set(_ALIASES)
    for key in data:
        if key not in known:
            near = difflib.get_close_matches(str(key), sorted(known), n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise ConfigError(f"{source}: key {key!r}", data[key],
                              f"one of {', '.join(sorted(known))}{hint}")
    for key in ("name", "mass"):
        if key not in data:
            raise ConfigError(f"{source}: key {key!r}", "missing", "given (it has no default "
                              "for another vehicle)")
    kw = {k: v for k, v in data.items() if k in names}
    if "thrust_to_torque" in data:
        if "k_drag" in data:
            raise ConfigError(f"{source}: thrust_to_torque", data["thrust_to_torque"],
                              "given once (k_drag is the same value)")
        kw["k_drag"] = data["thrust_to_torque"]
    inertia = kw.get("inertia")
    if isinstance(inertia, (list, tuple)) and len(inertia) == 3 and all(
            isinstance(r, (list, tuple)) for r in inertia):
        kw.update(_split_inertia(inertia, source))
    if "layout" in data or "arm_length" in data:
        if "rotor_positions" in data:
            raise ConfigError(f"{source}: layout/arm_length", data.get("layout"),
                              "absent when rotor_positions are given")
        if "layout" not in data or "arm_length" not in data:
            raise ConfigError(f"{source}: layout", data.get("layout"),
                              "given together with arm_length (or give rotor_positions)")
        kw["rotor_positions"] = layout_positions(data["layout"], data["arm_length"])
    if "max_thrust" in data:
        if "rotor_max_thrust" in data:
            raise ConfigError(f"{source}: max_thrust", data["max_thrust"],
                              "given once (rotor_max_thrust is the same value)")
        top = data["max_thrust"]
        kw["rotor_max_thrust"] = tuple(top) if isinstance(top, (list, tuple)) else (top,) * 4
    return Airframe.from_dict(kw)  # its fields only, lists read as tuples


def _split_inertia(matrix, source: str) -> dict:
    rows = [tuple(r) for r in matrix]
    if any(len(r) != 3 for r in rows):
        raise ConfigError(f"{source}: inertia", matrix, "3 numbers or a 3 x 3 matrix (kg m^2)")
    for i in range(3):
        for j in range(i + 1, 3):
            a, b = rows[i][j], rows[j][i]
            if not (isinstance(a, (int, float)) and isinstance(b, (int, float))
                    and math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-15)):
                raise ConfigError(f"{source}: inertia", matrix, "a symmetric 3 x 3 matrix")
    return {"inertia": (rows[0][0], rows[1][1], rows[2][2]),
            "inertia_products": (rows[0][1], rows[0][2], rows[1][2])}


def load_airframe(path: str | os.PathLike) -> Airframe:
    """The airframe of a ``.toml`` or ``.json`` file (ConfigError naming the file and key)."""
    return airframe_from_mapping(airframe_mapping(path), f"airframe file {Path(path)}")


def airframe_mapping(path: str | os.PathLike) -> dict:
    """The keys and values of a ``.toml`` or ``.json`` airframe file as written (not yet
    checked; :func:`load_airframe` checks them): which keys a file gives, e.g. for
    ``rampnet import --ulog`` to compare only those with the log's rotor parameters."""
    path = Path(path)
    source = f"airframe file {path}"
    if path.suffix.lower() not in (".toml", ".json"):
        raise ConfigError("--airframe", str(path), "a .toml or .json file")
    try:
        if not path.is_file():
            raise ConfigError("--airframe", str(path), "an existing regular file")
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ConfigError("--airframe", str(path), f"a file of at most {MAX_FILE_BYTES} bytes")
        require_kind(path, ("json", "text", "csv"), "airframe file", "a TOML or JSON text file")
        text = read_text(path, "airframe file", MAX_FILE_BYTES)
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError("--airframe", str(path), f"a readable text file ({exc})") from None
    try:
        if path.suffix.lower() == ".toml":
            try:
                import tomllib
            except ModuleNotFoundError:  # Python 3.10
                import tomli as tomllib

            data = tomllib.loads(text)
        else:
            data = loads_json(text, f"airframe file {path}")
    except ValueError as exc:  # tomllib.TOMLDecodeError and JSONDecodeError are ValueErrors
        raise ConfigError("--airframe", str(path), f"valid {path.suffix[1:].upper()} ({exc})") \
            from None
    if not isinstance(data, dict):
        raise ConfigError(source, type(data).__name__, "a table of airframe keys")
    return data


def save_airframe(airframe: Airframe, path: str | os.PathLike) -> Path:
    """Write ``airframe`` as JSON (every field, the inverse of :func:`load_airframe`)."""
    path = Path(path)
    path.write_text(json.dumps(airframe.to_dict(), indent=2, allow_nan=False) + "\n")
    return path
