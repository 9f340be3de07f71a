"""What a file is, from its first bytes, and the one opener of every file rampnet reads
(:func:`open_regular`: regular files only, sizes bounded; :func:`read_json`: depth bounded).

What a file is, from its first bytes: so that a wrong file given as an input is refused by
what it is ("a CSV text file"), not by the parser that choked on it (numpy's "pickled data").

Every loader of rampnet's files (datasets and flight logs ``.npz``, model files
``.safetensors``, JSON gains / overrides, airframe files) calls :func:`require_kind` before it
parses.
"""
from __future__ import annotations

import json
import os
import struct
from typing import IO

from rampnet.errors import ModelFileError, shorten

#: bytes read to tell what a file is
HEAD_BYTES = 4096
#: the UTF-8 byte-order mark some editors (Windows Notepad, Excel's "CSV UTF-8") write first:
#: every text reader accepts it (read_text decodes "utf-8-sig")
UTF8_BOM = b"\xef\xbb\xbf"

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
    head = head.removeprefix(UTF8_BOM)  # a byte-order mark is read past, as every reader does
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


# ------------------------------------------------------------------ reading (issue 34)
#: the default bound of one file rampnet reads whole, bytes
READ_MAX_BYTES = 1 << 30


class SpecialFileError(OSError):
    """A path to read that is not a regular file (a FIFO would block for ever, a device such
    as /dev/zero would be read without end), or one larger than its bound."""


def open_regular(path: str | os.PathLike, what: str = "file",
                 max_bytes: int | None = READ_MAX_BYTES) -> IO[bytes]:
    """Open ``path`` for reading (binary) if it is a regular file of at most ``max_bytes``
    bytes (None: no bound), else :class:`SpecialFileError` naming ``what`` and the path.

    The one opener of the files rampnet reads: opened non-blocking (a FIFO's open returns at
    once instead of waiting for a writer), then checked with ``fstat`` on the descriptor
    itself (no race between the check and the open), then switched back to blocking."""
    import fcntl
    import stat

    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(
                st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode) else "a device")
            raise SpecialFileError(f"{what} {path} is {kind}, not a regular file")
        if max_bytes is not None and st.st_size > max_bytes:
            raise SpecialFileError(f"{what} {path} has {st.st_size} bytes, more than the "
                                   f"{max_bytes} allowed")
        flags = fcntl.fcntl(fd, fcntl.F_GETFL)
        fcntl.fcntl(fd, fcntl.F_SETFL, flags & ~getattr(os, "O_NONBLOCK", 0))
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bytes(path: str | os.PathLike, what: str = "file",
               max_bytes: int | None = READ_MAX_BYTES) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (:func:`open_regular`); a file
    that grows past the bound while read is refused too."""
    with open_regular(path, what, max_bytes) as fh:
        data = fh.read() if max_bytes is None else fh.read(max_bytes + 1)
    if max_bytes is not None and len(data) > max_bytes:
        raise SpecialFileError(f"{what} {path} has more than the {max_bytes} bytes allowed")
    return data


def read_text(path: str | os.PathLike, what: str = "file",
              max_bytes: int | None = READ_MAX_BYTES) -> str:
    """:func:`read_bytes` decoded as UTF-8 (a leading byte-order mark dropped)."""
    return read_bytes(path, what, max_bytes).decode("utf-8-sig")


#: deepest nesting accepted in a JSON input (an airframe, gains, overrides, a plan: <= 6)
MAX_JSON_DEPTH = 64


def loads_json(text: str, what: str = "JSON", max_depth: int = MAX_JSON_DEPTH):
    """``json.loads(text)`` with its nesting bounded by ``max_depth``: ValueError (as for
    invalid JSON) for deeper input, which would otherwise exhaust Python's recursion."""
    try:
        value = json.loads(text)
    except RecursionError:
        raise ValueError(f"{what} is nested deeper than {max_depth} levels") from None
    stack = [(value, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, (dict, list)):
            if depth > max_depth:
                raise ValueError(f"{what} is nested deeper than {max_depth} levels")
            stack.extend((v, depth + 1) for v in (item.values() if isinstance(item, dict)
                                                  else item))
    return value


def read_json(path: str | os.PathLike, what: str = "JSON file",
              max_bytes: int | None = 64 << 20, max_depth: int = MAX_JSON_DEPTH):
    """The JSON value of a regular file of at most ``max_bytes`` (:func:`read_text`,
    :func:`loads_json`): OSError when it cannot be read, ValueError when it is not JSON."""
    return loads_json(read_text(path, what, max_bytes), f"{what} {path}", max_depth)


__all__ = ["HEAD_BYTES", "NAMES", "describe", "require_kind", "sniff", "open_regular",
           "read_bytes", "read_text", "read_json", "loads_json", "SpecialFileError",
           "READ_MAX_BYTES", "MAX_JSON_DEPTH"]
