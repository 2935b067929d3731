"""The hybrid transitions, written once for both engines: the rates of the guards and switching
values along the flow, sliding (which slots slide, their equivalent values, the ends of a
slide), the events of a discrete state, the discrete state at
the start and after a scheduled change, a guard firing (latching, sliding, grazing), and the
guards due at once without a crossing to locate (carried past by a time event's jump, or put
on their surface by another switch).

Each transition is a loop over a closed loop's slots and their guards, deciding with
:mod:`oscadapt.hybrid`'s tolerances. It reaches the loop only through the *primitives* below
(how many slots, a guard's direction and value, the slots' inputs, ...), called with the
engine's model of the loop ``m`` first. :func:`bind` gives each engine its own copy of the
transitions with its primitives in place: the reference engine's are Python over its evaluators
(:mod:`oscadapt.sim.reference`), the compiled engine's are numba functions over its arrays
(:mod:`oscadapt.sim.fast.transitions`), where the copies are compiled in. So a decision is
changed here, once, for both.

The discrete state is ``modes`` (one mode per slot) and ``mems`` (the slots' memories, laid out
as the engine keeps them), both changed in place. This file is one of the compiled integrator's
``COMPILED_FROM`` sources.
"""

from __future__ import annotations

import types

import numpy as np

from ..hybrid import (
    SLIDE, carried_past, crosses_at_once, equivalent_value, fd_step, guard_offset, on_surface,
    restart_value, slide_kept,
)
from ..jitable import bind_copies


# -- the primitives (each engine binds its own; these say what they do) ------------------------
def n_slots(m):
    """The number of slots."""
    raise NotImplementedError


def slides(m, i):
    """Whether slot ``i``'s element switches on a sign it can slide on."""
    raise NotImplementedError


def has_memory(m, i):
    """Whether slot ``i``'s element has memory (latched at its switches)."""
    raise NotImplementedError


def uses_rate(m, i):
    """Whether slot ``i``'s element switches on its input's rate."""
    raise NotImplementedError


def n_guards(m, i):
    """How many guard indices slot ``i``'s element has (the most any mode has)."""
    raise NotImplementedError


def provisional(m, i):
    """The mode slot ``i`` is evaluated in before its initial state is known."""
    raise NotImplementedError


def clear_memories(m, mems):
    """Every slot's memory set to zero."""
    raise NotImplementedError


def slot_inputs(m, t, y, modes, mems):
    """(v, vd): every slot's input and its rate along the flow at (t, y)."""
    raise NotImplementedError


def event_of(m, events, e):
    """Event ``e`` of ``events`` (:func:`add_event`): (slot, guard, kind, direction, target, on
    rate)."""
    raise NotImplementedError


def max_abs(y):
    """max |y_k| (the divergence bound's measure of a state)."""
    raise NotImplementedError


def switch_of(m, i, j, mode):
    """(direction, target, on_rate) of slot ``i``'s guard ``j`` in ``mode`` (direction 0: the
    mode has no guard ``j``)."""
    raise NotImplementedError


def surface(m, i, j, mode, mems, y, v, vd):
    """The value of slot ``i``'s guard ``j`` of ``mode`` at the state ``y`` (the slot's internal
    states there) with the slot's input ``v`` and its rate ``vd``."""
    raise NotImplementedError


def slot_values(m, t, y, modes, mems):
    """v: every slot's input at (t, y) (without the rates)."""
    raise NotImplementedError


def field(m, t, y, modes, mems):
    """dy/dt at (t, y) in the discrete state (modes, mems)."""
    raise NotImplementedError


def displaced(m, y, f, h):
    """The state y + h f (in the engine's scratch: valid until the next call)."""
    raise NotImplementedError


def start(m, i, v, vd, mems):
    """Slot ``i``'s mode at input ``v`` and rate ``vd``, its memory set as at a start."""
    raise NotImplementedError


def latch(m, i, j, mode, t, y, modes, mems):
    """Slot ``i``'s memory entered when its guard ``j`` of ``mode`` fires at (t, y) (from the
    slot's input and rate there; nothing to do, and nothing evaluated, for a guard that latches
    nothing)."""
    raise NotImplementedError


