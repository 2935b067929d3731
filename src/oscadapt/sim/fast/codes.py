"""The flat numeric layout the fast engine's compiled kernel reads.

A closed loop becomes, per segment, one row of integer codes (``IP_*`` columns: which plant,
damping, elements, controller and command, whether adaptation runs, whether the loop changed at
the segment's start) and one row of float parameters (``FP_*`` columns). The kernel branches on
the codes, so one compilation serves every scenario; batches only vary the float rows, the
initial states and the solver options.

The module-level integers are compile-time constants for numba. numba's on-disk cache checks
only the source file of the compiled functions (kernel.py), so after changing a value here,
clear the cache (``__pycache__/kernel.*.nbi``/``.nbc``) or touch kernel.py.
"""

from __future__ import annotations

# -- integer codes per segment (columns of ``ip``) -------------------------------------------
IP_PLANT = 0
IP_DAMPING = 1
IP_EL0 = 2          # element in slot 0 (stiffness / stick saturation)
IP_EL1 = 3          # element in slot 1 (input map / slip sign)
IP_CTRL = 4
IP_CMD = 5
IP_ADAPTING = 6
IP_RECONCILE = 7    # 1 when the closed loop differs from the previous segment's
N_IP = 8

PLANT_OSCILLATOR = 0
PLANT_STICKSLIP = 1

DAMPING_LINEAR = 0
DAMPING_VANDERPOL = 1

CTRL_ADAPTIVE = 0
CTRL_LINEAR = 1

CMD_CONSTANT = 0
CMD_SINE = 1

# -- float parameters per segment (columns of ``fp``) ---------------------------------------
# oscillator
FP_MASS = 0
FP_B = 1
FP_DAMP = 2         # c (linear) or eps (Van der Pol)
# stick-slip
FP_SS_M = 3
FP_SS_K = 4
FP_SS_L = 5
FP_SS_A0 = 6
FP_SS_A1 = 7
FP_SS_A2 = 8
FP_SS_TAU_K = 9
FP_SS_TAU_R = 10
FP_SS_KS = 11
FP_SS_DS = 12
FP_SS_VS = 13
# the two slots' element parameters (two each)
FP_EL0 = 14
FP_EL1 = 16
# controller: adaptive m0, m1, G00, G01, G10, G11, lam; linear g0, g1
FP_CTRL = 18
# command: constant value; sine amplitude, omega, phase, offset
FP_CMD = 25
N_FP = 29

# -- per-run solver options (columns of ``opt``) ---------------------------------------------
OPT_RTOL = 0
OPT_ATOL = 1
OPT_BOUND = 2
OPT_MAX_EVENTS = 3
OPT_MAX_STEP = 4
OPT_METHOD = 5      # METHOD_* below
N_OPT = 6

METHOD_DP5 = 0      # explicit Dormand-Prince 5(4)
METHOD_RODAS4 = 1   # Rosenbrock (linearly implicit), for stiff loops
#: The scenarios' ``solver.method`` values that select Rodas4 (the implicit scipy methods).
IMPLICIT_METHODS = ("Radau", "BDF", "LSODA")

# -- catalogue element codes -----------------------------------------------------------------
EL_IDENTITY = 0
EL_LINEAR = 1
EL_CUBIC = 2
EL_DEADZONE = 3
EL_SATURATION = 4
EL_ODD_QUADRATIC = 5
EL_IDEAL_RELAY = 6
EL_RATE_SIGN = 7
EL_SIGN = 8
EL_RELAY_HYSTERESIS = 9
EL_LINEAR_RELAY = 10
EL_PLAY = 11

#: Code and parameter fields (in ``FP_EL*`` order) of each catalogue kind.
ELEMENTS: dict[str, tuple[int, tuple[str, ...]]] = {
    "identity": (EL_IDENTITY, ()),
    "linear": (EL_LINEAR, ("k",)),
    "cubic": (EL_CUBIC, ("k1", "k3")),
    "deadzone": (EL_DEADZONE, ("e1", "e2")),
    "saturation": (EL_SATURATION, ("limit",)),
    "odd_quadratic": (EL_ODD_QUADRATIC, ()),
    "ideal_relay": (EL_IDEAL_RELAY, ("M",)),
    "rate_sign": (EL_RATE_SIGN, ("h",)),
    "sign": (EL_SIGN, ()),
    "relay_hysteresis": (EL_RELAY_HYSTERESIS, ("M", "delta")),
    "linear_relay": (EL_LINEAR_RELAY, ("h", "delta")),
    "play": (EL_PLAY, ("h",)),
}

# -- per-run results (columns of ``res``) ----------------------------------------------------
RES_STATUS = 0      # STATUS_* below
RES_T_STOP = 1
RES_WORST = 2       # index of the offending state (diverged runs)
RES_WORST_VALUE = 3
RES_FINAL_X1 = 4    # |x1| at the last sample
RES_FINAL_X2 = 5
RES_ERR_FINAL = 6   # max over the final 10% of max(|x1|, |x2|)
RES_MAX_U = 7       # max |u| over the samples
RES_N_SAMPLES = 8
RES_SETTLE = 9      # last sample time with max(|x1|, |x2|) > SETTLE_TOL (0 if none)
RES_MAX_GAIN = 10   # max |K_i| over the samples (gain states; fixed gains of linear controllers)
N_RES = 11
#: The error level that settle times refer to (the claims' *converged* threshold).
SETTLE_TOL = 0.01

STATUS_OK = 0
STATUS_DIVERGED = 1        # beyond the divergence bound
STATUS_FAILED = 2          # step size underflow / non-finite state
STATUS_ZENO = 3
STATUS_MAX_EVENTS = 4

# -- diagnostics counters (columns of ``diag``) ----------------------------------------------
DIAG_KEYS = ("nfev", "njev", "nlu", "steps", "events", "restarts", "sliding_entries", "grazings",
             "rejected_steps")
D_NFEV = 0
D_NJEV = 1
D_NLU = 2
D_STEPS = 3
D_EVENTS = 4
D_RESTARTS = 5
D_SLIDING = 6
D_GRAZINGS = 7
D_REJECTED = 8
N_DIAG = 9
