"""Event location in the compiled integrator: the events of a discrete state (each guard of
each slot, the ends of a slide, the divergence bound: rows of ``evs`` that
:func:`oscadapt.sim.transitions.events_of` makes, valued by
:func:`oscadapt.sim.transitions.event_value`) on the dense output, Brent's method there, the
guards' rates at a step's ends (:func:`oscadapt.sim.transitions.guard_rates`), the search for a crossing and return of a guard's surface
inside one step (:func:`oscadapt.sim.guard_model.excursion`), and the earliest event of an
accepted step from all of them (:func:`_earliest_event`)."""

from __future__ import annotations

import math

from .. import guard_model
from ..transitions import EVENT_GUARD as EV_GUARD  # the kinds of events, as events_of makes them
from ..codes import D_NFEV
from .kernel import _hot, _hot_sums, _inline, before_surface, crossed, EPS
from .transitions import _rhs, event_value, guard_rates, rate_along_field
from .dense import _dense, _dense_coefficients, _interpolant


@_inline
def _event_on_dense(m, q, e, x):
    """Event ``e``'s value at time ``x`` on a step's dense output, ``q`` = (the interpolant,
    the events, the piece's vector field, the divergence bound and scale), in the loop ``m``
    (the interpolated state is left in ``wk[4]``)."""
    dense, evs, vf, bound, scale = q
    yd = m[3][4]
    _dense(dense, x, yd)
    return event_value(m, evs, e, x, yd, vf[0], vf[1], bound, scale)


@_hot_sums
def _brent(q, e, xa, xb, fa, fb):
    """Root of event ``e`` on the dense output ``q`` (as :func:`_event_on_dense` takes it) in
    [xa, xb] (scipy's brentq, xtol = rtol = 4 eps).

    ``fa``, ``fb``: the event's values at xa and xb where known (at the step's ends, from the
    step's own states), else nan (evaluated on the dense output)."""
    vf = q[2]
    m = (vf[2], vf[4], vf[5], vf[6])
    xtol = 4.0 * EPS
    rtol = 4.0 * EPS
    xpre = xa
    xcur = xb
    fpre = fa
    if math.isnan(fpre):
        fpre = _event_on_dense(m, q, e, xpre)
    fcur = fb
    if math.isnan(fcur):
        fcur = _event_on_dense(m, q, e, xcur)
    if fpre == 0.0:
        return xpre
    if fcur == 0.0 or fpre * fcur > 0.0:
        return xcur
    xblk = 0.0
    fblk = 0.0
    spre = 0.0
    scur = 0.0
    for _ in range(100):
        if fpre != 0.0 and fcur != 0.0 and (fpre < 0.0) != (fcur < 0.0):
            xblk = xpre
            fblk = fpre
            spre = xcur - xpre
            scur = spre
        if abs(fblk) < abs(fcur):
            xpre = xcur
            xcur = xblk
            xblk = xpre
            fpre = fcur
            fcur = fblk
            fblk = fpre
        delta = (xtol + rtol * abs(xcur)) / 2.0
        sbis = (xblk - xcur) / 2.0
        if fcur == 0.0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2.0 * abs(stry) < min(abs(spre), 3.0 * abs(sbis) - delta):
                spre = scur
                scur = stry
            else:
                spre = sbis
                scur = sbis
        else:
            spre = sbis
            scur = sbis
        xpre = xcur
        fpre = fcur
        if abs(scur) > delta:
            xcur += scur
        else:
            xcur += delta if sbis > 0 else -delta
        fcur = _event_on_dense(m, q, e, xcur)
    return xcur


#: The guards' cubic model over a step (:mod:`oscadapt.sim.guard_model`, shared with the
#: reference engine), compiled into the loop.
_bump = _hot(guard_model.bump)


@_inline
def _on_dense_rate(m, q, e, x):
    wk = m[3]
    evs, vf = q[1], q[2]
    yd = wk[4]  # the dense output at x, from _event_on_dense
    f = wk[5]
    _rhs(x, yd, vf, f)
    return rate_along_field(m, evs[e, 0], evs[e, 1], x, yd, f, vf[0], vf[1])


