"""Dense output and output samples of the compiled integrator: the interpolant's coefficients
of a step (degree 7 for DOP853, quartic for DP5, cubic Hermite for Rodas4), its value at a
time, and the samples of a step taken from it (each row through the loop's record function,
with the run's summary metrics)."""

from __future__ import annotations

import numpy as np

from ..codes import (
    D_NFEV, META_GAIN_HI, META_GAIN_LO, META_NCOL, R_MS, R_ROW, RES_ERR_FINAL, RES_ERR_LAST,
    RES_FINAL_X1, RES_FINAL_X2, RES_LAST_ABOVE, RES_MAX_GAIN, RES_MAX_U, RES_N_SAMPLES,
    RES_STATUS, RES_T_STOP, RES_WORST, RES_WORST_VALUE, STATUS_OK,
)
from .kernel import _hot_sums, _inline, _record_row, edge_above, edge_below
from .transitions import with_sliding
from .steppers import _dop853_dense_stages, DOP_D, DOP_POWER, RK_P


#: The error below which a run counts as settled (the claims' converged threshold).
SETTLE_TOL = 0.01


@_hot_sums
def _dense_coefficients(meth, step, vf):
    """The interpolant of the accepted ``step`` in :func:`_dense`'s form (``Q[c, k]``:
    coefficient c of state k), for the method ``meth``: DP5's quartic, DOP853's of degree 7
    (three more stages, into K[13:16]), or for Rodas4 the cubic Hermite interpolant of y, f at
    both ends (K[0] and K[6]). Returns the right-hand-side evaluations it made."""
    implicit, dop = meth[0], meth[1]
    t, _, h, y, y_new, K, Q = step
    wk = vf[6]
    n = y.shape[0]
    if dop:
        _dop853_dense_stages(t, y, h, K, wk[5], vf)
        for k in range(n):
            # the stages into locals first: a store into Q may alias K for the compiler, which
            # would otherwise load every stage again for each coefficient
            k0 = K[0, k]
            k5 = K[5, k]
            k6 = K[6, k]
            k7 = K[7, k]
            k8 = K[8, k]
            k9 = K[9, k]
            k10 = K[10, k]
            k11 = K[11, k]
            k12 = K[12, k]
            k13 = K[13, k]
            k14 = K[14, k]
            k15 = K[15, k]
            dy = y_new[k] - y[k]
            Q[0, k] = dy
            Q[1, k] = h * k0 - dy
            Q[2, k] = 2.0 * dy - h * (k12 + k0)
            Q[3, k] = h * (DOP_D[0, 0] * k0 + DOP_D[0, 5] * k5 + DOP_D[0, 6] * k6
                    + DOP_D[0, 7] * k7 + DOP_D[0, 8] * k8 + DOP_D[0, 9] * k9 + DOP_D[0, 10] * k10
                    + DOP_D[0, 11] * k11 + DOP_D[0, 12] * k12 + DOP_D[0, 13] * k13
                    + DOP_D[0, 14] * k14 + DOP_D[0, 15] * k15)
            Q[4, k] = h * (DOP_D[1, 0] * k0 + DOP_D[1, 5] * k5 + DOP_D[1, 6] * k6
                    + DOP_D[1, 7] * k7 + DOP_D[1, 8] * k8 + DOP_D[1, 9] * k9 + DOP_D[1, 10] * k10
                    + DOP_D[1, 11] * k11 + DOP_D[1, 12] * k12 + DOP_D[1, 13] * k13
                    + DOP_D[1, 14] * k14 + DOP_D[1, 15] * k15)
            Q[5, k] = h * (DOP_D[2, 0] * k0 + DOP_D[2, 5] * k5 + DOP_D[2, 6] * k6
                    + DOP_D[2, 7] * k7 + DOP_D[2, 8] * k8 + DOP_D[2, 9] * k9 + DOP_D[2, 10] * k10
                    + DOP_D[2, 11] * k11 + DOP_D[2, 12] * k12 + DOP_D[2, 13] * k13
                    + DOP_D[2, 14] * k14 + DOP_D[2, 15] * k15)
            Q[6, k] = h * (DOP_D[3, 0] * k0 + DOP_D[3, 5] * k5 + DOP_D[3, 6] * k6
                    + DOP_D[3, 7] * k7 + DOP_D[3, 8] * k8 + DOP_D[3, 9] * k9 + DOP_D[3, 10] * k10
                    + DOP_D[3, 11] * k11 + DOP_D[3, 12] * k12 + DOP_D[3, 13] * k13
                    + DOP_D[3, 14] * k14 + DOP_D[3, 15] * k15)
        return 3
    if implicit:
        for k in range(n):
            d = (y_new[k] - y[k]) / h
            Q[0, k] = K[0, k]
            Q[1, k] = 3.0 * d - 2.0 * K[0, k] - K[6, k]
            Q[2, k] = K[0, k] + K[6, k] - 2.0 * d
            Q[3, k] = 0.0
        return 0
    for c in range(4):
        p0 = RK_P[0, c]
        p2 = RK_P[2, c]
        p3 = RK_P[3, c]
        p4 = RK_P[4, c]
        p5 = RK_P[5, c]
        p6 = RK_P[6, c]
        for k in range(n):
            Q[c, k] = (K[0, k] * p0 + K[2, k] * p2 + K[3, k] * p3 + K[4, k] * p4 + K[5, k] * p5
                       + K[6, k] * p6)
    return 0


@_inline
def _interpolant(step, meth):
    """The interpolant ``dense`` = (t0, h, y0, Q, dop) of the accepted ``step`` of the method
    ``meth``, as :func:`_dense` takes it (its coefficients made by :func:`_dense_coefficients`)."""
    return step[0], step[2], step[3], step[6], meth[1]


