"""Model side of vhop-htf: hybrid models in CasADi, simulation, limit cycles."""
from .hybrid import HybridModel, Mode, Transition
from .vhop import VhopParams, vhop_model, drop_state, rest_state
from .simulate import Simulator, Trajectory, Event, ZenoError

__all__ = ["HybridModel", "Mode", "Transition", "VhopParams", "vhop_model", "drop_state",
           "rest_state", "Simulator", "Trajectory", "Event", "ZenoError"]
