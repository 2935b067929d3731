"""The compiled kernel of the fast engine (numba, cached on disk).

One generic kernel serves every scenario: the closed loop arrives as integer codes and float
parameters per segment (see :mod:`oscadapt.sim.fast.codes`) and the kernel branches on the codes.
It mirrors the reference engine's hybrid loop:

* Dormand-Prince 5(4) with scipy's step-size control and its quartic dense output (stages
  unrolled with literal coefficients), or, for scenarios that ask for an implicit method
  (``solver.method`` Radau, BDF or LSODA: the stiff stick-slip loop), the Rosenbrock method
  Rodas4 with a forward-difference Jacobian per step, the same step control (exponent 1/4 of
  its order-3 error estimate) and a cubic Hermite dense output;
* every guard of the current discrete state (and, while sliding, the equivalent value reaching
  -1 or +1, and the divergence bound) is evaluated at each step end; a sign change in the
  guard's direction is located inside the step by Brent's method on the dense output, the mode
  (and latched memory) changes there and integration restarts from that point with the step
  size of the step that contained it;
* as in the reference engine, a non-sliding guard fires a band of 1e-12 max(1, |y|) beyond its
  surface (a trajectory creeping along a kink at rounding level would otherwise switch back and
  forth), a root at the restart point itself is retried with a tiny first step, and a mode
  entered whose own guard fires at once means the surface was reached from both sides: a sign
  switch then slides with Filippov's equivalent value (central differences along the flow, as
  :meth:`oscadapt.sim.closedloop.ClosedLoop.equivalent_unit`), any other element only grazed it
  and keeps its mode;
* segment boundaries are exact (steps are clipped to them, and to ``max_step``); samples come
  from the dense output, whose coefficients are only formed for steps that hold a sample or a
  sign change.

Every plant has exactly two slots, so modes and memories travel as scalars ``(m0, m1, e0, e1)``.
:func:`run_batch` runs many closed loops in parallel, each with its own steps; runs share no
state, so the results are bit-identical whatever the number of threads. :func:`run_serial` runs
them on the calling thread (single runs: it saves the thread pool's start-up, ~0.3 ms).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .codes import (
    CMD_SINE, CTRL_ADAPTIVE, CTRL_LINEAR, D_EVENTS, D_GRAZINGS, D_NFEV, D_NJEV, D_NLU, D_REJECTED,
    D_RESTARTS, D_SLIDING, D_STEPS, DAMPING_LINEAR, EL_CUBIC, EL_DEADZONE, EL_IDEAL_RELAY,
    EL_IDENTITY, EL_LINEAR, EL_LINEAR_RELAY, EL_ODD_QUADRATIC, EL_PLAY, EL_RATE_SIGN,
    EL_RELAY_HYSTERESIS, EL_SATURATION, EL_SIGN, FP_B, FP_CMD, FP_CTRL, FP_DAMP, FP_EL0, FP_EL1,
    FP_MASS, FP_SS_A0, FP_SS_A2, FP_SS_DS, FP_SS_K, FP_SS_KS, FP_SS_L, FP_SS_M, FP_SS_TAU_K,
    FP_SS_TAU_R, FP_SS_VS, IP_ADAPTING, IP_CMD, IP_CTRL, IP_DAMPING, IP_EL0, IP_EL1, IP_PLANT,
    IP_RECONCILE, METHOD_RODAS4, OPT_ATOL, OPT_BOUND, OPT_MAX_EVENTS, OPT_MAX_STEP, OPT_METHOD,
    OPT_RTOL, PLANT_OSCILLATOR, PLANT_STICKSLIP, RES_ERR_FINAL, RES_FINAL_X1, RES_FINAL_X2,
    RES_MAX_GAIN, RES_MAX_U, RES_N_SAMPLES, RES_SETTLE, RES_STATUS, RES_T_STOP, RES_WORST,
    RES_WORST_VALUE, SETTLE_TOL, STATUS_DIVERGED, STATUS_FAILED, STATUS_MAX_EVENTS, STATUS_OK, STATUS_ZENO,
)

#: The sliding mode of sign switches (oscillator.nonlinear.SLIDE).
SLIDE = 0
#: Relative step of the central differences for equivalent values (as in closedloop._FD_STEP).
FD_STEP = 1e-7
#: Kinds of event functions.
EV_GUARD = 0
EV_ALPHA = 1
EV_DIVERGE = 2
MAX_EV = 5
#: Sample-time tolerance (as the reference engine's).
T_TOL = 1e-12
#: Half-width of the band around a surface within which a non-sliding guard does not fire,
#: relative to max(1, |y|) at the restart (as reference._GUARD_BAND).
GUARD_BAND = 1e-12
#: A guard within this (relative) distance of its surface counts as on it (reference._fires_at_once).
ON_SURFACE = 1e-9
EPS = np.finfo(np.float64).eps

#: The helpers allocate nothing, so they are compiled without numba's reference counting: with it,
#: every call that passes arrays through a branch costs several atomic increments (10x slower).
_hot = njit(cache=True, _nrt=False)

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
SAFETY = 0.9
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0


# --------------------------------------------------------------------------------------------
# catalogue elements (mirror oscadapt.nonlinear.catalogue)
# --------------------------------------------------------------------------------------------
@_hot
def _sgn(x):
    return 1 if x >= 0 else -1


@_hot
def slides(code):
    """True for sign switches, which can slide."""
    return code == EL_IDEAL_RELAY or code == EL_RATE_SIGN or code == EL_SIGN


@_hot
def _has_memory(code):
    return code == EL_RELAY_HYSTERESIS or code == EL_LINEAR_RELAY or code == EL_PLAY


@_hot
def _el_output(code, mode, v, mem, p0, p1):
    """The smooth map of ``mode`` at input ``v``."""
    if code == EL_IDENTITY:
        return v
    if code == EL_LINEAR:
        return p0 * v
    if code == EL_CUBIC:
        return p0 * v + p1 * v * v * v
    if code == EL_DEADZONE:
        if mode > 0:
            return v - p1
        if mode < 0:
            return v - p0
        return 0.0
    if code == EL_SATURATION:
        return v if mode == 0 else mode * p0
    if code == EL_ODD_QUADRATIC:
        return mode * v * v
    if code == EL_IDEAL_RELAY or code == EL_RATE_SIGN or code == EL_SIGN:
        unit = mem if mode == SLIDE else float(mode)
        if code == EL_IDEAL_RELAY:
            return p0 * unit
        if code == EL_RATE_SIGN:
            return v - p0 * unit
        return unit
    if code == EL_RELAY_HYSTERESIS:
        return p0 * mode
    if code == EL_LINEAR_RELAY:
        return v + p0 * mode
    # play
    if mode > 0:
        return v - p0
    if mode < 0:
        return v + p0
    return mem


@_hot
def _el_first_mode(code):
    """``element.modes[0]`` (+1 for sign switches): the provisional mode before initialisation."""
    if slides(code):
        return 1
    if code == EL_IDENTITY or code == EL_LINEAR or code == EL_CUBIC:
        return 0
    return -1


@_hot
def _el_initial(code, v, vd, p0, p1):
    """(mode, memory) at the start from input ``v`` and rate ``vd``."""
    if code == EL_DEADZONE:
        return (1 if v > p1 else (-1 if v < p0 else 0)), 0.0
    if code == EL_SATURATION:
        return (1 if v >= p0 else (-1 if v <= -p0 else 0)), 0.0
    if code == EL_ODD_QUADRATIC:
        return (1 if v >= 0 else -1), 0.0
    if code == EL_IDEAL_RELAY or code == EL_SIGN:
        return _sgn(v), 0.0
    if code == EL_RATE_SIGN:
        return _sgn(vd), 0.0
    if code == EL_RELAY_HYSTERESIS or code == EL_LINEAR_RELAY:
        if v > p1:
            return 1, 0.0
        if v < -p1:
            return -1, 0.0
        return _sgn(v), 0.0
    if code == EL_PLAY:
        w = min(max(0.0, v - p0), v + p0)
        if w == v - p0 and vd > 0:
            return 1, w
        if w == v + p0 and vd < 0:
            return -1, w
        return 0, w
    return 0, 0.0


@_hot
def _el_reconcile(code, mode, mem, v, vd, p0, p1):
    """(mode, memory) after a scheduled parameter change: memory and sliding are kept."""
    if _has_memory(code) or (slides(code) and mode == SLIDE):
        return mode, mem
    return _el_initial(code, v, vd, p0, p1)


@_hot
def _el_nguards(code, mode):
    if code == EL_DEADZONE or code == EL_SATURATION or code == EL_PLAY:
        return 2 if mode == 0 else 1
    if code == EL_ODD_QUADRATIC or code == EL_RELAY_HYSTERESIS or code == EL_LINEAR_RELAY:
        return 1
    if slides(code):
        return 0 if mode == SLIDE else 1
    return 0


@_hot
def _el_guard_on_rate(code, mode):
    return (code == EL_RATE_SIGN or code == EL_PLAY) and mode != 0


@_hot
def _el_guard(code, mode, j, v, vd, mem, p0, p1):
    """Guard ``j`` of ``mode``: (surface value, direction, target mode)."""
    if code == EL_DEADZONE or code == EL_SATURATION:
        lo = p0 if code == EL_DEADZONE else -p0
        hi = p1 if code == EL_DEADZONE else p0
        if mode == 0:
            if j == 0:
                return v - hi, 1, 1
            return v - lo, -1, -1
        if mode > 0:
            return v - hi, -1, 0
        return v - lo, 1, 0
    if code == EL_ODD_QUADRATIC:
        return v, -mode, -mode
    if slides(code):
        return (vd if code == EL_RATE_SIGN else v), -mode, -mode
    if code == EL_RELAY_HYSTERESIS or code == EL_LINEAR_RELAY:
        if mode > 0:
            return v + p1, -1, -1
        return v - p1, 1, 1
    # play
    if mode > 0:
        return vd, -1, 0
    if mode < 0:
        return vd, 1, 0
    if j == 0:
        return v - mem - p0, 1, 1
    return v - mem + p0, -1, -1


@_hot
def _el_latch(code, mode, v, mem, p0):
    """The memory latched when a guard of ``mode`` fires (the play operator's turning output)."""
    if code == EL_PLAY and mode > 0:
        return v - p0
    if code == EL_PLAY and mode < 0:
        return v + p0
    return mem


# --------------------------------------------------------------------------------------------
# the closed loop (mirrors ClosedLoop, Oscillator, StickSlip, the controllers and commands)
# --------------------------------------------------------------------------------------------
@_hot
def _command(t, ipk, fpk):
    """(r_des, r_des', r_des'') at t."""
    if ipk[IP_CMD] == CMD_SINE:
        a = fpk[FP_CMD]
        w = fpk[FP_CMD + 1]
        arg = w * t + fpk[FP_CMD + 2]
        s = math.sin(arg)
        return fpk[FP_CMD + 3] + a * s, a * w * math.cos(arg), -a * w * w * s
    return fpk[FP_CMD], 0.0, 0.0


@_hot
def n_plant_states(plant):
    return 4 if plant == PLANT_STICKSLIP else 2


@_hot
def _eta_rate(y, fpk):
    """eta' of eq. (40)."""
    return (1.0 - y[3]) * y[1] - y[3] * y[2] / fpk[FP_SS_TAU_R]


@_hot
def _control(t, y, ipk, fpk):
    """(u, x1, x2) at (t, y)."""
    rd0, rd1, rd2 = _command(t, ipk, fpk)
    x1 = y[0] - rd0
    x2 = y[1] - rd1
    if ipk[IP_CTRL] == CTRL_ADAPTIVE:
        c = n_plant_states(ipk[IP_PLANT])
        u = y[c + 2] + y[c] * x1 + y[c + 1] * x2
    else:
        u = fpk[FP_CTRL] * x1 + fpk[FP_CTRL + 1] * x2
    return u, x1, x2


@_hot
def _slot_values(y, u, ipk, fpk):
    """The inputs (v0, v1) of the two slots."""
    if ipk[IP_PLANT] == PLANT_OSCILLATOR:
        return y[0], u
    ed = _eta_rate(y, fpk)
    return fpk[FP_SS_KS] * y[2] + fpk[FP_SS_DS] * ed, ed


@_hot
def _friction(y, w0, w1, fpk):
    """F_f of eq. (36) from the slot outputs."""
    kappa = y[3]
    return (1.0 - kappa) * w0 + kappa * (fpk[FP_SS_A0] * w1 + fpk[FP_SS_A2] * _eta_rate(y, fpk))


@_hot
def evaluate(t, y, m0, m1, e0, e1, ipk, fpk, dy):
    """dy/dt into ``dy``; returns (u, x1, x2, w0, w1)."""
    u, x1, x2 = _control(t, y, ipk, fpk)
    v0, v1 = _slot_values(y, u, ipk, fpk)
    w0 = _el_output(ipk[IP_EL0], m0, v0, e0, fpk[FP_EL0], fpk[FP_EL0 + 1])
    w1 = _el_output(ipk[IP_EL1], m1, v1, e1, fpk[FP_EL1], fpk[FP_EL1 + 1])
    plant = ipk[IP_PLANT]
    if plant == PLANT_OSCILLATOR:
        r = y[0]
        rdot = y[1]
        if ipk[IP_DAMPING] == DAMPING_LINEAR:
            fd = fpk[FP_DAMP] * rdot
        else:
            fd = -fpk[FP_DAMP] * (1.0 - r * r) * rdot
        dy[0] = rdot
        dy[1] = (fpk[FP_B] * w1 - fd - w0) / fpk[FP_MASS]
    else:
        ed = _eta_rate(y, fpk)
        q = ed / fpk[FP_SS_VS]
        dy[0] = y[1]
        dy[1] = (u - _friction(y, w0, w1, fpk)) / fpk[FP_SS_M]
        dy[2] = ed
        dy[3] = (-y[3] + 1.0 - math.exp(-(q * q))) / fpk[FP_SS_TAU_K]
    if ipk[IP_CTRL] == CTRL_ADAPTIVE:
        c = n_plant_states(plant)
        if ipk[IP_ADAPTING]:
            s = fpk[FP_CTRL] * x1 + fpk[FP_CTRL + 1] * x2
            dy[c] = -s * (fpk[FP_CTRL + 2] * x1 + fpk[FP_CTRL + 3] * x2)
            dy[c + 1] = -s * (fpk[FP_CTRL + 4] * x1 + fpk[FP_CTRL + 5] * x2)
            dy[c + 2] = -fpk[FP_CTRL + 6] * s
        else:
            dy[c] = 0.0
            dy[c + 1] = 0.0
            dy[c + 2] = 0.0
    return u, x1, x2, w0, w1


@_hot
def _slot_inputs(t, y, m0, m1, e0, e1, ipk, fpk, dy):
    """(v0, v1, v0', v1'): the slots' inputs and their rates along the flow."""
    u, x1, x2, w0, w1 = evaluate(t, y, m0, m1, e0, e1, ipk, fpk, dy)
    v0, v1 = _slot_values(y, u, ipk, fpk)
    rd0, rd1, rd2 = _command(t, ipk, fpk)
    xd1 = dy[0] - rd1
    xd2 = dy[1] - rd2
    if ipk[IP_CTRL] == CTRL_ADAPTIVE:
        c = n_plant_states(ipk[IP_PLANT])
        udot = dy[c + 2] + dy[c] * x1 + y[c] * xd1 + dy[c + 1] * x2 + y[c + 1] * xd2
    else:
        udot = fpk[FP_CTRL] * xd1 + fpk[FP_CTRL + 1] * xd2
    if ipk[IP_PLANT] == PLANT_OSCILLATOR:
        return v0, v1, y[1], udot
    tau_r = fpk[FP_SS_TAU_R]
    edd = (1.0 - y[3]) * dy[1] - dy[3] * y[1] - (dy[3] * y[2] + y[3] * dy[2]) / tau_r
    return v0, v1, fpk[FP_SS_KS] * dy[2] + fpk[FP_SS_DS] * edd, edd


@_hot
def _switching_value(i, t, y, m0, m1, e0, e1, ipk, fpk, dy):
    """The quantity whose sign slot ``i``'s sign switch switches on."""
    code = ipk[IP_EL0] if i == 0 else ipk[IP_EL1]
    if code == EL_RATE_SIGN:
        v0, v1, vd0, vd1 = _slot_inputs(t, y, m0, m1, e0, e1, ipk, fpk, dy)
        return vd0 if i == 0 else vd1
    u, x1, x2 = _control(t, y, ipk, fpk)
    v0, v1 = _slot_values(y, u, ipk, fpk)
    return v0 if i == 0 else v1


@_hot
def _guard_value(i, j, t, y, m0, m1, e0, e1, ipk, fpk, dy):
    """The value of guard ``j`` of slot ``i``'s current mode at (t, y)."""
    code = ipk[IP_EL0] if i == 0 else ipk[IP_EL1]
    mode = m0 if i == 0 else m1
    if _el_guard_on_rate(code, mode):
        v0, v1, vd0, vd1 = _slot_inputs(t, y, m0, m1, e0, e1, ipk, fpk, dy)
    else:
        u, x1, x2 = _control(t, y, ipk, fpk)
        v0, v1 = _slot_values(y, u, ipk, fpk)
        vd0 = 0.0
        vd1 = 0.0
    if i == 0:
        g, d, tg = _el_guard(code, mode, j, v0, vd0, e0, fpk[FP_EL0], fpk[FP_EL0 + 1])
    else:
        g, d, tg = _el_guard(code, mode, j, v1, vd1, e1, fpk[FP_EL1], fpk[FP_EL1 + 1])
    return g


@_hot
def _flow_value(i, j, t, y, m0, m1, e0, e1, ipk, fpk, dy):
    """Slot ``i``'s switching value (``j < 0``) or the value of its guard ``j``."""
    if j < 0:
        return _switching_value(i, t, y, m0, m1, e0, e1, ipk, fpk, dy)
    return _guard_value(i, j, t, y, m0, m1, e0, e1, ipk, fpk, dy)


@_hot
def _rate_along_flow(i, j, t, y, m0, m1, e0, e1, ipk, fpk, wk):
    """d/dt of :func:`_flow_value` along the flow, by central differences."""
    f = wk[0]
    yp = wk[1]
    evaluate(t, y, m0, m1, e0, e1, ipk, fpk, f)
    n = y.shape[0]
    scale = max(1.0, abs(t))
    fmax = 0.0
    for k in range(n):
        scale = max(scale, abs(y[k]))
        fmax = max(fmax, abs(f[k]))
    eps = FD_STEP * scale / max(fmax, 1.0)
    for k in range(n):
        yp[k] = y[k] + eps * f[k]
    up = _flow_value(i, j, t + eps, yp, m0, m1, e0, e1, ipk, fpk, wk[2])
    for k in range(n):
        yp[k] = y[k] - eps * f[k]
    down = _flow_value(i, j, t - eps, yp, m0, m1, e0, e1, ipk, fpk, wk[2])
    return (up - down) / (2.0 * eps)


@_hot
def _equivalent_unit(i, t, y, m0, m1, e0, e1, ipk, fpk, wk):
    """Filippov's equivalent value of sliding slot ``i``."""
    if i == 0:
        a = _rate_along_flow(0, -1, t, y, -1, m1, e0, e1, ipk, fpk, wk)
        b = _rate_along_flow(0, -1, t, y, 1, m1, e0, e1, ipk, fpk, wk)
    else:
        a = _rate_along_flow(1, -1, t, y, m0, -1, e0, e1, ipk, fpk, wk)
        b = _rate_along_flow(1, -1, t, y, m0, 1, e0, e1, ipk, fpk, wk)
    if a == b:
        return 0.0
    return -1.0 + 2.0 * a / (a - b)


@_hot
def _is_sliding(m0, m1, ipk):
    return (m0 == SLIDE and slides(ipk[IP_EL0])) or (m1 == SLIDE and slides(ipk[IP_EL1]))


@_hot
def _with_sliding(t, y, m0, m1, e0, e1, ipk, fpk, wk):
    """(e0, e1) with every sliding slot's memory set to its current equivalent value."""
    if m0 == SLIDE and slides(ipk[IP_EL0]):
        e0 = _equivalent_unit(0, t, y, m0, m1, e0, e1, ipk, fpk, wk)
    if m1 == SLIDE and slides(ipk[IP_EL1]):
        e1 = _equivalent_unit(1, t, y, m0, m1, e0, e1, ipk, fpk, wk)
    return e0, e1


@_hot
def _rhs(t, y, m0, m1, e0, e1, sliding, ipk, fpk, dy, wk):
    """The vector field integrated in the discrete state (with equivalent values when sliding)."""
    if sliding:
        e0, e1 = _with_sliding(t, y, m0, m1, e0, e1, ipk, fpk, wk)
    evaluate(t, y, m0, m1, e0, e1, ipk, fpk, dy)


# --------------------------------------------------------------------------------------------
# the discrete state: initialisation, reconciliation, events and switches
# --------------------------------------------------------------------------------------------
@_hot
def _initial_discrete(t, y, ipk, fpk, wk):
    c0 = ipk[IP_EL0]
    c1 = ipk[IP_EL1]
    m0 = _el_first_mode(c0)
    m1 = _el_first_mode(c1)
    v0, v1, vd0, vd1 = _slot_inputs(t, y, m0, m1, 0.0, 0.0, ipk, fpk, wk[3])
    m0, e0 = _el_initial(c0, v0, 0.0, fpk[FP_EL0], fpk[FP_EL0 + 1])
    m1, e1 = _el_initial(c1, v1, 0.0, fpk[FP_EL1], fpk[FP_EL1 + 1])
    v0, v1, vd0, vd1 = _slot_inputs(t, y, m0, m1, e0, e1, ipk, fpk, wk[3])
    m0, e0 = _el_initial(c0, v0, vd0, fpk[FP_EL0], fpk[FP_EL0 + 1])
    m1, e1 = _el_initial(c1, v1, vd1, fpk[FP_EL1], fpk[FP_EL1 + 1])
    return m0, m1, e0, e1


@_hot
def _reconcile(t, y, m0, m1, e0, e1, ipk, fpk, wk):
    v0, v1, vd0, vd1 = _slot_inputs(t, y, m0, m1, e0, e1, ipk, fpk, wk[3])
    m0n, e0n = _el_reconcile(ipk[IP_EL0], m0, e0, v0, vd0, fpk[FP_EL0], fpk[FP_EL0 + 1])
    m1n, e1n = _el_reconcile(ipk[IP_EL1], m1, e1, v1, vd1, fpk[FP_EL1], fpk[FP_EL1 + 1])
    return m0n, m1n, e0n, e1n


@_hot
def _build_events(m0, m1, ipk, evs):
    """Fill ``evs`` (rows: slot, guard index, kind, direction, target); return their number."""
    ne = 0
    for i in range(2):
        code = ipk[IP_EL0] if i == 0 else ipk[IP_EL1]
        mode = m0 if i == 0 else m1
        if slides(code) and mode == SLIDE:
            for target in (1, -1):
                evs[ne, 0] = i
                evs[ne, 1] = 0
                evs[ne, 2] = EV_ALPHA
                evs[ne, 3] = target
                evs[ne, 4] = target
                ne += 1
            continue
        for j in range(_el_nguards(code, mode)):
            g, direction, target = _el_guard(code, mode, j, 0.0, 0.0, 0.0, 0.0, 0.0)
            evs[ne, 0] = i
            evs[ne, 1] = j
            evs[ne, 2] = EV_GUARD
            evs[ne, 3] = direction
            evs[ne, 4] = target
            ne += 1
    evs[ne, 2] = EV_DIVERGE
    evs[ne, 3] = -1
    ne += 1
    return ne


@_hot
def _event_value(e, evs, t, y, m0, m1, e0, e1, ipk, fpk, wk, bound, band):
    """Event function ``e``; a non-sliding guard fires ``band`` beyond its surface."""
    kind = evs[e, 2]
    if kind == EV_DIVERGE:
        big = 0.0
        for k in range(y.shape[0]):
            big = max(big, abs(y[k]))
        return bound - big
    i = evs[e, 0]
    if kind == EV_ALPHA:
        alpha = _equivalent_unit(i, t, y, m0, m1, e0, e1, ipk, fpk, wk)
        return alpha - 1.0 if evs[e, 4] == 1 else alpha + 1.0
    g = _guard_value(i, evs[e, 1], t, y, m0, m1, e0, e1, ipk, fpk, wk[3])
    code = ipk[IP_EL0] if i == 0 else ipk[IP_EL1]
    if slides(code):
        return g
    return g - evs[e, 3] * band


@_hot
def _fires_at_once(i, t, y, m0, m1, e0, e1, ipk, fpk, wk):
    """True when a guard of slot ``i``'s mode is on its surface at (t, y) and moving across it."""
    code = ipk[IP_EL0] if i == 0 else ipk[IP_EL1]
    mode = m0 if i == 0 else m1
    big = 1.0
    for k in range(y.shape[0]):
        big = max(big, abs(y[k]))
    for j in range(_el_nguards(code, mode)):
        value = _guard_value(i, j, t, y, m0, m1, e0, e1, ipk, fpk, wk[3])
        if abs(value) > ON_SURFACE * big:
            continue
        g, direction, target = _el_guard(code, mode, j, 0.0, 0.0, 0.0, 0.0, 0.0)
        if _rate_along_flow(i, j, t, y, m0, m1, e0, e1, ipk, fpk, wk) * direction > 0:
            return True
    return False


@_hot
def _switch(i, target, is_guard, t, y, m0, m1, e0, e1, ipk, fpk, wk):
    """The discrete state after slot ``i``'s event fires at (t, y), and whether sliding began
    or the surface was only grazed (as reference._switch).

    If a guard of the entered mode would fire at once, the surface was reached from both sides:
    a sign switch slides on it; any other element (continuous there) only grazed it and keeps
    its old mode.
    """
    code = ipk[IP_EL0] if i == 0 else ipk[IP_EL1]
    old = m0 if i == 0 else m1
    m0_old, m1_old, e0_old, e1_old = m0, m1, e0, e1
    if is_guard and code == EL_PLAY and old != 0:
        v0, v1, vd0, vd1 = _slot_inputs(t, y, m0, m1, e0, e1, ipk, fpk, wk[3])
        if i == 0:
            e0 = _el_latch(code, old, v0, e0, fpk[FP_EL0])
        else:
            e1 = _el_latch(code, old, v1, e1, fpk[FP_EL1])
    if i == 0:
        m0 = target
    else:
        m1 = target
    if (slides(code) and old == SLIDE) or not _fires_at_once(i, t, y, m0, m1, e0, e1, ipk, fpk, wk):
        return m0, m1, e0, e1, 0, 0
    if not slides(code):
        return m0_old, m1_old, e0_old, e1_old, 0, 1
    if i == 0:
        m0 = SLIDE
        e0 = min(1.0, max(-1.0, _equivalent_unit(0, t, y, m0, m1, e0, e1, ipk, fpk, wk)))
    else:
        m1 = SLIDE
        e1 = min(1.0, max(-1.0, _equivalent_unit(1, t, y, m0, m1, e0, e1, ipk, fpk, wk)))
    return m0, m1, e0, e1, 1, 0


# --------------------------------------------------------------------------------------------
# the two methods: Dormand-Prince 5(4) (explicit) and Rodas4 (Rosenbrock, for stiff loops)
# --------------------------------------------------------------------------------------------
@_hot
def _rms_scaled(a, y, rtol, atol):
    acc = 0.0
    for k in range(a.shape[0]):
        q = a[k] / (atol + abs(y[k]) * rtol)
        acc += q * q
    return math.sqrt(acc / a.shape[0])


@_hot
def _error_norm(err, y, y_new, rtol, atol):
    """scipy's RMS norm of ``err`` scaled by atol + rtol max(|y|, |y_new|)."""
    acc = 0.0
    for k in range(y.shape[0]):
        q = err[k] / (atol + max(abs(y[k]), abs(y_new[k])) * rtol)
        acc += q * q
    return math.sqrt(acc / y.shape[0])


@_hot
def _initial_step(t, y, f, t_bound, max_step, rtol, atol, order, m0, m1, e0, e1, sliding, ipk,
                  fpk, wk):
    """scipy's select_initial_step for a method whose error estimate has order ``order``."""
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
    _rhs(t + h0, y1, m0, m1, e0, e1, sliding, ipk, fpk, f1, wk)
    for k in range(n):
        f1[k] = f1[k] - f[k]
    d2 = _rms_scaled(f1, y, rtol, atol) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / (order + 1))
    return min(100.0 * h0, h1, interval, max_step)


