"""A sampled-data controller inside a closed loop: its sample instants as time events.

With ``[controller] sample_period = Ts`` the controller runs as its discrete form
(:mod:`oscadapt.digital`): at each instant t_k = k Ts it measures, computes u_k from its states
at t_k and advances its states to t_k+1 with the measurement held; the plant sees u_k from
t_k + delay to t_k+1 + delay. Between instants the plant, with all its hybrid elements, is
integrated as always, with u and the controller states constant.

The engines see this as time events of the schedule (:func:`cut_at_samples`): each instant is a
segment boundary whose segment carries the event (:data:`SAMPLE`, or :data:`APPLY` for the
arrival of a delayed u), and :meth:`~oscadapt.sim.closedloop.ClosedLoop.at_event` is the state's
jump there. The loop's state vector holds what the discrete controller keeps between instants:
the held input ``u_held``, the advanced states ``<state>_next`` (written at t_k, taken at
t_k+1) and, with a delay, ``u_next`` (computed at t_k, applied at t_k + delay).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import BudgetError
from . import codes

#: The event at a segment's start: none, a sample instant, the arrival of a delayed u.
NONE, SAMPLE, APPLY = "", "sample", "apply"
#: The loop functions' bit for each of them (``loop_sample``'s ``ev``).
_EVENT_BITS = {APPLY: codes.EV_APPLY, SAMPLE: codes.EV_SAMPLE}
#: Instants closer than this (relative to max(1, |t|)) to a segment boundary are on it.
ON_BOUNDARY = 1e-12
#: Bytes a run keeps per sample event (its segment, and the compiled engine's row of it): an
#: upper estimate for the memory budget.
EVENT_BYTES = 1024


@dataclass(frozen=True)
class Sampling:
    """How a loop's controller is sampled.

    Parameters
    ----------
    period
        The sampling period Ts > 0.
    delay
        The computation delay in [0, Ts]: u_k reaches the plant at t_k + delay.
    method
        How the states advance over an interval: ``"exact"``, ``"euler"`` or ``"tustin"``
        (docs/sampled.md).
    quantization
        None, or (bits, ranges): an ADC on the measured channels (ranges one per channel).
    adapt_from
        The time adaptation starts (the interval holding it adapts over its part after it;
        ``inf``: never).
    """

    period: float
    delay: float = 0.0
    method: str = "exact"
    quantization: tuple | None = None
    adapt_from: float = 0.0

    def instants(self, t0: float, t1: float) -> np.ndarray:
        """The sample instants k Ts in [t0, t1)."""
        k0 = math.ceil(t0 / self.period - ON_BOUNDARY)
        k1 = math.ceil(t1 / self.period - ON_BOUNDARY)
        return np.arange(k0, k1) * self.period

    def count(self, t_end: float) -> float:
        """How many time events a run to ``t_end`` has (an estimate in floats, for budgets)."""
        return (t_end / self.period + 1.0) * (2.0 if self.delay > 0.0 else 1.0)

    def quantization_table(self) -> dict | None:
        """The ADC as :func:`oscadapt.digital.discretize` takes it."""
        if self.quantization is None:
            return None
        bits, ranges = self.quantization
        return {"bits": bits, "range": list(ranges)}


def cut_at_samples(segments: tuple, max_steps: int, max_memory_mb: float = math.inf) -> tuple:
    """The segments cut at every sample instant (and delayed arrival) of the run's
    :class:`Sampling`, each piece carrying the events at its start in the order they act
    (:data:`APPLY` before :data:`SAMPLE` at one instant). A run without sampling is left as it
    is.

    Raises
    ------
    ScenarioError
        When the segments' loops are sampled differently (an event may not change it).
    BudgetError
        When the run would have more than ``max_steps`` (``solver.max_steps``) sample events
        (each one is at least one step), or they would take more than ``max_memory_mb``.
    """
    from ..errors import ScenarioError
    from .schedule import Segment

    samplings = {getattr(seg.loop, "sampling", None) for seg in segments}
    if samplings == {None}:
        return segments
    if len(samplings) > 1:
        raise ScenarioError("events: the controller's sampling (controller.sample_period, delay, "
                            "quantization, sample_method) is the same in every segment; an event "
                            "may not change it")
    (sampling,) = samplings
    t0, t1 = segments[0].t_start, segments[-1].t_end
    total = sampling.count(t1 - t0)
    if total > max_steps:
        raise BudgetError(f"controller.sample_period = {sampling.period:g} gives about {total:.4g} sample "
                          f"events, more than solver.max_steps = {max_steps} (each is at least one "
                          "step); raise controller.sample_period or solver.max_steps")
    if total * EVENT_BYTES / 2**20 > max_memory_mb:
        raise BudgetError(f"controller.sample_period = {sampling.period:g} gives about {total:.4g} sample "
                          f"events, about {total * EVENT_BYTES / 2**20:.4g} MiB, more than "
                          f"solver.max_memory_mb = {max_memory_mb:g}; raise controller.sample_period "
                          "or solver.max_memory_mb")
    instants = sampling.instants(t0, t1).tolist()
    events = [(t, SAMPLE) for t in instants]
    if sampling.delay > 0.0:
        events += [(t + sampling.delay, APPLY) for t in instants]
    events.sort(key=lambda e: (e[0], e[1] != APPLY))
    merged: list[tuple[float, tuple[str, ...]]] = []
    for t, kind in events:
        if merged and t - merged[-1][0] <= ON_BOUNDARY * max(1.0, abs(t)):  # one instant
            kinds = merged[-1][1] + (kind,)
            merged[-1] = (merged[-1][0], tuple(sorted(kinds, key=lambda e: e != APPLY)))
        elif t1 - t > ON_BOUNDARY * max(1.0, abs(t)):
            merged.append((t, (kind,)))
    out, k = [], 0
    for seg in segments:
        while k < len(merged) and merged[k][0] < seg.t_start - ON_BOUNDARY * max(1.0, abs(seg.t_start)):
            k += 1
        start, first = seg.t_start, seg.events
        if k < len(merged) and abs(merged[k][0] - start) <= ON_BOUNDARY * max(1.0, abs(start)):
            first = first + merged[k][1]
            k += 1
        pieces = [(start, first)]
        while k < len(merged) and seg.t_end - merged[k][0] > ON_BOUNDARY * max(1.0, abs(seg.t_end)):
            pieces.append(merged[k])
            k += 1
        ends = [t for t, _ in pieces[1:]] + [seg.t_end]
        out += [Segment(a, b, seg.loop, ev) for (a, ev), b in zip(pieces, ends)]
    return tuple(out)


def event_bits(events: tuple[str, ...]) -> int:
    """The time events of one instant as the loop functions take them (``loop_sample``'s
    ``ev``: :data:`APPLY` and :data:`SAMPLE` as bits, a delayed u applied first)."""
    return sum(_EVENT_BITS[event] for event in set(events))
