"""The guards on the vector field of one discrete state, in the compiled integrator: a guard's
value, a slot's switching value, and their rates along the flow (central differences along the
known field), as :mod:`oscadapt.sim.closedloop` for the reference engine."""

from __future__ import annotations

from .codes import R_V, R_VD, SL_RATE
from .kernel import _eval, _hot, _inline, _inputs, _surface, _switch_of, _values, fd_step


@_inline
def _guard_value(i, j, mode, on_rate, t, y, modes, mems, ctx, p, ad, dy):
    """The value of guard ``j`` of slot ``i`` in ``mode`` at (t, y)."""
    fns, slot, s = ctx
    if on_rate:
        _inputs(fns, t, y, modes, mems, p, ad, dy, s)
    else:
        _values(fns, t, y, modes, mems, p, s)
        s[R_VD, i] = 0.0
    return _surface(fns, i, j, mode, mems, y, s[R_V, i], s[R_VD, i], p)


@_hot
def _flow_value(i, j, t, y, modes, mems, ctx, p, ad, dy):
    """Slot ``i``'s switching value (``j < 0``: its input, or its rate) or guard ``j``'s value."""
    fns, slot, s = ctx
    if j < 0:
        if slot[1 + i, SL_RATE]:
            _inputs(fns, t, y, modes, mems, p, ad, dy, s)
            return s[R_VD, i]
        _values(fns, t, y, modes, mems, p, s)
        return s[R_V, i]
    direction, target, on_rate = _switch_of(fns, i, j, modes[i], p)
    return _guard_value(i, j, modes[i], on_rate, t, y, modes, mems, ctx, p, ad, dy)


@_hot
def _fd_step(t, y, f):
    """The step along the field ``f`` of the central differences of a rate along the flow
    (:func:`oscadapt.hybrid.fd_step`)."""
    ymax = 0.0
    fmax = 0.0
    for k in range(y.shape[0]):
        ymax = max(ymax, abs(y[k]))
        fmax = max(fmax, abs(f[k]))
    return fd_step(t, ymax, fmax)


@_hot
def _rate_along_flow(i, j, t, y, modes, mems, ctx, p, ad, wk):
    """d/dt of :func:`_flow_value` along the flow, by central differences."""
    fns, slot, s = ctx
    f = wk[0]
    yp = wk[1]
    _eval(fns, t, y, modes, mems, p, ad, f, s)
    n = y.shape[0]
    eps = _fd_step(t, y, f)
    for k in range(n):
        yp[k] = y[k] + eps * f[k]
    up = _flow_value(i, j, t + eps, yp, modes, mems, ctx, p, ad, wk[2])
    for k in range(n):
        yp[k] = y[k] - eps * f[k]
    down = _flow_value(i, j, t - eps, yp, modes, mems, ctx, p, ad, wk[2])
    return (up - down) / (2.0 * eps)
