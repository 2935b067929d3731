"""The tableaux and the steppers of the compiled integrator: Dormand-Prince 5(4) (scipy's
RK45), DOP853 (scipy's, with the three more stages of its dense output) and the Rosenbrock
method Rodas4 (for stiff loops: a forward-difference Jacobian per step and its LU
factorization). Each step returns its error norm (:mod:`.stepsize`); :func:`_accepted_step`
takes the method's steps until error control accepts one."""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate._ivp import dop853_coefficients as _dop853

from .kernel import _hot, _hot_sums, _inline, EPS
from .transitions import _rhs
from ..codes import D_NFEV, D_NJEV, D_NLU, D_REJECTED
from .stepsize import _error_factor, _error_norm, MAX_FACTOR, MIN_FACTOR, SAFETY


# Dormand-Prince 5(4), as scipy.integrate.RK45. The stage, solution and error weights are module
# constants (numba folds them into the unrolled stages); RK_P is the quartic dense output.
DP_C2, DP_C3, DP_C4, DP_C5 = 1 / 5, 3 / 10, 4 / 5, 8 / 9
DP_A21 = 1 / 5
DP_A31, DP_A32 = 3 / 40, 9 / 40
DP_A41, DP_A42, DP_A43 = 44 / 45, -56 / 15, 32 / 9
DP_A51, DP_A52, DP_A53, DP_A54 = 19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729
DP_A61, DP_A62, DP_A63, DP_A64, DP_A65 = (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176,
                                          -5103 / 18656)
DP_B1, DP_B3, DP_B4, DP_B5, DP_B6 = 35 / 384, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84
DP_E1, DP_E3, DP_E4, DP_E5, DP_E6, DP_E7 = (-71 / 57600, 71 / 16695, -71 / 1920, 17253 / 339200,
                                            -22 / 525, 1 / 40)
RK_P = np.array([  # row 1 (the second stage) is zero, and skipped
    [1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
    [0.0, 0.0, 0.0, 0.0],
    [0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
    [0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
    [0.0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632],
    [0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
    [0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423],
])
# DOP853 (Hairer, Norsett & Wanner, Solving ODEs I, sec. II.10), as scipy.integrate.DOP853:
# 12 stages, 3 more for the dense output of degree 7.
DOP_A = _dop853.A
DOP_B = _dop853.B
DOP_C = _dop853.C
DOP_E3 = _dop853.E3
DOP_E5 = _dop853.E5
DOP_D = _dop853.D
DOP_POWER = _dop853.INTERPOLATOR_POWER
# Rodas4 (Hairer & Wanner, Solving ODEs II, sec. IV.7), in the form
#   (1/(h g) - J) k_i = f(t + alpha_i h, y + sum_j A_ij k_j) + sum_j C_ij / h k_j + gamma_i h df/dt,
#   y_new = y + sum_i M_i k_i, error estimate k_6 (embedded order 3).
RO_GAMMA0 = 0.25
RO_ALPHA = np.array([0.0, 0.386, 0.21, 0.63, 1.0, 1.0])
RO_GAMMA = np.array([0.25, -0.1043, 0.1035, -0.3620000000000023e-01, 0.0, 0.0])
RO_A = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [1.544, 0.0, 0.0, 0.0, 0.0],
    [0.9466785280815826, 0.2557011698983284, 0.0, 0.0, 0.0],
    [3.314825187068521, 2.896124015972201, 0.9986419139977817, 0.0, 0.0],
    [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 0.0],
    [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 1.0],
])
RO_C = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [-5.6688, 0.0, 0.0, 0.0, 0.0],
    [-2.430093356833875, -0.2063599157091915, 0.0, 0.0, 0.0],
    [-0.1073529058151375, -9.594562251023355, -20.47028614809616, 0.0, 0.0],
    [7.496443313967647, -10.24680431464352, -33.99990352819905, 11.70890893206160, 0.0],
    [8.083246795921522, -7.981132988064893, -31.52159432874371, 16.31930543123136,
     -6.058818238834054],
])
RO_M = np.array([1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950,
                 1.0, 1.0])


