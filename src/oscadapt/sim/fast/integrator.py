"""The integrator of the compiled engine, compiled once for every loop structure: its driver
(one run: segments, steps, events, switches, samples, budgets, Ctrl-C) and its entry points.

Its parts, by interface: :mod:`.kernel` (calling a loop's functions, compilation flags, the
hybrid decisions compiled in), :mod:`.transitions` (the hybrid transitions of
:mod:`oscadapt.sim.transitions` compiled in: the guards' rates along the flow, sliding, the
events of a discrete state, the discrete state at starts, restarts and switches; a guard's
value and the field of a discrete state),
:mod:`.stepsize` (step-size control), :mod:`.steppers` (tableaux, steps, a step accepted by
error control), :mod:`.dense` (dense output and samples) and :mod:`.events` (event location,
the earliest event of a step). The driver :func:`_run` reads as the algorithm: per segment,
per piece of constant discrete state, an accepted step, its earliest event, then a sample and
the next step, or a switch and a restart.

The loop a run integrates arrives as data: a tuple ``fns`` of nine compiled functions made for
its structure by :mod:`oscadapt.sim.loopcode` from the parts' declarations (first-class
function values of the signatures below, whose arrays travel as data pointers: each call a few
nanoseconds), an integer array
``slot`` with its sizes and the flags of its slots (layout ``META_*`` / ``SL_*`` in
:mod:`oscadapt.sim.codes`) and its parameter rows. So this module compiles once (cached on disk by numba),
and a new loop structure only compiles its nine small functions.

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
  has not crossed (:func:`oscadapt.sim.guard_model.excursion`), so an excursion across its
  surface and back within one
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
is the integrator's scratch, ``s`` (rows ``R_*``) the loop functions'. They travel in groups:
a segment's loop ``m`` = (ctx, p, ad, wk), with ``ctx`` = (fns, slot, s), what the shared
transitions take; a piece's vector field ``vf`` = (modes, mems, ctx, sliding, p, ad, wk), what
the steppers, the dense output and the event location take; a run's method ``meth`` =
(implicit, dop, order, fsal) and step-size control ``ctl`` = (rtol, atol, max_step); an
accepted ``step`` = (t, t_new, h, y, y_new, K, Q); a step's interpolant ``dense`` = (t0, h,
y0, Q, dop); a piece's events ``piece`` = (ne, evs, gbuf, n_guards, bound, scale); where the
samples go, ``rec`` = (ts, out, res); a switch's log ``log`` = (r, evlog, cap, cnt).
:func:`run_serial` runs
closed loops one after the other, each with its own steps, on the calling thread;
:func:`run_released` does the same without the GIL, so threads run slices of a batch in
parallel; runs share no state, so the results are bit-identical whatever the number of threads.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
from numba import njit, types

from ..codes import (
    D_EVENTS, D_NFEV, D_RESTARTS, D_STEPS,
    INTERRUPT_EVERY, IP_ADAPTING, IP_EVENTS, IP_RECONCILE, META_MAX_EV, META_NMEM, META_NSLOT,
    META_WIDTH, METHOD_DOP853, METHOD_RODAS4, N_ROWS, OPT_ATOL, OPT_BOUND, OPT_GUARD_SAMPLES,
    OPT_MAX_EVENTS, OPT_MAX_STEP, OPT_MAX_STEPS, OPT_METHOD, OPT_MIN_STEP, OPT_RTOL,
    RES_STATUS, RES_T_STOP, RES_WORST, RES_WORST_VALUE,
    STATUS_DIVERGED, STATUS_FAILED, STATUS_INTERRUPTED, STATUS_MAX_EVENTS, STATUS_MAX_STEPS,
    STATUS_MIN_STEP, STATUS_OK, STATUS_ZENO,
)
from .kernel import (
    _check_signals_at, _clear_error_at, _functions, _hot, _inline, _mat, _sample, _vec,
    is_zeno, retry_step, root_at_start, switches_at_instant, too_short,
)
from .transitions import (
    _rhs, events_of, fire, fire_pending, initial_discrete, is_sliding, reconcile, start_value,
)
from .stepsize import _initial_step
from .steppers import _accepted_step, DOP_POWER
from .dense import _dense, _interpolant, _keep_initial, _record, _reset_results, _step_samples
from .events import _earliest_event
from ..transitions import EVENT_DIVERGENCE as EV_DIVERGE, EVENT_GUARD as EV_GUARD


#: The other sources compiled into this module's cached machine code (the integrator's parts,
#: whose helpers are compiled into its entry points, and the constants and functions frozen
#: into it), and their digest. numba's on-disk cache is invalidated when this file changes,
#: not when they do: an edit of one of them must change this file too, so importing with
#: another digest is an error that says what to write here.
COMPILED_FROM = ("sim/fast/kernel.py", "sim/transitions.py", "sim/fast/transitions.py",
                 "sim/fast/stepsize.py", "sim/fast/steppers.py", "sim/fast/dense.py",
                 "sim/fast/events.py", "sim/codes.py", "sim/guard_model.py", "hybrid.py",
                 "jitable.py")
COMPILED_FROM_DIGEST = "43b285f35206e6ff"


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


# the driver's parts (these, steppers._accepted_step, events._earliest_event) are inlined into
# it: called, with their 20-odd array arguments, input-relay's run (7240 pieces) took 18.3 ms
# against 15.6 ms for the one-function driver (medians of 4 alternating children); inlined,
# 12.5 ms against 13.6 ms
@_inline
def _options(o):
    """A run's step-size control ``ctl`` = (rtol, atol, max step) and budgets from its row of
    ``opt``: (ctl, the divergence bound, max events, min step, max steps, the guard samples
    inside a step)."""
    return ((o[OPT_RTOL], o[OPT_ATOL], o[OPT_MAX_STEP]), o[OPT_BOUND], o[OPT_MAX_EVENTS],
            o[OPT_MIN_STEP], o[OPT_MAX_STEPS], int(o[OPT_GUARD_SAMPLES]))


@_inline
def _method(o):
    """A run's method ``meth`` from its row of ``opt``: (implicit: Rodas4, DOP853, the order of
    the error estimate, the stage that holds the field at the step's end)."""
    implicit = o[OPT_METHOD] == METHOD_RODAS4
    dop = o[OPT_METHOD] == METHOD_DOP853
    return implicit, dop, 3 if implicit else (7 if dop else 4), 12 if dop else 6


