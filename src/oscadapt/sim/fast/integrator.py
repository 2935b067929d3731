"""The integrator of the compiled engine, compiled once for every loop structure.

The loop a run integrates arrives as data: a tuple ``fns`` of eight compiled functions made for
its structure by :mod:`oscadapt.sim.fast.codegen` from the parts' declarations (first-class
function values of the signatures below, whose arrays travel as data pointers: each call a few
nanoseconds), an integer array
``slot`` with its sizes and the flags of its slots (layout ``META_*`` / ``SL_*`` in
:mod:`.codes`) and its parameter rows. So this module compiles once (cached on disk by numba),
and a new loop structure only compiles its eight small functions.

It mirrors the reference engine's hybrid loop:

* DOP853 (the scenario's default ``solver.method``, as the reference engine) or
  Dormand-Prince 5(4) (``RK45``, ``RK23``) with scipy's step-size control and dense output
  (degree 7 for DOP853, quartic for DP5), or, for scenarios that ask for an implicit method
  (``solver.method`` Radau, BDF or LSODA: the stiff stick-slip loop), the Rosenbrock method
  Rodas4 with a forward-difference Jacobian per step, the same step control (exponent 1/4 of
  its order-3 error estimate) and a cubic Hermite dense output;
* every guard of the current discrete state (and, while sliding, the equivalent value reaching
  -1 or +1, and the divergence bound) is evaluated at each step end, with its rate along the
  flow (central differences along the known field there); a guard on the same side of its
  surface at both ends whose cubic Hermite model over the step bumps towards the surface is
  evaluated on the dense output at the top of the bump, refined around the true top while it
  has not crossed (:func:`_excursion`), so an excursion across its surface and back within one
  step is found whatever the step's length; each guard is also evaluated at
  ``solver.guard_samples`` points inside the step (0 by default); the earliest sign change in
  the guard's direction is located by Brent's method on the dense output, the mode
  (and latched memory) changes there and integration restarts from that point with the step
  size of the step that contained it;
* as in the reference engine, a non-sliding guard fires a band of 1e-12 max(1, |y|) beyond its
  surface, a root at the restart point itself is retried with a tiny first step, and a mode
  entered whose guard back to the old mode fires at once means the surface was reached from
  both sides: a sign switch then slides with Filippov's equivalent value (central differences
  along the flow), any other element only grazed it and keeps its mode;
* a state beyond the divergence bound (or not finite) at the start stops the run at once;
* segment boundaries are exact (steps are clipped to them, and to ``max_step``); samples come
  from the dense output, whose coefficients are only formed for steps that hold a sample or a
  sign change.

The discrete state is ``modes`` (one int per slot) and ``mems`` (the slots' memory values;
for a sliding slot ``mems[MEM_LO]`` holds the equivalent value). ``wk`` (6 state-sized rows)
is the integrator's scratch, ``s`` (rows ``R_*``) the loop functions'. :func:`run_serial` runs
closed loops one after the other, each with its own steps, on the calling thread;
:func:`run_released` does the same without the GIL, so threads run slices of a batch in
parallel; runs share no state, so the results are bit-identical whatever the number of threads.
"""

from __future__ import annotations

import hashlib
import math
import warnings
from pathlib import Path

import numpy as np
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic
from numba.core.errors import NumbaExperimentalFeatureWarning
from scipy.integrate._ivp import dop853_coefficients as _dop853

from .codes import (
    D_EVENTS, D_GRAZINGS, D_NFEV, D_NJEV, D_NLU, D_REJECTED, D_RESTARTS, D_SLIDING, D_STEPS,
    IP_ADAPTING, IP_EVENTS, IP_RECONCILE, META_GAIN_HI, META_GAIN_LO, META_MAX_EV, META_NCOL, META_NMEM,
    META_NSLOT, META_WIDTH, METHOD_DOP853, METHOD_RODAS4, N_ROWS, OPT_ATOL, OPT_BOUND, OPT_MAX_EVENTS, OPT_MAX_STEP,
    OPT_METHOD, OPT_RTOL, R_MO, R_MS, R_ROW, R_V, R_VD, RES_ERR_FINAL, RES_ERR_LAST,
    RES_FINAL_X1, RES_FINAL_X2, RES_LAST_ABOVE, RES_MAX_GAIN, RES_MAX_U, RES_N_SAMPLES,
    RES_STATUS, RES_T_STOP, RES_WORST, RES_WORST_VALUE, SL_MEM_HI, SL_MEM_LO, SL_MEMORY,
    SL_NGUARDS, SL_PROVISIONAL, SL_RATE, SL_SLIDES, STATUS_DIVERGED, STATUS_FAILED,
    STATUS_MAX_EVENTS, STATUS_OK, STATUS_ZENO, OPT_MIN_STEP, OPT_MAX_STEPS, STATUS_MAX_STEPS,
    STATUS_MIN_STEP, STATUS_INTERRUPTED, INTERRUPT_EVERY, OPT_GUARD_SAMPLES,
)

from ... import hybrid  # one of COMPILED_FROM: its decisions are compiled in below
from ...hybrid import SLIDE
from .. import guard_model
from ..guard_model import EXCURSION_ITERATIONS

#: The other sources compiled into this module's cached machine code (their constants and
#: functions are frozen into it), and their digest. numba's on-disk cache is invalidated when
#: this file changes, not when they do: an edit of one of them must change this file too, so
#: importing with another digest is an error that says what to write here.
COMPILED_FROM = ("sim/fast/codes.py", "sim/guard_model.py", "hybrid.py")
COMPILED_FROM_DIGEST = "a3cc88819493d110"


def compiled_from_digest() -> str:
    """The digest of :data:`COMPILED_FROM` (line endings normalised)."""
    package = Path(__file__).resolve().parents[2]
    h = hashlib.sha256()
    for name in COMPILED_FROM:
        h.update(name.encode())
        h.update((package / name).read_bytes().replace(b"\r\n", b"\n"))
    return h.hexdigest()[:16]


if compiled_from_digest() != COMPILED_FROM_DIGEST:
    raise ImportError(
        f"oscadapt.sim.fast.integrator: {' or '.join(COMPILED_FROM)} changed since this module "
        f"was last compiled: set COMPILED_FROM_DIGEST = {compiled_from_digest()!r} in {__file__} "
        "(numba then compiles the integrator again instead of loading stale machine code)")

# the loop functions are first-class function values; numba marks that feature experimental
warnings.filterwarnings("ignore", category=NumbaExperimentalFeatureWarning)

_f8, _i8, _b1 = types.float64, types.int64, types.boolean
_vec, _ivec, _mat = types.float64[::1], types.int64[::1], types.float64[:, ::1]
_fp, _ip = types.CPointer(types.float64), types.CPointer(types.int64)
#: The signatures of the eight loop functions (see :mod:`oscadapt.sim.fast.codegen`). Their
#: arrays travel as data pointers: each generated function knows its loop's sizes and views
#: the memory with :func:`view1` / :func:`view2`, so a call passes 8 words instead of about 50
#: (numba passes an array as 7 to 9 words), which made the call cost more than the field.
SIG_EVAL = types.void(_f8, _fp, _ip, _fp, _fp, _i8, _fp, _fp)
SIG_VALUES = _f8(_f8, _fp, _ip, _fp, _fp, _fp)
SIG_INPUTS = SIG_EVAL
SIG_RECORD = types.UniTuple(_f8, 4)(_f8, _fp, _ip, _fp, _fp, _i8, _fp, _fp, _fp)
SIG_SWITCH = types.Tuple((_i8, _i8, _b1))(_i8, _i8, _i8, _fp)
SIG_SURFACE = _f8(_i8, _i8, _i8, _fp, _fp, _f8, _f8, _fp)
SIG_LATCH = types.void(_i8, _i8, _i8, _fp, _fp, _f8, _f8, _fp)
SIG_START = _i8(_i8, _f8, _f8, _fp, _fp)
SIG_SAMPLE = types.void(_f8, _i8, _fp, _fp, _fp)
SIGNATURES = (SIG_EVAL, SIG_VALUES, SIG_INPUTS, SIG_RECORD, SIG_SWITCH, SIG_SURFACE, SIG_LATCH,
              SIG_START, SIG_SAMPLE)


