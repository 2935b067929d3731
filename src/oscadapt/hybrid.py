"""The tolerances of the hybrid (switching) semantics, the decisions taken with them, and the
words of its stop reasons, written once for both engines.

The decisions are plain functions of numbers (is a guard on its surface, does it cross at once,
is a root at the restart, are two switches at the same instant, ...): the reference engine calls
them as Python, the compiled integrator (:mod:`oscadapt.sim.fast.integrator`) compiles them in
and freezes the tolerances into its machine code, so this file is one of its ``COMPILED_FROM``
sources: an edit here must be followed by the new digest there, or the integrator refuses to
import instead of running with the old values. No other module of the package defines the
tolerances, nor reads them: each engine asks these functions (a test checks both).
"""

from __future__ import annotations

#: The sliding mode of elements whose switch is a sign that can be reached from both sides.
SLIDE = 0
#: A slide is kept across a scheduled change while its switching value is within this distance
#: (relative to max(1, |v|)) of its surface.
SLIDE_KEPT = 1e-9
#: Relative step of the central differences of a quantity along the flow (rates of guards,
#: Filippov's equivalent values).
FD_STEP = 1e-7
#: Half-width of the band around a surface within which a non-sliding guard does not fire,
#: relative to max(1, |y|) at the restart: a trajectory creeping along a kink at rounding level
#: would otherwise switch back and forth without time advancing. The maps are continuous or have
#: hysteresis there, so firing this late costs an error of the same (rounding) order.
GUARD_BAND = 1e-12
#: The same for a sign switch that can slide, much narrower (it enters its slide at the
#: crossing): at a restart just after a crossing its new guard sits on the surface at rounding
#: level, and without a band that rounding could put it on the far side already, so that its
#: next crossing within the first step would not be a sign change and be missed.
SLIDE_BAND = 1e-13
#: A guard within this distance (relative to max(1, |y|)) of its surface is on it ...
ON_SURFACE = 1e-9
#: ... and crosses it at once when moving across at least this fast (relative to max(1, |y|)):
#: a guard entered where its surface's rate is itself zero (a projection released as its
#: update changes sign) is not crossed at once, whatever the rounding of that rate.
CROSSING_RATE = 1e-8
#: Steps in a row shorter than ``solver.min_step`` that stop a run.
SHORT_STEPS = 10
#: Output samples within this distance of a piece's end belong to the next piece.
SAMPLE_EDGE = 1e-12
#: A root within this distance (relative to max(1, |t|)) of a restart is at the restart itself:
#: the piece is integrated again with a tiny first step ...
ROOT_AT_START = 1e-13
#: ... of this size (relative to max(1, |t|)).
RETRY_STEP = 1e-9
#: Switches closer in time than this (relative to max(1, |t|)) are at the same instant ...
SAME_INSTANT = 1e-12
#: ... and more than this many of them in a row are Zeno switching: the run stops.
ZENO_SWITCHES = 50



# -- the decisions on these tolerances (``scale`` is max(1, |y|) where it is taken) -------------
def guard_offset(direction: float, slides: bool, scale: float) -> float:
    """How far beyond its surface, in its direction, a guard fires: :data:`SLIDE_BAND` for a
    sign switch that can slide, else :data:`GUARD_BAND`, times ``scale`` at the restart."""
    return direction * ((SLIDE_BAND if slides else GUARD_BAND) * scale)


def on_surface(value: float, scale: float) -> bool:
    """A guard's value is on its surface (:data:`ON_SURFACE`)."""
    return abs(value) <= ON_SURFACE * scale


def crosses_at_once(rate: float, direction: float, scale: float) -> bool:
    """A guard on its surface moving across it in its direction (:data:`CROSSING_RATE`)."""
    return rate * direction > CROSSING_RATE * scale


def carried_past(value: float, direction: float, scale: float) -> bool:
    """A guard already beyond its surface in its direction (a jump of its input carried it)."""
    return value * direction > ON_SURFACE * scale


def slide_kept(switching_value: float, v: float) -> bool:
    """A slide outlasts a scheduled change while its switching value stays on the surface
    (:data:`SLIDE_KEPT`, relative to max(1, |v|))."""
    return abs(switching_value) <= SLIDE_KEPT * max(1.0, abs(v))


def fd_step(t: float, y_max: float, f_max: float) -> float:
    """The step along the field of the central differences of a rate along the flow:
    :data:`FD_STEP` relative to max(1, |t|, max |y|), divided by max(1, max |f|)."""
    return FD_STEP * max(1.0, abs(t), y_max) / max(f_max, 1.0)


