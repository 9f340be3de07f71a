"""Issue 34, item 4: help that teaches. Each plant preset has a line saying what it is, each
training field its allowed values, its meaning and the default a run really gets (the
default preset's value), and no help prints raw reStructuredText. Checked against the tables
(presets, configs, docstrings), never against literals."""
from __future__ import annotations

import argparse
import dataclasses
import re
import typing

import pytest

from rampnet.cli import build_parser, main
from rampnet.errors import ConfigError
from rampnet.presets import field_notes, first_sentence, parse_field, plain_text
from rampnet.registry import KINDS, train_config


def _help(argv, capsys) -> str:
    with pytest.raises(SystemExit):
        main([*argv, "--help"])
    return capsys.readouterr().out


def _flat(text: str) -> str:
    return " ".join(text.split())


def _parsers(parser, argv=()):
    yield list(argv), parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, (*argv, name))


# ------------------------------------------------------------------ plant presets
@pytest.mark.parametrize("command", ["fly", "collect"])
def test_every_plant_preset_is_explained(command, capsys):
    from rampnet.sim.disturbances import PRESET_NOTES, PRESETS

    assert list(PRESET_NOTES) == list(PRESETS)  # one note per preset, in the table's order
    text = _flat(_help([command], capsys))
    for name in PRESETS:
        note = PRESET_NOTES[name]
        assert len(note.split()) >= 3, name
        assert f" {name} {_flat(note)}" in text, name


def test_the_change_presets_say_their_base_and_change():
    """The ``*-CHANGE`` presets' notes are made from the table they are made from."""
    from rampnet.sim.disturbances import CHANGE_TIME, CHANGES, PRESET_NOTES, Disturbances

    for change, what in CHANGES.items():
        for prefix, base in (("paper", "paper"), ("clean", "paper-deterministic")):
            note = PRESET_NOTES[f"{prefix}-{change}"]
            assert note.startswith(f"{base},") and what in note and f"{CHANGE_TIME:g} s" in note
            events = Disturbances.preset(f"{prefix}-{change}").events
            assert [ev.time for ev in events] == [CHANGE_TIME]


# ------------------------------------------------------------------ training fields
def _field_lines(text: str) -> dict[str, tuple[str, str]]:
    """field -> (its head's inside the parentheses, the meaning below it) of a train --help."""
    body = text.split("\nfields of ", 1)[1].splitlines()[2:]
    out, name = {}, None
    for line in body:
        m = re.match(r"^  (\w+) \((.*)\)$", line)
        if m:
            name = m.group(1)
            out[name] = (m.group(2), "")
        elif name and line.startswith("      "):
            out[name] = (out[name][0], (out[name][1] + " " + line.strip()).strip())
    return out


def _default_preset(kind: str) -> str:
    """What ``rampnet train KIND`` runs with when --preset is not given (the parser's)."""
    parser = dict((" ".join(a), p) for a, p in _parsers(build_parser()))[f"train {kind}"]
    return parser._option_string_actions["--preset"].default


@pytest.mark.parametrize("kind", KINDS)
def test_every_training_field_has_its_meaning_and_real_default(kind, capsys):
    cls, presets = train_config(kind)
    preset = _default_preset(kind)
    lines = _field_lines(_help(["train", kind], capsys))
    notes = field_notes(cls)
    assert list(lines) == [f.name for f in dataclasses.fields(cls)]
    for f in dataclasses.fields(cls):
        head, meaning = lines[f.name]
        # the meaning is the docstring's, as plain text
        assert meaning == _flat(first_sentence(notes[f.name])), f.name
        assert len(meaning.split()) >= 2 and "``" not in meaning, f.name
        # the default shown, read back as --set reads it, is the default preset's value
        shown = re.search(r"; default (.*?)(;|$)", head).group(1)
        real = presets[preset].get(f.name, f.default)
        assert parse_field(cls, f.name, shown) == real, (f.name, shown, real)
        # each other preset's value is shown where it differs from that default
        for name, values in presets.items():
            theirs = values.get(f.name, f.default)
            if name != preset and theirs != real:
                assert re.search(rf"[;,] {name} ([^;,)]+)", head), (f.name, name)


@pytest.mark.parametrize("kind", KINDS)
def test_every_field_is_documented_and_no_note_is_stale(kind):
    cls, _ = train_config(kind)
    names = {f.name for f in dataclasses.fields(cls)}
    assert set(field_notes(cls)) == names


@pytest.mark.parametrize("kind", KINDS)
def test_string_fields_list_exactly_what_the_config_accepts(kind, capsys):
    cls, presets = train_config(kind)
    preset = _default_preset(kind)
    lines = _field_lines(_help(["train", kind], capsys))
    hints = typing.get_type_hints(cls)  # str, or a value type of names (the Ansatz)
    strings = [f.name for f in dataclasses.fields(cls)
               if isinstance(hints[f.name], type) and issubclass(hints[f.name], str)]
    assert set(strings) == set(getattr(cls, "CHOICES", {}))  # every string field has a list
    for name in strings:
        listed = re.match(r"str: (.*?);", lines[name][0]).group(1).split(" | ")
        assert tuple(listed) == cls.CHOICES[name]
        for value in listed:  # each listed value is accepted ...
            assert getattr(cls.preset(preset, **{name: value}), name) == value
        with pytest.raises(ConfigError, match=name):  # ... and one not listed is refused
            cls.preset(preset, **{name: "not-" + listed[0]})


# ------------------------------------------------------------------ plain text
def test_plain_text_of_rst():
    assert plain_text("the ``rampnet`` command, :class:`~a.b.Cls` and :func:`a.fn`") == \
        "the rampnet command, Cls and a.fn"


def test_no_help_prints_raw_rst(capsys):
    rst = re.compile(r"``|:[a-z]+:`")
    for argv, _ in _parsers(build_parser()):
        text = _help(argv, capsys)
        assert not rst.search(text), (argv, rst.search(text).group(0))
    top = _help([], capsys)
    assert "Exit codes: 0 success" in top and "rampnet verify" in top


# ------------------------------------------------------------------ every default shown (issue 22)
def test_every_help_shows_every_default():
    """For every subcommand and every option whose default is not None (nor a flag's False),
    the --help text says ``default: VALUE`` (generated from the parser, not a list)."""
    checked = 0
    for argv, parser in _parsers(build_parser()):
        name = " ".join(["rampnet", *argv])
        text = " ".join(parser.format_help().split())
        for action in parser._actions:
            d = action.default
            if (not action.option_strings or d is None or d is argparse.SUPPRESS
                    or isinstance(d, bool)):
                continue
            shown = ",".join(map(str, d)) if isinstance(d, (list, tuple)) else str(d)
            entry = " ".join(parser._get_formatter()._format_action(action).split())
            assert f"(default: {shown})" in entry, (name, entry)
            assert entry in text  # the entry is the one --help prints
            checked += 1
    assert checked >= 40  # every command has some


def test_train_preset_default_is_in_its_help(capsys):
    with pytest.raises(SystemExit):
        main(["train", "pinn", "--help"])
    assert "(default: paper)" in " ".join(capsys.readouterr().out.split())
