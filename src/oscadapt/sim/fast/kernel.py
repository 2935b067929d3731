"""What every part of the compiled integrator is built on: how it calls a loop's functions and
how it is compiled.

* The signatures ``SIG_*`` of the loop functions that :mod:`oscadapt.sim.loopcode` generates per loop
  structure, whose arrays travel as data pointers (:func:`view1`, :func:`view2` view them
  again with the loop's sizes), and :func:`_functions`, which makes first-class function
  values of them from their addresses.
* The calls of those functions with arrays (``_eval``, ``_values``, ... : inlined).
* The compilation flags of the integrator's helpers (``_hot``, ``_hot_sums``, ``_inline``),
  and the decisions of the hybrid semantics (:mod:`oscadapt.hybrid`) compiled in.

The helpers are compiled into the driver of :mod:`.integrator` and are not cached on
their own: numba's cache of a function is invalidated by edits of its own file only, so a
helper cached here would be stale inside a caller whose file did not change. The driver and
the entry points are cached, with a digest of every file compiled into them (:data:`.integrator.COMPILED_FROM`).
"""

from __future__ import annotations

import warnings

import numpy as np
from numba import njit, types
from numba.core import cgutils
from numba.core.errors import NumbaExperimentalFeatureWarning
from numba.extending import intrinsic

from ... import hybrid


# the loop functions are first-class function values; numba marks that feature experimental
warnings.filterwarnings("ignore", category=NumbaExperimentalFeatureWarning)

_f8, _i8, _b1 = types.float64, types.int64, types.boolean
_vec, _ivec, _mat = types.float64[::1], types.int64[::1], types.float64[:, ::1]
_fp, _ip = types.CPointer(types.float64), types.CPointer(types.int64)
#: The signatures of the nine loop functions (see :mod:`oscadapt.sim.loopcode`). Their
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
def view_at(typingctx, ptr, offset, n):
    """The ``n`` values from ``ptr[offset]`` on as a 1-d array: a loop function's constant
    slice of an array it was passed (cheaper to compile than slicing the array's view)."""
    if not isinstance(ptr, types.CPointer):
        return None
    arrty = types.Array(ptr.dtype, 1, "C")

    def codegen(context, builder, signature, args):
        data = builder.gep(args[0], [context.cast(builder, args[1], signature.args[1], types.intp)])
        dims = [context.cast(builder, args[2], signature.args[2], types.intp)]
        return _populate(context, builder, arrty, data, dims)

    return arrty(ptr, offset, n), codegen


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


@njit(error_model="numpy")
def _functions(addresses):
    """The loop functions from their addresses (rows: C wrapper, native function)."""
    a = addresses
    return (_eval_at(a[0, 0], a[0, 1]), _values_at(a[1, 0], a[1, 1]), _inputs_at(a[2, 0], a[2, 1]),
            _record_at(a[3, 0], a[3, 1]), _switch_at(a[4, 0], a[4, 1]),
            _surface_at(a[5, 0], a[5, 1]), _latch_at(a[6, 0], a[6, 1]), _start_at(a[7, 0], a[7, 1]),
            _sample_at(a[8, 0], a[8, 1]))

#: The loop functions called with arrays (inlined: each passes its arrays' data pointers).
_inline = njit(_nrt=False, error_model="numpy", inline="always")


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
_hot = njit(_nrt=False, error_model="numpy")
#: DOP853's stage sums may be summed in any order and with fused multiply-adds (LLVM's
#: ``reassoc`` and ``contract``): a sum of up to nine products then takes a tree's depth instead
#: of a chain's, on the critical path of every stage. Only DOP853's step (its stage sums and
#: error estimate), the interpolants' coefficients, the sampling on them and Brent's method on
#: them carry these flags: nothing in them depends on the order of additions.
_hot_sums = njit(_nrt=False, error_model="numpy", fastmath={"reassoc", "contract"})

#: The hybrid semantics' decisions, written once in :mod:`oscadapt.hybrid` (the reference engine
#: calls the same functions as Python), compiled in here.
_decision = njit(_nrt=False, error_model="numpy", inline="always")
guard_offset = _decision(hybrid.guard_offset)
on_surface = _decision(hybrid.on_surface)
crosses_at_once = _decision(hybrid.crosses_at_once)
carried_past = _decision(hybrid.carried_past)
slide_kept = _decision(hybrid.slide_kept)
fd_step = _decision(hybrid.fd_step)
equivalent_value = _decision(hybrid.equivalent_value)
root_at_start = _decision(hybrid.root_at_start)
switches_at_instant = _decision(hybrid.switches_at_instant)
retry_step = _decision(hybrid.retry_step)
is_zeno = _decision(hybrid.is_zeno)
too_short = _decision(hybrid.too_short)
edge_below = _decision(hybrid.edge_below)
edge_above = _decision(hybrid.edge_above)
crossed = _decision(hybrid.crossed)
restart_value = _decision(hybrid.restart_value)
before_surface = _decision(hybrid.before_surface)

EPS = np.finfo(np.float64).eps