def equivalent_value(a: float, b: float) -> float:
    """Filippov's equivalent value alpha in [-1, 1] where the switching value's rates along the
    fields of modes -1 and +1 are ``a`` and ``b``: the combination tangent to the surface."""
    if a == b:
        return 0.0
    return -1.0 + 2.0 * a / (a - b)


def root_at_start(t_root: float, t_piece: float) -> bool:
    """A root at the restart point itself (:data:`ROOT_AT_START`): the piece is integrated again
    with a tiny first step."""
    return t_root <= t_piece + ROOT_AT_START * max(1.0, abs(t_piece))


def retry_step(t: float) -> float:
    """The first step of a piece integrated again after a root at its restart point
    (:data:`RETRY_STEP`)."""
    return RETRY_STEP * max(1.0, abs(t))


def switches_at_instant(t: float, t_last: float, before: int) -> int:
    """The switches in a row at one instant after a switch at ``t``: one more than ``before``
    when the previous switch, at ``t_last``, was at the same instant (:data:`SAME_INSTANT`),
    else 0."""
    return before + 1 if t - t_last < SAME_INSTANT * max(1.0, abs(t)) else 0


def is_zeno(switches_at_one_instant: int) -> bool:
    """More switches in a row at one instant than :data:`ZENO_SWITCHES`: the run stops."""
    return switches_at_one_instant > ZENO_SWITCHES


def too_short(steps_in_a_row: int) -> bool:
    """:data:`SHORT_STEPS` steps in a row shorter than ``solver.min_step``: the run stops."""
    return steps_in_a_row >= SHORT_STEPS



def crossed(g_old: float, g_new: float, direction: float) -> bool:
    """An event's value changed sign in its direction between two points (reaching 0 counts,
    as in scipy's ``solve_ivp``)."""
    if direction > 0:
        return g_old <= 0.0 and g_new >= 0.0
    return direction < 0 and g_old >= 0.0 and g_new <= 0.0


def restart_value(value: float, direction: float) -> float:
    """A guard's value at a restart after an event: one already beyond 0 in its direction counts
    as 0, a root at the restart point. A root that Brent's method locates may lie a rounding
    error past the firing point; where the discrete state keeps that guard (a grazing puts the
    mode back), it fires there again instead of being stepped over with its element in a mode
    its input has left."""
    return 0.0 if value * direction > 0.0 else value


def before_surface(g_old: float, g_new: float, direction: float) -> bool:
    """A guard on the near side of its surface at both ends of a step: it may still have crossed
    and come back inside the step (the excursion check)."""
    return direction * g_old < 0.0 and direction * g_new < 0.0

def edge_below(t: float) -> float:
    """Output samples at or after this time belong to the piece that starts at ``t``
    (:data:`SAMPLE_EDGE` before it: a sample at a restart is taken from the new piece)."""
    return t - SAMPLE_EDGE


def edge_above(t: float) -> float:
    """Output samples up to this time are taken at the end ``t`` of a run (:data:`SAMPLE_EDGE`
    after it)."""
    return t + SAMPLE_EDGE


# -- the reasons a run stops before t_end, in the words both engines use ------------------------
def state_text(name: str, value: float) -> str:
    """A state and its value, as the stop messages name it."""
    return f"{name} = {value:.4g}"


def diverged_message(t: float, state: str, bound: float, initial: bool = False) -> str:
    """A state beyond ``solver.divergence_bound`` (or not finite), at the start or at ``t``."""
    return (f"diverged at t = {t:.6g}: {'the initial state ' if initial else ''}{state} exceeds "
            f"the divergence bound {bound:g}")


def failed_message(t: float, why: str, state: str) -> str:
    """The integrator could not go on (its step fell below the spacing of floating-point numbers)."""
    return f"integration failed at t = {t:.6g} ({why}); largest state {state}"


def zeno_message(t: float, slot: str) -> str:
    """More than :data:`ZENO_SWITCHES` switches at the same instant."""
    return f"Zeno switching at t = {t:.9g}: slot {slot!r} switches without time advancing"


def max_events_message(t: float, max_events: int) -> str:
    """More switching events than ``solver.max_events``."""
    return (f"more than solver.max_events = {max_events} switching events by t = {t:.6g}; "
            "raise solver.max_events if this is expected")


def max_steps_message(t: float, max_steps: int) -> str:
    """More steps than ``solver.max_steps``."""
    return (f"stopped at t = {t:.6g} after solver.max_steps = {max_steps} steps; raise "
            "solver.max_steps if this is expected")


def min_step_message(t: float, min_step: float) -> str:
    """:data:`SHORT_STEPS` steps in a row shorter than ``solver.min_step``."""
    return f"stopped at t = {t:.6g}: {SHORT_STEPS} steps in a row shorter than solver.min_step = {min_step:g}"
