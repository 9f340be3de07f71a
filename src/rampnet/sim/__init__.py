"""The true plant: Eq. (8) rigid body + seeded, switchable disturbances (see plant.py), and
:class:`PlantProtocol`, what any plant must offer to be flown (protocol.py)."""
from rampnet.sim.disturbances import (
    CHANGEABLE, CHANGES, N_THETA, PRESETS, Change, Disturbances, with_change)
from rampnet.sim.plant import (
    DRAG_ABS_EPS, Plant, PlantDivergedError, plant_airframe, plant_ode, plant_ode_theta)
from rampnet.sim.protocol import PlantProtocol

__all__ = ["PRESETS", "CHANGEABLE", "CHANGES", "N_THETA", "Change", "with_change",
           "plant_ode_theta",
           "Disturbances", "Plant", "PlantDivergedError", "plant_ode",
           "plant_airframe", "DRAG_ABS_EPS", "PlantProtocol"]