@_inline
def _advance(ne, y, y_new, K, fsal, gbuf):
    """Move to the end of an accepted step without an event: the state, the field there (first
    same as last) and the events' values and rates (``gbuf`` rows 1 and 3 into rows 0 and 2)."""
    for k in range(y.shape[0]):
        y[k] = y_new[k]
        K[0, k] = K[fsal, k]
    for e in range(ne):
        gbuf[0, e] = gbuf[1, e]
        gbuf[2, e] = gbuf[3, e]


@_inline
def _start_run(r, t, y, y0, ip, p, modes, mems, ctx, wk, bound):
    """Run ``r`` at its start ``t``: ``y`` = y0 (at a sampled controller's first instant, after
    its jump), the discrete state of its first segment (parameters ``p``). Returns whether the
    state is finite and within ``bound``."""
    for k in range(y.shape[0]):
        y[k] = y0[r, k]
    finite, big = _finite_and_size(y)
    if ip[0, IP_EVENTS] and finite and big <= bound:  # a sampled controller's first instant
        _sample(ctx[0], t, ip[0, IP_EVENTS], y, p, ctx[2])
        finite, big = _finite_and_size(y)
    initial_discrete((ctx, p, ip[0, IP_ADAPTING], wk), t, y, modes, mems)
    return finite and big <= bound


@_inline
def _budget(h, min_step, max_steps, short, cnt, signals):
    """Count an accepted step of size ``h`` (``short``: the steps shorter than ``min_step`` in a
    row before it) and let Python handle a pending Ctrl-C every ``INTERRUPT_EVERY`` steps.
    Returns (the status: ok, too many steps, too many short steps or interrupted, the short
    steps in a row)."""
    cnt[D_STEPS] += 1
    short = short + 1 if h < min_step else 0
    if cnt[D_STEPS] > max_steps:
        return STATUS_MAX_STEPS, short
    if too_short(short):
        return STATUS_MIN_STEP, short
    if signals[0] and cnt[D_STEPS] % INTERRUPT_EVERY == 0 and signals[1]() != 0:
        signals[2]()  # the KeyboardInterrupt is raised again by the caller
        return STATUS_INTERRUPTED, short
    return STATUS_OK, short


