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

from rampnet.native import load_compiled

log = logging.getLogger(__name__)

#: the C compiler's flags: optimised, no fused multiply-add (the virtual machine rounds each
#: product and sum)
FLAGS = ("-O2", "-ffp-contract=off")

#: step digest -> the loaded function (the C source is generated once per step and length)
_loaded: dict[str, object] = {}


def compiled_steps(step, n: int):
    """``step.mapaccum(n)`` (a CasADi SX ``Function`` whose first input is the state)
    compiled to C and loaded (cached per process and, on disk, per machine); None where it
    cannot be built or loaded (:func:`rampnet.native.load_compiled`: remembered per cache
    folder and compiler)."""
    import casadi as ca

    key = hashlib.sha256(f"{n}\0{step.serialize()}".encode()).hexdigest()[:16]
    if key in _loaded:
        return _loaded[key]
    name = f"rampnet_plant_{key}"
    mapped = step.mapaccum(name, n)
    if mapped.name() != name:  # n = 1: CasADi hands the step itself back, under its name
        ins = mapped.sx_in() if mapped.is_a("SXFunction") else mapped.mx_in()
        mapped = ca.Function(name, ins, mapped.call(ins))
    gen = ca.CodeGenerator(name, {"with_header": False})
    gen.add(mapped)
    fn = load_compiled(gen.dump(), "rampnet-plant", lambda lib: ca.external(name, str(lib)),
                       FLAGS, "compiled plant steps", log)
    if fn is not None:
        _loaded[key] = fn
    return fn


__all__ = ["FLAGS", "compiled_steps"]