@intrinsic
def _ptr(typingctx, arr):
    """The data pointer of a C-contiguous array (typing fails for any other layout, so a
    strided view can never reach a loop function)."""
    if not isinstance(arr, types.Array) or arr.layout != "C":
        return None

    def codegen(context, builder, signature, args):
        return cgutils.create_struct_proxy(signature.args[0])(context, builder, value=args[0]).data

    return types.CPointer(arr.dtype)(arr), codegen


def _populate(context, builder, arrty, data, dims):
    """An array of type ``arrty`` over ``data`` with shape ``dims`` (C order, no owner)."""
    ary = context.make_array(arrty)(context, builder)
    itemsize = context.get_constant(types.intp, context.get_abi_sizeof(
        context.get_data_type(arrty.dtype)))
    strides = [itemsize]
    for d in reversed(dims[1:]):
        strides.insert(0, builder.mul(strides[0], d))
    context.populate_array(ary, data=data, shape=cgutils.pack_array(builder, dims),
                           strides=cgutils.pack_array(builder, strides), itemsize=itemsize,
                           meminfo=None)
    return ary._getvalue()


@intrinsic
def view1(typingctx, ptr, n):
    """The memory at ``ptr`` as a 1-d array of length ``n`` (the integrator owns it)."""
    if not isinstance(ptr, types.CPointer):
        return None
    arrty = types.Array(ptr.dtype, 1, "C")

    def codegen(context, builder, signature, args):
        dims = [context.cast(builder, args[1], signature.args[1], types.intp)]
        return _populate(context, builder, arrty, args[0], dims)

    return arrty(ptr, n), codegen


@intrinsic
def view2(typingctx, ptr, n, m):
    """The memory at ``ptr`` as an (n, m) C-ordered array (the integrator owns it)."""
    if not isinstance(ptr, types.CPointer):
        return None
    arrty = types.Array(ptr.dtype, 2, "C")

    def codegen(context, builder, signature, args):
        dims = [context.cast(builder, a, t, types.intp) for a, t in zip(args[1:], signature.args[1:])]
        return _populate(context, builder, arrty, args[0], dims)

    return arrty(ptr, n, m), codegen



def _function_at(sig):
    """An intrinsic making a first-class function of signature ``sig`` from its two addresses
    (numba's C wrapper and native function), so the loop functions travel as an int64 array:
    passing function objects from Python costs tens of microseconds a call to unbox."""
    fnty = types.FunctionType(sig)

    @intrinsic
    def at(typingctx, c_addr, jit_addr):
        def codegen(context, builder, signature, args):
            sfunc = cgutils.create_struct_proxy(fnty)(context, builder)
            voidptr = context.get_value_type(types.voidptr)
            sfunc.c_addr = builder.inttoptr(args[0], voidptr)
            sfunc.py_addr = voidptr(None)
            sfunc.jit_addr = builder.inttoptr(args[1], voidptr)
            return sfunc._getvalue()

        return fnty(types.int64, types.int64), codegen

    return at


(_eval_at, _values_at, _inputs_at, _record_at, _switch_at, _surface_at, _latch_at,
 _start_at, _sample_at) = (_function_at(sig) for sig in SIGNATURES)
#: Python's C API functions the single-run entry calls to let Ctrl-C through.
_check_signals_at = _function_at(types.int32())
_clear_error_at = _function_at(types.void())


@njit(cache=True, error_model="numpy")
def _functions(addresses):
    """The loop functions from their addresses (rows: C wrapper, native function)."""
    a = addresses
    return (_eval_at(a[0, 0], a[0, 1]), _values_at(a[1, 0], a[1, 1]), _inputs_at(a[2, 0], a[2, 1]),
            _record_at(a[3, 0], a[3, 1]), _switch_at(a[4, 0], a[4, 1]),
            _surface_at(a[5, 0], a[5, 1]), _latch_at(a[6, 0], a[6, 1]), _start_at(a[7, 0], a[7, 1]),
            _sample_at(a[8, 0], a[8, 1]))

#: The loop functions called with arrays (inlined: each passes its arrays' data pointers).
_inline = njit(cache=True, _nrt=False, error_model="numpy", inline="always")


@_inline
def _eval(fns, t, y, modes, mems, p, ad, dy, s):
    fns[0](t, _ptr(y), _ptr(modes), _ptr(mems), _ptr(p), ad, _ptr(dy), _ptr(s))


@_inline
def _values(fns, t, y, modes, mems, p, s):
    return fns[1](t, _ptr(y), _ptr(modes), _ptr(mems), _ptr(p), _ptr(s))


@_inline
def _inputs(fns, t, y, modes, mems, p, ad, dy, s):
    fns[2](t, _ptr(y), _ptr(modes), _ptr(mems), _ptr(p), ad, _ptr(dy), _ptr(s))


@_inline
def _record_row(fns, t, y, modes, mems, p, ad, dy, s, row):
    return fns[3](t, _ptr(y), _ptr(modes), _ptr(mems), _ptr(p), ad, _ptr(dy), _ptr(s), _ptr(row))


@_inline
def _switch_of(fns, i, j, mode, p):
    return fns[4](i, j, mode, _ptr(p))


@_inline
def _surface(fns, i, j, mode, mems, y, v, vd, p):
    return fns[5](i, j, mode, _ptr(mems), _ptr(y), v, vd, _ptr(p))


@_inline
def _latch(fns, i, j, mode, mems, y, v, vd, p):
    fns[6](i, j, mode, _ptr(mems), _ptr(y), v, vd, _ptr(p))


@_inline
def _start(fns, i, v, vd, mems, p):
    return fns[7](i, v, vd, _ptr(mems), _ptr(p))


@_inline
def _sample(fns, t, ev, y, p, s):
    fns[8](t, ev, _ptr(y), _ptr(p), _ptr(s))


#: The helpers allocate nothing, so they are compiled without numba's reference counting: with it,
#: every call that passes arrays through a branch costs several atomic increments (10x slower).
#: Arithmetic follows IEEE (error_model "numpy"): a division by zero gives inf or nan, which the
#: step control and the divergence check handle, instead of raising inside the kernel.
_hot = njit(cache=True, _nrt=False, error_model="numpy")
#: DOP853's stage sums may be summed in any order and with fused multiply-adds (LLVM's
#: ``reassoc`` and ``contract``): a sum of up to nine products then takes a tree's depth instead
#: of a chain's, on the critical path of every stage. Only DOP853's step (its stage sums and
#: error estimate), the interpolants' coefficients, the sampling on them and Brent's method on
#: them carry these flags: nothing in them depends on the order of additions.
_hot_sums = njit(cache=True, _nrt=False, error_model="numpy", fastmath={"reassoc", "contract"})

#: The hybrid semantics' decisions, written once in :mod:`oscadapt.hybrid` (the reference engine
#: calls the same functions as Python), compiled in here.
_decision = njit(cache=True, _nrt=False, error_model="numpy", inline="always")
guard_offset = _decision(hybrid.guard_offset)
on_surface = _decision(hybrid.on_surface)
crosses_at_once = _decision(hybrid.crosses_at_once)
carried_past = _decision(hybrid.carried_past)
slide_kept = _decision(hybrid.slide_kept)
fd_step = _decision(hybrid.fd_step)
equivalent_value = _decision(hybrid.equivalent_value)
root_at_start = _decision(hybrid.root_at_start)
same_instant = _decision(hybrid.same_instant)
is_zeno = _decision(hybrid.is_zeno)
too_short = _decision(hybrid.too_short)
edge_below = _decision(hybrid.edge_below)
edge_above = _decision(hybrid.edge_above)
crossed = _decision(hybrid.crossed)
before_surface = _decision(hybrid.before_surface)

