"""The hybrid transitions of the compiled integrator: those of :mod:`oscadapt.sim.transitions`
(written once for both engines), bound to the primitives below and compiled in, and the vector
field of a discrete state with its slides' equivalent values in place (:func:`_rhs`).

The model of the loop ``m`` is ``(ctx, p, ad, wk)``: the loop functions and the slot array with
the loop functions' work rows ``ctx = (fns, slot, s)``, the segment's parameters and adaptation
flag, and the integrator's scratch rows. The memories are the flat array ``mems`` (slot ``i``'s
in ``mems[SL_MEM_LO:SL_MEM_HI]``, a sliding slot's equivalent value first), and a switch is
logged into ``log = (r, evlog, cap, cnt)``: run ``r``'s rows of the event log, their number,
and the run's counters. The events of a discrete state are the rows of ``evs`` (slot, guard,
kind, direction, target, on rate).
"""

from __future__ import annotations

from .. import transitions as _shared
from ..codes import (
    D_GRAZINGS, D_SLIDING, META_NMEM, META_NSLOT, R_MO, R_MS, R_V, R_VD, SL_MEM_HI, SL_MEM_LO, SL_MEMORY,
    SL_NGUARDS, SL_PROVISIONAL, SL_RATE, SL_SLIDES,
)
from .kernel import (
    _eval, _hot, _inline, _inputs, _latch, _start, _surface, _switch_of, _values, carried_past,
    crosses_at_once, equivalent_value, fd_step, guard_offset, on_surface, restart_value, slide_kept,
)


@_inline
def _n_slots(m):
    return m[0][1][0, META_NSLOT]


@_inline
def _slides(m, i):
    return m[0][1][1 + i, SL_SLIDES] != 0


@_inline
def _has_memory(m, i):
    return m[0][1][1 + i, SL_MEMORY] != 0


@_inline
def _uses_rate(m, i):
    return m[0][1][1 + i, SL_RATE] != 0


@_inline
def _n_guards(m, i):
    return m[0][1][1 + i, SL_NGUARDS]


@_inline
def _provisional(m, i):
    return m[0][1][1 + i, SL_PROVISIONAL]


@_inline
def _clear_memories(m, mems):
    for k in range(m[0][1][0, META_NMEM]):
        mems[k] = 0.0


@_inline
def _slot_inputs(m, t, y, modes, mems):
    ctx, p, ad, wk = m
    fns, slot, s = ctx
    _inputs(fns, t, y, modes, mems, p, ad, wk[3], s)
    return s[R_V], s[R_VD]


@_inline
def _slot_values(m, t, y, modes, mems):
    ctx, p, ad, wk = m
    fns, slot, s = ctx
    _values(fns, t, y, modes, mems, p, s)
    return s[R_V]


@_inline
def _field(m, t, y, modes, mems):
    ctx, p, ad, wk = m
    fns, slot, s = ctx
    f = wk[0]
    _eval(fns, t, y, modes, mems, p, ad, f, s)
    return f


@_inline
def _displaced(m, y, f, h):
    yp = m[3][1]
    for k in range(y.shape[0]):
        yp[k] = y[k] + h * f[k]
    return yp


@_inline
def _switch_of_slot(m, i, j, mode):
    return _switch_of(m[0][0], i, j, mode, m[1])


@_inline
def _surface_of(m, i, j, mode, mems, y, v, vd):
    return _surface(m[0][0], i, j, mode, mems, y, v, vd, m[1])


@_inline
def _event_of(m, evs, e):
    return evs[e, 0], evs[e, 1], evs[e, 2], evs[e, 3], evs[e, 4], evs[e, 5] != 0


@_inline
def _max_abs(y):
    big = 0.0
    for k in range(y.shape[0]):
        big = max(big, abs(y[k]))
    return big


@_inline
def _start_slot(m, i, v, vd, mems):
    return _start(m[0][0], i, v, vd, mems, m[1])


@_inline
def _latch_slot(m, i, j, mode, t, y, modes, mems):
    ctx, p, ad, wk = m
    fns, slot, s = ctx
    _inputs(fns, t, y, modes, mems, p, ad, wk[3], s)
    _latch(fns, i, j, mode, mems, y, s[R_V, i], s[R_VD, i], p)


