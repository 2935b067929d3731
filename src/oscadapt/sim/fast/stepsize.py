"""Step-size control of the compiled integrator, as scipy's: the error norm of a step, the
factor of the next step from it, and the initial step (Hairer, Norsett & Wanner's algorithm,
scipy's ``select_initial_step``)."""

from __future__ import annotations

import math

from .kernel import _hot, _inline
from .transitions import _rhs


SAFETY = 0.9
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0


@_hot
def _rms_scaled(a, y, rtol, atol):
    acc = 0.0
    for k in range(y.shape[0]):
        q = a[k] / (atol + abs(y[k]) * rtol)
        acc += q * q
    return math.sqrt(acc / y.shape[0])


@_hot
def _error_norm(err, y, y_new, rtol, atol):
    """scipy's RMS norm of ``err`` scaled by atol + rtol max(|y|, |y_new|)."""
    acc = 0.0
    for k in range(y.shape[0]):
        q = err[k] / (atol + max(abs(y[k]), abs(y_new[k])) * rtol)
        acc += q * q
    return math.sqrt(acc / y.shape[0])


@_inline
def _error_factor(errn, order):
    """errn ** (-1 / (order + 1)), the step-size factor before the safety factor: DOP853's
    eighth root and Rodas4's fourth as chained square roots (pow was 9% of a DOP853 batch; the
    roots agree with it to an ulp or two), DP5's fifth with pow."""
    if order == 7:
        return 1.0 / math.sqrt(math.sqrt(math.sqrt(errn)))
    if order == 3:
        return 1.0 / math.sqrt(math.sqrt(errn))
    return errn ** (-1.0 / (order + 1))


@_hot
def _initial_step(t, y, f, t_bound, ctl, order, vf):
    """scipy's select_initial_step under the control ``ctl`` = (rtol, atol, max_step) for a
    method whose error estimate has order ``order``."""
    rtol, atol, max_step = ctl
    wk = vf[6]
    n = y.shape[0]
    interval = t_bound - t
    d0 = _rms_scaled(y, y, rtol, atol)
    d1 = _rms_scaled(f, y, rtol, atol)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, interval)
    y1 = wk[5]
    f1 = wk[4]
    for k in range(n):
        y1[k] = y[k] + h0 * f[k]
    _rhs(t + h0, y1, vf, f1)
    for k in range(n):
        f1[k] = f1[k] - f[k]
    d2 = _rms_scaled(f1, y, rtol, atol) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / (order + 1))
    return min(100.0 * h0, h1, interval, max_step)