def copy_memories(m, mems, out):
    """Every slot's memory copied into ``out``."""
    raise NotImplementedError


def save_memory(m, i, mems):
    """Slot ``i``'s memory, kept to be put back by :func:`restore_memory`."""
    raise NotImplementedError


def restore_memory(m, i, mems, saved):
    """Slot ``i``'s memory as :func:`save_memory` kept it."""
    raise NotImplementedError


def set_slide_value(m, i, mems, alpha):
    """Sliding slot ``i``'s equivalent value set to ``alpha``."""
    raise NotImplementedError


def scale(y):
    """max(1, max |y_i|): the scale of the tolerances at a state."""
    raise NotImplementedError


def add_event(m, events, ne, i, j, kind, direction, target, on_rate):
    """Event ``ne`` of a discrete state (slot ``i``'s guard ``j``, or the end of its slide, or
    the divergence bound: ``kind``; the direction of the sign change that fires it and the mode
    it enters) put into ``events``; returns the number of events."""
    raise NotImplementedError


def log_switch(m, log, nev, t, i, old, new, entered, grazed):
    """Switch ``nev`` (slot ``i`` from ``old`` to ``new`` at t; sliding entered, surface only
    grazed) logged and counted in ``log``; returns the number of switches logged."""
    raise NotImplementedError


PRIMITIVES = ("n_slots", "slides", "has_memory", "uses_rate", "n_guards", "provisional",
              "clear_memories", "slot_inputs", "slot_values", "field", "displaced", "switch_of",
              "surface", "event_of", "max_abs", "start", "latch", "copy_memories", "save_memory", "restore_memory",
              "set_slide_value", "scale", "add_event", "log_switch")

#: The kinds of the events of a discrete state (:func:`events_of`).
EVENT_GUARD, EVENT_SLIDE_END, EVENT_DIVERGENCE = 0, 1, 2


# -- guards and their rates along the flow -----------------------------------------------------
def guard_value(m, i, j, mode, on_rate, t, y, modes, mems):
    """The value of slot ``i``'s guard ``j`` of ``mode`` at (t, y) (``on_rate``: a guard on the
    rate of the slot's input)."""
    if on_rate:
        v, vd = slot_inputs(m, t, y, modes, mems)
        return surface(m, i, j, mode, mems, y, v[i], vd[i])
    return surface(m, i, j, mode, mems, y, slot_values(m, t, y, modes, mems)[i], 0.0)


def flow_value(m, i, j, t, y, modes, mems):
    """Slot ``i``'s switching value at (t, y) (``j`` < 0: its input, or its input's rate for an
    element that switches on the rate), or the value of its guard ``j`` in its mode."""
    if j < 0:
        if uses_rate(m, i):
            return slot_inputs(m, t, y, modes, mems)[1][i]
        return slot_values(m, t, y, modes, mems)[i]
    direction, target, on_rate = switch_of(m, i, j, modes[i])
    return guard_value(m, i, j, modes[i], on_rate, t, y, modes, mems)


def rate_along_field(m, i, j, t, y, f, modes, mems):
    """d/dt of :func:`flow_value` along the field ``f`` at (t, y): central differences with the
    step :func:`oscadapt.hybrid.fd_step` scaled to t, y and f."""
    eps = fd_step(t, scale(y), scale(f))
    up = flow_value(m, i, j, t + eps, displaced(m, y, f, eps), modes, mems)
    down = flow_value(m, i, j, t - eps, displaced(m, y, f, -eps), modes, mems)
    return (up - down) / (2.0 * eps)