@_hot
def _dp5_step(t, y, h, K, y_new, ytmp, rtol, atol, m0, m1, e0, e1, sliding, ipk, fpk, wk):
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
    _rhs(t + DP_C2 * h, ytmp, m0, m1, e0, e1, sliding, ipk, fpk, k1, wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DP_A31 * k0[k] + DP_A32 * k1[k])
    _rhs(t + DP_C3 * h, ytmp, m0, m1, e0, e1, sliding, ipk, fpk, k2, wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DP_A41 * k0[k] + DP_A42 * k1[k] + DP_A43 * k2[k])
    _rhs(t + DP_C4 * h, ytmp, m0, m1, e0, e1, sliding, ipk, fpk, k3, wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DP_A51 * k0[k] + DP_A52 * k1[k] + DP_A53 * k2[k] + DP_A54 * k3[k])
    _rhs(t + DP_C5 * h, ytmp, m0, m1, e0, e1, sliding, ipk, fpk, k4, wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DP_A61 * k0[k] + DP_A62 * k1[k] + DP_A63 * k2[k] + DP_A64 * k3[k]
                              + DP_A65 * k4[k])
    _rhs(t + h, ytmp, m0, m1, e0, e1, sliding, ipk, fpk, k5, wk)
    finite = True
    for k in range(n):
        y_new[k] = y[k] + h * (DP_B1 * k0[k] + DP_B3 * k2[k] + DP_B4 * k3[k] + DP_B5 * k4[k]
                               + DP_B6 * k5[k])
        finite = finite and math.isfinite(y_new[k])
    if not finite:
        return np.nan
    _rhs(t + h, y_new, m0, m1, e0, e1, sliding, ipk, fpk, k6, wk)
    acc = 0.0
    for k in range(n):
        err = h * (DP_E1 * k0[k] + DP_E3 * k2[k] + DP_E4 * k3[k] + DP_E5 * k4[k] + DP_E6 * k5[k]
                   + DP_E7 * k6[k])
        q = err / (atol + max(abs(y[k]), abs(y_new[k])) * rtol)
        acc += q * q
    return math.sqrt(acc / n)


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
def _jacobian(t, y, K, J, ytmp, m0, m1, e0, e1, sliding, ipk, fpk, wk):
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
        _rhs(t, ytmp, m0, m1, e0, e1, sliding, ipk, fpk, fj, wk)
        for k in range(n):
            J[k, j] = (fj[k] - f0[k]) / d
        ytmp[j] = y[j]
    dt = math.sqrt(EPS) * max(1e-6, abs(t))
    dfdt = K[7]
    _rhs(t + dt, y, m0, m1, e0, e1, sliding, ipk, fpk, dfdt, wk)
    for k in range(n):
        dfdt[k] = (dfdt[k] - f0[k]) / dt


