"""The true plant: Eq. (8) rigid body + seeded, switchable disturbances (see plant.py), and
:class:`PlantProtocol`, what any plant must offer to be flown (protocol.py).

The names below are imported on first use (:mod:`rampnet.lazy`): the presets' table
(``rampnet.sim.disturbances``) is read by the command line's parser without casadi."""
from rampnet.lazy import lazy_exports

_EXPORTS = {
    **dict.fromkeys(("CHANGEABLE", "CHANGES", "N_THETA", "PRESETS", "PRESET_NOTES", "Change",
                     "Disturbances", "with_change"), ".disturbances"),
    **dict.fromkeys(("DRAG_ABS_EPS", "Plant", "PlantDivergedError", "plant_airframe",
                     "plant_ode", "plant_ode_theta"), ".plant"),
    "PlantProtocol": ".protocol",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = ["PRESETS", "PRESET_NOTES", "CHANGEABLE", "CHANGES", "N_THETA", "Change",
           "with_change", "plant_ode_theta", "Disturbances", "Plant", "PlantDivergedError",
           "plant_ode", "plant_airframe", "DRAG_ABS_EPS", "PlantProtocol"]
