"""Lazy package attributes (PEP 562): a package's public names are imported on first use.

Importing one light submodule (``rampnet.sim.disturbances``, ``rampnet.control.settings``,
``rampnet.learning.train_configs``) runs its package's ``__init__``; were that ``__init__`` to
import every submodule, the command line's help would import casadi, scipy and torch (issue 32:
3 s to start). ``from rampnet.sim import Plant`` works as before; the submodule is imported
when the name is first read.
"""
from __future__ import annotations

import importlib
import sys


def lazy_exports(package: str, exports: dict[str, str]):
    """``(__getattr__, __dir__)`` for the package ``package``: its attribute ``name`` is the
    attribute of the same name of the module ``exports[name]`` (a relative name as in
    ``from .mpc import``: ``".mpc"``, ``"..models.pinn_net"``), imported on first access and
    then kept in the package's namespace."""

    def __getattr__(name: str):
        where = exports.get(name)
        if where is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(where, package), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(exports))

    return __getattr__, __dir__