@_inline
def _copy_finite(src, dst):
    """Copy ``src`` into ``dst``; whether every entry is finite."""
    finite = True
    for k in range(src.shape[0]):
        dst[k] = src[k]
        finite = finite and math.isfinite(dst[k])
    return finite


@_inline
def _switch_at(ie, evs, t, y, modes, mems, m, log, nev, same_time, last_event_t, max_events):
    """Fire event ``ie`` (a guard or a switching rate) at (t, y) of the loop ``m``, then the
    guards it put on their surface crossing at once (logged into ``log``). Returns (the status:
    ok, Zeno switching or too many events, the number of events logged, the run of switches at
    the same instant)."""
    status = STATUS_OK
    nev = fire(m, evs[ie, 0], evs[ie, 1], evs[ie, 4], evs[ie, 2] == EV_GUARD, t, y, modes, mems,
               log, nev)
    # guards crossed at the same instant
    nev = fire_pending(np.bool_(False), m, t, y, modes, mems, log, nev)
    same_time = switches_at_instant(t, last_event_t, same_time)
    if is_zeno(same_time):
        status = STATUS_ZENO
    if nev > max_events:
        status = STATUS_MAX_EVENTS
    return status, nev, same_time


@_inline
def _enter_segment(seg, t, y, ip, modes, mems, m, log, nev, bound):
    """The discrete state at the start of segment ``seg`` > 0 (its loop ``m``): reconciled with
    the segment's loop where it changed, and at a sample instant after the jump of u and the
    controller's states; then the guards that the change carried past fire (logged into
    ``log``). Returns (whether the jump put the state beyond ``bound`` or made it not finite,
    the number of events logged)."""
    ctx, p, ad, wk = m
    if ip[seg, IP_RECONCILE]:
        reconcile(m, t, y, modes, mems)
    if ip[seg, IP_EVENTS]:  # a sample instant: u and the controller's states jump
        _sample(ctx[0], t, ip[seg, IP_EVENTS], y, p, ctx[2])
        finite, big = _finite_and_size(y)
        if not finite or big > bound:
            return True, nev
        reconcile(m, t, y, modes, mems)
    if ip[seg, IP_RECONCILE] or ip[seg, IP_EVENTS]:
        nev = fire_pending(np.bool_(True), m, t, y, modes, mems, log, nev)
    return False, nev


@_inline
def _start_piece(t, y, tb, h, retry_small, after_event, ctl, order, evs, gbuf, modes, mems, m, K,
                 bound, cnt):
    """Start a piece of integration in the discrete state (modes, mems) at (t, y) of the loop
    ``m``: its vector field ``vf`` (the discrete state, whether a slot slides, the loop), the
    field there (``K[0]``), the events of the state (``evs``) and their values (``gbuf[0]``;
    ``after_event``: a restart after an event, :func:`oscadapt.sim.transitions.start_value`).
    Returns (``vf``; the ``piece`` that :func:`.events._earliest_event` takes: the number of
    events, ``evs``, ``gbuf``, the number of guards, the divergence bound and the scale of the
    divergence event; the first step: ``h``, or the initial step's under ``ctl`` where ``h`` <
    0, or a tiny one to retry a root at the restart point)."""
    ctx, p, ad, wk = m
    vf = (modes, mems, ctx, is_sliding(m, modes), p, ad, wk)
    ne = events_of(m, modes, evs)
    big = 1.0
    for k in range(y.shape[0]):
        big = max(big, abs(y[k]))
    _rhs(t, y, vf, K[0])
    cnt[D_NFEV] += 1
    g_old = gbuf[0]
    n_guards = 0
    for e in range(ne):
        g_old[e] = start_value(m, evs, e, t, y, modes, mems, bound, big, after_event)
        n_guards += evs[e, 2] == EV_GUARD
    if h < 0.0:
        h = _initial_step(t, y, K[0], tb, ctl, order, vf)
        cnt[D_NFEV] += 1
    if retry_small:
        h = retry_step(t)
    cnt[D_RESTARTS] += 1
    return vf, (ne, evs, gbuf, n_guards, bound, big), h


