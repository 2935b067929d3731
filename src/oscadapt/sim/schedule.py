"""A simulation problem as engines see it: closed loops on consecutive time segments.

Scheduled changes (adaptation released, parameters changed, command stepped) split the run into
segments with one :class:`~oscadapt.sim.closedloop.ClosedLoop` each; engines integrate each
segment separately, so those changes are exact segment boundaries, never stepped over.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError, check_real
from .closedloop import ClosedLoop


@dataclass(frozen=True)
class SolverOptions:
    """Accuracy and safety settings of an engine.

    Parameters
    ----------
    method
        The scipy integrator of the reference engine (``DOP853``, ``RK45``, ``Radau``, ``BDF``,
        ``LSODA``); Radau or BDF for stiff loops such as stick-slip.
    rtol, atol
        Relative and absolute tolerances of the local error.
    divergence_bound
        A run stops as diverged when any state exceeds this in magnitude, or turns non-finite.
    max_events
        A run stops with an error after this many switching events (Zeno protection).
    max_step
        The longest step. A guard is checked at step ends, so an excursion across a switching
        surface shorter than a step can be missed; no excursion longer than ``max_step`` is.
    """

    method: str = "DOP853"
    rtol: float = 1e-8
    atol: float = 1e-10
    divergence_bound: float = 1e6
    max_events: int = 200_000
    max_step: float = 0.05

    METHODS = ("DOP853", "RK45", "RK23", "Radau", "BDF", "LSODA")

    def __post_init__(self):
        if self.method not in self.METHODS:
            raise ParameterError("method", self.method, "one of " + ", ".join(self.METHODS))
        rtol = check_real("rtol", self.rtol, positive=True)
        if not 1e-13 <= rtol < 1:
            raise ParameterError("rtol", rtol, "a number in [1e-13, 1)")
        object.__setattr__(self, "rtol", rtol)
        object.__setattr__(self, "atol", check_real("atol", self.atol, positive=True))
        object.__setattr__(self, "divergence_bound",
                           check_real("divergence_bound", self.divergence_bound, positive=True))
        object.__setattr__(self, "max_step", check_real("max_step", self.max_step, positive=True))
        if isinstance(self.max_events, bool) or not isinstance(self.max_events, int) or self.max_events < 1:
            raise ParameterError("max_events", self.max_events, "an integer >= 1")


@dataclass(frozen=True)
class Segment:
    """The closed loop in force on [t_start, t_end]."""

    t_start: float
    t_end: float
    loop: ClosedLoop


@dataclass(frozen=True)
class Schedule:
    """Consecutive segments, the initial values by state name, and the output grid."""

    segments: tuple[Segment, ...]
    initial: dict
    output_dt: float = 0.01
    options: SolverOptions = field(default_factory=SolverOptions)

    @property
    def t_end(self) -> float:
        return self.segments[-1].t_end

    @property
    def state_names(self) -> tuple[str, ...]:
        return self.segments[0].loop.state_names

    def y0(self) -> np.ndarray:
        """The initial state vector, in the order of :attr:`state_names`."""
        return self.segments[0].loop.initial_vector(self.initial)

    def sample_times(self) -> np.ndarray:
        """0, dt, 2 dt, ... and t_end."""
        n = int(np.floor(self.t_end / self.output_dt + 1e-9))
        t = np.arange(n + 1) * self.output_dt
        if self.t_end - t[-1] > 1e-9 * self.output_dt:
            t = np.append(t, self.t_end)
        else:
            t[-1] = self.t_end
        return t