@_hot
def _dp5_step(t, y, h, K, y_new, ytmp, rtol, atol, vf):
    """One Dormand-Prince step from (t, y) with K[0] = f(t, y), the stages unrolled.

    Returns the error norm (nan for a non-finite solution); K[6] = f(t + h, y_new).
    """
    n = y.shape[0]
    k0 = K[0]
    k1 = K[1]
    k2 = K[2]
    k3 = K[3]
    k4 = K[4]
    k5 = K[5]
    k6 = K[6]
    for k in range(n):
        ytmp[k] = y[k] + h * (DP_A21 * k0[k])
    _rhs(t + DP_C2 * h, ytmp, vf, k1)
    for k in range(n):
        ytmp[k] = y[k] + h * (DP_A31 * k0[k] + DP_A32 * k1[k])
    _rhs(t + DP_C3 * h, ytmp, vf, k2)
    for k in range(n):
        ytmp[k] = y[k] + h * (DP_A41 * k0[k] + DP_A42 * k1[k] + DP_A43 * k2[k])
    _rhs(t + DP_C4 * h, ytmp, vf, k3)
    for k in range(n):
        ytmp[k] = y[k] + h * (DP_A51 * k0[k] + DP_A52 * k1[k] + DP_A53 * k2[k] + DP_A54 * k3[k])
    _rhs(t + DP_C5 * h, ytmp, vf, k4)
    for k in range(n):
        ytmp[k] = y[k] + h * (DP_A61 * k0[k] + DP_A62 * k1[k] + DP_A63 * k2[k] + DP_A64 * k3[k]
                              + DP_A65 * k4[k])
    _rhs(t + h, ytmp, vf, k5)
    finite = True
    for k in range(n):
        y_new[k] = y[k] + h * (DP_B1 * k0[k] + DP_B3 * k2[k] + DP_B4 * k3[k] + DP_B5 * k4[k]
                               + DP_B6 * k5[k])
        finite = finite and math.isfinite(y_new[k])
    if not finite:
        return np.nan
    _rhs(t + h, y_new, vf, k6)
    acc = 0.0
    for k in range(n):
        err = h * (DP_E1 * k0[k] + DP_E3 * k2[k] + DP_E4 * k3[k] + DP_E5 * k4[k] + DP_E6 * k5[k]
                   + DP_E7 * k6[k])
        q = err / (atol + max(abs(y[k]), abs(y_new[k])) * rtol)
        acc += q * q
    return math.sqrt(acc / n)


@_hot_sums
def _dop853_dense_stages(t, y, h, K, ytmp, vf):
    """DOP853's three stages of the dense output into K[13:16] (K[0:13] of the step given).

    The stage sums here and in :func:`_dop853_step` are written out term by term over the
    non-zero entries of scipy's tables (tests/test_fast_engine checks that they are exactly
    those): with constant indices the coefficients fold into the code, and the states' sums
    run side by side, 40 to 55% faster than a loop over the table.
    """
    n = y.shape[0]
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[13, 0] * K[0, k] + DOP_A[13, 6] * K[6, k]
                + DOP_A[13, 7] * K[7, k] + DOP_A[13, 8] * K[8, k] + DOP_A[13, 9] * K[9, k]
                + DOP_A[13, 10] * K[10, k] + DOP_A[13, 11] * K[11, k] + DOP_A[13, 12] * K[12, k])
    _rhs(t + DOP_C[13] * h, ytmp, vf, K[13])
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[14, 0] * K[0, k] + DOP_A[14, 5] * K[5, k]
                + DOP_A[14, 6] * K[6, k] + DOP_A[14, 7] * K[7, k] + DOP_A[14, 10] * K[10, k]
                + DOP_A[14, 11] * K[11, k] + DOP_A[14, 12] * K[12, k] + DOP_A[14, 13] * K[13, k])
    _rhs(t + DOP_C[14] * h, ytmp, vf, K[14])
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[15, 0] * K[0, k] + DOP_A[15, 5] * K[5, k]
                + DOP_A[15, 6] * K[6, k] + DOP_A[15, 7] * K[7, k] + DOP_A[15, 8] * K[8, k]
                + DOP_A[15, 12] * K[12, k] + DOP_A[15, 13] * K[13, k] + DOP_A[15, 14] * K[14, k])
    _rhs(t + DOP_C[15] * h, ytmp, vf, K[15])


