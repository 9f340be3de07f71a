"""Issue 22, class 8: the docs state the code's defaults (docs/pinn.md once called `taylor`
and the position input the defaults after both had changed)."""
from __future__ import annotations

import argparse
import ast
import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rampnet.registry import KINDS, train_config

ROOT = Path(__file__).resolve().parents[1]
DOCS = [p for p in sorted((ROOT / "docs").glob("*.md"))] + [ROOT / "README.md"]


def _classes():
    from rampnet.collect import CollectConfig
    from rampnet.flightspec import FlightSpec

    return [train_config(k)[0] for k in KINDS] + [FlightSpec, CollectConfig]


def _defaults() -> dict[str, list]:
    """field name -> the defaults it has in the settings classes (a name may be in several)."""
    out: dict[str, list] = {}
    for cls in _classes():
        for f in dataclasses.fields(cls):
            if f.default is not dataclasses.MISSING:
                out.setdefault(f.name, []).append(f.default)
    return out


def _table(text: str, kind: str) -> dict[str, str]:
    body = re.search(rf"<!-- defaults: {kind} -->(.*?)<!-- /defaults: {kind} -->", text, re.S)
    assert body, f"docs/pinn.md has no defaults table for {kind}"
    rows = {}
    for line in body.group(1).splitlines():
        m = re.match(r"^\| `(\w+)` \| `(.*?)` \|", line)
        if m:
            rows[m.group(1)] = m.group(2)
    return rows


@pytest.mark.parametrize("kind", KINDS)
def test_the_defaults_table_of_the_docs_is_the_dataclass(kind):
    """Parsed from docs/pinn.md and compared with ``dataclasses.fields`` (every field, its
    default); regenerate with ``python scripts/docs_defaults.py``."""
    cls, _ = train_config(kind)
    rows = _table((ROOT / "docs" / "pinn.md").read_text(), kind)
    expected = {f.name: repr(f.default) for f in dataclasses.fields(cls)}
    assert rows == expected


def test_the_generated_tables_are_current():
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "docs_defaults.py"),
                           "--check"], capture_output=True, text=True)
    assert proc.returncode == 0, "run: python scripts/docs_defaults.py"


def _value(text: str):
    try:
        return ast.literal_eval(text.strip())
    except (ValueError, SyntaxError):
        return {"true": True, "false": False, "none": None}.get(text.strip().lower(),
                                                               text.strip().strip("\"'"))


def _same(a, b) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return list(a) == list(b)
    return a == b or str(a) == str(b)


def _claims():
    """Every place the prose says a value is the default: ``field=value`` ... default;
    a table row marked (**default**) with its ``field = value`` and `word` items;
    `word` (default ...)."""
    for path in DOCS:
        for n, line in enumerate(path.read_text().splitlines(), 1):
            where = f"{path.name}:{n}"
            for m in re.finditer(r"`(\w+)\s*=\s*([^`]+)`[^.;|`]{0,25}\bdefault", line):
                yield where, "field", m.group(1), m.group(2)
            if "(**default**)" in line and line.startswith("|"):
                cell = line.split("|")[1]
                for m in re.finditer(r"\b(\w+) = ([\w.+-]+)", cell):
                    yield where, "field", m.group(1), m.group(2)
                for m in re.finditer(r"`(\w+)`", cell):
                    yield where, "word", m.group(1), None
            for m in re.finditer(r"`(\w+)`[ ,]*\((?:\*\*)?default(?:\*\*)?[,)]", line):
                yield where, "word", m.group(1), None


def test_every_default_the_prose_states_is_the_code_default():
    from rampnet.cli import build_parser

    defaults = _defaults()
    words = {v for vals in defaults.values() for v in vals if isinstance(v, str)}
    parser = build_parser()  # command-line defaults (e.g. --executor local)

    def walk(p):
        for a in p._actions:
            if isinstance(a.default, str):
                words.add(a.default)
            if isinstance(a, argparse._SubParsersAction):  # subcommands
                for sub in a.choices.values():
                    walk(sub)
    walk(parser)
    checked, wrong = 0, []
    for where, what, name, value in _claims():
        if what == "field":
            if name not in defaults:
                continue
            checked += 1
            if not any(_same(_value(value), d) for d in defaults[name]):
                wrong.append(f"{where}: says {name} = {value} is the default; the code: "
                             f"{defaults[name]}")
        else:
            checked += 1
            if name not in words:
                wrong.append(f"{where}: calls `{name}` the default; no setting has it as its "
                             "default")
    assert not wrong, "\n".join(wrong)
    assert checked >= 5


def test_the_check_catches_the_issue_s_case(tmp_path, monkeypatch):
    """The old docs' row (`taylor`, position input ... (**default**)) is caught."""
    doc = tmp_path / "old.md"
    doc.write_text("| `taylor`, position_input = True, P = D's box (**default**) | 5 |\n"
                   "* `position_input=True`, default: ...\n")
    monkeypatch.setattr(sys.modules[__name__], "DOCS", [doc])
    with pytest.raises(AssertionError) as exc:
        test_every_default_the_prose_states_is_the_code_default()
    assert "`taylor`" in str(exc.value) and "position_input" in str(exc.value)
