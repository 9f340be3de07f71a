"""The plant's n sim steps as one compiled C call.

:class:`rampnet.sim.Plant` integrates with a CasADi function of one sim step (RK4 and the
quaternion's renormalisation), which CasADi's virtual machine evaluates in ~10 us on the
2-core box: five of them per control step were a third of a nominal flight's time outside
the solver. :func:`compiled_steps` generates C for ``step.mapaccum(n)`` (n steps, the state
carried from one to the next, the other inputs one column per step; the plant's RK4 step
alone, or its whole step from the command), compiles it once per
machine into the rampnet build cache (:mod:`rampnet.native`: named by the source's digest,
checksummed) and loads it with ``casadi.external``: one call of ~2 us for the five steps.
The generated code performs the virtual machine's operations in the same order (flags
without floating-point contraction), so the two agree to the last bit in every case tested
(``tests/test_flight_cost.py``). Where no C compiler works, None: the plant keeps the
virtual machine (the reason logged once).
"""
from __future__ import annotations

import hashlib
import logging
import os

from rampnet.native import compiled_library, default_cache_root

log = logging.getLogger(__name__)

#: the C compiler's flags: optimised, no fused multiply-add (the virtual machine rounds each
#: product and sum)
FLAGS = ("-O2", "-ffp-contract=off")

_loaded: dict[str, object] = {}
#: (cache folder, $CC) -> why a build failed there (not tried again in the same place, and
#: no stop to a build elsewhere: another RAMPNET_CACHE or HOME, another CC); (folder, CC,
#: key) -> why one built function did not load (the others still do)
_failed: dict[tuple, str] = {}


def compiled_steps(step, n: int):
    """``step.mapaccum(n)`` (a CasADi SX ``Function`` whose first input is the state)
    compiled to C and loaded (cached per process and, on disk, per machine); None where it
    cannot be built."""
    import casadi as ca

    key = hashlib.sha256(f"{n}\0{step.serialize()}".encode()).hexdigest()[:16]
    if key in _loaded:
        return _loaded[key]
    try:
        root = default_cache_root()
    except RuntimeError as exc:  # no cache folder (a HOME that does not exist)
        return _unavailable(("", os.environ.get("CC", "cc")), exc)
    where = (str(root), os.environ.get("CC", "cc"))
    if where in _failed:
        return None
    if (where[0], where[1], key) in _failed:
        return None
    name = f"rampnet_plant_{key}"
    mapped = step.mapaccum(name, n)
    if mapped.name() != name:  # n = 1: CasADi hands the step itself back, under its name
        ins = mapped.sx_in() if mapped.is_a("SXFunction") else mapped.mx_in()
        mapped = ca.Function(name, ins, mapped.call(ins))
    gen = ca.CodeGenerator(name, {"with_header": False})
    gen.add(mapped)
    try:
        lib = compiled_library(gen.dump(), "rampnet-plant", root, FLAGS)
    except Exception as exc:  # noqa: BLE001 - no compiler, a failed build: the VM here
        return _unavailable(where, exc)
    try:
        _loaded[key] = ca.external(name, str(lib))
    except Exception as exc:  # noqa: BLE001 - this function alone cannot load: its VM
        return _unavailable((where[0], where[1], key), exc)
    return _loaded[key]


def _unavailable(where: tuple, exc: Exception) -> None:
    """Log once per place why the compiled steps are not available; None."""
    if where not in _failed:
        _failed[where] = f"{type(exc).__name__}: {exc}"
        log.info("compiled plant steps not available (%s); using CasADi's virtual machine",
                 _failed[where][:300])
    return None


__all__ = ["FLAGS", "compiled_steps"]