@_hot
def _rodas_step(t, y, h, K, J, G, piv, y_new, ytmp, rtol, atol, m0, m1, e0, e1, sliding, ipk,
                fpk, wk):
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
            _rhs(t + RO_ALPHA[s] * h, ytmp, m0, m1, e0, e1, sliding, ipk, fpk, ks, wk)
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
    _rhs(t + h, y_new, m0, m1, e0, e1, sliding, ipk, fpk, K[6], wk)
    return errn


@_hot
def _dense_coefficients(implicit, K, Q, y, y_new, h):
    """The step's interpolant in :func:`_dense`'s form: DP5's quartic, or for Rodas4 the cubic
    Hermite interpolant of y, f at both ends (K[0] and K[6])."""
    n = Q.shape[0]
    if implicit:
        for k in range(n):
            d = (y_new[k] - y[k]) / h
            Q[k, 0] = K[0, k]
            Q[k, 1] = 3.0 * d - 2.0 * K[0, k] - K[6, k]
            Q[k, 2] = K[0, k] + K[6, k] - 2.0 * d
            Q[k, 3] = 0.0
        return
    for c in range(4):
        p0 = RK_P[0, c]
        p2 = RK_P[2, c]
        p3 = RK_P[3, c]
        p4 = RK_P[4, c]
        p5 = RK_P[5, c]
        p6 = RK_P[6, c]
        for k in range(n):
            Q[k, c] = (K[0, k] * p0 + K[2, k] * p2 + K[3, k] * p3 + K[4, k] * p4 + K[5, k] * p5
                       + K[6, k] * p6)


