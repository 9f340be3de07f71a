"""What a file is, from its first bytes: so that a wrong file given as an input is refused by
what it is ("a CSV text file"), not by the parser that choked on it (numpy's "pickled data").

Every loader of rampnet's files (datasets and flight logs ``.npz``, model files
``.safetensors``, JSON gains / overrides, airframe files) calls :func:`require_kind` before it
parses.
"""
from __future__ import annotations

import os
import struct

from rampnet.errors import ModelFileError, shorten

#: bytes read to tell what a file is
HEAD_BYTES = 4096

#: what each kind is called in a message
NAMES = {"empty": "an empty file", "zip": "a zip archive (e.g. a NumPy .npz)",
         "npy": "a NumPy .npy array", "safetensors": "a safetensors file",
         "json": "JSON text", "csv": "a CSV text file", "text": "a text file",
         "binary": "a binary file"}


def sniff(head: bytes, size: int) -> tuple[str, str]:
    """``(kind, description)`` of a file of ``size`` bytes that begins with ``head``; kind is a
    key of :data:`NAMES`, the description quotes a text file's first line (shortened)."""
    if size == 0:
        return "empty", NAMES["empty"]
    if head.startswith(b"PK\x03\x04") or head.startswith(b"PK\x05\x06"):
        return "zip", NAMES["zip"]
    if head.startswith(b"\x93NUMPY"):
        return "npy", NAMES["npy"]
    if len(head) >= 9 and head[8:9] == b"{":  # a header length, then its JSON
        (n,) = struct.unpack("<Q", head[:8])
        if 0 < n < 1 << 30:  # (a truncated file is still one: its loader says so)
            return "safetensors", NAMES["safetensors"]
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError as exc:  # a multi-byte character cut at the end is still text
        if exc.start < len(head) - 4:
            return "binary", NAMES["binary"]
        text = head[:exc.start].decode("utf-8")
    if "\x00" in text:
        return "binary", NAMES["binary"]
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    content = [ln for ln in lines if not ln.startswith("#")]
    first = content[0] if content else (lines[0] if lines else "")
    kind = ("json" if first[:1] in "{[" and first else
            "csv" if "," in first and "=" not in first else "text")
    return kind, f"{NAMES[kind]} (first line {shorten(first, 60)!r})"


def describe(path: str | os.PathLike) -> tuple[str, str]:
    """:func:`sniff` of the file at ``path`` (OSError when it cannot be read)."""
    from rampnet.fileio import open_regular

    with open_regular(path, "file", None) as fh:  # a FIFO or device: SpecialFileError
        head = fh.read(HEAD_BYTES)
        size = os.fstat(fh.fileno()).st_size
    return sniff(head, size)


def require_kind(path: str | os.PathLike, kinds: tuple[str, ...], what: str, expected: str,
                 hints: dict | None = None) -> None:
    """Raise :class:`ModelFileError` ``"{what} {path} is not {expected}: it is ..."`` unless
    the file is of one of ``kinds``; ``hints[kind]`` is added for a kind the user may have
    meant (a flight log given as a dataset). A file that cannot be read passes: the loader
    then says why."""
    from rampnet.fileio import SpecialFileError

    try:
        kind, description = describe(path)
    except SpecialFileError as exc:  # never handed on to a loader that would wait on it
        raise ModelFileError(f"{what} {path} is not {expected}: {exc}") from None
    except OSError:
        return
    if kind not in kinds:
        hint = (hints or {}).get(kind)
        raise ModelFileError(f"{what} {path} is not {expected}: it is {description}"
                             + (f"; {hint}" if hint else ""))


__all__ = ["HEAD_BYTES", "NAMES", "describe", "require_kind", "sniff"]
