"""A simulation problem as engines see it: closed loops on consecutive time segments.

Scheduled changes (adaptation released, parameters changed, command stepped) split the run into
segments with one :class:`~oscadapt.sim.closedloop.ClosedLoop` each; engines integrate each
segment separately, so those changes are exact segment boundaries, never stepped over.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np

from ..errors import BudgetError, ParameterError, check_integer, check_real
from .closedloop import ClosedLoop
from .sampling import cut_at_samples

#: Bytes an engine keeps per logged switching event (time, slot, mode before, mode after).
EVENT_BYTES = 32
#: Bytes per output sample and signal.
SAMPLE_BYTES = 8
#: Signals per sample beyond the states (command, errors, inputs, element outputs): an upper
#: estimate used by the memory budget.
EXTRA_SIGNALS = 12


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
        The longest step. Not needed for switching: both engines find a guard's excursion
        across its surface and back within a step (a cubic model of the guard from its values
        and rates at the step ends, checked and refined on the dense output), down to
        excursions whose depth is of the order of the integration error.
    guard_samples
        Besides that, every guard is evaluated at this many evenly spaced points inside each
        step on the dense output (0, the default), an extra check that finds excursions longer
        than a step / (n + 1) whatever their shape.
    min_step
        A run stops (status ``"failed"``, trajectory kept) when its steps stay shorter than
        this (0: only when they reach the spacing of floating-point numbers).
    max_steps
        The step budget: a run stops (status ``"failed"``, trajectory kept) after this many
        steps, and a run that needs more (``t_end / max_step``) is refused up front.
    max_samples
        The most output samples (``t_end / output_dt + 1``) a run may have.
    max_memory_mb
        The memory a run's output (samples, and the event log of ``max_events`` events) may
        take, in MiB; a batch's trajectories together.
    """

    method: str = "DOP853"
    rtol: float = 1e-8
    atol: float = 1e-10
    divergence_bound: float = 1e6
    max_events: int = 200_000
    max_step: float = math.inf
    min_step: float = 0.0
    max_steps: int = 10_000_000
    max_samples: int = 1_000_000
    max_memory_mb: float = 4096.0
    guard_samples: int = 0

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
        if self.max_step != math.inf:  # the default: no limit
            object.__setattr__(self, "max_step", check_real("max_step", self.max_step, positive=True))
        min_step = check_real("min_step", self.min_step, nonnegative=True)
        if min_step > self.max_step:
            raise ParameterError("min_step", min_step, f"a step <= max_step = {self.max_step:g}")
        object.__setattr__(self, "min_step", min_step)
        for name in ("max_events", "max_steps", "max_samples"):
            object.__setattr__(self, name, check_integer(name, getattr(self, name), minimum=1))
        try:
            samples = check_integer("guard_samples", self.guard_samples, minimum=0)
        except ParameterError:
            samples = -1
        if not 0 <= samples <= 64:
            raise ParameterError("guard_samples", self.guard_samples, "an integer in [0, 64]")
        object.__setattr__(self, "guard_samples", samples)
        object.__setattr__(self, "max_memory_mb", check_real("max_memory_mb", self.max_memory_mb,
                                                             positive=True))

    def event_log_bytes(self) -> int:
        """The memory of an event log with room for ``max_events`` events."""
        return (self.max_events + 1) * EVENT_BYTES


@dataclass(frozen=True)
class Segment:
    """The closed loop in force on [t_start, t_end], and the time events at its start (the
    sampled controller's, :mod:`oscadapt.sim.sampling`), in the order they act."""

    t_start: float
    t_end: float
    loop: ClosedLoop
    events: tuple[str, ...] = ()


