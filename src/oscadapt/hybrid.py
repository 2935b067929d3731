"""The tolerances of the hybrid (switching) semantics and the words of its stop reasons, written
once for both engines.

The reference engine reads the tolerances as Python numbers; the compiled integrator
(:mod:`oscadapt.sim.fast.integrator`) freezes them into its machine code, so this file is one of
its ``COMPILED_FROM`` sources: an edit here must be followed by the new digest there, or the
integrator refuses to import instead of running with the old values. No other module of the
package defines these names (a test checks it).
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
#: the piece is integrated again with a tiny first step.
ROOT_AT_START = 1e-13
#: Switches closer in time than this (relative to max(1, |t|)) are at the same instant ...
SAME_INSTANT = 1e-12
#: ... and more than this many of them in a row are Zeno switching: the run stops.
ZENO_SWITCHES = 50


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
