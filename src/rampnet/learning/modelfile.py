"""PINN model files: safetensors weights + a JSON header in the safetensors metadata.

Layout: one ``.safetensors`` file (no pickle anywhere). Tensors: every entry of the network's
``state_dict`` (weights, biases and the normalisation buffers ``in_mean``, ``in_std``,
``out_mean``, ``out_scale``), all float64. Metadata (strings):
  * ``rampnet.header``: JSON with ``format``, ``architecture`` (hidden widths, activation,
    inputs, T, ``ansatz``: "taylor" or "increment"; absent means "increment"), ``T``, ``airframe`` (dict), ``state_layout``, ``training`` (config and summary),
    ``data_sha256``, ``rampnet_version``, ``tensors_sha256`` (sha256 over the sorted tensor
    names, dtypes, shapes and bytes) and free-form ``extra``;
  * ``rampnet.header_sha256``: sha256 of the header string itself, so a flipped bit in the
    header (e.g. in a number) is caught even where it leaves valid JSON.
Reading, writing and every check are those of :mod:`rampnet.safefile`, shared with
the KNODE and GP files.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from rampnet.errors import ModelFileError
from rampnet.learning.pinn import PinnNet
from rampnet.safefile import header_of, load_model_file, save_model_file
from rampnet.quadrotor.params import Airframe

MODEL_FORMAT = "rampnet.pinn/1"


def save_pinn(path: str | os.PathLike, net: PinnNet, airframe: Airframe, *,
              training: dict | None = None, data_sha256: str | None = None,
              extra: dict | None = None) -> Path:
    """Write the network and its provenance to ``path`` atomically; returns the path."""
    arrays = {k: v.detach().to(torch.float64).cpu().contiguous().numpy()
              for k, v in net.state_dict().items()}
    return save_model_file(path, MODEL_FORMAT, arrays, airframe, net.T, training=training,
                           data_sha256=data_sha256, architecture=net.architecture(),
                           extra=extra or {})


def load_pinn(path: str | os.PathLike, airframe: Airframe | None = None,
              T: float | None = None) -> tuple[PinnNet, dict]:
    """Read a model file; returns ``(net, header)``, the net in float64 and eval mode."""
    arrays, header = load_model_file(path, MODEL_FORMAT, airframe=airframe, T=T)
    arch = header.get("architecture", {})
    try:
        ansatz = arch.get("ansatz", "increment")  # files before the "taylor" ansatz
        net = PinnNet(float(header["T"]), tuple(arch["hidden"]), bool(arch["position_input"]),
                      dtype=torch.float64, ansatz=ansatz,
                      airframe=airframe if airframe is not None
                      else Airframe.from_dict(header["airframe"]))
        net.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in arrays.items()},
                            strict=True)
    except Exception as exc:
        raise ModelFileError(f"model file {path}: weights do not fit the architecture "
                             f"({type(exc).__name__}: {exc})") from None
    net.eval()
    for p in net.parameters():
        p.requires_grad_(False)
    return net, header


__all__ = ["MODEL_FORMAT", "save_pinn", "load_pinn", "header_of"]
