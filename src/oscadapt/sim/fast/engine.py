"""The fast engine's single run: encode the schedule, run the integrator, build the Trajectory."""

from __future__ import annotations

import time
import warnings
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np

from ... import hybrid
from ...errors import DivergenceWarning
from ..schedule import Schedule
from ..trajectory import EventLog, Trajectory
from .. import codes as C
from .codegen import addresses
from .encode import Encoded, encode_schedule
from .integrator import run_released, run_serial

#: The most runs per call of the batch entry, and the time a call should take: Ctrl-C is
#: handled between calls (results do not depend on the chunking: runs are independent).
BATCH_CHUNK = 4096
CHUNK_SECONDS = 0.25
#: Events kept per run of a batch in a first pass; a run with more is run again with room for
#: all of them (same results: runs are deterministic), so the log is never sized from
#: max_events. A single run gets room for SINGLE_RUN_EVENTS at once (32 MB of address space,
#: touched only as far as it is used).
EVENTS_PER_RUN = 4096
SINGLE_RUN_EVENTS = 1_000_000
#: The trajectory status of each integrator status ("failed": stopped by a budget or by
#: switching without time advancing; "diverged": the bound, a non-finite state or a step-size
#: underflow).
TRAJECTORY_STATUS = {C.STATUS_OK: "ok", C.STATUS_DIVERGED: "diverged", C.STATUS_FAILED: "diverged",
                     C.STATUS_ZENO: "failed", C.STATUS_MAX_EVENTS: "failed",
                     C.STATUS_MAX_STEPS: "failed", C.STATUS_MIN_STEP: "failed"}


def allocate(n_runs: int, enc: Encoded, samples: bool, event_capacity: int):
    """Output arrays of the integrator for ``n_runs`` runs."""
    ns = enc.ts.size if samples else 0
    out = np.empty((n_runs, len(enc.columns), ns))  # a column's samples are contiguous
    res = np.empty((n_runs, C.N_RES))
    evlog = np.empty((n_runs, event_capacity, 4))
    diag = np.empty((n_runs, C.N_DIAG), dtype=np.int64)
    return out, res, evlog, diag


