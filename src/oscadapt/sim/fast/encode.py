"""From a :class:`~oscadapt.sim.schedule.Schedule` to the compiled engine's arrays.

Each segment's closed loop gives its generated code (:func:`~oscadapt.sim.fast.codegen.compiled`,
the same for every segment: the state vector cannot change during a run) and its packed
parameter vector; the solver options and flags go to the layouts of :mod:`oscadapt.sim.codes`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import SimulationError
from ..schedule import Schedule
from .. import codes as C
from ..sampling import event_bits
from ..loopcode import LoopCode, generate, packed_parameters
from .codegen import compiled



@dataclass(frozen=True)
class Encoded:
    """A schedule as the compiled module's arrays, with the names needed to read its output.

    Attributes
    ----------
    code : LoopCode
        The loop structure's generated module.
    ip : ndarray of int64, shape (nseg, N_IP)
        Flags per segment (adapting, reconcile, the time events at its start).
    fp : ndarray of float64, shape (nseg, NP)
        Parameters per segment.
    tseg : ndarray, shape (nseg + 1,)
        Segment boundaries.
    ts : ndarray
        Output sample times (``Schedule.sample_times()``).
    y0 : ndarray
        Initial state.
    opt : ndarray, shape (N_OPT,)
        The solver options in the layout ``OPT_*`` of :mod:`oscadapt.sim.codes`.
    state_names, columns, slot_names
        Names of the states, of the output columns, and of the slots.
    """

    code: LoopCode
    ip: np.ndarray
    fp: np.ndarray
    tseg: np.ndarray
    ts: np.ndarray
    y0: np.ndarray
    opt: np.ndarray
    state_names: tuple[str, ...]
    slot_names: tuple[str, ...]

    @property
    def columns(self) -> tuple[str, ...]:
        return self.code.columns


def encode_schedule(schedule: Schedule) -> Encoded:
    """The compiled engine's arrays for ``schedule`` (made once per schedule and kept in its
    ``memo``: the engine only reads them).

    Raises
    ------
    SimulationError
        When the segments' loops differ in structure, or a loop cannot be compiled.
    """
    enc = schedule.memo.get("fast")
    if enc is None:
        enc = schedule.memo["fast"] = _encode(schedule)
    return enc


def _encode(schedule: Schedule) -> Encoded:
    segs = schedule.segments
    code = compiled(segs[0].loop)
    ip = np.zeros((len(segs), C.N_IP), dtype=np.int64)
    fp = np.zeros((len(segs), code.n_params))
    prev = None
    for k, seg in enumerate(segs):
        if seg.loop is not segs[0].loop and generate(seg.loop).source != code.source:
            raise SimulationError("the fast engine needs the same loop structure in every segment "
                                  f"(the loop changes kind at t = {seg.t_start:g}); "
                                  "use engine='reference'")
        fp[k] = packed_parameters(seg.loop)
        ip[k, C.IP_ADAPTING] = int(bool(seg.loop.adapting))
        ip[k, C.IP_RECONCILE] = int(prev is not None and seg.loop is not prev)
        ip[k, C.IP_EVENTS] = event_bits(seg.events)
        prev = seg.loop
    tseg = np.array([segs[0].t_start] + [s.t_end for s in segs], dtype=float)
    opts = schedule.options
    method = (C.METHOD_RODAS4 if opts.method in C.IMPLICIT_METHODS
              else C.METHOD_DOP853 if opts.method == "DOP853" else C.METHOD_DP5)
    opt = np.zeros(C.N_OPT)
    opt[[C.OPT_RTOL, C.OPT_ATOL, C.OPT_BOUND, C.OPT_MAX_EVENTS, C.OPT_MAX_STEP, C.OPT_METHOD,
         C.OPT_MIN_STEP, C.OPT_MAX_STEPS, C.OPT_GUARD_SAMPLES]] = (
        opts.rtol, opts.atol, opts.divergence_bound, opts.max_events, opts.max_step, method,
        opts.min_step, opts.max_steps, opts.guard_samples)
    return Encoded(code=code, ip=ip, fp=fp, tseg=tseg, ts=schedule.sample_times(), y0=schedule.y0(),
                   opt=opt, state_names=tuple(schedule.state_names),
                   slot_names=tuple(s.name for s in segs[0].loop.slots))