# cached itself (its file's digest covers every part it compiles in): an entry point compiled
# later in another process (run_released, on a first batch) loads it instead of compiling it
@njit(cache=True, _nrt=False, error_model="numpy")
def _run(r, ctx, given, kept, work, signals):
    """Integrate run ``r`` of the loop ``ctx`` over all segments (see the module docstring).

    ``given`` = (ip, fp, tseg, ts, y0, opt) and ``kept`` = (out, res, evlog, diag) are the
    entry points' arrays (:func:`run_serial`). ``work`` = (vec (3, n), K (16, n), Q
    (DOP_POWER, n), mats (2, n, n), piv (n,), evs (MAX_EV, 6), gbuf (4, MAX_EV: values and
    rates of the events at both step ends), modes (NSLOT + 1,), mems (NMEM + 1,), wk (6, n))
    and the loop functions' ``ctx[2]`` (N_ROWS, WIDTH) are the run's work arrays
    (:func:`_work_arrays`), allocated by the caller so that this loop runs without reference
    counting.
    """
    ip, fp, tseg, ts, y0, opt = given
    out, res, evlog, diag = kept
    vec, K, Q, mats, piv, evs, gbuf, modes, mems, wk = work
    nseg = ip.shape[0]
    ctl, bound, max_events, min_step, max_steps, n_inside = _options(opt[r])
    meth = _method(opt[r])
    order, fsal = meth[2], meth[3]
    y, y_new, ytmp = vec[0], vec[1], vec[2]
    stepper = (K, mats, piv, y_new, ytmp)  # the steppers' work arrays
    rec = (ts, out, res)  # where samples go
    _reset_results(r, res, diag, tseg[nseg])
    cnt = diag[r]  # the run's counters (D_*), counted in place
    log = (r, evlog, evlog.shape[1], cnt)
    t = tseg[0]
    status = STATUS_OK
    if not _start_run(r, t, y, y0, ip, fp[r, 0], modes, mems, ctx, wk, bound):
        status = STATUS_DIVERGED
        _stop(r, res, status, t, y)
        nseg = 0
    h = -1.0
    short = 0
    # the counters and the flag passed to helpers start as variables of their types, not as
    # literals (a literal 0 or False types the first calls with Literal[int](0) or
    # Literal[bool](False) and compiles each of those helpers twice); so are the flags that
    # _switch_at, _enter_segment and a step's event pass on (np.bool_: with literals, numba's
    # compile log showed fire_pending, fire, switch and _record compiled twice)
    ks = np.int64(0)
    nev = np.int64(0)
    last_event_t = -np.inf
    same_time = 0
    vf = (modes, mems, ctx, False, fp[r, 0], ip[0, IP_ADAPTING], wk)  # the piece's vector field
    piece = (np.int64(0), evs, gbuf, np.int64(0), bound, 0.0)  # its events (_start_piece)
    old_rates, t_piece = True, t
    retry_small = np.bool_(False)
    for seg in range(nseg):
        m = (ctx, fp[r, seg], ip[seg, IP_ADAPTING], wk)  # the segment's loop
        if seg > 0:
            diverged, nev = _enter_segment(seg, t, y, ip, modes, mems, m, log, nev, bound)
            if diverged:
                status = STATUS_DIVERGED
                _stop(r, res, status, t, y)
                break
        tb = tseg[seg + 1]
        last = seg == nseg - 1
        restart = True
        after_event = np.bool_(False)  # the segment's first piece
        retry_small = False
        while t < tb:
            if restart:
                vf, piece, h = _start_piece(t, y, tb, h, retry_small, after_event, ctl, order, evs,
                                            gbuf, modes, mems, m, K, bound, cnt)
                old_rates = piece[3] == 0  # r_old is computed when a bump check needs it
                t_piece = t
                restart = False
            # -- one accepted step (scipy's step-size control) --
            hh, t_new, h_next = _accepted_step(meth, ctl, t, y, h, tb, stepper, vf, cnt)
            if hh < 0.0:
                status = STATUS_FAILED
                _stop(r, res, status, t, y)
                break
            status, short = _budget(hh, min_step, max_steps, short, cnt, signals)
            if status != STATUS_OK:
                _stop(r, res, status, t, y)
                break
            # -- events: the earliest sign change in its direction, located on the dense output --
            step = (t, t_new, hh, y, y_new, K, Q)
            ie, te, have_q, new_rates = _earliest_event(step, meth, piece, vf, old_rates, n_inside, cnt)
            if ie < 0:
                ks = _step_samples(r, ks, step, last and t_new == tb, have_q, meth, vf, rec, cnt)
                t = t_new
                _advance(piece[0], y, y_new, K, fsal, gbuf)
                old_rates = new_rates
                h = h_next
                continue
            dense = _interpolant(step, meth)
            ks = _record(r, ks, te, np.bool_(False), dense, vf, rec)
            _dense(dense, te, ytmp)
            t = te
            finite = _copy_finite(ytmp, y)
            h = hh
            restart = True
            after_event = np.bool_(True)
            if root_at_start(te, t_piece) and not retry_small:
                # a root at the restart point itself: a guard sits on its surface there and a
                # large first step crossed it again later; retry with a tiny first step
                retry_small = True
                continue
            retry_small = False
            if evs[ie, 2] == EV_DIVERGE or not finite:
                status = STATUS_DIVERGED if finite else STATUS_FAILED
                _stop(r, res, status, t, y)
                break
            status, nev, same_time = _switch_at(ie, evs, t, y, modes, mems, m, log, nev, same_time,
                                                last_event_t, max_events)
            last_event_t = t
            if status != STATUS_OK:
                _stop(r, res, status, t, y)
                res[r, RES_WORST] = evs[ie, 0]
                break
        if status != STATUS_OK:
            break
    _keep_initial(r, ks, tseg[0], y, y0[r], modes, mems, (ctx, fp[r, 0], ip[0, IP_ADAPTING], wk), rec)
    cnt[D_EVENTS] = nev