@_inline
def _copy_memories(m, mems, out):
    for k in range(m[0][1][0, META_NMEM]):
        out[k] = mems[k]


@_inline
def _save_memory(m, i, mems):
    slot, s = m[0][1], m[0][2]
    saved = s[R_MO]
    for k in range(slot[1 + i, SL_MEM_LO], slot[1 + i, SL_MEM_HI]):
        saved[k] = mems[k]
    return saved


@_inline
def _restore_memory(m, i, mems, saved):
    slot = m[0][1]
    for k in range(slot[1 + i, SL_MEM_LO], slot[1 + i, SL_MEM_HI]):
        mems[k] = saved[k]


@_inline
def _set_slide_value(m, i, mems, alpha):
    mems[m[0][1][1 + i, SL_MEM_LO]] = alpha


@_inline
def _scale(y):
    return max(1.0, _max_abs(y))


@_inline
def _add_event(m, evs, ne, i, j, kind, direction, target, on_rate):
    evs[ne, 0] = i
    evs[ne, 1] = j
    evs[ne, 2] = kind
    evs[ne, 3] = direction
    evs[ne, 4] = target
    evs[ne, 5] = 1 if on_rate else 0
    return ne + 1


@_inline
def _log_switch(m, log, nev, t, i, old, new, entered, grazed):
    r, evlog, cap, cnt = log
    cnt[D_SLIDING] += entered
    cnt[D_GRAZINGS] += grazed
    if nev < cap:
        evlog[r, nev, 0] = t
        evlog[r, nev, 1] = i
        evlog[r, nev, 2] = old
        evlog[r, nev, 3] = new
    return nev + 1


_bound = _shared.bind({
    "n_slots": _n_slots, "slides": _slides, "has_memory": _has_memory, "uses_rate": _uses_rate,
    "n_guards": _n_guards, "provisional": _provisional, "clear_memories": _clear_memories,
    "slot_inputs": _slot_inputs, "slot_values": _slot_values, "field": _field,
    "displaced": _displaced, "switch_of": _switch_of_slot, "surface": _surface_of,
    "event_of": _event_of, "max_abs": _max_abs, "start": _start_slot, "latch": _latch_slot, "copy_memories": _copy_memories,
    "save_memory": _save_memory, "restore_memory": _restore_memory,
    "set_slide_value": _set_slide_value, "scale": _scale, "add_event": _add_event,
    "log_switch": _log_switch,
    # inlined where events are located
}, jit=_hot, jits={"event_value": _inline, "guard_value": _inline, "start_value": _inline},
    decisions={"carried_past": carried_past, "crosses_at_once": crosses_at_once,
               "equivalent_value": equivalent_value, "fd_step": fd_step, "guard_offset": guard_offset,
               "on_surface": on_surface, "restart_value": restart_value, "slide_kept": slide_kept})
rate_along_field = _bound.rate_along_field
guard_rates = _bound.guard_rates
is_sliding = _bound.is_sliding
with_sliding = _bound.with_sliding
slide_end_rate = _bound.slide_end_rate
events_of = _bound.events_of
event_value = _bound.event_value
start_value = _bound.start_value
initial_discrete = _bound.initial_discrete
reconcile = _bound.reconcile
fire = _bound.fire
fire_pending = _bound.fire_pending


@_inline
def _rhs(t, y, vf, dy):
    """dy: the vector field ``vf`` of a piece at (t, y), with the equivalent values in place
    when a slot slides (:func:`with_sliding`). ``vf`` = (modes, mems, ctx, sliding, p, ad, wk):
    the discrete state, the loop's functions and work rows, whether a slot slides, the
    segment's parameters and adaptation flag, the integrator's scratch rows."""
    modes, mems, ctx, sliding, p, ad, wk = vf
    fns, slot, s = ctx
    if sliding:
        ms = s[R_MS]
        with_sliding((ctx, p, ad, wk), t, y, modes, mems, ms)
        _eval(fns, t, y, modes, ms, p, ad, dy, s)
    else:
        _eval(fns, t, y, modes, mems, p, ad, dy, s)
