"""Controllers: real-time tracking MPC over any dynamics model (acados or CasADi backend).

The names below are imported on first use (:mod:`rampnet.lazy`): the settings' tables
(``rampnet.control.settings``) are read by the command line's parser without the MPC."""
from rampnet.lazy import lazy_exports

_EXPORTS = {"MpcController": ".mpc", "FALLBACK_NONE": ".mpc", "FALLBACK_SHIFTED_PLAN": ".mpc",
            "FALLBACK_HOVER": ".mpc", "ControllerProtocol": ".protocol",
            "MpcSettings": ".settings"}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = ["MpcController", "MpcSettings", "ControllerProtocol", "FALLBACK_NONE",
           "FALLBACK_SHIFTED_PLAN", "FALLBACK_HOVER"]