#: Kinds of event functions.
EV_GUARD = 0
EV_ALPHA = 1
EV_DIVERGE = 2
EPS = np.finfo(np.float64).eps
#: The error below which a run counts as settled (the claims' converged threshold).
SETTLE_TOL = 0.01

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
SAFETY = 0.9
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0





# --------------------------------------------------------------------------------------------
# the hybrid logic over the loop functions (ctx = (fns, slot, s))
# --------------------------------------------------------------------------------------------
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


@_hot
def _equivalent_unit(i, t, y, modes, mems, ctx, p, ad, wk):
    """Filippov's equivalent value of sliding slot ``i``."""
    mode = modes[i]
    modes[i] = -1
    a = _rate_along_flow(i, -1, t, y, modes, mems, ctx, p, ad, wk)
    modes[i] = 1
    b = _rate_along_flow(i, -1, t, y, modes, mems, ctx, p, ad, wk)
    modes[i] = mode
    return equivalent_value(a, b)


@_hot
def _is_sliding(modes, slot):
    for i in range(slot[0, META_NSLOT]):
        if slot[1 + i, SL_SLIDES] and modes[i] == SLIDE:
            return True
    return False


@_hot
def _with_sliding(t, y, modes, mems, ctx, p, ad, wk, out):
    """``mems`` into ``out``, with every sliding slot's equivalent value set."""
    slot = ctx[1]
    for k in range(slot[0, META_NMEM]):
        out[k] = mems[k]
    for i in range(slot[0, META_NSLOT]):
        if slot[1 + i, SL_SLIDES] and modes[i] == SLIDE:
            out[slot[1 + i, SL_MEM_LO]] = _equivalent_unit(i, t, y, modes, out, ctx, p, ad, wk)


@_inline
def _rhs(t, y, modes, mems, ctx, sliding, p, ad, dy, wk):
    """The vector field integrated in the discrete state (with equivalent values when sliding)."""
    fns, slot, s = ctx
    if sliding:
        ms = s[R_MS]
        _with_sliding(t, y, modes, mems, ctx, p, ad, wk, ms)
        _eval(fns, t, y, modes, ms, p, ad, dy, s)
    else:
        _eval(fns, t, y, modes, mems, p, ad, dy, s)


@_hot
def _initial_discrete(t, y, modes, mems, ctx, p, ad, wk):
    """Modes and memories at the start, from the elements' inputs and rates (two passes)."""
    fns, slot, s = ctx
    nslot = slot[0, META_NSLOT]
    for i in range(nslot):
        modes[i] = slot[1 + i, SL_PROVISIONAL]
    for k in range(slot[0, META_NMEM]):
        mems[k] = 0.0
    _inputs(fns, t, y, modes, mems, p, ad, wk[3], s)
    for i in range(nslot):
        modes[i] = _start(fns, i, s[R_V, i], 0.0, mems, p)
    _inputs(fns, t, y, modes, mems, p, ad, wk[3], s)
    for i in range(nslot):
        modes[i] = _start(fns, i, s[R_V, i], s[R_VD, i], mems, p)


@_hot
def _reconcile(t, y, modes, mems, ctx, p, ad, wk):
    """The discrete state after a scheduled change: memory is kept, and a slide while its
    surface is still reached (a change that moves the switching value off it, e.g. a step of
    the command under a gate on u, leaves the slide; see HybridElement.reconcile)."""
    fns, slot, s = ctx
    _inputs(fns, t, y, modes, mems, p, ad, wk[3], s)
    for i in range(slot[0, META_NSLOT]):
        if slot[1 + i, SL_SLIDES] and modes[i] == SLIDE:
            value = s[R_VD, i] if slot[1 + i, SL_RATE] else s[R_V, i]
            if slide_kept(value, s[R_V, i]):
                continue
        elif slot[1 + i, SL_MEMORY]:
            continue
        modes[i] = _start(fns, i, s[R_V, i], s[R_VD, i], mems, p)


@_hot
def _build_events(modes, ctx, p, evs):
    """Fill ``evs`` (rows: slot, guard, kind, direction, target, on_rate); return their number."""
    fns, slot, s = ctx
    ne = 0
    for i in range(slot[0, META_NSLOT]):
        if slot[1 + i, SL_SLIDES] and modes[i] == SLIDE:
            for target in (1, -1):
                evs[ne, 0] = i
                evs[ne, 1] = 0
                evs[ne, 2] = EV_ALPHA
                evs[ne, 3] = target
                evs[ne, 4] = target
                evs[ne, 5] = 0
                ne += 1
            continue
        for j in range(slot[1 + i, SL_NGUARDS]):
            direction, target, on_rate = _switch_of(fns, i, j, modes[i], p)
            if direction == 0:
                continue
            evs[ne, 0] = i
            evs[ne, 1] = j
            evs[ne, 2] = EV_GUARD
            evs[ne, 3] = direction
            evs[ne, 4] = target
            evs[ne, 5] = 1 if on_rate else 0
            ne += 1
    evs[ne, 2] = EV_DIVERGE
    evs[ne, 3] = -1
    ne += 1
    return ne


@_inline
def _event_value(e, evs, t, y, modes, mems, ctx, p, ad, wk, bound, scale):
    """Event function ``e``; a guard fires beyond its surface (:func:`oscadapt.hybrid.guard_offset`
    at ``scale``, max(1, |y|) at the restart)."""
    kind = evs[e, 2]
    if kind == EV_DIVERGE:
        big = 0.0
        for k in range(y.shape[0]):
            big = max(big, abs(y[k]))
        return bound - big
    i = evs[e, 0]
    if kind == EV_ALPHA:
        # a slide ends where the field of the side it leaves to turns tangent: the rate of the
        # switching value in mode +1 rises through 0 (alpha reaches +1) or in mode -1 falls
        # through 0 (alpha reaches -1); these rates have no pole, alpha = -1 + 2a/(a - b) has
        mode = modes[i]
        modes[i] = evs[e, 4]
        rate = _rate_along_flow(i, -1, t, y, modes, mems, ctx, p, ad, wk)
        modes[i] = mode
        return rate
    g = _guard_value(i, evs[e, 1], modes[i], evs[e, 5] != 0, t, y, modes, mems, ctx, p, ad, wk[3])
    return g - guard_offset(evs[e, 3], ctx[1][1 + i, SL_SLIDES] != 0, scale)


@_hot
def _fires_at_once(i, back_to, t, y, modes, mems, ctx, p, ad, wk):
    """True when slot ``i``'s guard back to mode ``back_to`` is on its surface at (t, y) and
    moving across it (as reference._fires_at_once)."""
    fns, slot, s = ctx
    big = 1.0
    for k in range(y.shape[0]):
        big = max(big, abs(y[k]))
    for j in range(slot[1 + i, SL_NGUARDS]):
        direction, target, on_rate = _switch_of(fns, i, j, modes[i], p)
        if direction == 0 or target != back_to:
            continue
        value = _guard_value(i, j, modes[i], on_rate, t, y, modes, mems, ctx, p, ad, wk[3])
        if not on_surface(value, big):
            continue
        if crosses_at_once(_rate_along_flow(i, j, t, y, modes, mems, ctx, p, ad, wk), direction, big):
            return True
    return False


@_hot
def _log_event(evlog, r, nev, cap, t, i, old, new):
    """Event ``nev`` of run ``r`` (slot ``i`` from mode ``old`` to ``new`` at t) into the log,
    while it has room; returns the number of events."""
    if nev < cap:
        evlog[r, nev, 0] = t
        evlog[r, nev, 1] = i
        evlog[r, nev, 2] = old
        evlog[r, nev, 3] = new
    return nev + 1