@_hot_sums
def _dop853_step(t, y, h, K, y_new, ytmp, rtol, atol, vf):
    """One DOP853 step (Hairer's 8(5,3) pair, scipy's coefficients and error norm) from (t, y)
    with K[0] = f(t, y); the stages go to K[1:12], K[12] = f(t + h, y_new).

    Returns the error norm (nan for a non-finite solution).
    """
    n = y.shape[0]
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[1, 0] * K[0, k])
    _rhs(t + DOP_C[1] * h, ytmp, vf, K[1])
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[2, 0] * K[0, k] + DOP_A[2, 1] * K[1, k])
    _rhs(t + DOP_C[2] * h, ytmp, vf, K[2])
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[3, 0] * K[0, k] + DOP_A[3, 2] * K[2, k])
    _rhs(t + DOP_C[3] * h, ytmp, vf, K[3])
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[4, 0] * K[0, k] + DOP_A[4, 2] * K[2, k]
                + DOP_A[4, 3] * K[3, k])
    _rhs(t + DOP_C[4] * h, ytmp, vf, K[4])
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[5, 0] * K[0, k] + DOP_A[5, 3] * K[3, k]
                + DOP_A[5, 4] * K[4, k])
    _rhs(t + DOP_C[5] * h, ytmp, vf, K[5])
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[6, 0] * K[0, k] + DOP_A[6, 3] * K[3, k]
                + DOP_A[6, 4] * K[4, k] + DOP_A[6, 5] * K[5, k])
    _rhs(t + DOP_C[6] * h, ytmp, vf, K[6])
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[7, 0] * K[0, k] + DOP_A[7, 3] * K[3, k]
                + DOP_A[7, 4] * K[4, k] + DOP_A[7, 5] * K[5, k] + DOP_A[7, 6] * K[6, k])
    _rhs(t + DOP_C[7] * h, ytmp, vf, K[7])
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[8, 0] * K[0, k] + DOP_A[8, 3] * K[3, k]
                + DOP_A[8, 4] * K[4, k] + DOP_A[8, 5] * K[5, k] + DOP_A[8, 6] * K[6, k]
                + DOP_A[8, 7] * K[7, k])
    _rhs(t + DOP_C[8] * h, ytmp, vf, K[8])
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[9, 0] * K[0, k] + DOP_A[9, 3] * K[3, k]
                + DOP_A[9, 4] * K[4, k] + DOP_A[9, 5] * K[5, k] + DOP_A[9, 6] * K[6, k]
                + DOP_A[9, 7] * K[7, k] + DOP_A[9, 8] * K[8, k])
    _rhs(t + DOP_C[9] * h, ytmp, vf, K[9])
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[10, 0] * K[0, k] + DOP_A[10, 3] * K[3, k]
                + DOP_A[10, 4] * K[4, k] + DOP_A[10, 5] * K[5, k] + DOP_A[10, 6] * K[6, k]
                + DOP_A[10, 7] * K[7, k] + DOP_A[10, 8] * K[8, k] + DOP_A[10, 9] * K[9, k])
    _rhs(t + DOP_C[10] * h, ytmp, vf, K[10])
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[11, 0] * K[0, k] + DOP_A[11, 3] * K[3, k]
                + DOP_A[11, 4] * K[4, k] + DOP_A[11, 5] * K[5, k] + DOP_A[11, 6] * K[6, k]
                + DOP_A[11, 7] * K[7, k] + DOP_A[11, 8] * K[8, k] + DOP_A[11, 9] * K[9, k]
                + DOP_A[11, 10] * K[10, k])
    _rhs(t + DOP_C[11] * h, ytmp, vf, K[11])
    finite = True
    for k in range(n):
        y_new[k] = y[k] + h * (DOP_B[0] * K[0, k] + DOP_B[5] * K[5, k] + DOP_B[6] * K[6, k]
                + DOP_B[7] * K[7, k] + DOP_B[8] * K[8, k] + DOP_B[9] * K[9, k]
                + DOP_B[10] * K[10, k] + DOP_B[11] * K[11, k])
        finite = finite and math.isfinite(y_new[k])
    if not finite:
        return np.nan
    _rhs(t + h, y_new, vf, K[12])
    e5 = 0.0
    e3 = 0.0
    for k in range(n):
        a5 = (DOP_E5[0] * K[0, k] + DOP_E5[5] * K[5, k] + DOP_E5[6] * K[6, k] + DOP_E5[7] * K[7, k]
                + DOP_E5[8] * K[8, k] + DOP_E5[9] * K[9, k] + DOP_E5[10] * K[10, k]
                + DOP_E5[11] * K[11, k])
        a3 = (DOP_E3[0] * K[0, k] + DOP_E3[5] * K[5, k] + DOP_E3[6] * K[6, k] + DOP_E3[7] * K[7, k]
                + DOP_E3[8] * K[8, k] + DOP_E3[9] * K[9, k] + DOP_E3[10] * K[10, k]
                + DOP_E3[11] * K[11, k])
        inv = 1.0 / (atol + max(abs(y[k]), abs(y_new[k])) * rtol)
        e5 += (a5 * inv) ** 2
        e3 += (a3 * inv) ** 2
    if e5 == 0.0 and e3 == 0.0:
        return 0.0
    return abs(h) * e5 / math.sqrt((e5 + 0.01 * e3) * n)


