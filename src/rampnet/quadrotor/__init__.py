"""Airframe parameters and the nominal ODE (paper Eq. 8)."""
from rampnet.quadrotor.dynamics import (
    NU,
    NX,
    STATE_NAMES,
    hover_input,
    hover_state,
    nominal_ode,
)
from rampnet.quadrotor.params import GRAVITY, Airframe, hummingbird
from rampnet.quadrotor.quaternion import quat_rotate, quat_rotate_inverse

__all__ = [
    "NX", "NU", "STATE_NAMES", "GRAVITY", "Airframe", "hummingbird", "nominal_ode",
    "hover_state", "hover_input", "quat_rotate", "quat_rotate_inverse",
]