#: The excursion search of :mod:`oscadapt.sim.guard_model` (shared with the reference engine)
#: over the step's dense output ``q``, compiled into the loop.
_excursion = guard_model.bind({"event_on_dense": _event_on_dense, "rate_on_dense": _on_dense_rate},
                              jit=_hot, decisions={"bump": _bump}).excursion


@_inline
def _earliest_event(step, meth, piece, vf, old_rates, n_inside, cnt):
    """The earliest of the piece's events in the accepted ``step`` = (t, t_new, hh, y, y_new,
    K, Q) of the method ``meth``: a sign change in its direction at the step's ends, an
    excursion across a guard's surface and back that the guard's cubic model shows, or one at
    the ``n_inside`` points inside the step, located by Brent's method on the dense output.

    ``piece`` = (ne, evs, gbuf, n_guards, bound, scale): the ``ne`` events ``evs`` of the
    piece's discrete state, of which ``n_guards`` are guards, and ``gbuf``, their values at
    both ends (rows 0, 1: row 1 is written here) and the guards' rates there (rows 2, 3:
    computed when a bump check first needs them; row 2 is there already when ``old_rates``).
    Returns (the event, or -1; its time; whether ``Q`` holds the step's interpolant; whether
    row 3 holds the rates at the step's end, as it does when there are no guards)."""
    t, t_new, hh, y, y_new, K, Q = step
    ne, evs, gbuf, n_guards, bound, scale = piece
    modes, mems, ctx, sliding, p, ad, wk = vf
    dq = (_interpolant(step, meth), evs, vf, bound, scale)  # the step's dense output
    fsal = meth[3]
    g_old = gbuf[0]
    g_new = gbuf[1]
    r_old = gbuf[2]
    r_new = gbuf[3]
    have_q = False
    new_rates = n_guards == 0  # r_new likewise (it becomes r_old of the next step)
    ie = -1
    te = t_new
    for e in range(ne):
        g_new[e] = event_value((ctx, p, ad, wk), evs, e, t_new, y_new, modes, mems, bound, scale)
        d = evs[e, 3]
        xa = t
        xb = t_new
        found_one = crossed(g_old[e], g_new[e], d)
        if not found_one and evs[e, 2] == EV_GUARD and before_surface(g_old[e], g_new[e], d):
            # the guard's cubic model from its values and rates at the step ends: a bump
            # towards the surface is checked on the dense output at its top
            if not old_rates:
                guard_rates((ctx, p, ad, wk), evs, ne, t, y, K[0], modes, mems, r_old)
                old_rates = True
            if not new_rates:
                guard_rates((ctx, p, ad, wk), evs, ne, t_new, y_new, K[fsal], modes, mems, r_new)
                new_rates = True
            if _bump(d * g_old[e], d * g_new[e], d * hh * r_old[e], d * hh * r_new[e]) > 0.0:
                if not have_q:
                    cnt[D_NFEV] += _dense_coefficients(meth, step, vf)
                    have_q = True
                found, xq, xr, _, _ = _excursion((ctx, p, ad, wk), dq, e, d, t, t + hh, g_old[e],
                                                 g_new[e], r_old[e], r_new[e])
                if found and xr < te:
                    xa = xq
                    xb = xr
                    found_one = True
        if not found_one and n_inside > 0 and evs[e, 2] == EV_GUARD:
            # an excursion across the surface and back within the step
            if not have_q:
                cnt[D_NFEV] += _dense_coefficients(meth, step, vf)
                have_q = True
            g_prev = g_old[e]
            for q in range(1, n_inside + 1):
                xq = t + hh * q / (n_inside + 1)
                if xq >= te:
                    break
                gq = _event_on_dense((ctx, p, ad, wk), dq, e, xq)
                if crossed(g_prev, gq, d):
                    xb = xq
                    found_one = True
                    break
                xa = xq
                g_prev = gq
        if found_one:
            if not have_q:
                cnt[D_NFEV] += _dense_coefficients(meth, step, vf)
                have_q = True
            root = _brent(dq, e, xa, xb, g_old[e] if xa == t else math.nan,
                          g_new[e] if xb == t_new else math.nan)
            if ie < 0 or root < te:
                ie = e
                te = root
    return ie, te, have_q, new_rates
