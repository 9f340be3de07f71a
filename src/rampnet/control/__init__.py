"""Controllers: real-time tracking MPC over any dynamics model (acados or CasADi backend)."""
from rampnet.control.mpc import FALLBACK_HOVER, FALLBACK_NONE, FALLBACK_SHIFTED_PLAN, MpcController
from rampnet.control.protocol import ControllerProtocol
from rampnet.control.settings import MpcSettings

__all__ = ["MpcController", "MpcSettings", "ControllerProtocol", "FALLBACK_NONE",
           "FALLBACK_SHIFTED_PLAN", "FALLBACK_HOVER"]
