"""The search for an excursion of a guard across its surface and back within one step (where
the guard has the same sign at both ends), which both engines make: scipy, like most solvers,
looks for sign changes at step ends only, so such an excursion would be missed whatever the
tolerance.

The model is the cubic Hermite interpolant of the guard's values and rates along the flow at
the two ends; :func:`bump` says whether it bumps towards the surface and where its top is, and
:func:`excursion` checks the model on the step's dense output and refines it. Written once, in
the Python that numba compiles: the reference engine calls these functions as Python, with its
primitives (:func:`event_on_dense`, :func:`rate_on_dense`) bound in by :func:`bind`, and the
compiled integrator compiles them into its loop with its own.
"""

from __future__ import annotations

import math
import sys
import types

from ..jitable import bind_copies, helper


#: The model is checked on the dense output where its bump towards the surface, grown by this
#: factor, would reach the surface (the model is only a model) ...
BUMP_REACH = 2.0
#: ... and refined at most this many times around the guard's true top.
EXCURSION_ITERATIONS = 8


@helper
def hermite(x: float, g0: float, g1: float, d0: float, d1: float) -> float:
    """The cubic Hermite interpolant on [0, 1] of values g0, g1 and slopes d0, d1 at x."""
    x2 = x * x
    x3 = x2 * x
    return ((2.0 * x3 - 3.0 * x2 + 1.0) * g0 + (x3 - 2.0 * x2 + x) * d0
            + (3.0 * x2 - 2.0 * x3) * g1 + (x3 - x2) * d1)


@helper
def bump(G0: float, G1: float, D0: float, D1: float) -> float:
    """The top in (0, 1) of a bump towards 0 of the cubic Hermite model of values ``G0``, ``G1``
    < 0 and slopes ``D0``, ``D1`` (per unit interval) at 0 and 1: its highest interior maximum,
    if that rises above the ends by at least 1 / BUMP_REACH of the way to 0; else -1."""
    # p'(x) = a x^2 + b x + c
    a = 6.0 * (G0 - G1) + 3.0 * (D0 + D1)
    b = 6.0 * (G1 - G0) - 4.0 * D0 - 2.0 * D1
    c = D0
    best_x = -1.0
    best_p = -math.inf
    dip = -1.0
    for k in range(2):
        if a == 0.0:
            if k == 1 or b == 0.0:
                break
            x = -c / b
        else:
            disc = b * b - 4.0 * a * c
            if disc < 0.0:
                break
            q = -0.5 * (b + math.copysign(math.sqrt(disc), b))
            if q == 0.0:
                break
            x = q / a if k == 0 else c / q
        if not (0.0 < x < 1.0):
            continue
        if 2.0 * a * x + b >= 0.0:  # a minimum
            dip = x
            continue
        px = hermite(x, G0, G1, D0, D1)
        if px > best_p:
            best_p = px
            best_x = x
    if best_x < 0.0:
        return -1.0
    # the rise is measured from the model's dip before its top where it has one (a guard that
    # starts on its surface after a switch, moves away and comes back), else from its start
    left = hermite(dip, G0, G1, D0, D1) if 0.0 < dip < best_x else G0
    rise = best_p - max(left, G1)
    if rise <= 0.0 or best_p + (BUMP_REACH - 1.0) * rise < 0.0:
        return -1.0
    return best_x


# -- the search (each engine binds its primitives) ---------------------------------------------
def event_on_dense(m, q, e, x):
    """The value of event ``e`` at time ``x`` on the step's dense output ``q`` (the state there
    kept for :func:`rate_on_dense`)."""
    raise NotImplementedError


def rate_on_dense(m, q, e, x):
    """d/dt along the flow of event ``e``'s guard at the point ``x`` of the dense output ``q``
    where :func:`event_on_dense` last evaluated it."""
    raise NotImplementedError


PRIMITIVES = ("event_on_dense", "rate_on_dense")
#: What a compiled engine binds its compiled copy of.
DECISIONS = ("bump",)
_EPS = sys.float_info.epsilon


def excursion(m, q, e, d, xa, xb, ga, gb, ra, rb):
    """An excursion of guard event ``e`` (direction ``d``) across its surface and back within
    the step [xa, xb], on the same side of its surface at both ends (values ``ga``, ``gb``,
    rates ``ra``, ``rb``).

    The cubic Hermite model of the guard over the step says whether and where it bumps towards
    the surface; the guard is evaluated on the dense output at the top of that bump, and while
    it has not crossed there, the model is rebuilt (with the true value and rate there) on the
    part of the step that holds the true top, and checked again. Returns ``(found, xa, xb, ga,
    gb)``: the guard before its surface at xa and beyond it at xb (a bracket for Brent's
    method), and its values there. Costs nothing more than the step-end rates for a guard that
    does not bump towards its surface; each check costs a guard evaluation, each refinement a
    field evaluation and two guard evaluations more."""
    ga = d * ga
    gb = d * gb
    ra = d * ra
    rb = d * rb
    for _ in range(EXCURSION_ITERATIONS):
        w = xb - xa
        if w <= 4.0 * _EPS * max(1.0, abs(xa)):
            break
        x = bump(ga, gb, w * ra, w * rb)
        if x < 0.0:
            break
        xq = xa + w * x
        gq = d * event_on_dense(m, q, e, xq)
        if gq >= 0.0:
            return True, xa, xq, d * ga, d * gq
        rq = d * rate_on_dense(m, q, e, xq)
        if rq > 0.0:  # still rising: the top is after xq
            xa = xq
            ga = gq
            ra = rq
        else:
            xb = xq
            gb = gq
            rb = rq
    return False, xa, xb, d * ga, d * gb


def bind(primitives: dict, jit=None, decisions: dict | None = None) -> types.SimpleNamespace:
    """:func:`excursion` with an engine's ``primitives`` (each of :data:`PRIMITIVES`) and, for
    a compiled engine, its ``jit`` and compiled ``decisions`` (:data:`DECISIONS`)
    (:func:`oscadapt.jitable.bind_copies`)."""
    return bind_copies("the excursion search's", globals(), ("excursion",), primitives, PRIMITIVES,
                       jit, decisions, DECISIONS)