@_inline
def _dense(dense, tt, out):
    """The interpolant ``dense`` = (t0, h, y0, Q, dop) of the step [t0, t0 + h] at tt, into
    ``out``: DOP853's of degree 7 (``dop``, in scipy's form), else the polynomial
    y0 + h x (Q0 + x (Q1 + x (Q2 + x Q3)))."""
    t0, h, y0, Q, dop = dense
    x = (tt - t0) / h
    if dop:
        xm = 1.0 - x
        for k in range(y0.shape[0]):
            acc = 0.0
            for i in range(DOP_POWER):
                acc += Q[DOP_POWER - 1 - i, k]
                acc *= x if i % 2 == 0 else xm
            out[k] = y0[k] + acc
        return
    for k in range(y0.shape[0]):
        out[k] = y0[k] + h * x * (Q[0, k] + x * (Q[1, k] + x * (Q[2, k] + x * Q[3, k])))

@_inline
def _store(r, ks, tk, yk, modes, mems, m, rec):
    """Sample ``ks`` of the loop ``m`` at (tk, yk) (mems with the equivalent values of sliding
    slots): its row in ``out`` (if kept) and the run's summary (``rec`` = (ts, out, res))."""
    ctx, p, ad, wk = m
    ts, out, res = rec
    t_final = ts[ts.shape[0] - 1]
    fns, slot, s = ctx
    row = s[R_ROW]
    err, perf0, perf1, uabs = _record_row(fns, tk, yk, modes, mems, p, ad, wk[3], s, row)
    if out.shape[2] > 0:
        for k in range(slot[0, META_NCOL]):
            out[r, k, ks] = row[k]
    res[r, RES_FINAL_X1] = perf0
    res[r, RES_FINAL_X2] = perf1
    res[r, RES_ERR_LAST] = err
    if err > SETTLE_TOL:
        res[r, RES_LAST_ABOVE] = tk
    if tk >= edge_below(0.9 * t_final):
        res[r, RES_ERR_FINAL] = max(res[r, RES_ERR_FINAL], err)
    res[r, RES_MAX_U] = max(res[r, RES_MAX_U], uabs)
    for k in range(slot[0, META_GAIN_LO], slot[0, META_GAIN_HI]):
        res[r, RES_MAX_GAIN] = max(res[r, RES_MAX_GAIN], abs(row[k]))
    res[r, RES_N_SAMPLES] = ks + 1


@_inline
def _reset_results(r, res, diag, t_stop):
    """Run ``r``'s rows of ``res`` and ``diag`` before its first step: no stop yet (status ok
    at ``t_stop``, the last segment's end, no offending state), the summary of its samples
    (:func:`_store`) empty and its counters at 0."""
    for k in range(diag.shape[1]):
        diag[r, k] = 0
    res[r, RES_STATUS] = STATUS_OK
    res[r, RES_T_STOP] = t_stop
    res[r, RES_WORST] = -1
    res[r, RES_WORST_VALUE] = np.nan
    res[r, RES_FINAL_X1] = np.nan
    res[r, RES_FINAL_X2] = np.nan
    res[r, RES_ERR_FINAL] = 0.0
    res[r, RES_MAX_U] = 0.0
    res[r, RES_N_SAMPLES] = 0
    res[r, RES_LAST_ABOVE] = -np.inf
    res[r, RES_MAX_GAIN] = 0.0
    res[r, RES_ERR_LAST] = np.nan


@_hot_sums
def _record(r, ks, tb, include_end, dense, vf, rec):
    """Write the samples in [.., tb) (or [.., tb] with ``include_end``) of the step whose
    interpolant is ``dense`` into ``rec`` = (ts, out, res); return the index of the next
    sample. With ``out`` of zero length only the summary is updated."""
    modes, mems, ctx, sliding, p, ad, wk = vf
    ts, out, res = rec
    ns = ts.shape[0]
    yk = wk[4]
    while ks < ns:
        tk = ts[ks]
        if not (tk < edge_below(tb) or (include_end and tk <= edge_above(tb))):
            break
        _dense(dense, tk, yk)
        mm = mems
        if sliding:
            mm = ctx[2][R_MS]
            with_sliding((ctx, p, ad, wk), tk, yk, modes, mems, mm)
        _store(r, ks, tk, yk, modes, mm, (ctx, p, ad, wk), rec)
        ks += 1
    return ks


@_inline
def _step_samples(r, ks, step, include_end, have_q, meth, vf, rec, cnt):
    """The samples of an accepted ``step`` without an event (:func:`_record`), its dense output
    made first where the event search did not make it (``have_q``); returns the index of the
    next sample."""
    t_new = step[1]
    ts = rec[0]
    if ks < ts.shape[0] and ts[ks] <= edge_above(t_new):
        if not have_q:
            cnt[D_NFEV] += _dense_coefficients(meth, step, vf)
        ks = _record(r, ks, t_new, include_end, _interpolant(step, meth), vf, rec)
    return ks


@_inline
def _keep_initial(r, ks, t0, y, y0, modes, mems, m, rec):
    """A run stopped before its first step (no sample taken, ``ks`` = 0) keeps its initial
    state ``y0`` as its one sample, where the grid ``rec[0]`` starts at ``t0``."""
    ts = rec[0]
    if ks == 0 and ts.shape[0] > 0 and ts[0] <= edge_above(t0):
        for k in range(y.shape[0]):
            y[k] = y0[k]
        _store(r, 0, ts[0], y, modes, mems, m, rec)
