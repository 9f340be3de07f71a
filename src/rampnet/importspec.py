"""Load a user's object from an explicit ``"package.module:attribute"`` spec (no eval).

Used where a user plugs in their own code by name: a trajectory (``rampnet fly --trajectory
mymod:MyTrajectory``, ``FlightSpec.trajectory``, sweep configs) or a plant factory
(``rampnet collect --plant mymod:make_plant``). The module is imported with
:func:`importlib.import_module` (it must be importable: installed, or on ``PYTHONPATH``), the
attribute is read with ``getattr`` (dots walk nested attributes, e.g. ``mod:Class.build``).
"""
from __future__ import annotations

import importlib
import re

from rampnet.errors import ConfigError, RampnetError, UserCodeError

_SPEC = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*$")


def is_import_spec(text) -> bool:
    """True when ``text`` has the form ``"module.path:attr"``."""
    return isinstance(text, str) and bool(_SPEC.match(text))


def load_object(spec: str, field: str = "spec"):
    """The object named by ``spec`` (``"module:attr"``); ConfigError naming ``field`` otherwise."""
    if not is_import_spec(spec):
        raise ConfigError(field, spec, "'package.module:attribute' (an importable module, a "
                                       "colon, a name defined in it)")
    module_name, attr = spec.split(":")
    try:
        obj = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError(field, spec, f"an importable module ({type(exc).__name__}: {exc}; "
                                       "is it installed or on PYTHONPATH?)") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ConfigError(field, spec, f"a name defined in module {module_name!r} (no "
                                           f"attribute {part!r})")
        obj = getattr(obj, part)
    return obj


def call_user(fn, spec: str, what: str, *args, **kwargs):
    """``fn(*args, **kwargs)`` for a user's ``fn`` loaded from ``spec``: an exception it raises
    (other than rampnet's own errors and interrupts) becomes a :class:`UserCodeError` naming
    ``what`` and ``spec``, so it is reported as the user's (exit 2), with the cause chained."""
    try:
        return fn(*args, **kwargs)
    except RampnetError:
        raise
    except Exception as exc:  # noqa: BLE001 - the user's code: any exception is theirs
        raise UserCodeError(what, spec, exc) from exc


def user_factory(spec: str, what: str, field: str):
    """The callable named by ``spec``, wrapped by :func:`call_user` (ConfigError when it is
    not callable)."""
    fn = load_object(spec, field)
    if not callable(fn):
        raise ConfigError(field, spec, f"a function or class ({what})")
    return lambda *args, **kwargs: call_user(fn, spec, what, *args, **kwargs)


__all__ = ["is_import_spec", "load_object", "call_user", "user_factory"]
