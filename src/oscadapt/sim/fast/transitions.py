"""The hybrid transitions of the compiled integrator: the discrete state at the start and
after a scheduled change, a guard firing (latching, sliding, grazing), the guards due at once
without a crossing to locate (carried past by a time event's jump, or put on their surface by
another switch) and the event log. Each decision is one of :mod:`oscadapt.hybrid`'s (as
:mod:`oscadapt.sim.reference` takes them)."""

from __future__ import annotations

from ...hybrid import SLIDE
from .codes import (
    D_GRAZINGS, D_SLIDING, META_NMEM, META_NSLOT, R_MO, R_V, R_VD, SL_MEM_HI, SL_MEM_LO, SL_MEMORY, SL_NGUARDS,
    SL_PROVISIONAL, SL_RATE, SL_SLIDES,
)
from .kernel import (
    _hot, _inputs, _latch, _start, _switch_of, carried_past, crosses_at_once, on_surface,
    slide_kept,
)
from .field import _equivalent_unit, _guard_value, _rate_along_flow


@_hot
def _initial_discrete(t, y, modes, mems, ctx, p, ad, wk):
    """Modes and memories at the start, from the elements' inputs and rates (two passes)."""
    fns, slot, s = ctx
    nslot = slot[0, META_NSLOT]
    for i in range(nslot):
        modes[i] = slot[1 + i, SL_PROVISIONAL]
    for k in range(slot[0, META_NMEM]):
        mems[k] = 0.0
    _inputs(fns, t, y, modes, mems, p, ad, wk[3], s)
    for i in range(nslot):
        modes[i] = _start(fns, i, s[R_V, i], 0.0, mems, p)
    _inputs(fns, t, y, modes, mems, p, ad, wk[3], s)
    for i in range(nslot):
        modes[i] = _start(fns, i, s[R_V, i], s[R_VD, i], mems, p)


@_hot
def _reconcile(t, y, modes, mems, ctx, p, ad, wk):
    """The discrete state after a scheduled change: memory is kept, and a slide while its
    surface is still reached (a change that moves the switching value off it, e.g. a step of
    the command under a gate on u, leaves the slide; see HybridElement.reconcile)."""
    fns, slot, s = ctx
    _inputs(fns, t, y, modes, mems, p, ad, wk[3], s)
    for i in range(slot[0, META_NSLOT]):
        if slot[1 + i, SL_SLIDES] and modes[i] == SLIDE:
            value = s[R_VD, i] if slot[1 + i, SL_RATE] else s[R_V, i]
            if slide_kept(value, s[R_V, i]):
                continue
        elif slot[1 + i, SL_MEMORY]:
            continue
        modes[i] = _start(fns, i, s[R_V, i], s[R_VD, i], mems, p)



@_hot
def _fires_at_once(i, back_to, t, y, modes, mems, ctx, p, ad, wk):
    """True when slot ``i``'s guard back to mode ``back_to`` is on its surface at (t, y) and
    moving across it (as reference._fires_at_once)."""
    fns, slot, s = ctx
    big = 1.0
    for k in range(y.shape[0]):
        big = max(big, abs(y[k]))
    for j in range(slot[1 + i, SL_NGUARDS]):
        direction, target, on_rate = _switch_of(fns, i, j, modes[i], p)
        if direction == 0 or target != back_to:
            continue
        value = _guard_value(i, j, modes[i], on_rate, t, y, modes, mems, ctx, p, ad, wk[3])
        if not on_surface(value, big):
            continue
        if crosses_at_once(_rate_along_flow(i, j, t, y, modes, mems, ctx, p, ad, wk), direction, big):
            return True
    return False


@_hot
def _log_event(evlog, r, nev, cap, t, i, old, new):
    """Event ``nev`` of run ``r`` (slot ``i`` from mode ``old`` to ``new`` at t) into the log,
    while it has room; returns the number of events."""
    if nev < cap:
        evlog[r, nev, 0] = t
        evlog[r, nev, 1] = i
        evlog[r, nev, 2] = old
        evlog[r, nev, 3] = new
    return nev + 1