def guard_rates(m, events, ne, t, y, f, modes, mems, out):
    """The rate along the field ``f`` at (t, y) of each of the ``ne`` events' guards into
    ``out`` (0 for the other events): :func:`rate_along_field` for all of them at once, the
    slots' inputs evaluated once on each side for all guards."""
    on_rate = False
    for e in range(ne):
        i, j, kind, direction, target, rate = event_of(m, events, e)
        if kind == EVENT_GUARD and rate:
            on_rate = True
    eps = fd_step(t, scale(y), scale(f))
    for side in range(2):
        h = eps if side == 0 else -eps
        yp = displaced(m, y, f, h)
        if on_rate:
            v, vd = slot_inputs(m, t + h, yp, modes, mems)
        else:
            v = slot_values(m, t + h, yp, modes, mems)
            vd = v  # not read: no guard is on a rate
        for e in range(ne):
            i, j, kind, direction, target, rate = event_of(m, events, e)
            if kind != EVENT_GUARD:
                out[e] = 0.0
                continue
            g = surface(m, i, j, modes[i], mems, yp, v[i], vd[i] if rate else 0.0)
            out[e] = g if side == 0 else (out[e] - g) / (2.0 * eps)


def rate_along_flow(m, i, j, t, y, modes, mems):
    """d/dt of :func:`flow_value` along the flow of the discrete state at (t, y)."""
    return rate_along_field(m, i, j, t, y, field(m, t, y, modes, mems), modes, mems)


# -- sliding -----------------------------------------------------------------------------------
def is_sliding(m, modes):
    """Whether a slot of the discrete state slides."""
    for i in range(n_slots(m)):
        if slides(m, i) and modes[i] == SLIDE:
            return True
    return False


def equivalent_unit(m, i, t, y, modes, mems):
    """Filippov's equivalent value of sliding slot ``i`` at (t, y): the convex combination of
    the fields of its modes -1 and +1 that is tangent to its switching surface, from the rates
    of its switching value along each (``modes`` is changed and put back)."""
    mode = modes[i]
    modes[i] = -1
    a = rate_along_flow(m, i, -1, t, y, modes, mems)
    modes[i] = 1
    b = rate_along_flow(m, i, -1, t, y, modes, mems)
    modes[i] = mode
    return equivalent_value(a, b)


def with_sliding(m, t, y, modes, mems, out):
    """``mems`` into ``out``, each sliding slot's equivalent value at (t, y) set."""
    copy_memories(m, mems, out)
    for i in range(n_slots(m)):
        if slides(m, i) and modes[i] == SLIDE:
            set_slide_value(m, i, out, equivalent_unit(m, i, t, y, modes, out))


def slide_end_rate(m, i, target, t, y, modes, mems):
    """The value of the event that ends slot ``i``'s slide towards mode ``target``: the rate of
    its switching value along the field of that mode. A slide ends where the field of the side
    it leaves to turns tangent: this rate rises through 0 in mode +1 (the equivalent value
    reaches +1) or falls through 0 in mode -1; it has no pole, the equivalent value has."""
    mode = modes[i]
    modes[i] = target
    rate = rate_along_flow(m, i, -1, t, y, modes, mems)
    modes[i] = mode
    return rate


# -- the transitions ---------------------------------------------------------------------------
def events_of(m, modes, events):
    """The events of the discrete state ``modes``, in this order, into ``events``: per slot, the
    two ends of its slide (to mode +1, then -1: its equivalent value reaching that bound) while
    it slides, else each guard its mode has (by index); then the divergence bound. Returns their
    number."""
    ne = 0
    for i in range(n_slots(m)):
        if slides(m, i) and modes[i] == SLIDE:
            for target in (1, -1):
                ne = add_event(m, events, ne, i, 0, EVENT_SLIDE_END, target, target, False)
            continue
        for j in range(n_guards(m, i)):
            direction, target, on_rate = switch_of(m, i, j, modes[i])
            if direction != 0:
                ne = add_event(m, events, ne, i, j, EVENT_GUARD, direction, target, on_rate)
    return add_event(m, events, ne, -1, 0, EVENT_DIVERGENCE, -1, 0, False)


def event_value(m, events, e, t, y, modes, mems, bound, big):
    """Event ``e``'s value at (t, y): a guard's value beyond its surface by its band (it fires
    where this changes sign in its direction; :func:`oscadapt.hybrid.guard_offset` at the scale
    ``big``, max(1, |y|) at the piece's start), the rate that ends a slide
    (:func:`slide_end_rate`), or the divergence ``bound`` less max |y|."""
    i, j, kind, direction, target, on_rate = event_of(m, events, e)
    if kind == EVENT_DIVERGENCE:
        return bound - max_abs(y)
    if kind == EVENT_SLIDE_END:
        return slide_end_rate(m, i, target, t, y, modes, mems)
    return (guard_value(m, i, j, modes[i], on_rate, t, y, modes, mems)
            - guard_offset(direction, slides(m, i), big))


