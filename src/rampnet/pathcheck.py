"""Checks of the paths a command reads and writes, made before any work starts.

:func:`check_input` refuses an input that is not a regular file of bounded size,
:func:`check_output` an output that cannot be written (inside the installed package, under a
file, a file where a folder is needed), :func:`check_distinct` an output that is one of the
inputs (or of the other outputs). Each raises :class:`~rampnet.errors.ConfigError` naming the
``flag`` (the command-line option or the parameter) that gave the path.
"""
from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

from rampnet.errors import ConfigError

#: largest input file (--model, --data) read, bytes: a device such as /dev/zero is refused
MAX_INPUT_BYTES = 4 << 30


def package_dir() -> Path:
    """The installed package's folder (this module lives in it)."""
    return Path(__file__).resolve().parent


def check_output(path: Path, flag: str, *, folder: bool, files=()) -> None:
    """Refuse, before any work, an output ``path`` that cannot be written: inside the
    installed package (package data is read-only), under a regular file, a file where a
    folder is needed (or the reverse), or in a location where no file can be created.
    ``flag`` names the value in the error (a command-line option, or a parameter's name).
    ``files``: the names of the files the command writes into the folder ``path``, each
    checked the same way (a folder named ``flight.png`` otherwise fails after the work)."""
    for name in files:
        check_output(Path(path) / name, f"{flag} (its {name})", folder=False)

    p = Path(path).expanduser().absolute()
    pkg = package_dir()
    real = p.resolve()
    if real == pkg or pkg in real.parents:
        raise ConfigError(flag, str(path), f"a path outside the installed package {pkg} "
                                           "(package data is read-only)")
    if p.exists() and folder != p.is_dir():
        raise ConfigError(flag, str(path), "a folder (it is a file)" if folder else
                          "a file name (it is a folder)")
    anc = p if folder else p.parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise ConfigError(flag, str(path), f"a path whose folders can be made ({anc} is not "
                                           "a folder)")
    try:
        fd, probe = tempfile.mkstemp(dir=anc, prefix=".rampnet-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(flag, str(path), f"a writable location ({anc}: "
                                           f"{exc.strerror or exc})") from None


def check_input(path: Path, flag: str, max_bytes: int = MAX_INPUT_BYTES) -> None:
    """Refuse, before opening it, an input that is not a regular file of bounded size (a FIFO
    would block for ever, a device such as /dev/zero would be read without end)."""
    try:
        st = Path(path).stat()
    except OSError as exc:
        raise ConfigError(flag, str(path), f"an existing, readable file "
                                           f"({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(flag, str(path), "a regular file (this is a folder, FIFO, socket or "
                                           "device)")
    if st.st_size > max_bytes:
        raise ConfigError(flag, str(path), f"a file of at most {max_bytes} bytes "
                                           f"(it has {st.st_size})")


def check_distinct(inputs: dict, outputs: dict, folders: dict | None = None) -> None:
    """Refuse, before any work, an output that is one of the inputs: ``inputs`` and
    ``outputs`` map a flag to a path (None: not given). An output names an input when both
    are the same file by :func:`os.path.samefile` (the same path written otherwise, a
    symbolic link to it, a hard link of it); ``folders`` (flag -> output folder) also refuse
    an input that lies inside a folder the command fills (``--overrides`` inside
    ``reproduce --out``). Two outputs that name one file are refused too (``import
    --holdout-out`` equal to ``--out`` overwrote the training part)."""
    given = [(f, Path(p)) for f, p in outputs.items() if p is not None]
    for i, (aflag, a) in enumerate(given):
        for bflag, b in given[i + 1:]:
            try:
                same = a.resolve() == b.resolve() or (a.exists() and b.exists()
                                                      and os.path.samefile(a, b))
            except OSError:
                same = False
            if same:
                raise ConfigError(bflag, str(b), f"a file other than {aflag} {a} (two outputs "
                                  "of one command never share a file)")
    for iflag, ipath in inputs.items():
        if ipath is None or not Path(ipath).exists():
            continue
        for oflag, opath in outputs.items():
            if opath is None:
                continue
            try:
                same = Path(opath).exists() and os.path.samefile(ipath, opath)
            except OSError:
                same = False
            if same:
                raise ConfigError(oflag, str(opath), f"a file other than the input {iflag} "
                                  f"{ipath} (an output never replaces an input)")
        real = Path(ipath).resolve()
        for oflag, folder in (folders or {}).items():
            top = Path(folder).resolve()
            if top == real or top in real.parents:
                raise ConfigError(iflag, str(ipath), f"a file outside the output folder "
                                  f"{oflag} {folder} (the command writes there)")