@_hot
def _dense(tt, t0, h, y0, Q, out):
    """The interpolant of the step [t0, t0 + h] at tt, into ``out``."""
    x = (tt - t0) / h
    for k in range(y0.shape[0]):
        out[k] = y0[k] + h * x * (Q[k, 0] + x * (Q[k, 1] + x * (Q[k, 2] + x * Q[k, 3])))

@_hot
def _event_on_dense(e, tt, t0, h, y0, Q, evs, m0, m1, e0, e1, ipk, fpk, wk, bound, band):
    yd = wk[4]
    _dense(tt, t0, h, y0, Q, yd)
    return _event_value(e, evs, tt, yd, m0, m1, e0, e1, ipk, fpk, wk, bound, band)


@_hot
def _brent(e, xa, xb, t0, h, y0, Q, evs, m0, m1, e0, e1, ipk, fpk, wk, bound, band):
    """Root of event ``e`` on the dense output in [xa, xb] (scipy's brentq, xtol = rtol = 4 eps)."""
    xtol = 4.0 * EPS
    rtol = 4.0 * EPS
    xpre = xa
    xcur = xb
    fpre = _event_on_dense(e, xpre, t0, h, y0, Q, evs, m0, m1, e0, e1, ipk, fpk, wk, bound, band)
    fcur = _event_on_dense(e, xcur, t0, h, y0, Q, evs, m0, m1, e0, e1, ipk, fpk, wk, bound, band)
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
        fcur = _event_on_dense(e, xcur, t0, h, y0, Q, evs, m0, m1, e0, e1, ipk, fpk, wk, bound, band)
    return xcur