def start_value(m, events, e, t, y, modes, mems, bound, big, after_event):
    """Event ``e``'s value where a piece starts at (t, y) (:func:`event_value`); at a restart
    after an event (``after_event``) a guard already past its firing point is at it
    (:func:`oscadapt.hybrid.restart_value`)."""
    value = event_value(m, events, e, t, y, modes, mems, bound, big)
    i, j, kind, direction, target, on_rate = event_of(m, events, e)
    if after_event and kind == EVENT_GUARD:
        return restart_value(value, direction)
    return value


def initial_discrete(m, t, y, modes, mems):
    """Modes and memories at the start, from the elements' inputs and rates (two passes: the
    rates depend on the modes)."""
    n = n_slots(m)
    for i in range(n):
        modes[i] = provisional(m, i)
    clear_memories(m, mems)
    v, vd = slot_inputs(m, t, y, modes, mems)
    for i in range(n):
        modes[i] = start(m, i, v[i], 0.0, mems)
    v, vd = slot_inputs(m, t, y, modes, mems)
    for i in range(n):
        modes[i] = start(m, i, v[i], vd[i], mems)


def reconcile(m, t, y, modes, mems):
    """The discrete state after a scheduled change of the loop's parameters: memory is kept,
    and a slide while its switching value is still on the surface (a change that moves it off,
    e.g. a step of the command under a gate on u, leaves the slide to the side the value is
    on); a memoryless element takes its mode from its input."""
    v, vd = slot_inputs(m, t, y, modes, mems)
    for i in range(n_slots(m)):
        if slides(m, i) and modes[i] == SLIDE:
            if slide_kept(vd[i] if uses_rate(m, i) else v[i], v[i]):
                continue
        elif has_memory(m, i):
            continue
        modes[i] = start(m, i, v[i], vd[i], mems)


def fires_at_once(m, i, back_to, t, y, modes, mems):
    """True when slot ``i``'s guard back to mode ``back_to`` is on its surface at (t, y) and
    moving across it (guards to other modes, e.g. of another play of a Prandtl-Ishlinskii
    operator that turns at the same instant, fire on their own)."""
    big = scale(y)
    for j in range(n_guards(m, i)):
        direction, target, on_rate = switch_of(m, i, j, modes[i])
        if direction == 0 or target != back_to:
            continue
        if not on_surface(guard_value(m, i, j, modes[i], on_rate, t, y, modes, mems), big):
            continue
        if crosses_at_once(rate_along_flow(m, i, j, t, y, modes, mems), direction, big):
            return True
    return False


def switch(m, i, j, target, is_guard, t, y, modes, mems):
    """Slot ``i``'s event (its guard ``j`` when ``is_guard``, else the end of its slide) fires
    at (t, y): the discrete state changes in place. Returns (sliding entered, surface only
    grazed).

    If the entered mode's guard back to the old mode fires at once (the entered mode's field
    points back across the same surface), the surface was reached from both sides: a sign
    switch slides on it; any other element (continuous across the surface) only grazed it, and
    keeps its mode and memory."""
    old = modes[i]
    saved = save_memory(m, i, mems)
    if is_guard and has_memory(m, i):
        latch(m, i, j, old, t, y, modes, mems)
    modes[i] = target
    if (slides(m, i) and old == SLIDE) or not fires_at_once(m, i, old, t, y, modes, mems):
        return 0, 0
    if not slides(m, i):
        modes[i] = old
        restore_memory(m, i, mems, saved)
        return 0, 1
    modes[i] = SLIDE
    set_slide_value(m, i, mems, min(1.0, max(-1.0, equivalent_unit(m, i, t, y, modes, mems))))
    return 1, 0


def fire(m, i, j, target, is_guard, t, y, modes, mems, log, nev):
    """Slot ``i``'s event fires at (t, y) (:func:`switch`) and is logged; returns the number of
    switches logged."""
    old = modes[i]
    entered, grazed = switch(m, i, j, target, is_guard, t, y, modes, mems)
    return log_switch(m, log, nev, t, i, old, modes[i], entered, grazed)