@_hot
def _jumped(t, y, modes, mems, ctx, p, ad, wk):
    """(slot, guard, target) of a guard of an element with memory that a jump of its input at a
    time event (a command's jump, a sampled controller's u) carried across its surface, or
    (-1, 0, 0) (as reference._jumped). Memoryless elements take their mode from the input at
    the event (:func:`_reconcile`); an element with memory would otherwise keep a mode its
    input has left, and the guard, already past, would never fire."""
    fns, slot, s = ctx
    big = 1.0
    for k in range(y.shape[0]):
        big = max(big, abs(y[k]))
    for i in range(slot[0, META_NSLOT]):
        if not slot[1 + i, SL_MEMORY] or (slot[1 + i, SL_SLIDES] and modes[i] == SLIDE):
            continue
        for j in range(slot[1 + i, SL_NGUARDS]):
            direction, target, on_rate = _switch_of(fns, i, j, modes[i], p)
            if direction == 0 or on_rate:
                continue
            value = _guard_value(i, j, modes[i], on_rate, t, y, modes, mems, ctx, p, ad, wk[3])
            if carried_past(value, direction, big):
                return i, j, target
    return -1, 0, 0


@_hot
def _fire_pending(jumps, r, t, y, modes, mems, ctx, p, ad, wk, evlog, nev, cap):
    """Fire, one by one, the guards due at t without a crossing to locate, logging each: with
    ``jumps``, those a jump at a time event carried past (:func:`_jumped`), else those another
    switch put on their surface moving across (:func:`_coincident`). Returns (events logged so
    far, sliding entries, grazings) (as reference._fire_pending)."""
    entries = 0
    grazings = 0
    for _ in range(2 * ctx[1][0, META_NSLOT] + (1 if jumps else 0)):
        if jumps:
            i, j, target = _jumped(t, y, modes, mems, ctx, p, ad, wk)
        else:
            i, j, target = _coincident(t, y, modes, mems, ctx, p, ad, wk)
        if i < 0:
            break
        old = modes[i]
        entered, grazed = _switch(i, j, target, True, t, y, modes, mems, ctx, p, ad, wk)
        entries += entered
        grazings += grazed
        nev = _log_event(evlog, r, nev, cap, t, i, old, modes[i])
    return nev, entries, grazings


@_hot
def _coincident(t, y, modes, mems, ctx, p, ad, wk):
    """(slot, guard, target) of a guard that another switch at (t, y) put on its surface and
    that crosses it at once (two gains whose updates change sign together), or (-1, 0, 0)
    (as reference._coincident)."""
    fns, slot, s = ctx
    big = 1.0
    for k in range(y.shape[0]):
        big = max(big, abs(y[k]))
    for i in range(slot[0, META_NSLOT]):
        if slot[1 + i, SL_SLIDES] and modes[i] == SLIDE:
            continue
        for j in range(slot[1 + i, SL_NGUARDS]):
            direction, target, on_rate = _switch_of(fns, i, j, modes[i], p)
            if direction == 0:
                continue
            value = _guard_value(i, j, modes[i], on_rate, t, y, modes, mems, ctx, p, ad, wk[3])
            if not on_surface(value, big):
                continue
            if crosses_at_once(_rate_along_flow(i, j, t, y, modes, mems, ctx, p, ad, wk), direction, big):
                return i, j, target
    return -1, 0, 0


@_hot
def _switch(i, j, target, is_guard, t, y, modes, mems, ctx, p, ad, wk):
    """Slot ``i``'s event fires at (t, y): the discrete state changes in place; returns
    (sliding entered, surface only grazed), as reference._switch."""
    fns, slot, s = ctx
    old = modes[i]
    lo = slot[1 + i, SL_MEM_LO]
    hi = slot[1 + i, SL_MEM_HI]
    saved = s[R_MO]
    for k in range(lo, hi):
        saved[k] = mems[k]
    if is_guard and slot[1 + i, SL_MEMORY]:
        _inputs(fns, t, y, modes, mems, p, ad, wk[3], s)
        _latch(fns, i, j, old, mems, y, s[R_V, i], s[R_VD, i], p)
    modes[i] = target
    if (slot[1 + i, SL_SLIDES] and old == SLIDE) or not _fires_at_once(i, old, t, y, modes, mems,
                                                                       ctx, p, ad, wk):
        return 0, 0
    if not slot[1 + i, SL_SLIDES]:
        modes[i] = old
        for k in range(lo, hi):
            mems[k] = saved[k]
        return 0, 1
    modes[i] = SLIDE
    mems[lo] = min(1.0, max(-1.0, _equivalent_unit(i, t, y, modes, mems, ctx, p, ad, wk)))
    return 1, 0


# --------------------------------------------------------------------------------------------
# the two methods: Dormand-Prince 5(4) (explicit) and Rodas4 (Rosenbrock, for stiff loops)
# --------------------------------------------------------------------------------------------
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
def _initial_step(t, y, f, t_bound, max_step, rtol, atol, order, modes, mems, ctx, sliding, p, ad,
                  wk):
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
    _rhs(t + h0, y1, modes, mems, ctx, sliding, p, ad, f1, wk)
    for k in range(n):
        f1[k] = f1[k] - f[k]
    d2 = _rms_scaled(f1, y, rtol, atol) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / (order + 1))
    return min(100.0 * h0, h1, interval, max_step)


@_hot
def _dp5_step(t, y, h, K, y_new, ytmp, rtol, atol, modes, mems, ctx, sliding, p, ad, wk):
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
    _rhs(t + DP_C2 * h, ytmp, modes, mems, ctx, sliding, p, ad, k1, wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DP_A31 * k0[k] + DP_A32 * k1[k])
    _rhs(t + DP_C3 * h, ytmp, modes, mems, ctx, sliding, p, ad, k2, wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DP_A41 * k0[k] + DP_A42 * k1[k] + DP_A43 * k2[k])
    _rhs(t + DP_C4 * h, ytmp, modes, mems, ctx, sliding, p, ad, k3, wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DP_A51 * k0[k] + DP_A52 * k1[k] + DP_A53 * k2[k] + DP_A54 * k3[k])
    _rhs(t + DP_C5 * h, ytmp, modes, mems, ctx, sliding, p, ad, k4, wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DP_A61 * k0[k] + DP_A62 * k1[k] + DP_A63 * k2[k] + DP_A64 * k3[k]
                              + DP_A65 * k4[k])
    _rhs(t + h, ytmp, modes, mems, ctx, sliding, p, ad, k5, wk)
    finite = True
    for k in range(n):
        y_new[k] = y[k] + h * (DP_B1 * k0[k] + DP_B3 * k2[k] + DP_B4 * k3[k] + DP_B5 * k4[k]
                               + DP_B6 * k5[k])
        finite = finite and math.isfinite(y_new[k])
    if not finite:
        return np.nan
    _rhs(t + h, y_new, modes, mems, ctx, sliding, p, ad, k6, wk)
    acc = 0.0
    for k in range(n):
        err = h * (DP_E1 * k0[k] + DP_E3 * k2[k] + DP_E4 * k3[k] + DP_E5 * k4[k] + DP_E6 * k5[k]
                   + DP_E7 * k6[k])
        q = err / (atol + max(abs(y[k]), abs(y_new[k])) * rtol)
        acc += q * q
    return math.sqrt(acc / n)


@_hot_sums
def _dop853_dense_stages(t, y, h, K, ytmp, modes, mems, ctx, sliding, p, ad, wk):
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
    _rhs(t + DOP_C[13] * h, ytmp, modes, mems, ctx, sliding, p, ad, K[13], wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[14, 0] * K[0, k] + DOP_A[14, 5] * K[5, k]
                + DOP_A[14, 6] * K[6, k] + DOP_A[14, 7] * K[7, k] + DOP_A[14, 10] * K[10, k]
                + DOP_A[14, 11] * K[11, k] + DOP_A[14, 12] * K[12, k] + DOP_A[14, 13] * K[13, k])
    _rhs(t + DOP_C[14] * h, ytmp, modes, mems, ctx, sliding, p, ad, K[14], wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[15, 0] * K[0, k] + DOP_A[15, 5] * K[5, k]
                + DOP_A[15, 6] * K[6, k] + DOP_A[15, 7] * K[7, k] + DOP_A[15, 8] * K[8, k]
                + DOP_A[15, 12] * K[12, k] + DOP_A[15, 13] * K[13, k] + DOP_A[15, 14] * K[14, k])
    _rhs(t + DOP_C[15] * h, ytmp, modes, mems, ctx, sliding, p, ad, K[15], wk)


