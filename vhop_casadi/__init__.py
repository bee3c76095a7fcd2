"""Model side of vhop-htf: hybrid models in CasADi, simulation, limit cycles, stability,
linearisation along the orbit."""
from .hybrid import HybridModel, Mode, ParameterError, Transition, symbols
from .integrators import segment_integrator
from .vhop import VhopParams, vhop_model, drop_state, rest_state
from .bouncing_ball import BallParams, ball_model, impact_phase
from .simulate import Simulator, Trajectory, Event, ZenoError
from .limit_cycle import LimitCycle, LimitCycleError, find_limit_cycle, output_deviation
from .stability import Stability, stability
from .linearize import orbit_linearization
from .continuation import continue_orbit
from .bifurcation_curve import continue_bifurcation
from .grazing import EventMargins, event_margins
from .design import orbit_report, sweep
from .own_time import PhaseResponse, own_time, phase_response

__all__ = ["HybridModel", "Mode", "ParameterError", "Transition", "symbols", "segment_integrator", "VhopParams",
           "vhop_model", "drop_state", "rest_state", "BallParams", "ball_model", "impact_phase", "Simulator", "Trajectory", "Event",
           "ZenoError", "LimitCycle", "LimitCycleError", "find_limit_cycle", "output_deviation", "Stability",
           "stability", "orbit_linearization", "continue_orbit", "continue_bifurcation", "EventMargins", "event_margins", "orbit_report", "sweep",
           "own_time", "phase_response", "PhaseResponse"]
