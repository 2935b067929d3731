"""The array layouts of the compiled engine's inputs and outputs (not of the model parts).

The model parts' parameters and states are laid out by :mod:`oscadapt.sim.loopcode` from
their declarations; what stays here is the engine's own bookkeeping: per-segment flags, per-run
solver options, per-run results and diagnostics. The generated modules import these names, and
their cache key includes this file's text, so a change here never runs stale compiled code.
"""

from __future__ import annotations

# -- integer flags per segment (columns of ``ip``) -------------------------------------------
IP_ADAPTING = 0     # 1 while the controller adapts
IP_RECONCILE = 1    # 1 when the closed loop differs from the previous segment's
IP_EVENTS = 2       # a sampled controller's time events at the segment's start: EV_APPLY | EV_SAMPLE
N_IP = 3
EV_APPLY = 1        # a delayed u arrives
EV_SAMPLE = 2       # a sample instant

# -- per-run solver options (columns of ``opt``) ---------------------------------------------
OPT_RTOL = 0
OPT_ATOL = 1
OPT_BOUND = 2
OPT_MAX_EVENTS = 3
OPT_MAX_STEP = 4
OPT_METHOD = 5      # METHOD_* below
OPT_MIN_STEP = 6    # 10 accepted steps in a row shorter than this stop the run (0: off)
OPT_MAX_STEPS = 7   # the accepted steps a run may take
OPT_GUARD_SAMPLES = 8  # points inside each step where guards are evaluated besides its end
N_OPT = 9

METHOD_DP5 = 0      # explicit Dormand-Prince 5(4)
METHOD_RODAS4 = 1   # Rosenbrock (linearly implicit), for stiff loops
METHOD_DOP853 = 2   # explicit Dormand-Prince 8(5,3)
#: The scenarios' ``solver.method`` values that select Rodas4 (the implicit scipy methods).
IMPLICIT_METHODS = ("Radau", "BDF", "LSODA")

# -- per-run results (columns of ``res``) ----------------------------------------------------
RES_STATUS = 0      # STATUS_* below
RES_T_STOP = 1
RES_WORST = 2       # index of the offending state (diverged runs)
RES_WORST_VALUE = 3
RES_FINAL_X1 = 4    # |first performance variable| at the last sample
RES_FINAL_X2 = 5    # |second performance variable| (nan if there is one)
RES_ERR_FINAL = 6   # max over the final 10% of max |performance variables|
RES_MAX_U = 7       # max |u| over the samples
RES_N_SAMPLES = 8
RES_LAST_ABOVE = 9  # the last sample time with max |performance variables| > 0.01 (-inf: none)
RES_MAX_GAIN = 10   # max |K entries| over the samples (a fixed law's gains for a fixed law)
RES_ERR_LAST = 11   # max |performance variables| at the last sample
N_RES = 12

STATUS_OK = 0
STATUS_DIVERGED = 1        # beyond the divergence bound
STATUS_FAILED = 2          # step size underflow / non-finite state
STATUS_ZENO = 3
STATUS_MAX_EVENTS = 4
STATUS_MAX_STEPS = 5
STATUS_MIN_STEP = 6
STATUS_INTERRUPTED = 7     # the caller set the interrupt flag (Ctrl-C)
#: Accepted steps between two looks at the interrupt flag.
INTERRUPT_EVERY = 1024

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

# -- the loop's layout as the integrator reads it (``slot``: row 0 sizes, row 1 + i slot i) --
META_NSLOT = 0
META_NMEM = 1
META_NCOL = 2
META_MAX_EV = 3
META_GAIN_LO = 4    # the gains K are the output columns GAIN_LO:GAIN_HI
META_GAIN_HI = 5
META_WIDTH = 6      # the width of the work array s
N_META = 7
SL_SLIDES = 0       # 1 for a sign switch that can slide
SL_RATE = 1         # 1 when a guard or the sliding surface depends on the input's rate
SL_MEMORY = 2       # 1 for an element with memory
SL_NGUARDS = 3      # guard indices j of slot_switch
SL_PROVISIONAL = 4  # the mode evaluated before the initial state is known
SL_MEM_LO = 5       # the slot's memory is mems[MEM_LO:MEM_HI]
SL_MEM_HI = 6
N_SLOTCOL = 7

# -- rows of the loop functions' work array ``s`` --------------------------------------------
R_V = 0             # the slots' inputs
R_VD = 1            # their rates
R_W = 2             # the slots' outputs
R_AUX = 3           # the plant's sub-part values (damping force, ...)
R_X = 4             # the error x = [r - r_des, r' - r_des'] (oscillators)
R_XD = 5            # its rate
R_U = 6             # the control input(s)
R_RD = 7            # the command's derivatives
R_Y = 8             # the measured output y (state-space loops)
R_Z = 9             # the performance variable z (state-space loops)
R_MS = 10           # memories with the sliding slots' equivalent values
R_MO = 11           # a slot's memories before a switch
R_ROW = 12          # one output row
R_DW = 13           # a sampled controller's step-map work
R_DU = 14           # its u
N_ROWS = 15