def call_entry(enc: Encoded, fp, y0, opt, out, res, evlog, diag, parallel: bool) -> None:
    """Run the integrator on every run.

    A single run, or a batch on one thread (``numba.get_num_threads()``), runs on the calling
    thread with :func:`~.integrator.run_serial`, which lets Ctrl-C through every
    ``INTERRUPT_EVERY`` steps. A ``parallel`` batch on several threads goes in chunks sized to
    take about :data:`CHUNK_SECONDS` each, every chunk split into slices that a pool of that
    many threads runs with :func:`~.integrator.run_released` (without the GIL); Python handles
    Ctrl-C between chunks. Results do not depend on the chunking: runs are independent.

    Raises
    ------
    KeyboardInterrupt
        When a run was interrupted.
    """
    n = fp.shape[0]
    threads = numba.get_num_threads() if parallel else 1
    args = (addresses(enc.code), enc.code.slot, enc.ip)
    if threads == 1 or n == 1:
        run_serial(*args, fp, enc.tseg, enc.ts, y0, opt, out, res, evlog, diag)
        if np.any(res[:, C.RES_STATUS] == C.STATUS_INTERRUPTED):
            raise KeyboardInterrupt
        return

    def piece(lo: int, hi: int) -> None:
        run_released(*args, fp[lo:hi], enc.tseg, enc.ts, y0[lo:hi], opt[lo:hi], out[lo:hi],
                     res[lo:hi], evlog[lo:hi], diag[lo:hi])

    # no runs, on this thread: run_released is compiled (once per installation, about 15 s) or
    # loaded here, where Ctrl-C stops it at once, not in a worker the pool would wait for
    piece(0, 0)
    step, lo = threads, 0
    with ThreadPoolExecutor(max_workers=threads) as pool:
        while lo < n:
            hi = min(n, lo + step)
            start = time.perf_counter()
            # a few slices per thread, taken as threads come free: runs differ in cost
            cuts = np.unique(np.linspace(lo, hi, min(hi - lo, 4 * threads) + 1).astype(int))
            for job in [pool.submit(piece, a, b) for a, b in zip(cuts[:-1], cuts[1:])]:
                job.result()
            per_run = max(time.perf_counter() - start, 1e-6) / (hi - lo)
            step = max(threads, min(BATCH_CHUNK, int(CHUNK_SECONDS / per_run) // threads * threads))
            lo = hi


def stop_message(enc: Encoded, res_row: np.ndarray, opt_row: np.ndarray) -> str:
    """The message of a run that did not reach t_end ("" for one that did), in the reference
    engine's words."""
    status = int(res_row[C.RES_STATUS])
    t = res_row[C.RES_T_STOP]
    worst = int(res_row[C.RES_WORST])
    if status == C.STATUS_OK:
        return ""
    if status == C.STATUS_ZENO:
        return hybrid.zeno_message(t, enc.slot_names[worst])
    if status == C.STATUS_MAX_EVENTS:
        return hybrid.max_events_message(t, int(opt_row[C.OPT_MAX_EVENTS]))
    if status == C.STATUS_MAX_STEPS:
        return hybrid.max_steps_message(t, int(opt_row[C.OPT_MAX_STEPS]))
    if status == C.STATUS_MIN_STEP:
        return hybrid.min_step_message(t, opt_row[C.OPT_MIN_STEP])
    state = hybrid.state_text(enc.state_names[worst], res_row[C.RES_WORST_VALUE])
    if status == C.STATUS_DIVERGED:
        return hybrid.diverged_message(t, state, opt_row[C.OPT_BOUND], initial=t == enc.tseg[0])
    return hybrid.failed_message(t, "the step size fell below the spacing of floating-point numbers", state)


def build_trajectory(enc: Encoded, out: np.ndarray, res_row: np.ndarray, evlog: np.ndarray,
                     diag_row: np.ndarray, opt_row: np.ndarray, name: str,
                     warn: bool = True, own: bool = False) -> Trajectory:
    """The :class:`Trajectory` of one run from the integrator's output.

    A run that stopped early (diverged, or failed a budget) keeps its samples up to there and
    says why in its message; ``warn`` emits a :class:`DivergenceWarning` for it (single runs
    do, batches report it in the trajectories' status instead). With ``own`` the signals are
    views of ``out`` (a single run's array, used by nothing else), else copies (a batch's rows:
    a trajectory kept alone must not keep the whole batch in memory).
    """
    status = int(res_row[C.RES_STATUS])
    message = stop_message(enc, res_row, opt_row)
    ns = int(res_row[C.RES_N_SAMPLES])
    data = {col: out[j, :ns] if own else out[j, :ns].copy() for j, col in enumerate(enc.columns)}
    events = EventLog(evlog[:min(int(diag_row[C.D_EVENTS]), evlog.shape[0])].copy(), enc.slot_names)
    diagnostics = {key: int(v) for key, v in zip(C.DIAG_KEYS, diag_row)}
    sampled = (enc.ip[:, C.IP_EVENTS] & C.EV_SAMPLE) != 0
    if sampled.any():  # the sampled controller's instants reached
        diagnostics["samples"] = int(np.count_nonzero(sampled & (enc.tseg[:-1] <= res_row[C.RES_T_STOP])))
    traj = Trajectory(t=enc.ts[:ns].copy(), data=data, status=TRAJECTORY_STATUS[status],
                      message=message, t_stop=float(res_row[C.RES_T_STOP]),
                      diagnostics=diagnostics, events=events, name=name)
    if status != C.STATUS_OK and warn:
        warnings.warn(f"{name + ': ' if name else ''}{message}", DivergenceWarning, stacklevel=3)
    return traj


def run_encoded(enc: Encoded, fp: np.ndarray, y0: np.ndarray, opt: np.ndarray, samples: bool,
                parallel: bool = False):
    """Run ``fp.shape[0]`` runs of ``enc``'s loop (on numba's number of threads when
    ``parallel``); every run's whole event log is kept.

    Returns the integrator's (out, res, evlog, diag) with one row per run.
    """
    n = fp.shape[0]
    per_run = EVENTS_PER_RUN if n > 1 else SINGLE_RUN_EVENTS
    cap = int(min(per_run, opt[:, C.OPT_MAX_EVENTS].max() + 1))
    out, res, evlog, diag = allocate(n, enc, samples=samples, event_capacity=cap if samples else 0)
    call_entry(enc, fp, y0, opt, out, res, evlog, diag, parallel)
    again = np.flatnonzero(diag[:, C.D_EVENTS] > cap) if samples else np.zeros(0, dtype=int)
    if again.size:
        cap2 = int(diag[again, C.D_EVENTS].max())
        out2, res2, evlog2, diag2 = allocate(again.size, enc, samples=True, event_capacity=cap2)
        call_entry(enc, fp[again], y0[again], opt[again], out2, res2, evlog2, diag2, parallel)
        evlog = np.concatenate([evlog, np.zeros((n, cap2 - cap, 4))], axis=1)
        out[again], res[again], evlog[again], diag[again] = out2, res2, evlog2, diag2
    return out, res, evlog, diag


def simulate_fast(schedule: Schedule, name: str = "") -> Trajectory:
    """Integrate ``schedule`` with the compiled engine.

    DOP853, Dormand-Prince 5(4) or Rodas4 (see Notes) with scipy's step control at the schedule's
    rtol/atol, switching instants located inside steps on the dense output, sliding with
    Filippov's equivalent value, segment boundaries exact (see :mod:`oscadapt.sim.fast.integrator`).
    The first call in a process loads the integrator and the loop's functions from numba's
    on-disk cache, or compiles them (the integrator once per installation, tens of seconds;
    each new loop structure a few seconds).

    Parameters
    ----------
    schedule
        The segments, initial values, output grid and solver options.
    name
        The run's name for messages and the trajectory.

    Returns
    -------
    Trajectory
        The same columns, sample grid, events, statuses, messages and diagnostics keys as the
        reference engine (``njev`` and ``nlu`` count Jacobians and LU factorisations, 0 for
        Dormand-Prince; ``rejected_steps`` is added).

    Raises
    ------
    KeyboardInterrupt
        On Ctrl-C, within ``INTERRUPT_EVERY`` steps.

    Notes
    -----
    ``schedule.options.method`` chooses the method: DOP853 selects Hairer's 8(5,3) pair (scipy's
    coefficients); Radau, BDF and LSODA (the implicit scipy methods; the stick-slip scenario
    asks for Radau) select the Rosenbrock method Rodas4; every other value Dormand-Prince 5(4).
    """
    enc = encode_schedule(schedule)
    out, res, evlog, diag = run_encoded(enc, enc.fp[None], enc.y0[None], enc.opt[None], True)
    return build_trajectory(enc, out[0], res[0], evlog[0], diag[0], enc.opt, name, own=True)