def cut_at_jumps(segments: tuple[Segment, ...]) -> tuple[Segment, ...]:
    """The segments cut at every instant where their loop's command jumps, each piece with the
    smooth command the loop follows there (:meth:`~oscadapt.control.command.Command.jumps`,
    :meth:`~oscadapt.control.command.Command.between`): the engines stop at each segment's end
    exactly, so a jump is never stepped over. Smooth commands leave the segments as they are."""
    out: list[Segment] = []
    for seg in segments:
        command = seg.loop.command
        cuts = [seg.t_start, *command.jumps(seg.t_start, seg.t_end).tolist(), seg.t_end]
        for a, b in zip(cuts[:-1], cuts[1:]):
            smooth = command.between(a, b)
            if smooth is command:
                out.append(Segment(a, b, seg.loop, seg.events if a == seg.t_start else ()))
                continue
            loop = seg.loop.with_command(smooth)
            if out and out[-1].loop == loop:
                loop = out[-1].loop
            out.append(Segment(a, b, loop, seg.events if a == seg.t_start else ()))
    return tuple(out)


@dataclass(frozen=True)
class Schedule:
    """Consecutive segments, the initial values by state name, and the output grid."""

    segments: tuple[Segment, ...]
    initial: Mapping
    output_dt: float = 0.01
    options: SolverOptions = field(default_factory=SolverOptions)
    #: What an engine derived from this (immutable) schedule, by engine: the compiled engine's
    #: arrays are encoded once per schedule (see :func:`oscadapt.sim.fast.encode.encode_schedule`).
    memo: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        # read-only: a scenario hands out its one schedule again and again
        object.__setattr__(self, "initial", MappingProxyType(dict(self.initial)))
        object.__setattr__(self, "segments", cut_at_samples(cut_at_jumps(tuple(self.segments)),
                                                            self.options.max_steps,
                                                            self.options.max_memory_mb))
        self.check_budget()

    def __getstate__(self) -> dict:
        return {**self.__dict__, "initial": dict(self.initial), "memo": {}}

    def __setstate__(self, state: dict) -> None:
        for key, value in state.items():
            object.__setattr__(self, key, value)
        object.__setattr__(self, "initial", MappingProxyType(dict(self.initial)))

    def n_samples(self) -> int:
        """The number of output samples, without building the grid."""
        n = math.floor(self.t_end / self.output_dt + 1e-9) + 1
        return n + (self.t_end - (n - 1) * self.output_dt > 1e-9 * self.output_dt)

    def sample_bytes(self) -> int:
        """An upper estimate of the memory of one run's output samples."""
        return self.n_samples() * (len(self.state_names) + EXTRA_SIGNALS) * SAMPLE_BYTES

    def run_bytes(self) -> int:
        """An upper estimate of one run's output memory: samples and event log."""
        return self.sample_bytes() + self.options.event_log_bytes()

    def check_budget(self) -> None:
        """Refuse, before anything runs, a schedule whose sample grid, step count or memory
        would pass the limits of its :class:`SolverOptions`.

        Raises
        ------
        BudgetError
            Naming the number that passes the limit and the key that raises it.
        """
        opts = self.options
        ratio = self.t_end / self.output_dt  # may overflow to inf: n_samples only once it is small
        if ratio + 1 > opts.max_samples:
            raise BudgetError(f"t_end / output_dt = {self.t_end:g} / {self.output_dt:g} gives {ratio + 1:.4g} "
                              f"output samples, more than solver.max_samples = {opts.max_samples}; "
                              "raise output_dt or solver.max_samples")
        steps = (self.t_end - self.segments[0].t_start) / opts.max_step
        if steps > opts.max_steps:
            raise BudgetError(f"solver.max_step = {opts.max_step:g} needs at least {steps:.4g} steps to "
                              f"reach t_end = {self.t_end:g}, more than solver.max_steps = "
                              f"{opts.max_steps}; raise solver.max_step or solver.max_steps")
        mib = self.run_bytes() / 2**20
        if mib > opts.max_memory_mb:
            raise BudgetError(f"the run would take about {mib:.4g} MiB ({self.n_samples()} samples, an "
                              f"event log for solver.max_events = {opts.max_events} events), more than "
                              f"solver.max_memory_mb = {opts.max_memory_mb:g}; lower solver.max_events "
                              "or the number of samples, or raise solver.max_memory_mb")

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
        t = np.arange(self.n_samples()) * self.output_dt
        t[-1] = self.t_end
        return t