@_hot_sums
def _dop853_step(t, y, h, K, y_new, ytmp, rtol, atol, modes, mems, ctx, sliding, p, ad, wk):
    """One DOP853 step (Hairer's 8(5,3) pair, scipy's coefficients and error norm) from (t, y)
    with K[0] = f(t, y); the stages go to K[1:12], K[12] = f(t + h, y_new).

    Returns the error norm (nan for a non-finite solution).
    """
    n = y.shape[0]
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[1, 0] * K[0, k])
    _rhs(t + DOP_C[1] * h, ytmp, modes, mems, ctx, sliding, p, ad, K[1], wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[2, 0] * K[0, k] + DOP_A[2, 1] * K[1, k])
    _rhs(t + DOP_C[2] * h, ytmp, modes, mems, ctx, sliding, p, ad, K[2], wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[3, 0] * K[0, k] + DOP_A[3, 2] * K[2, k])
    _rhs(t + DOP_C[3] * h, ytmp, modes, mems, ctx, sliding, p, ad, K[3], wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[4, 0] * K[0, k] + DOP_A[4, 2] * K[2, k]
                + DOP_A[4, 3] * K[3, k])
    _rhs(t + DOP_C[4] * h, ytmp, modes, mems, ctx, sliding, p, ad, K[4], wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[5, 0] * K[0, k] + DOP_A[5, 3] * K[3, k]
                + DOP_A[5, 4] * K[4, k])
    _rhs(t + DOP_C[5] * h, ytmp, modes, mems, ctx, sliding, p, ad, K[5], wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[6, 0] * K[0, k] + DOP_A[6, 3] * K[3, k]
                + DOP_A[6, 4] * K[4, k] + DOP_A[6, 5] * K[5, k])
    _rhs(t + DOP_C[6] * h, ytmp, modes, mems, ctx, sliding, p, ad, K[6], wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[7, 0] * K[0, k] + DOP_A[7, 3] * K[3, k]
                + DOP_A[7, 4] * K[4, k] + DOP_A[7, 5] * K[5, k] + DOP_A[7, 6] * K[6, k])
    _rhs(t + DOP_C[7] * h, ytmp, modes, mems, ctx, sliding, p, ad, K[7], wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[8, 0] * K[0, k] + DOP_A[8, 3] * K[3, k]
                + DOP_A[8, 4] * K[4, k] + DOP_A[8, 5] * K[5, k] + DOP_A[8, 6] * K[6, k]
                + DOP_A[8, 7] * K[7, k])
    _rhs(t + DOP_C[8] * h, ytmp, modes, mems, ctx, sliding, p, ad, K[8], wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[9, 0] * K[0, k] + DOP_A[9, 3] * K[3, k]
                + DOP_A[9, 4] * K[4, k] + DOP_A[9, 5] * K[5, k] + DOP_A[9, 6] * K[6, k]
                + DOP_A[9, 7] * K[7, k] + DOP_A[9, 8] * K[8, k])
    _rhs(t + DOP_C[9] * h, ytmp, modes, mems, ctx, sliding, p, ad, K[9], wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[10, 0] * K[0, k] + DOP_A[10, 3] * K[3, k]
                + DOP_A[10, 4] * K[4, k] + DOP_A[10, 5] * K[5, k] + DOP_A[10, 6] * K[6, k]
                + DOP_A[10, 7] * K[7, k] + DOP_A[10, 8] * K[8, k] + DOP_A[10, 9] * K[9, k])
    _rhs(t + DOP_C[10] * h, ytmp, modes, mems, ctx, sliding, p, ad, K[10], wk)
    for k in range(n):
        ytmp[k] = y[k] + h * (DOP_A[11, 0] * K[0, k] + DOP_A[11, 3] * K[3, k]
                + DOP_A[11, 4] * K[4, k] + DOP_A[11, 5] * K[5, k] + DOP_A[11, 6] * K[6, k]
                + DOP_A[11, 7] * K[7, k] + DOP_A[11, 8] * K[8, k] + DOP_A[11, 9] * K[9, k]
                + DOP_A[11, 10] * K[10, k])
    _rhs(t + DOP_C[11] * h, ytmp, modes, mems, ctx, sliding, p, ad, K[11], wk)
    finite = True
    for k in range(n):
        y_new[k] = y[k] + h * (DOP_B[0] * K[0, k] + DOP_B[5] * K[5, k] + DOP_B[6] * K[6, k]
                + DOP_B[7] * K[7, k] + DOP_B[8] * K[8, k] + DOP_B[9] * K[9, k]
                + DOP_B[10] * K[10, k] + DOP_B[11] * K[11, k])
        finite = finite and math.isfinite(y_new[k])
    if not finite:
        return np.nan
    _rhs(t + h, y_new, modes, mems, ctx, sliding, p, ad, K[12], wk)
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
def _jacobian(t, y, K, J, ytmp, modes, mems, ctx, sliding, p, ad, wk):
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
        _rhs(t, ytmp, modes, mems, ctx, sliding, p, ad, fj, wk)
        for k in range(n):
            J[k, j] = (fj[k] - f0[k]) / d
        ytmp[j] = y[j]
    dt = math.sqrt(EPS) * max(1e-6, abs(t))
    dfdt = K[7]
    _rhs(t + dt, y, modes, mems, ctx, sliding, p, ad, dfdt, wk)
    for k in range(n):
        dfdt[k] = (dfdt[k] - f0[k]) / dt


@_hot
def _rodas_step(t, y, h, K, J, G, piv, y_new, ytmp, rtol, atol, modes, mems, ctx, sliding, p, ad,
                wk):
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
            _rhs(t + RO_ALPHA[s] * h, ytmp, modes, mems, ctx, sliding, p, ad, ks, wk)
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
    _rhs(t + h, y_new, modes, mems, ctx, sliding, p, ad, K[6], wk)
    return errn


@_hot_sums
def _dense_coefficients(implicit, dop, K, Q, t, y, y_new, h, modes, mems, ctx, sliding, p, ad, wk):
    """The step's interpolant in :func:`_dense`'s form (``Q[c, k]``: coefficient c of state k):
    DP5's quartic, DOP853's of degree 7 (three more stages, into K[13:16]), or for Rodas4 the
    cubic Hermite interpolant of y, f at both ends (K[0] and K[6]). Returns the right-hand-side
    evaluations it made."""
    n = y.shape[0]
    if dop:
        _dop853_dense_stages(t, y, h, K, wk[5], modes, mems, ctx, sliding, p, ad, wk)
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
def _dense(dop, tt, t0, h, y0, Q, out):
    """The interpolant of the step [t0, t0 + h] at tt, into ``out``: DOP853's of degree 7
    (``dop``, in scipy's form), else the polynomial y0 + h x (Q0 + x (Q1 + x (Q2 + x Q3)))."""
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
def _event_on_dense(e, tt, t0, h, y0, Q, dop, evs, modes, mems, ctx, p, ad, wk, bound, scale):
    yd = wk[4]
    _dense(dop, tt, t0, h, y0, Q, yd)
    return _event_value(e, evs, tt, yd, modes, mems, ctx, p, ad, wk, bound, scale)


@_hot_sums
def _brent(e, xa, xb, fa, fb, t0, h, y0, Q, dop, evs, modes, mems, ctx, p, ad, wk, bound, scale):
    """Root of event ``e`` on the dense output in [xa, xb] (scipy's brentq, xtol = rtol = 4 eps).

    ``fa``, ``fb``: the event's values at xa and xb where known (at the step's ends, from the
    step's own states), else nan (evaluated on the dense output)."""
    xtol = 4.0 * EPS
    rtol = 4.0 * EPS
    xpre = xa
    xcur = xb
    fpre = fa
    if math.isnan(fpre):
        fpre = _event_on_dense(e, xpre, t0, h, y0, Q, dop, evs, modes, mems, ctx, p, ad, wk, bound,
                               scale)
    fcur = fb
    if math.isnan(fcur):
        fcur = _event_on_dense(e, xcur, t0, h, y0, Q, dop, evs, modes, mems, ctx, p, ad, wk, bound,
                               scale)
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
        fcur = _event_on_dense(e, xcur, t0, h, y0, Q, dop, evs, modes, mems, ctx, p, ad, wk, bound, scale)
    return xcur