# --------------------------------------------------------------------------------------------
# output samples
# --------------------------------------------------------------------------------------------
@_hot
def _record(r, ks, tb, include_end, t0, h, y0, Q, m0, m1, e0, e1, sliding, ipk, fpk, wk,
            ts, out, res):
    """Write the samples in [.., tb) (or [.., tb] with ``include_end``) of the step; return the
    index of the next sample. With ``out`` of zero length only the summary is updated."""
    ns = ts.shape[0]
    n = y0.shape[0]
    store = out.shape[1] > 0
    t_final = ts[ns - 1]
    yk = wk[4]
    while ks < ns:
        tk = ts[ks]
        if not (tk < tb - T_TOL or (include_end and tk <= tb + T_TOL)):
            break
        _dense(tk, t0, h, y0, Q, yk)
        s0, s1 = e0, e1
        if sliding:
            s0, s1 = _with_sliding(tk, yk, m0, m1, e0, e1, ipk, fpk, wk)
        u, x1, x2, w0, w1 = evaluate(tk, yk, m0, m1, s0, s1, ipk, fpk, wk[3])
        if store:
            rd0, rd1, rd2 = _command(tk, ipk, fpk)
            for k in range(n):
                out[r, ks, k] = yk[k]
            out[r, ks, n] = rd0
            out[r, ks, n + 1] = rd1
            out[r, ks, n + 2] = x1
            out[r, ks, n + 3] = x2
            out[r, ks, n + 4] = u
            col = n + 5
            if ipk[IP_CTRL] == CTRL_LINEAR:
                out[r, ks, col] = fpk[FP_CTRL]
                out[r, ks, col + 1] = fpk[FP_CTRL + 1]
                out[r, ks, col + 2] = 0.0
                col += 3
            if ipk[IP_PLANT] == PLANT_OSCILLATOR:
                out[r, ks, col] = w1
            else:
                out[r, ks, col] = yk[0] - fpk[FP_SS_L] + u / fpk[FP_SS_K]
                out[r, ks, col + 1] = _friction(yk, w0, w1, fpk)
        res[r, RES_FINAL_X1] = abs(x1)
        res[r, RES_FINAL_X2] = abs(x2)
        if tk >= 0.9 * t_final - T_TOL:
            res[r, RES_ERR_FINAL] = max(res[r, RES_ERR_FINAL], abs(x1), abs(x2))
        res[r, RES_MAX_U] = max(res[r, RES_MAX_U], abs(u))
        if max(abs(x1), abs(x2)) > SETTLE_TOL:
            res[r, RES_SETTLE] = tk
        if ipk[IP_CTRL] == CTRL_ADAPTIVE:
            c = n_plant_states(ipk[IP_PLANT])
            gain = max(abs(yk[c]), abs(yk[c + 1]))
        else:
            gain = max(abs(fpk[FP_CTRL]), abs(fpk[FP_CTRL + 1]))
        res[r, RES_MAX_GAIN] = max(res[r, RES_MAX_GAIN], gain)
        ks += 1
    res[r, RES_N_SAMPLES] = ks
    return ks