@njit(inline="always", error_model="numpy")
def _work_arrays(n, slot):
    """A run's work arrays for :func:`_run` (``work``: ``vec`` to ``wk``), and the loop
    functions' rows, fresh for each run."""
    max_ev = slot[0, META_MAX_EV]
    return ((np.empty((3, n)), np.empty((16, n)), np.empty((DOP_POWER, n)), np.empty((2, n, n)),
             np.empty(n, dtype=np.int64), np.zeros((max_ev, 6), dtype=np.int64), np.empty((4, max_ev)),
             np.zeros(slot[0, META_NSLOT] + 1, dtype=np.int64), np.zeros(slot[0, META_NMEM] + 1),
             np.zeros((6, n))), np.zeros((N_ROWS, slot[0, META_WIDTH])))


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
        The addresses (C wrapper, native function) of the nine loop functions of the loop's
        structure, in the order of :data:`SIGNATURES`, then of ``PyErr_CheckSignals`` and
        ``PyErr_Clear`` (:func:`oscadapt.sim.fast.codegen.addresses`).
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
    # np.bool_: a bool variable, not a literal, so that both entry points call the same _run
    # (a literal True and False would type two, and a first batch would compile it again)
    signals = (np.bool_(True), _check_signals_at(addresses[9, 0], 0), _clear_error_at(addresses[10, 0], 0))
    for r in range(fp.shape[0]):
        work, s = _work_arrays(y0.shape[1], slot)
        _run(r, (fns, slot, s), (ip, fp, tseg, ts, y0, opt), (out, res, evlog, diag), work, signals)


# compiled on its first call (a batch on several threads), with the types of run_serial's
# signature: a process that only runs single runs (reproduce, the CLI) never compiles it
@njit(cache=True, nogil=True, error_model="numpy")
def run_released(addresses, slot, ip, fp, tseg, ts, y0, opt, out, res, evlog, diag):
    """:func:`run_serial` without the GIL, for batches: Python threads run disjoint slices of
    a batch at once (:func:`oscadapt.sim.fast.engine.call_entry`). It cannot look at signals;
    callers run big batches in chunks and let Python handle Ctrl-C between them. It calls the
    same cached driver as :func:`run_serial` (a ``prange`` entry recompiled the whole
    integrator), so a first batch after single runs compiles this entry alone: 8.1 s, against
    80 to 86 s when the two entries typed the driver differently."""
    fns = _functions(addresses)
    signals = (np.bool_(False), _check_signals_at(addresses[9, 0], 0), _clear_error_at(addresses[10, 0], 0))
    for r in range(fp.shape[0]):
        work, s = _work_arrays(y0.shape[1], slot)
        _run(r, (fns, slot, s), (ip, fp, tseg, ts, y0, opt), (out, res, evlog, diag), work, signals)