@_hot
def _guard_rates(ne, evs, t, y, f, modes, mems, ctx, p, ad, wk, out):
    """d/dt along the field ``f`` at (t, y) of every guard event's value, into ``out`` (central
    differences as :func:`_rate_along_flow`, with ``f`` given: the step ends' fields are known,
    so this costs two evaluations of the slots' inputs, shared by all guards)."""
    fns, slot, s = ctx
    n = y.shape[0]
    on_rate = False
    for e in range(ne):
        if evs[e, 2] == EV_GUARD and evs[e, 5] != 0:
            on_rate = True
    eps = _fd_step(t, y, f)
    yp = wk[1]
    for side in range(2):
        sgn = 1.0 if side == 0 else -1.0
        for k in range(n):
            yp[k] = y[k] + sgn * eps * f[k]
        if on_rate:
            _inputs(fns, t + sgn * eps, yp, modes, mems, p, ad, wk[3], s)
        else:
            _values(fns, t + sgn * eps, yp, modes, mems, p, s)
        for e in range(ne):
            if evs[e, 2] != EV_GUARD:
                out[e] = 0.0
                continue
            i = evs[e, 0]
            vd = s[R_VD, i] if evs[e, 5] != 0 else 0.0
            g = _surface(fns, i, evs[e, 1], modes[i], mems, yp, s[R_V, i], vd, p)
            out[e] = g if side == 0 else (out[e] - g) / (2.0 * eps)


#: The guards' cubic model over a step (:mod:`oscadapt.sim.guard_model`, shared with the
#: reference engine), compiled into the loop.
_bump = _hot(guard_model.bump)


@_hot
def _event_rate(e, evs, t, y, f, modes, mems, ctx, p, ad, wk):
    """d/dt of guard event ``e``'s value at (t, y) along the field ``f`` (central differences as
    :func:`_rate_along_flow`; wk[1] and wk[3] are scratch)."""
    fns, slot, s = ctx
    n = y.shape[0]
    eps = _fd_step(t, y, f)
    yp = wk[1]
    i = evs[e, 0]
    for k in range(n):
        yp[k] = y[k] + eps * f[k]
    up = _guard_value(i, evs[e, 1], modes[i], evs[e, 5] != 0, t + eps, yp, modes, mems, ctx, p, ad,
                      wk[3])
    for k in range(n):
        yp[k] = y[k] - eps * f[k]
    down = _guard_value(i, evs[e, 1], modes[i], evs[e, 5] != 0, t - eps, yp, modes, mems, ctx, p, ad,
                        wk[3])
    return (up - down) / (2.0 * eps)


@_hot
def _excursion(e, g0, g1, r0, r1, t0, h, y0, Q, dop, evs, modes, mems, ctx, sliding, p, ad, wk,
               bound, scale):
    """An excursion of guard event ``e`` across its surface and back within the step [t0, t0 + h],
    on the same side of its surface at both ends (values ``g0``, ``g1``, rates ``r0``, ``r1``).

    The cubic Hermite model of the guard over the step says whether and where it bumps towards
    the surface; the guard is evaluated on the dense output at the top of that bump, and while
    it has not crossed there, the model is rebuilt (with the true value and rate there) on the
    part of the step that holds the true top, and checked again. Returns ``(found, xa, xb)``,
    the guard before its surface at xa and beyond it at xb (a bracket for Brent's method).
    Costs nothing more than the step-end rates for a guard that does not bump towards its
    surface; each check costs a guard evaluation, each refinement a field evaluation and two
    guard evaluations more."""
    d = evs[e, 3]
    xa = t0
    xb = t0 + h
    ga = d * g0
    gb = d * g1
    ra = d * r0
    rb = d * r1
    yd = wk[4]
    f = wk[5]
    for _ in range(EXCURSION_ITERATIONS):
        w = xb - xa
        if w <= 4.0 * EPS * max(1.0, abs(xa)):
            break
        x = _bump(ga, gb, w * ra, w * rb)
        if x < 0.0:
            break
        xq = xa + w * x
        gq = d * _event_on_dense(e, xq, t0, h, y0, Q, dop, evs, modes, mems, ctx, p, ad, wk, bound,
                                 scale)
        if gq >= 0.0:
            return True, xa, xq
        # yd holds the dense output at xq (from _event_on_dense)
        _rhs(xq, yd, modes, mems, ctx, sliding, p, ad, f, wk)
        rq = d * _event_rate(e, evs, xq, yd, f, modes, mems, ctx, p, ad, wk)
        if rq > 0.0:  # still rising: the top is after xq
            xa = xq
            ga = gq
            ra = rq
        else:
            xb = xq
            gb = gq
            rb = rq
    return False, xa, xb


# --------------------------------------------------------------------------------------------
# output samples
# --------------------------------------------------------------------------------------------
@_inline
def _store(r, ks, tk, yk, modes, mems, ctx, p, ad, wk, t_final, out, res):
    """Sample ``ks`` at (tk, yk) (mems with the equivalent values of sliding slots): its row
    in ``out`` (if kept) and the run's summary."""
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


@_hot_sums
def _record(r, ks, tb, include_end, t0, h, y0, Q, dop, modes, mems, ctx, sliding, p, ad, wk, ts,
            out, res):
    """Write the samples in [.., tb) (or [.., tb] with ``include_end``) of the step; return the
    index of the next sample. With ``out`` of zero length only the summary is updated."""
    ns = ts.shape[0]
    yk = wk[4]
    while ks < ns:
        tk = ts[ks]
        if not (tk < edge_below(tb) or (include_end and tk <= edge_above(tb))):
            break
        _dense(dop, tk, t0, h, y0, Q, yk)
        mm = mems
        if sliding:
            mm = ctx[2][R_MS]
            _with_sliding(tk, yk, modes, mems, ctx, p, ad, wk, mm)
        _store(r, ks, tk, yk, modes, mm, ctx, p, ad, wk, ts[ns - 1], out, res)
        ks += 1
    return ks


