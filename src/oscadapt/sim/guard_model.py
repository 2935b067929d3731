"""The cubic model of a guard over a step, which both engines use to find an excursion across
its surface and back within one step (where the guard has the same sign at both ends).

The model is the cubic Hermite interpolant of the guard's values and rates along the flow at
the two ends; :func:`bump` says whether it bumps towards the surface and where its top is.
Written once, in the Python that numba compiles: the reference engine calls these functions as
they are, the compiled integrator compiles them into its loop.
"""

from __future__ import annotations

import math

from ..jitable import helper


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
