"""Airframe parameters and the nominal ODE (paper Eq. 8)."""
from rampnet.quadrotor.dynamics import (
    NU,
    NX,
    STATE_NAMES,
    hover_input,
    hover_state,
    nominal_ode,
)
from rampnet.quadrotor.airframe_file import airframe_from_mapping, load_airframe, save_airframe
from rampnet.quadrotor.params import GRAVITY, Airframe, hummingbird, layout_positions
from rampnet.quadrotor.quaternion import quat_rotate, quat_rotate_inverse

__all__ = [
    "NX", "NU", "STATE_NAMES", "GRAVITY", "Airframe", "hummingbird", "nominal_ode",
    "hover_state", "hover_input", "quat_rotate", "quat_rotate_inverse", "load_airframe",
    "save_airframe", "airframe_from_mapping", "layout_positions",
]