# --------------------------------------------------------------------------------------------
# one run, and many in parallel
# --------------------------------------------------------------------------------------------
@_hot
def _finite_and_size(y):
    """(every entry finite, max |y_i|)."""
    finite = True
    big = 0.0
    for k in range(y.shape[0]):
        finite = finite and math.isfinite(y[k])
        big = max(big, abs(y[k]))
    return finite, big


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
def _run(r, ctx, ip, fp, tseg, ts, y0, opt, out, res, evlog, diag, vec, K, Q, mats, piv, evs,
         gbuf, modes, mems, wk, signals):
    """Integrate run ``r`` over all segments (see the module docstring).

    ``vec`` (3, n), ``K`` (16, n), ``Q`` (DOP_POWER, n), ``mats`` (2, n, n), ``piv`` (n,), ``evs``
    (MAX_EV, 6), ``gbuf`` (4, MAX_EV: values and rates of the events at both step ends), ``modes`` (NSLOT + 1,), ``mems`` (NMEM + 1,), ``wk``
    (6, n) and the loop functions' ``ctx[2]`` (N_ROWS, WIDTH) are the run's work arrays,
    allocated by the caller so that this loop runs without reference counting.
    """
    n = y0.shape[1]
    nseg = ip.shape[0]
    rtol = opt[r, OPT_RTOL]
    atol = opt[r, OPT_ATOL]
    bound = opt[r, OPT_BOUND]
    max_events = opt[r, OPT_MAX_EVENTS]
    max_step = opt[r, OPT_MAX_STEP]
    min_step = opt[r, OPT_MIN_STEP]
    max_steps = opt[r, OPT_MAX_STEPS]
    n_inside = int(opt[r, OPT_GUARD_SAMPLES])
    short = 0
    implicit = opt[r, OPT_METHOD] == METHOD_RODAS4
    dop = opt[r, OPT_METHOD] == METHOD_DOP853
    order = 3 if implicit else (7 if dop else 4)
    fsal = 12 if dop else 6
    cap = evlog.shape[1]
    ns = ts.shape[0]
    y = vec[0]
    y_new = vec[1]
    ytmp = vec[2]
    J = mats[0]
    G = mats[1]
    g_old = gbuf[0]
    g_new = gbuf[1]
    r_old = gbuf[2]
    r_new = gbuf[3]
    n_guards = 0
    old_rates = True
    finite0 = True
    big0 = 0.0
    for k in range(n):
        y[k] = y0[r, k]
        finite0 = finite0 and math.isfinite(y[k])
        big0 = max(big0, abs(y[k]))
    res[r, RES_STATUS] = STATUS_OK
    res[r, RES_T_STOP] = tseg[nseg]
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
    nfev = 0
    njev = 0
    nlu = 0
    steps = 0
    rejected = 0
    restarts = 0
    entries = 0
    grazings = 0

    t = tseg[0]
    status = STATUS_OK
    if ip[0, IP_EVENTS] and finite0 and big0 <= bound:  # a sampled controller's first instant
        _sample(ctx[0], t, ip[0, IP_EVENTS], y, fp[r, 0], ctx[2])
        finite0, big0 = _finite_and_size(y)
    _initial_discrete(t, y, modes, mems, ctx, fp[r, 0], ip[0, IP_ADAPTING], wk)
    if not finite0 or big0 > bound:
        status = STATUS_DIVERGED
        _stop(r, res, status, t, y)
        nseg = 0
    h = -1.0
    ks = 0
    nev = 0
    last_event_t = -np.inf
    same_time = 0
    sliding = False
    ne = 0
    scale = 0.0
    t_piece = t
    retry_small = False
    need_jac = True
    for seg in range(nseg):
        p = fp[r, seg]
        ad = ip[seg, IP_ADAPTING]
        if seg > 0 and ip[seg, IP_RECONCILE]:
            _reconcile(t, y, modes, mems, ctx, p, ad, wk)
        if seg > 0 and ip[seg, IP_EVENTS]:  # a sample instant: u and the controller's states jump
            _sample(ctx[0], t, ip[seg, IP_EVENTS], y, p, ctx[2])
            finite, big = _finite_and_size(y)
            if not finite or big > bound:
                status = STATUS_DIVERGED
                _stop(r, res, status, t, y)
                break
            _reconcile(t, y, modes, mems, ctx, p, ad, wk)
        if seg > 0 and (ip[seg, IP_RECONCILE] or ip[seg, IP_EVENTS]):
            nev, entered, grazed = _fire_pending(True, r, t, y, modes, mems, ctx, p, ad, wk, evlog, nev, cap)
            entries += entered
            grazings += grazed
        tb = tseg[seg + 1]
        last = seg == nseg - 1
        restart = True
        retry_small = False
        while t < tb:
            if restart:
                sliding = _is_sliding(modes, ctx[1])
                ne = _build_events(modes, ctx, p, evs)
                big = 1.0
                for k in range(n):
                    big = max(big, abs(y[k]))
                scale = big
                t_piece = t
                _rhs(t, y, modes, mems, ctx, sliding, p, ad, K[0], wk)
                nfev += 1
                n_guards = 0
                for e in range(ne):
                    g_old[e] = _event_value(e, evs, t, y, modes, mems, ctx, p, ad, wk, bound, scale)
                    n_guards += evs[e, 2] == EV_GUARD
                old_rates = n_guards == 0  # r_old is computed when a bump check needs it
                if h < 0.0:
                    h = _initial_step(t, y, K[0], tb, max_step, rtol, atol, order, modes, mems,
                                      ctx, sliding, p, ad, wk)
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
                        _jacobian(t, y, K, J, ytmp, modes, mems, ctx, sliding, p, ad, wk)
                        njev += 1
                        nfev += n + 1
                        need_jac = False
                    errn = _rodas_step(t, y, hh, K, J, G, piv, y_new, ytmp, rtol, atol, modes,
                                       mems, ctx, sliding, p, ad, wk)
                    nlu += 1
                elif dop:
                    errn = _dop853_step(t, y, hh, K, y_new, ytmp, rtol, atol, modes, mems, ctx,
                                        sliding, p, ad, wk)
                    nfev += 6
                else:
                    errn = _dp5_step(t, y, hh, K, y_new, ytmp, rtol, atol, modes, mems, ctx, sliding,
                                     p, ad, wk)
                nfev += 6
                if errn < 1.0:
                    factor = MAX_FACTOR if errn == 0.0 else min(MAX_FACTOR, SAFETY * _error_factor(errn, order))
                    if step_rejected:
                        factor = min(1.0, factor)
                    h_next = hh * factor
                    break
                shrink = SAFETY * _error_factor(errn, order) if math.isfinite(errn) else MIN_FACTOR
                h = hh * max(MIN_FACTOR, shrink)
                step_rejected = True
                rejected += 1
            if failed:
                status = STATUS_FAILED
                _stop(r, res, status, t, y)
                break
            steps += 1
            need_jac = True
            short = short + 1 if hh < min_step else 0
            if steps > max_steps or too_short(short):
                status = STATUS_MAX_STEPS if steps > max_steps else STATUS_MIN_STEP
                _stop(r, res, status, t, y)
                break
            if signals[0] and steps % INTERRUPT_EVERY == 0 and signals[1]() != 0:
                signals[2]()  # the KeyboardInterrupt is raised again by the caller
                status = STATUS_INTERRUPTED
                _stop(r, res, status, t, y)
                break
            # -- events: the earliest sign change in its direction, located on the dense output --
            have_q = False
            new_rates = n_guards == 0  # r_new likewise (it becomes r_old of the next step)
            ie = -1
            te = t_new
            for e in range(ne):
                g_new[e] = _event_value(e, evs, t_new, y_new, modes, mems, ctx, p, ad, wk, bound, scale)
                d = evs[e, 3]
                xa = t
                xb = t_new
                found_one = crossed(g_old[e], g_new[e], d)
                if not found_one and evs[e, 2] == EV_GUARD and before_surface(g_old[e], g_new[e], d):
                    # the guard's cubic model from its values and rates at the step ends: a bump
                    # towards the surface is checked on the dense output at its top
                    if not old_rates:
                        _guard_rates(ne, evs, t, y, K[0], modes, mems, ctx, p, ad, wk, r_old)
                        old_rates = True
                    if not new_rates:
                        _guard_rates(ne, evs, t_new, y_new, K[fsal], modes, mems, ctx, p, ad, wk,
                                     r_new)
                        new_rates = True
                    if _bump(d * g_old[e], d * g_new[e], d * hh * r_old[e], d * hh * r_new[e]) > 0.0:
                        if not have_q:
                            nfev += _dense_coefficients(implicit, dop, K, Q, t, y, y_new, hh, modes,
                                                        mems, ctx, sliding, p, ad, wk)
                            have_q = True
                        found, xq, xr = _excursion(e, g_old[e], g_new[e], r_old[e], r_new[e], t, hh, y,
                                                   Q, dop, evs, modes, mems, ctx, sliding, p, ad, wk,
                                                   bound, scale)
                        if found and xr < te:
                            xa = xq
                            xb = xr
                            found_one = True
                if not found_one and n_inside > 0 and evs[e, 2] == EV_GUARD:
                    # an excursion across the surface and back within the step
                    if not have_q:
                        nfev += _dense_coefficients(implicit, dop, K, Q, t, y, y_new, hh, modes,
                                                    mems, ctx, sliding, p, ad, wk)
                        have_q = True
                    g_prev = g_old[e]
                    for q in range(1, n_inside + 1):
                        xq = t + hh * q / (n_inside + 1)
                        if xq >= te:
                            break
                        gq = _event_on_dense(e, xq, t, hh, y, Q, dop, evs, modes, mems, ctx, p, ad,
                                             wk, bound, scale)
                        if crossed(g_prev, gq, d):
                            xb = xq
                            found_one = True
                            break
                        xa = xq
                        g_prev = gq
                if found_one:
                    if not have_q:
                        nfev += _dense_coefficients(implicit, dop, K, Q, t, y, y_new, hh, modes,
                                                    mems, ctx, sliding, p, ad, wk)
                        have_q = True
                    root = _brent(e, xa, xb, g_old[e] if xa == t else np.nan,
                                  g_new[e] if xb == t_new else np.nan, t, hh, y, Q, dop, evs, modes,
                                  mems, ctx, p, ad, wk, bound, scale)
                    if ie < 0 or root < te:
                        ie = e
                        te = root
            if ie < 0:
                if ks < ns and ts[ks] <= edge_above(t_new):
                    if not have_q:
                        nfev += _dense_coefficients(implicit, dop, K, Q, t, y, y_new, hh, modes,
                                                    mems, ctx, sliding, p, ad, wk)
                    ks = _record(r, ks, t_new, last and t_new == tb, t, hh, y, Q, dop, modes, mems,
                                 ctx, sliding, p, ad, wk, ts, out, res)
                t = t_new
                for k in range(n):
                    y[k] = y_new[k]
                    K[0, k] = K[fsal, k]
                for e in range(ne):
                    g_old[e] = g_new[e]
                    r_old[e] = r_new[e]
                old_rates = new_rates
                h = h_next
                continue
            ks = _record(r, ks, te, False, t, hh, y, Q, dop, modes, mems, ctx, sliding, p, ad, wk, ts, out,
                         res)
            _dense(dop, te, t, hh, y, Q, ytmp)
            t = te
            finite = True
            for k in range(n):
                y[k] = ytmp[k]
                finite = finite and math.isfinite(y[k])
            h = hh
            restart = True
            if root_at_start(te, t_piece) and not retry_small:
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
            old = modes[i]
            entered, grazed = _switch(i, evs[ie, 1], evs[ie, 4], kind == EV_GUARD, t, y, modes,
                                      mems, ctx, p, ad, wk)
            entries += entered
            grazings += grazed
            nev = _log_event(evlog, r, nev, cap, t, i, old, modes[i])
            # guards crossed at the same instant
            nev, entered, grazed = _fire_pending(False, r, t, y, modes, mems, ctx, p, ad, wk, evlog, nev, cap)
            entries += entered
            grazings += grazed
            if same_instant(t, last_event_t):
                same_time += 1
                if is_zeno(same_time):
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
    if ks == 0 and ts.shape[0] > 0 and ts[0] <= edge_above(tseg[0]):
        # stopped before the first step: keep the initial state as the one sample
        for k in range(n):
            y[k] = y0[r, k]
        _store(r, 0, ts[0], y, modes, mems, ctx, fp[r, 0], ip[0, IP_ADAPTING], wk, ts[ts.shape[0] - 1],
               out, res)
    diag[r, D_NFEV] = nfev
    diag[r, D_NJEV] = njev
    diag[r, D_NLU] = nlu
    diag[r, D_STEPS] = steps
    diag[r, D_EVENTS] = nev
    diag[r, D_RESTARTS] = restarts
    diag[r, D_SLIDING] = entries
    diag[r, D_GRAZINGS] = grazings
    diag[r, D_REJECTED] = rejected