def jumped(m, t, y, modes, mems):
    """(slot, guard, target) of a guard of an element with memory that a jump of its input at a
    time event (a command's jump, a sampled controller's u) carried across its surface, or
    (-1, 0, 0). Memoryless elements take their mode from the input at the event
    (:func:`reconcile`); an element with memory would otherwise keep a mode its input has left,
    and the guard, already past, would never fire."""
    big = scale(y)
    for i in range(n_slots(m)):
        if not has_memory(m, i) or (slides(m, i) and modes[i] == SLIDE):
            continue
        for j in range(n_guards(m, i)):
            direction, target, on_rate = switch_of(m, i, j, modes[i])
            if direction == 0 or on_rate:
                continue
            if carried_past(guard_value(m, i, j, modes[i], on_rate, t, y, modes, mems), direction, big):
                return i, j, target
    return -1, 0, 0


def coincident(m, t, y, modes, mems):
    """(slot, guard, target) of a guard that another switch at (t, y) put on its surface and
    that crosses it at once (two gains whose updates change sign together), or (-1, 0, 0). The
    integrator would find it only as a root at the restart point, on whichever side rounding
    put it."""
    big = scale(y)
    for i in range(n_slots(m)):
        if slides(m, i) and modes[i] == SLIDE:
            continue
        for j in range(n_guards(m, i)):
            direction, target, on_rate = switch_of(m, i, j, modes[i])
            if direction == 0:
                continue
            if not on_surface(guard_value(m, i, j, modes[i], on_rate, t, y, modes, mems), big):
                continue
            if crosses_at_once(rate_along_flow(m, i, j, t, y, modes, mems), direction, big):
                return i, j, target
    return -1, 0, 0


def fire_pending(jumps, m, t, y, modes, mems, log, nev):
    """Fire, one by one, the guards due at t without a crossing to locate (:func:`fire`): with
    ``jumps``, those a jump at a time event carried past (:func:`jumped`), else those another
    switch put on their surface moving across (:func:`coincident`). Returns the number of
    switches logged."""
    for _ in range(2 * n_slots(m) + (1 if jumps else 0)):
        if jumps:
            i, j, target = jumped(m, t, y, modes, mems)
        else:
            i, j, target = coincident(m, t, y, modes, mems)
        if i < 0:
            break
        # a bool, not the literal True: compiled, a literal would type fire (and switch) a
        # second time, beside the integrator's call with a computed flag
        nev = fire(m, i, j, target, np.bool_(True), t, y, modes, mems, log, nev)
    return nev


TRANSITIONS = ("guard_value", "flow_value", "rate_along_field", "guard_rates", "rate_along_flow",
               "is_sliding", "equivalent_unit", "with_sliding", "slide_end_rate", "events_of",
               "event_value", "start_value", "initial_discrete", "reconcile", "fires_at_once", "switch",
               "fire", "jumped", "coincident", "fire_pending")


#: The decisions of :mod:`oscadapt.hybrid` the transitions take (a compiled engine binds its
#: compiled copies of them).
DECISIONS = ("carried_past", "crosses_at_once", "equivalent_value", "fd_step", "guard_offset",
             "on_surface", "restart_value", "slide_kept")


def bind(primitives: dict, jit=None, decisions: dict | None = None,
         jits: dict | None = None) -> types.SimpleNamespace:
    """The transitions with an engine's ``primitives`` (a function for each name of
    :data:`PRIMITIVES`, no more, no fewer) in place of the declarations above, each made by
    ``jit`` (for the compiled engine: a numba decorator, ``jits`` another for some names, with
    ``decisions``: its compiled functions of :data:`DECISIONS`) from this module's text
    (:func:`oscadapt.jitable.bind_copies`).

    Raises
    ------
    TypeError
        For a primitive or a decision missing, or not one of those named.
    """
    return bind_copies("the transitions'", globals(), TRANSITIONS, primitives, PRIMITIVES, jit,
                       decisions, DECISIONS, jits)