@_hot
def _lu(a, piv):
    """LU factorisation of ``a`` in place with partial pivoting; False when singular."""
    n = a.shape[0]
    for k in range(n):
        p = k
        big = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > big:
                big = abs(a[i, k])
                p = i
        piv[k] = p
        if big == 0.0 or not math.isfinite(big):
            return False
        if p != k:
            for j in range(n):
                tmp = a[k, j]
                a[k, j] = a[p, j]
                a[p, j] = tmp
        inv = 1.0 / a[k, k]
        for i in range(k + 1, n):
            f = a[i, k] * inv
            a[i, k] = f
            if f != 0.0:
                for j in range(k + 1, n):
                    a[i, j] -= f * a[k, j]
    return True


@_hot
def _lu_solve(a, piv, b):
    """Solve (LU) x = b in place, with the factors and pivots of :func:`_lu`."""
    n = a.shape[0]
    for k in range(n):
        p = piv[k]
        if p != k:
            tmp = b[k]
            b[k] = b[p]
            b[p] = tmp
    for i in range(n):
        acc = b[i]
        for j in range(i):
            acc -= a[i, j] * b[j]
        b[i] = acc
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for j in range(i + 1, n):
            acc -= a[i, j] * b[j]
        b[i] = acc / a[i, i]


@_hot
def _jacobian(t, y, K, J, ytmp, vf):
    """df/dy into ``J`` and df/dt into K[7] at (t, y) by forward differences from K[0] = f(t, y)
    (increments as Hairer's RODAS); K[1] is scratch."""
    n = y.shape[0]
    f0 = K[0]
    fj = K[1]
    for k in range(n):
        ytmp[k] = y[k]
    for j in range(n):
        ytmp[j] = y[j] + math.sqrt(EPS * max(1e-5, abs(y[j])))
        d = ytmp[j] - y[j]
        _rhs(t, ytmp, vf, fj)
        for k in range(n):
            J[k, j] = (fj[k] - f0[k]) / d
        ytmp[j] = y[j]
    dt = math.sqrt(EPS) * max(1e-6, abs(t))
    dfdt = K[7]
    _rhs(t + dt, y, vf, dfdt)
    for k in range(n):
        dfdt[k] = (dfdt[k] - f0[k]) / dt


