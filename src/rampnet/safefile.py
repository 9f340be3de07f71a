"""Model files of every learned model (PINN, KNODE, GP): safetensors arrays + a checked header.

On the ground of the package (it imports only errors, fileio and quadrotor), so that a model
loads without its trainer.

One ``.safetensors`` file, no pickle; arrays float64; metadata strings ``rampnet.header``
(JSON: ``format``, ``T``, ``airframe``, ``state_layout``, ``rampnet_version``,
``tensors_sha256`` - sha256 over the sorted names, dtypes, shapes and bytes - plus the
model's own fields, e.g. ``model``/``architecture``, ``training``, ``data_sha256``) and
``rampnet.header_sha256`` (sha256 of the header text, so a flipped bit in a number of the
header is caught even where it leaves valid JSON). Writes are atomic
(:func:`rampnet.fileio.atomic_write`). Loading refuses with
:class:`ModelFileError` an unreadable, truncated or damaged file, a checksum mismatch, another
format (a PINN file given as a KNODE file, say), another state layout, and (when given)
another airframe or step T.
"""
from __future__ import annotations

import hashlib
import json
import os
import struct
from pathlib import Path

import numpy as np

import rampnet
from rampnet.errors import ModelFileError, same_step
from rampnet.fileio import atomic_write, read_bytes
from rampnet.filekind import require_kind
from rampnet.quadrotor.dynamics import STATE_LAYOUT
from rampnet.quadrotor.params import Airframe, airframe_mismatch

HEADER_KEY = "rampnet.header"
#: largest model file read, bytes (a 16 x 2048 network is ~0.5 GB of float64)
MODEL_MAX_BYTES = 4 << 30
HEADER_SHA_KEY = "rampnet.header_sha256"


def tensors_sha256(arrays: dict[str, np.ndarray]) -> str:
    """sha256 over the sorted names, dtypes, shapes and bytes of named arrays (the model files'
    rule; :func:`rampnet.fileio.arrays_sha256` is the rule of datasets and flight logs)."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(json.dumps(list(a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_model_file(path: str | os.PathLike, fmt: str, arrays: dict[str, np.ndarray],
                    airframe: Airframe, T: float, model: dict | None = None, *,
                    training: dict | None = None, data_sha256: str | None = None,
                    **fields) -> Path:
    """Write ``arrays`` and the header atomically to ``path``; returns the path.

    ``model`` (architecture / hyper-parameters), ``training``, ``data_sha256`` and any further
    JSON-serialisable ``fields`` go into the header beside the checked keys.
    """
    from safetensors.numpy import save as st_save

    path = Path(path)
    arrays = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in arrays.items()}
    header = {**fields, "format": fmt, "T": float(T), "airframe": airframe.to_dict(),
              "state_layout": STATE_LAYOUT, "training": training or {},
              "data_sha256": data_sha256, "rampnet_version": rampnet.__version__,
              "tensors_sha256": tensors_sha256(arrays)}
    if model is not None:
        header["model"] = model
    text = json.dumps(header, sort_keys=True, allow_nan=True)
    blob = st_save(arrays, metadata={HEADER_KEY: text,
                                     HEADER_SHA_KEY: hashlib.sha256(text.encode()).hexdigest()})
    with atomic_write(path) as fh:
        fh.write(blob)
    return path


def read_metadata(blob: bytes, path) -> dict:
    """The safetensors metadata of file contents ``blob``, or ModelFileError if damaged."""
    if len(blob) < 8:
        raise ModelFileError(f"model file {path} is truncated ({len(blob)} bytes)")
    (n,) = struct.unpack("<Q", blob[:8])
    if n > len(blob) - 8:
        raise ModelFileError(f"model file {path} is truncated (header of {n} bytes, "
                             f"file of {len(blob)})")
    try:
        meta = json.loads(blob[8:8 + n].decode("utf-8"))["__metadata__"]
    except Exception as exc:
        raise ModelFileError(f"model file {path} has a damaged header ({exc})") from None
    if not isinstance(meta, dict):
        raise ModelFileError(f"model file {path} has a damaged header")
    return meta


def _require_model_file(path) -> None:
    require_kind(path, ("safetensors",), "model file", "a rampnet model file (.safetensors, "
                 "from rampnet train)", hints={
                     "zip": "a dataset? train a model on it: rampnet train KIND --data FILE",
                     "json": "PID gains? fly them with --controller pid --model FILE"})


def trained_lag(header: dict) -> float:
    """The rotor lag (s) a model was trained behind, from its file's header (the training
    record's ``actuator``; 0: none, as every file written before the lag existed)."""
    actuator = ((header.get("training") or {}).get("actuator") or {})
    return float(actuator.get("motor_time_constant", 0.0))


def header_of(path: str | os.PathLike) -> dict:
    """The JSON header alone (no checks beyond parsing), for inspection tools."""
    _require_model_file(path)
    blob = read_bytes(path, "model file", MODEL_MAX_BYTES)
    return json.loads(read_metadata(blob, path)[HEADER_KEY])


def load_model_file(path: str | os.PathLike, fmt: str, airframe: Airframe | None = None,
                    T: float | None = None) -> tuple[dict[str, np.ndarray], dict]:
    """Read and check a file written by :func:`save_model_file`; returns ``(arrays, header)``."""
    from safetensors.numpy import load as st_load

    path = Path(path)
    _require_model_file(path)
    try:
        blob = read_bytes(path, "model file", MODEL_MAX_BYTES)
    except FileNotFoundError:
        raise ModelFileError(f"model file {path} does not exist") from None
    except OSError as exc:
        raise ModelFileError(f"model file {path} cannot be read ({exc})") from None
    meta = read_metadata(blob, path)
    text = meta.get(HEADER_KEY)
    if not isinstance(text, str):
        raise ModelFileError(f"model file {path} is not a rampnet model file (no header)")
    if hashlib.sha256(text.encode()).hexdigest() != meta.get(HEADER_SHA_KEY):
        raise ModelFileError(f"model file {path}: header checksum mismatch (file damaged?)")
    try:
        header = json.loads(text)
        arrays = st_load(blob)
    except Exception as exc:
        raise ModelFileError(f"model file {path} is corrupt ({type(exc).__name__}: {exc})") \
            from None
    if header.get("format") != fmt:
        raise ModelFileError(f"model file {path}: format {header.get('format')!r} is not "
                             f"supported here (expected {fmt!r})")
    if header.get("state_layout") != STATE_LAYOUT:
        raise ModelFileError(f"model file {path}: state layout {header.get('state_layout')!r},"
                             f" expected {STATE_LAYOUT!r}")
    if tensors_sha256(arrays) != header.get("tensors_sha256"):
        raise ModelFileError(f"model file {path}: weights checksum mismatch (file damaged?)")
    if airframe is not None:
        why = airframe_mismatch(airframe, header.get("airframe", {}))
        if why:
            raise ModelFileError(f"model file {path} was trained for another airframe ({why})")
    if T is not None and not same_step(T, header.get("T")):
        raise ModelFileError(f"model file {path} predicts over T = {header.get('T')} s, "
                             f"expected {float(T)} s (the MPC step)")
    return arrays, header


__all__ = ["save_model_file", "load_model_file", "read_metadata", "header_of", "tensors_sha256"]