@njit(cache=True, error_model="numpy")
def _run_with_work(r, fns, slot, ip, fp, tseg, ts, y0, opt, out, res, evlog, diag, signals):
    """:func:`_run` with freshly allocated work arrays."""
    n = y0.shape[1]
    max_ev = slot[0, META_MAX_EV]
    vec = np.empty((3, n))
    K = np.empty((16, n))
    Q = np.empty((DOP_POWER, n))
    mats = np.empty((2, n, n))
    piv = np.empty(n, dtype=np.int64)
    evs = np.zeros((max_ev, 6), dtype=np.int64)
    gbuf = np.empty((4, max_ev))
    modes = np.zeros(slot[0, META_NSLOT] + 1, dtype=np.int64)
    mems = np.zeros(slot[0, META_NMEM] + 1)
    wk = np.zeros((6, n))
    s = np.zeros((N_ROWS, slot[0, META_WIDTH]))
    _run(r, (fns, slot, s), ip, fp, tseg, ts, y0, opt, out, res, evlog, diag, vec, K, Q, mats, piv,
         evs, gbuf, modes, mems, wk, signals)


#: The entry points' signature: fixed, so every loop structure runs the same compiled code.
_ENTRY = types.void(types.int64[:, ::1], types.int64[:, ::1], types.int64[:, ::1], types.float64[:, :, ::1],
                    _vec, _vec, _mat, _mat, types.float64[:, :, ::1], _mat,
                    types.float64[:, :, ::1], types.int64[:, ::1])


@njit(_ENTRY, cache=True, error_model="numpy")
def run_serial(addresses, slot, ip, fp, tseg, ts, y0, opt, out, res, evlog, diag):
    """Integrate the runs ``r = 0 .. N-1`` one after the other on the calling thread, holding
    the GIL: every ``INTERRUPT_EVERY`` steps it lets Python handle pending signals
    (``PyErr_CheckSignals``), so Ctrl-C stops the run with ``STATUS_INTERRUPTED``.

    Parameters
    ----------
    addresses : int64 (10, 2)
        The addresses (C wrapper, native function) of the eight loop functions of the loop's
        structure, in the order of :data:`SIGNATURES`, then of ``PyErr_CheckSignals`` and
        ``PyErr_Clear`` (:attr:`LoopCode.addresses <oscadapt.sim.fast.codegen.LoopCode.addresses>`).
    slot : int64 (1 + NSLOT, N_SLOTCOL)
        The loop's sizes (row 0, ``META_*``) and per-slot flags (``SL_*``).
    ip : int64 (nseg, N_IP)
        Per segment: adaptation on, and whether the loop changed at its start.
    fp : float64 (N, nseg, NP)
        Parameters per run and segment (the parts' packed parameters).
    tseg : float64 (nseg + 1,)
        Segment boundaries.
    ts : float64 (ns,)
        Output sample times.
    y0 : float64 (N, n)
        Initial states.
    opt : float64 (N, N_OPT)
        rtol, atol, divergence bound, max events, max step, method per run.
    out : float64 (N, NCOL, ns) or (N, NCOL, 0)
        Samples, a column's contiguous; zero length for summaries.
    res : float64 (N, N_RES)
        Per-run status and summary metrics (written).
    evlog : float64 (N, cap, 4)
        Switching events (t, slot, mode before, mode after), the first ``cap`` of them.
    diag : int64 (N, N_DIAG)
        Counters (written).
    """
    fns = _functions(addresses)
    signals = (True, _check_signals_at(addresses[9, 0], 0), _clear_error_at(addresses[10, 0], 0))
    for r in range(fp.shape[0]):
        _run_with_work(r, fns, slot, ip, fp, tseg, ts, y0, opt, out, res, evlog, diag, signals)


# compiled on its first call (a batch on several threads), with the types of run_serial's
# signature: a process that only runs single runs (reproduce, the CLI) never compiles it
@njit(cache=True, nogil=True, error_model="numpy")
def run_released(addresses, slot, ip, fp, tseg, ts, y0, opt, out, res, evlog, diag):
    """:func:`run_serial` without the GIL, for batches: Python threads run disjoint slices of
    a batch at once (:func:`oscadapt.sim.fast.engine.call_entry`). It cannot look at signals;
    callers run big batches in chunks and let Python handle Ctrl-C between them. It shares
    most compiled functions with :func:`run_serial` (a ``prange`` entry recompiled the whole
    integrator: 34 s; this one 14 s, on the first batch of an installation)."""
    fns = _functions(addresses)
    signals = (False, _check_signals_at(addresses[9, 0], 0), _clear_error_at(addresses[10, 0], 0))
    for r in range(fp.shape[0]):
        _run_with_work(r, fns, slot, ip, fp, tseg, ts, y0, opt, out, res, evlog, diag, signals)
