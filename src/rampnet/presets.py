"""Named presets for settings dataclasses: one way to build ``Config.preset(name, **overrides)``."""
from __future__ import annotations

from dataclasses import fields
from typing import TypeVar

from rampnet.errors import ConfigError

C = TypeVar("C")


def from_preset(cls: type[C], presets: dict[str, dict], name: str, overrides: dict) -> C:
    """``cls(**presets[name], **overrides)``, refusing unknown preset names and fields."""
    if name not in presets:
        raise ConfigError("preset", name, " or ".join(map(repr, presets)))
    known = {f.name for f in fields(cls)}
    bad = set(overrides) - known
    if bad:
        raise ConfigError(cls.__name__, sorted(bad), f"fields among {sorted(known)}")
    return cls(**{**presets[name], **overrides})


# ------------------------------------------------------------------ fields from text
def _field_types(cls) -> dict:
    import typing

    return typing.get_type_hints(cls)


def _parse_scalar(kind, text: str, where: str):
    text = text.strip()
    if kind is bool:
        low = text.lower()
        if low in ("true", "yes", "on", "1"):
            return True
        if low in ("false", "no", "off", "0"):
            return False
        raise ConfigError(where, text, "true or false")
    if kind is int:
        try:
            return int(text)
        except ValueError:
            raise ConfigError(where, text, "an integer") from None
    if kind is float:
        try:
            return float(text)
        except ValueError:
            raise ConfigError(where, text, "a number") from None
    if kind is str:
        return text
    raise ConfigError(where, text, f"a value of type {kind!r} (not settable from text)")


def parse_field(cls: type, name: str, text: str):
    """The value of field ``name`` of dataclass ``cls`` written as ``text``, by the field's type.

    bool: true/false (yes/no, on/off, 1/0); int, float, str as usual; ``X | None``: ``none``
    or an X; tuples: comma-separated items (``128,128``), the item type from the annotation
    or, for a bare ``tuple``, from the default's items. Range checks are the dataclass's own.
    """
    import types
    import typing

    known = {f.name: f for f in fields(cls)}
    if name not in known:
        raise ConfigError(cls.__name__, name, f"one of its fields: {', '.join(known)}")
    where = f"{cls.__name__}.{name}"
    kind = _field_types(cls)[name]
    args = typing.get_args(kind)
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        if type(None) in args and text.strip().lower() == "none":
            return None
        rest = [a for a in args if a is not type(None)]
        if len(rest) != 1:
            raise ConfigError(where, text, f"a value of type {kind!r} (not settable from text)")
        kind, args = rest[0], typing.get_args(rest[0])
    if kind is tuple or typing.get_origin(kind) is tuple:
        if args:
            item = args[0]
        else:
            default = known[name].default
            item = type(default[0]) if isinstance(default, tuple) and default else float
        parts = [p for p in text.split(",") if p.strip()]
        if not parts:
            raise ConfigError(where, text, f"comma-separated {item.__name__} values")
        return tuple(_parse_scalar(item, p, where) for p in parts)
    return _parse_scalar(kind, text, where)


def parse_assignments(cls: type, items: list[str]) -> dict:
    """``["field=value", ...]`` -> ``{field: parsed value}`` (see :func:`parse_field`)."""
    out: dict = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name.strip():
            raise ConfigError("--set", item, "field=value")
        out[name.strip()] = parse_field(cls, name.strip(), text)
    return out


def defaults_table(cls: type, presets: dict[str, dict] | None = None) -> str:
    """A markdown table of dataclass ``cls``'s fields: name, default and the value each
    preset gives it (blank where a preset keeps the default); the docs embed it
    (``scripts/docs_defaults.py`` writes it, a test compares)."""
    import dataclasses

    names = list(presets or {})

    def cell(v) -> str:
        return f"`{v!r}`".replace("|", "\\|")

    lines = ["| field | default | " + " | ".join(f"`{n}`" for n in names) + " |",
             "|---|---|" + "---|" * len(names)]
    for f in fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else "(required)"
        given = [cell(presets[n][f.name]) if f.name in presets[n] and
                 presets[n][f.name] != default else "" for n in names]
        lines.append(f"| `{f.name}` | {cell(default)} | " + " | ".join(given) + " |")
    return "\n".join(lines)


def describe_fields(cls: type, presets: dict[str, dict] | None = None) -> str:
    """One line per field of dataclass ``cls``: name, type, default (and presets' values)."""
    import dataclasses

    types_ = _field_types(cls)
    lines = []
    for f in fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else "(required)"
        kind = getattr(types_[f.name], "__name__", None) or str(types_[f.name])
        line = f"  {f.name} ({kind}, default {default!r})"
        if presets:
            given = [f"{p}: {v[f.name]!r}" for p, v in presets.items() if f.name in v]
            if given:
                line += "; " + ", ".join(given)
        lines.append(line)
    return "\n".join(lines)
