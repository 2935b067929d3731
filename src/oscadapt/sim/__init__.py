"""Simulation: the closed loop, schedules, engines and trajectories."""

from .closedloop import ClosedLoop
from .reference import simulate_reference
from .schedule import Schedule, Segment, SolverOptions
from .statespace import StateSpaceLoop
from .trajectory import Trajectory

__all__ = ["ClosedLoop", "Schedule", "Segment", "SolverOptions", "StateSpaceLoop", "Trajectory", "simulate_reference"]
