"""Write (or, with --check, compare) the tables of every training setting and its default in
docs/pinn.md, generated from the config dataclasses (``rampnet.presets.defaults_table``), so
that the docs state the code's defaults. Each table sits between
``<!-- defaults: KIND -->`` and ``<!-- /defaults: KIND -->``.

    python scripts/docs_defaults.py [--check]
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from rampnet.presets import defaults_table
from rampnet.registry import KINDS, train_config

DOC = Path(__file__).resolve().parents[1] / "docs" / "pinn.md"


def block(kind: str) -> str:
    """The generated table of training kind ``kind``, between its markers."""
    cls, presets = train_config(kind)
    return (f"<!-- defaults: {kind} -->\n`{cls.__name__}` "
            f"(`rampnet train {kind} --set FIELD=VALUE`):\n\n{defaults_table(cls, presets)}\n"
            f"<!-- /defaults: {kind} -->")


def rewrite(text: str) -> str:
    for kind in KINDS:
        pattern = re.compile(rf"<!-- defaults: {kind} -->.*?<!-- /defaults: {kind} -->", re.S)
        if not pattern.search(text):
            raise SystemExit(f"{DOC}: no <!-- defaults: {kind} --> block")
        new = block(kind)
        text = pattern.sub(lambda _, new=new: new, text)
    return text


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="exit 1 if the docs differ")
    args = p.parse_args(argv)
    text = DOC.read_text()
    new = rewrite(text)
    if args.check:
        return 0 if new == text else 1
    DOC.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