@_hot
def _jumped(t, y, modes, mems, ctx, p, ad, wk):
    """(slot, guard, target) of a guard of an element with memory that a jump of its input at a
    time event (a command's jump, a sampled controller's u) carried across its surface, or
    (-1, 0, 0) (as reference._jumped). Memoryless elements take their mode from the input at
    the event (:func:`_reconcile`); an element with memory would otherwise keep a mode its
    input has left, and the guard, already past, would never fire."""
    fns, slot, s = ctx
    big = 1.0
    for k in range(y.shape[0]):
        big = max(big, abs(y[k]))
    for i in range(slot[0, META_NSLOT]):
        if not slot[1 + i, SL_MEMORY] or (slot[1 + i, SL_SLIDES] and modes[i] == SLIDE):
            continue
        for j in range(slot[1 + i, SL_NGUARDS]):
            direction, target, on_rate = _switch_of(fns, i, j, modes[i], p)
            if direction == 0 or on_rate:
                continue
            value = _guard_value(i, j, modes[i], on_rate, t, y, modes, mems, ctx, p, ad, wk[3])
            if carried_past(value, direction, big):
                return i, j, target
    return -1, 0, 0


@_hot
def _fire(r, i, j, target, is_guard, t, y, modes, mems, ctx, p, ad, wk, evlog, nev, cap, cnt):
    """Slot ``i``'s event ``j`` fires at (t, y) (:func:`_switch`): the switch is logged and
    its sliding entry or grazing counted in ``cnt``; returns the number of events logged."""
    old = modes[i]
    entered, grazed = _switch(i, j, target, is_guard, t, y, modes, mems, ctx, p, ad, wk)
    cnt[D_SLIDING] += entered
    cnt[D_GRAZINGS] += grazed
    return _log_event(evlog, r, nev, cap, t, i, old, modes[i])


@_hot
def _fire_pending(jumps, r, t, y, modes, mems, ctx, p, ad, wk, evlog, nev, cap, cnt):
    """Fire, one by one, the guards due at t without a crossing to locate (:func:`_fire`):
    with ``jumps``, those a jump at a time event carried past (:func:`_jumped`), else those
    another switch put on their surface moving across (:func:`_coincident`). Returns the number
    of events logged (as reference._fire_pending)."""
    for _ in range(2 * ctx[1][0, META_NSLOT] + (1 if jumps else 0)):
        if jumps:
            i, j, target = _jumped(t, y, modes, mems, ctx, p, ad, wk)
        else:
            i, j, target = _coincident(t, y, modes, mems, ctx, p, ad, wk)
        if i < 0:
            break
        nev = _fire(r, i, j, target, True, t, y, modes, mems, ctx, p, ad, wk, evlog, nev, cap, cnt)
    return nev


@_hot
def _coincident(t, y, modes, mems, ctx, p, ad, wk):
    """(slot, guard, target) of a guard that another switch at (t, y) put on its surface and
    that crosses it at once (two gains whose updates change sign together), or (-1, 0, 0)
    (as reference._coincident)."""
    fns, slot, s = ctx
    big = 1.0
    for k in range(y.shape[0]):
        big = max(big, abs(y[k]))
    for i in range(slot[0, META_NSLOT]):
        if slot[1 + i, SL_SLIDES] and modes[i] == SLIDE:
            continue
        for j in range(slot[1 + i, SL_NGUARDS]):
            direction, target, on_rate = _switch_of(fns, i, j, modes[i], p)
            if direction == 0:
                continue
            value = _guard_value(i, j, modes[i], on_rate, t, y, modes, mems, ctx, p, ad, wk[3])
            if not on_surface(value, big):
                continue
            if crosses_at_once(_rate_along_flow(i, j, t, y, modes, mems, ctx, p, ad, wk), direction, big):
                return i, j, target
    return -1, 0, 0


@_hot
def _switch(i, j, target, is_guard, t, y, modes, mems, ctx, p, ad, wk):
    """Slot ``i``'s event fires at (t, y): the discrete state changes in place; returns
    (sliding entered, surface only grazed), as reference._switch."""
    fns, slot, s = ctx
    old = modes[i]
    lo = slot[1 + i, SL_MEM_LO]
    hi = slot[1 + i, SL_MEM_HI]
    saved = s[R_MO]
    for k in range(lo, hi):
        saved[k] = mems[k]
    if is_guard and slot[1 + i, SL_MEMORY]:
        _inputs(fns, t, y, modes, mems, p, ad, wk[3], s)
        _latch(fns, i, j, old, mems, y, s[R_V, i], s[R_VD, i], p)
    modes[i] = target
    if (slot[1 + i, SL_SLIDES] and old == SLIDE) or not _fires_at_once(i, old, t, y, modes, mems,
                                                                       ctx, p, ad, wk):
        return 0, 0
    if not slot[1 + i, SL_SLIDES]:
        modes[i] = old
        for k in range(lo, hi):
            mems[k] = saved[k]
        return 0, 1
    modes[i] = SLIDE
    mems[lo] = min(1.0, max(-1.0, _equivalent_unit(i, t, y, modes, mems, ctx, p, ad, wk)))
    return 1, 0