@_hot
def _rodas_step(t, y, h, K, J, G, piv, y_new, ytmp, rtol, atol, vf):
    """One Rodas4 step from (t, y) with K[0] = f(t, y), ``J`` = df/dy and K[7] = df/dt there.

    The stages go to K[1..6]. Returns the error norm (nan for a singular matrix or a non-finite
    solution); K[6] = f(t + h, y_new) afterwards.
    """
    n = y.shape[0]
    ghinv = 1.0 / (h * RO_GAMMA0)
    for i in range(n):
        for j in range(n):
            G[i, j] = -J[i, j]
        G[i, i] += ghinv
    if not _lu(G, piv):
        return np.nan
    for s in range(6):
        ks = K[1 + s]
        if s == 0:
            for k in range(n):
                ks[k] = K[0, k]
        else:
            for k in range(n):
                acc = y[k]
                for j in range(s):
                    acc += RO_A[s, j] * K[1 + j, k]
                ytmp[k] = acc
            _rhs(t + RO_ALPHA[s] * h, ytmp, vf, ks)
        hg = h * RO_GAMMA[s]
        for k in range(n):
            acc = ks[k] + hg * K[7, k]
            for j in range(s):
                acc += RO_C[s, j] / h * K[1 + j, k]
            ks[k] = acc
        _lu_solve(G, piv, ks)
    finite = True
    for k in range(n):
        acc = y[k]
        for j in range(6):
            acc += RO_M[j] * K[1 + j, k]
        y_new[k] = acc
        finite = finite and math.isfinite(acc)
    if not finite:
        return np.nan
    errn = _error_norm(K[6], y, y_new, rtol, atol)
    _rhs(t + h, y_new, vf, K[6])
    return errn


@_inline
def _accepted_step(meth, ctl, t, y, h, tb, work, vf, cnt):
    """One step of the method ``meth`` = (implicit, dop, order, fsal) from (t, y) of at most
    ``h`` (and ``max_step``, and not past ``tb``) that scipy's error control ``ctl`` = (rtol,
    atol, max_step) accepts, rejected tries retried smaller; ``work`` = (K, mats, piv, y_new,
    ytmp): the stages in ``K``, the end in ``y_new``. Returns (its size, its end time, the
    next step's size), or a size of -1 when the step fell below ten spacings of floats at t
    (the run fails there). Counts evaluations, Jacobians, factorizations and rejected tries in
    ``cnt``."""
    implicit, dop, order, _ = meth
    rtol, atol, max_step = ctl
    K, mats, piv, y_new, ytmp = work
    n = y.shape[0]
    J = mats[0]
    G = mats[1]
    step_rejected = False
    need_jac = implicit
    while True:
        if h < 10.0 * abs(np.nextafter(t, np.inf) - t):
            return -1.0, t, h
        h = min(h, max_step)
        t_new = min(t + h, tb)
        hh = t_new - t
        if implicit:
            if need_jac:
                _jacobian(t, y, K, J, ytmp, vf)
                cnt[D_NJEV] += 1
                cnt[D_NFEV] += n + 1
                need_jac = False
            errn = _rodas_step(t, y, hh, K, J, G, piv, y_new, ytmp, rtol, atol, vf)
            cnt[D_NLU] += 1
        elif dop:
            errn = _dop853_step(t, y, hh, K, y_new, ytmp, rtol, atol, vf)
            cnt[D_NFEV] += 6
        else:
            errn = _dp5_step(t, y, hh, K, y_new, ytmp, rtol, atol, vf)
        cnt[D_NFEV] += 6
        if errn < 1.0:
            factor = MAX_FACTOR if errn == 0.0 else min(MAX_FACTOR, SAFETY * _error_factor(errn, order))
            if step_rejected:
                factor = min(1.0, factor)
            return hh, t_new, hh * factor
        shrink = SAFETY * _error_factor(errn, order) if math.isfinite(errn) else MIN_FACTOR
        h = hh * max(MIN_FACTOR, shrink)
        step_rejected = True
        cnt[D_REJECTED] += 1
