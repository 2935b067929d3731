"""The pieces of the sampled-data step map that are not a controller's own declaration.

A controller's discrete step (:mod:`oscadapt.digital.forms`) is its declared ``feedback`` and
``adapt`` (and its robust law's declared methods) glued to the helpers here: the ADC, the time
adapting within a sample interval, and the advance of the controller's states over it by each
method. They are plain numeric functions on arrays and floats, written in the subset of Python
that numba compiles (see :mod:`oscadapt.parts`) and that :mod:`oscadapt.digital.c_export`
translates to C, so the Python step, the compiled step and the exported C code are one text.

Method codes (the ``method`` entry of the parameter vector): :data:`EXACT`, :data:`EULER`,
:data:`TUSTIN`.
"""

from __future__ import annotations

import math

from ..jitable import helper


#: The method codes, as the parameter vector holds them (floats).
EXACT, EULER, TUSTIN = 0.0, 1.0, 2.0
METHODS = {"exact": EXACT, "euler": EULER, "tustin": TUSTIN}


@helper
def quantize(meas, out, bits, lsb, code_lo, code_hi):
    """The ADC: ``out[i]`` is ``meas[i]`` rounded to the nearest multiple of ``lsb[i]`` (a half
    rounds up) and clamped to the codes ``[code_lo, code_hi]`` (two's complement, ``bits``
    bits); ``bits == 0`` copies ``meas`` unchanged."""
    for i in range(meas.shape[0]):
        if bits > 0.0:
            code = math.floor(meas[i] / lsb[i] + 0.5)
            out[i] = min(max(code, code_lo), code_hi) * lsb[i]
        else:
            out[i] = meas[i]


@helper
def adapting_time(t, ts, t_on):
    """How long the controller adapts within [t, t + ts): ``ts`` from ``t_on`` on, none before,
    the part after ``t_on`` in the interval that holds it."""
    h = t + ts - t_on
    if h > ts:
        h = ts
    if h < 0.0:
        h = 0.0
    return h


@helper
def advance_constant(c, dc, h):
    """c += h dc: the exact advance of states whose rates are constant over the interval (every
    method agrees on it)."""
    for i in range(c.shape[0]):
        c[i] += h * dc[i]


@helper
def leak_factor(rate, h, method):
    """The factor f of ``c += h f c'(t_k)`` for the leakage c' = g - rate (c - c0) with g and
    rate held: exact (1 - exp(-rate h)) / (rate h), Euler 1, Tustin (trapezoidal, the bilinear
    transform) 1 / (1 + rate h / 2)."""
    z = rate * h
    if method == 1.0:
        return 1.0
    if method == 2.0:
        return 1.0 / (1.0 + 0.5 * z)
    if z == 0.0:
        return 1.0
    return -math.expm1(-z) / z


@helper
def advance_leak(c, dc, h, rate, method):
    """c += h f dc, ``dc`` the leakage law's update at t_k (see :func:`leak_factor`)."""
    advance_constant(c, dc, h * leak_factor(rate, h, method))


@helper
def average(dc, dc_end):
    """dc = (dc + dc_end) / 2: the trapezoidal rule's rate from the rates at the two ends."""
    for i in range(dc.shape[0]):
        dc[i] = 0.5 * (dc[i] + dc_end[i])


@helper
def predict(c, dc, h, c_end):
    """c_end = c + h dc: the states at the interval's end by one Euler step."""
    for i in range(c.shape[0]):
        c_end[i] = c[i] + h * dc[i]


@helper
def project_line(c, delta, bound):
    """c + delta, stopped where a gain moving outwards meets the box [-bound, bound]: the exact
    advance of a projected gain whose update is constant (a gain already beyond the bound and
    moving outwards is held by its gate, so delta is 0 there)."""
    new = c + delta
    if delta > 0.0:
        return min(new, max(bound, c))
    if delta < 0.0:
        return max(new, min(-bound, c))
    return new


@helper
def advance_projection(c, dc, h, bounds, method):
    """c += h dc (``dc`` already gated at t_k), each gain stopped at its bound except for Euler,
    whose single step may overshoot it."""
    for i in range(c.shape[0]):
        if method == 1.0:
            c[i] += h * dc[i]
        else:
            c[i] = project_line(c[i], h * dc[i], bounds[i])


@helper
def gate_from_hold(signal):
    """1 (adapt) while the hold's switching signal ``limit - |u|`` is positive, else 0."""
    if signal > 0.0:
        return 1.0
    return 0.0