# --------------------------------------------------------------------------------------------
# one run, and many in parallel
# --------------------------------------------------------------------------------------------
@_hot
def _stop(r, res, status, t, y):
    """Record a stop with the offending state (the first non-finite one, else the largest)."""
    worst = 0
    for k in range(y.shape[0]):
        if not math.isfinite(y[k]):
            worst = k
            break
        if abs(y[k]) > abs(y[worst]):
            worst = k
    res[r, RES_STATUS] = status
    res[r, RES_T_STOP] = t
    res[r, RES_WORST] = worst
    res[r, RES_WORST_VALUE] = y[worst]


@_hot
def _run(r, ip, fp, tseg, ts, y0, opt, out, res, evlog, diag, vec, K, Q, mats, piv, evs, gbuf):
    """Integrate run ``r`` over all segments (see the module docstring).

    ``vec`` (9, ny), ``K`` (8, ny), ``Q`` (ny, 4), ``mats`` (2, ny, ny), ``piv`` (ny,), ``evs``
    (MAX_EV, 5) and ``gbuf`` (2, MAX_EV) are the run's work arrays, allocated by the caller so
    that this loop runs without reference counting.
    """
    n = y0.shape[1]
    nseg = ip.shape[0]
    rtol = opt[r, OPT_RTOL]
    atol = opt[r, OPT_ATOL]
    bound = opt[r, OPT_BOUND]
    max_events = opt[r, OPT_MAX_EVENTS]
    max_step = opt[r, OPT_MAX_STEP]
    implicit = opt[r, OPT_METHOD] == METHOD_RODAS4
    order = 3 if implicit else 4
    err_exp = -1.0 / (order + 1)
    cap = evlog.shape[1]
    ns = ts.shape[0]
    y = vec[0]
    y_new = vec[1]
    ytmp = vec[2]
    wk = vec[3:9]
    J = mats[0]
    G = mats[1]
    g_old = gbuf[0]
    g_new = gbuf[1]
    for k in range(n):
        y[k] = y0[r, k]
    res[r, RES_STATUS] = STATUS_OK
    res[r, RES_T_STOP] = tseg[nseg]
    res[r, RES_WORST] = -1
    res[r, RES_WORST_VALUE] = np.nan
    res[r, RES_FINAL_X1] = np.nan
    res[r, RES_FINAL_X2] = np.nan
    res[r, RES_ERR_FINAL] = 0.0
    res[r, RES_MAX_U] = 0.0
    res[r, RES_N_SAMPLES] = 0
    res[r, RES_SETTLE] = 0.0
    res[r, RES_MAX_GAIN] = 0.0
    nfev = 0
    njev = 0
    nlu = 0
    steps = 0
    rejected = 0
    restarts = 0
    entries = 0
    grazings = 0

    t = tseg[0]
    m0, m1, e0, e1 = _initial_discrete(t, y, ip[0], fp[r, 0], wk)
    h = -1.0
    ks = 0
    nev = 0
    last_event_t = -np.inf
    same_time = 0
    status = STATUS_OK
    sliding = False
    ne = 0
    band = 0.0
    t_piece = t
    retry_small = False
    need_jac = True
    for seg in range(nseg):
        ipk = ip[seg]
        fpk = fp[r, seg]
        if seg > 0 and ipk[IP_RECONCILE]:
            m0, m1, e0, e1 = _reconcile(t, y, m0, m1, e0, e1, ipk, fpk, wk)
        tb = tseg[seg + 1]
        last = seg == nseg - 1
        restart = True
        retry_small = False
        while t < tb:
            if restart:
                sliding = _is_sliding(m0, m1, ipk)
                ne = _build_events(m0, m1, ipk, evs)
                big = 1.0
                for k in range(n):
                    big = max(big, abs(y[k]))
                band = GUARD_BAND * big
                t_piece = t
                _rhs(t, y, m0, m1, e0, e1, sliding, ipk, fpk, K[0], wk)
                nfev += 1
                for e in range(ne):
                    g_old[e] = _event_value(e, evs, t, y, m0, m1, e0, e1, ipk, fpk, wk, bound, band)
                if h < 0.0:
                    h = _initial_step(t, y, K[0], tb, max_step, rtol, atol, order, m0, m1, e0, e1,
                                      sliding, ipk, fpk, wk)
                    nfev += 1
                if retry_small:
                    h = 1e-9 * max(1.0, abs(t))
                restarts += 1
                need_jac = True
                restart = False
            # -- one accepted step (scipy's step-size control) --
            step_rejected = False
            hh = 0.0
            t_new = t
            h_next = h
            failed = False
            while True:
                if h < 10.0 * abs(np.nextafter(t, np.inf) - t):
                    failed = True
                    break
                h = min(h, max_step)
                t_new = min(t + h, tb)
                hh = t_new - t
                if implicit:
                    if need_jac:
                        _jacobian(t, y, K, J, ytmp, m0, m1, e0, e1, sliding, ipk, fpk, wk)
                        njev += 1
                        nfev += n + 1
                        need_jac = False
                    errn = _rodas_step(t, y, hh, K, J, G, piv, y_new, ytmp, rtol, atol, m0, m1,
                                       e0, e1, sliding, ipk, fpk, wk)
                    nlu += 1
                else:
                    errn = _dp5_step(t, y, hh, K, y_new, ytmp, rtol, atol, m0, m1, e0, e1, sliding,
                                     ipk, fpk, wk)
                nfev += 6
                if errn < 1.0:
                    factor = MAX_FACTOR if errn == 0.0 else min(MAX_FACTOR, SAFETY * errn ** err_exp)
                    if step_rejected:
                        factor = min(1.0, factor)
                    h_next = hh * factor
                    break
                shrink = SAFETY * errn ** err_exp if math.isfinite(errn) else MIN_FACTOR
                h = hh * max(MIN_FACTOR, shrink)
                step_rejected = True
                rejected += 1
            if failed:
                status = STATUS_FAILED
                _stop(r, res, status, t, y)
                break
            steps += 1
            need_jac = True
            # -- events: the earliest sign change in its direction, located on the dense output --
            have_q = False
            ie = -1
            te = t_new
            for e in range(ne):
                g_new[e] = _event_value(e, evs, t_new, y_new, m0, m1, e0, e1, ipk, fpk, wk, bound,
                                        band)
                d = evs[e, 3]
                up = g_old[e] <= 0.0 and g_new[e] >= 0.0
                down = g_old[e] >= 0.0 and g_new[e] <= 0.0
                if (d > 0 and up) or (d < 0 and down):
                    if not have_q:
                        _dense_coefficients(implicit, K, Q, y, y_new, hh)
                        have_q = True
                    root = _brent(e, t, t_new, t, hh, y, Q, evs, m0, m1, e0, e1, ipk, fpk, wk,
                                  bound, band)
                    if ie < 0 or root < te:
                        ie = e
                        te = root
            if ie < 0:
                if ks < ns and ts[ks] <= t_new + T_TOL:
                    if not have_q:
                        _dense_coefficients(implicit, K, Q, y, y_new, hh)
                    ks = _record(r, ks, t_new, last and t_new == tb, t, hh, y, Q, m0, m1, e0, e1,
                                 sliding, ipk, fpk, wk, ts, out, res)
                t = t_new
                for k in range(n):
                    y[k] = y_new[k]
                    K[0, k] = K[6, k]
                for e in range(ne):
                    g_old[e] = g_new[e]
                h = h_next
                continue
            ks = _record(r, ks, te, False, t, hh, y, Q, m0, m1, e0, e1, sliding, ipk, fpk, wk,
                         ts, out, res)
            _dense(te, t, hh, y, Q, ytmp)
            t = te
            finite = True
            for k in range(n):
                y[k] = ytmp[k]
                finite = finite and math.isfinite(y[k])
            h = hh
            restart = True
            if te <= t_piece + 1e-13 * max(1.0, abs(t)) and not retry_small:
                # a root at the restart point itself: a guard sits on its surface there and a
                # large first step crossed it again later; retry with a tiny first step
                retry_small = True
                continue
            retry_small = False
            kind = evs[ie, 2]
            if kind == EV_DIVERGE or not finite:
                status = STATUS_DIVERGED if finite else STATUS_FAILED
                _stop(r, res, status, t, y)
                break
            i = evs[ie, 0]
            old = m0 if i == 0 else m1
            m0, m1, e0, e1, entered, grazed = _switch(i, evs[ie, 4], kind == EV_GUARD, t, y, m0, m1,
                                                      e0, e1, ipk, fpk, wk)
            entries += entered
            grazings += grazed
            if nev < cap:
                evlog[r, nev, 0] = t
                evlog[r, nev, 1] = i
                evlog[r, nev, 2] = old
                evlog[r, nev, 3] = m0 if i == 0 else m1
            nev += 1
            if t - last_event_t < 1e-12 * max(1.0, abs(t)):
                same_time += 1
                if same_time > 50:
                    status = STATUS_ZENO
            else:
                same_time = 0
            last_event_t = t
            if nev > max_events:
                status = STATUS_MAX_EVENTS
            if status != STATUS_OK:
                _stop(r, res, status, t, y)
                res[r, RES_WORST] = i
                break
        if status != STATUS_OK:
            break
    diag[r, D_NFEV] = nfev
    diag[r, D_NJEV] = njev
    diag[r, D_NLU] = nlu
    diag[r, D_STEPS] = steps
    diag[r, D_EVENTS] = nev
    diag[r, D_RESTARTS] = restarts
    diag[r, D_SLIDING] = entries
    diag[r, D_GRAZINGS] = grazings
    diag[r, D_REJECTED] = rejected


