"""Profiles and per-rule overrides of the data checks (``--checks``, ``--check RULE=VALUE``).

A profile is a set of :class:`~rampnet.learning.validate.DataRules` values: ``default`` (the
dataclass's, calibrated in docs/data-checks.md), ``strict`` (the limits before issue 31: any
row past a row limit refuses its flight, 5 % on the velocity scale, 1 % static rows) and
``lenient`` (twice the room: for logs of vehicles or sensors far from this project's).
Overrides name a field of DataRules (``max_bad_fraction=0.2``,
``thrust_scale_range=0.4,2.5``) and apply after the profile. The settings are stored with an
imported dataset (its ``meta["checks"]``) so that a trainer re-runs the same checks.
"""
from __future__ import annotations

import dataclasses
import math

from rampnet.errors import ConfigError
from rampnet.learning.validate import DataRules

PROFILES: dict[str, dict] = {
    "default": {},
    "strict": {"max_bad_fraction": 0.0, "max_static_fraction": 0.01, "max_step_error": 0.05,
               "max_held_fraction": 0.01, "max_attitude_jump": 0.05,
               "refuse_foreign_inputs": 1.0},
    "lenient": {"max_bad_fraction": 0.25, "max_static_fraction": 0.25, "max_step_error": 0.35,
                "max_kinematic_rel": 0.7, "max_attitude_jump": 0.2,
                "max_residual_accel": 60.0, "max_residual_alpha": 2000.0,
                "thrust_scale_range": (0.33, 3.0), "max_held_gap": 0.25,
                "max_held_fraction": 0.8, "max_input_ratio": 0.9, "max_shift_ratio": 1.5},
}

_FIELDS = {f.name: f for f in dataclasses.fields(DataRules)}


def _number(rule: str, text) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise ConfigError(f"--check {rule}", text, "a number") from None
    if not math.isfinite(value):
        raise ConfigError(f"--check {rule}", text, "a finite number")
    return value


def _value(rule: str, text):
    """``text`` (or a value) as the type of DataRules field ``rule``, range-checked."""
    default = getattr(DataRules(), rule)
    if isinstance(default, tuple):
        parts = text.split(",") if isinstance(text, str) else list(text)
        if len(parts) != 2:
            raise ConfigError(f"--check {rule}", text, "LO,HI (two numbers)")
        lo, hi = (_number(rule, p) for p in parts)
        if not 0 < lo < hi:
            raise ConfigError(f"--check {rule}", text, "LO,HI with 0 < LO < HI")
        return (lo, hi)
    value = _number(rule, text)
    if isinstance(default, int):
        if value != int(value) or value < 1:
            raise ConfigError(f"--check {rule}", text, "an integer >= 1")
        return int(value)
    if rule == "min_command":
        ok, allowed = value <= 0, "a normalised command <= 0"
    elif "fraction" in rule:
        ok, allowed = 0 <= value <= 1, "a fraction in [0, 1]"
    elif rule == "max_held_gap":
        ok, allowed = value >= 0, "a time >= 0 s (0: no held sample bridged)"
    else:
        ok, allowed = value > 0, "a number > 0"
    if not ok:
        raise ConfigError(f"--check {rule}", text, allowed)
    return value


def parse_checks(items) -> dict:
    """``["RULE=VALUE", ...]`` -> ``{rule: value}``; ConfigError naming an unknown rule (and
    the rules there are) or a bad value."""
    out = {}
    for item in items or ():
        rule, sep, text = str(item).partition("=")
        rule = rule.strip()
        if not sep or not rule:
            raise ConfigError("--check", item, "RULE=VALUE (e.g. max_bad_fraction=0.2)")
        if rule not in _FIELDS:
            raise ConfigError("--check", rule, "one of " + ", ".join(_FIELDS))
        out[rule] = _value(rule, text.strip())
    return out


def rules_for(profile: str = "default", overrides: dict | None = None) -> DataRules:
    """The rules of ``profile`` with ``overrides`` ({rule: value}, strings or values)."""
    if profile not in PROFILES:
        raise ConfigError("--checks", profile, "one of " + ", ".join(PROFILES))
    values = dict(PROFILES[profile])
    for rule, value in (overrides or {}).items():
        if rule not in _FIELDS:
            raise ConfigError("--check", rule, "one of " + ", ".join(_FIELDS))
        values[rule] = _value(rule, value)
    return DataRules(**values)


def settings_of(profile: str, overrides: dict | None) -> dict:
    """The JSON form stored with a dataset: ``{"profile": ..., "overrides": {...}}``."""
    rules_for(profile, overrides)  # validated
    return {"profile": profile, "overrides": {k: list(v) if isinstance(v, tuple) else v
                                              for k, v in (overrides or {}).items()}}


def chosen_checks(profile: str | None, items=None) -> tuple[DataRules | None, dict | None]:
    """(rules, stored settings) of a profile name and ``RULE=VALUE`` items (``--checks``,
    ``--check``: :func:`parse_checks`); (None, None) when neither is given (a trainer then
    re-runs the checks the dataset was imported with, :func:`rules_of_dataset`; an import
    takes the default profile)."""
    if profile is None and not items:
        return None, None
    profile, overrides = profile or "default", parse_checks(items)
    return rules_for(profile, overrides), settings_of(profile, overrides)


def rules_of_dataset(data) -> tuple[DataRules, str]:
    """(rules, words) the dataset was imported with (``meta["checks"]``, or the first
    flight's), else the default profile."""
    meta = getattr(data, "meta", {}) or {}
    stored = meta.get("checks")
    if not isinstance(stored, dict):
        flights = getattr(data, "flights", None) or []
        stored = next((f.get("checks") for f in flights
                       if isinstance(f, dict) and isinstance(f.get("checks"), dict)), None)
    if not isinstance(stored, dict) or "profile" not in stored:
        return DataRules(), "default"
    profile, overrides = stored.get("profile"), stored.get("overrides") or {}
    return rules_for(profile, overrides), describe(profile, overrides)


def describe(profile: str, overrides: dict | None) -> str:
    """``"lenient, max_bad_fraction=0.2"``."""
    extra = [f"{k}={','.join(map(str, v)) if isinstance(v, (list, tuple)) else v}"
             for k, v in (overrides or {}).items()]
    return ", ".join([profile] + extra)


__all__ = ["PROFILES", "parse_checks", "rules_for", "settings_of", "chosen_checks",
           "rules_of_dataset", "describe"]
