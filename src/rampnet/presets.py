"""Named presets for settings dataclasses: one way to build ``Config.preset(name, **overrides)``."""
from __future__ import annotations

import inspect
import re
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
    if kind is str or (isinstance(kind, type) and issubclass(kind, str)):
        return text  # a name: a value type of names (an Ansatz) is parsed by its dataclass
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


# ------------------------------------------------------------------ fields explained
_ROLE = re.compile(r":[a-z]+:`~?([^`<]*?)(?:\s*<[^>]*>)?`")


def plain_text(rst: str) -> str:
    """``rst`` (a docstring's reStructuredText) as plain text for a terminal: ````x```` -> x,
    ``:class:`~a.b.C``` -> C, ``:func:`a.b``` -> a.b."""
    def role(m: re.Match) -> str:
        target = m.group(1)
        return target.rsplit(".", 1)[-1] if m.group(0).count("~") else target

    return _ROLE.sub(role, rst).replace("``", "")


_ENTRY = re.compile(r"^(\w+(?:\s*,\s*\w+)*):\s+(.*)$")


def field_notes(cls: type) -> dict[str, str]:
    """Field name -> its meaning, from the ``Attributes:`` sections of the docstrings of ``cls``
    and its bases (Google style: ``name: text`` or ``a, b: text`` for fields that share one,
    continued on more indented lines), as one line of plain text."""
    notes: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        doc = inspect.cleandoc(klass.__dict__.get("__doc__") or "")
        lines = doc.splitlines()
        if "Attributes:" not in lines:
            continue
        body, indent, names = lines[lines.index("Attributes:") + 1:], None, []
        for line in body:
            if not line.strip():
                continue
            depth = len(line) - len(line.lstrip())
            if indent is None:
                indent = depth
            if depth < indent:  # the section ended
                break
            m = _ENTRY.match(line.strip()) if depth == indent else None
            if m:
                names = [n.strip() for n in m.group(1).split(",")]
                for n in names:
                    notes[n] = m.group(2).strip()
            else:
                for n in names:
                    notes[n] += " " + line.strip()
    return {n: plain_text(text) for n, text in notes.items()}


_SENTENCE_END = re.compile(r"(?<=[a-z0-9)%])\.\s+(?=[A-Z])")


def first_sentence(text: str) -> str:
    """The first sentence of ``text`` (up to a full stop followed by a capital)."""
    return _SENTENCE_END.split(text, maxsplit=1)[0].rstrip(".") + "."


def value_text(value) -> str:
    """``value`` written as ``--set FIELD=VALUE`` takes it (:func:`parse_field` reads it
    back): true/false, none, comma-separated tuples, numbers and strings as they are."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "none"
    if isinstance(value, (tuple, list)):
        return ",".join(map(value_text, value))
    return str(value)


def effective_defaults(cls: type, presets: dict[str, dict], preset: str) -> dict:
    """Field name -> the value a run with ``preset`` and no ``--set`` has: the preset's own,
    else the dataclass's default."""
    import dataclasses

    return {f.name: presets[preset].get(f.name, f.default) for f in fields(cls)
            if f.default is not dataclasses.MISSING}


def describe_fields(cls: type, presets: dict[str, dict] | None = None,
                    default_preset: str | None = None, width: int = 92) -> str:
    """What ``rampnet train KIND --help`` lists of dataclass ``cls``: per field its name, type
    (and, for a string field, its allowed values: ``cls.CHOICES``), its default under
    ``default_preset`` (the dataclass's own without one), the other presets' values where they
    differ, and its meaning (the first sentence of its ``Attributes:`` entry)."""
    import dataclasses
    import textwrap

    presets = presets or {}
    types_ = _field_types(cls)
    choices = getattr(cls, "CHOICES", {})
    notes = field_notes(cls)
    shown = (effective_defaults(cls, presets, default_preset) if default_preset
             else {f.name: f.default for f in fields(cls)})
    per_preset = {p: effective_defaults(cls, presets, p) for p in presets}
    lines = []
    for f in fields(cls):
        hint = types_[f.name]
        # a value type of names (an Ansatz) is typed as its name, a str
        kind = ("str" if isinstance(hint, type) and issubclass(hint, str)
                else getattr(hint, "__name__", None) or str(hint))
        if f.name in choices:
            kind += ": " + " | ".join(choices[f.name])
        default = shown.get(f.name, dataclasses.MISSING)
        head = f"  {f.name} ({kind}; default "
        head += "(required)" if default is dataclasses.MISSING else value_text(default)
        others = [f"{p} {value_text(v[f.name])}" for p, v in per_preset.items()
                  if p != default_preset and f.name in v and v[f.name] != default]
        if others:
            head += "; " + ", ".join(others)
        lines.append(head + ")")
        note = notes.get(f.name)
        lines.extend(textwrap.wrap(first_sentence(note) if note else "(not documented)",
                                   width, initial_indent=" " * 6, subsequent_indent=" " * 6,
                                   break_on_hyphens=False))
    return "\n".join(lines)