@njit(cache=True)
def _run_with_work(r, ip, fp, tseg, ts, y0, opt, out, res, evlog, diag):
    """:func:`_run` with freshly allocated work arrays."""
    n = y0.shape[1]
    vec = np.empty((9, n))
    K = np.empty((8, n))
    Q = np.empty((n, 4))
    mats = np.empty((2, n, n))
    piv = np.empty(n, dtype=np.int64)
    evs = np.zeros((MAX_EV, 5), dtype=np.int64)
    gbuf = np.empty((2, MAX_EV))
    _run(r, ip, fp, tseg, ts, y0, opt, out, res, evlog, diag, vec, K, Q, mats, piv, evs, gbuf)


@njit(cache=True)
def run_serial(ip, fp, tseg, ts, y0, opt, out, res, evlog, diag):
    """:func:`run_batch` on the calling thread (no thread-pool start-up: for single runs)."""
    for r in range(fp.shape[0]):
        _run_with_work(r, ip, fp, tseg, ts, y0, opt, out, res, evlog, diag)


@njit(parallel=True, cache=True)
def run_batch(ip, fp, tseg, ts, y0, opt, out, res, evlog, diag):
    """Integrate the runs ``r = 0 .. N-1`` in parallel.

    Parameters
    ----------
    ip : int64 (nseg, N_IP)
        Codes per segment, shared by the runs.
    fp : float64 (N, nseg, N_FP)
        Parameters per run and segment.
    tseg : float64 (nseg + 1,)
        Segment boundaries.
    ts : float64 (ns,)
        Output sample times.
    y0 : float64 (N, ny)
        Initial states.
    opt : float64 (N, N_OPT)
        rtol, atol, divergence bound, max events, max step, method per run.
    out : float64 (N, ns, ncols) or (N, 0, ncols)
        Samples (states, r_des, rdot_des, x1, x2, u, for linear controllers K1, K2, phi, then
        the plant outputs); zero length for summaries.
    res : float64 (N, N_RES)
        Per-run status and summary metrics (written).
    evlog : float64 (N, cap, 4)
        Switching events (t, slot, mode before, mode after), the first ``cap`` of them.
    diag : int64 (N, N_DIAG)
        Counters (written).
    """
    for r in prange(fp.shape[0]):
        _run_with_work(r, ip, fp, tseg, ts, y0, opt, out, res, evlog, diag)
