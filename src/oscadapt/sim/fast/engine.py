"""The fast engine's single run: encode the schedule, run the kernel, build the Trajectory."""

from __future__ import annotations

import warnings

import numpy as np

from ...errors import DivergenceWarning, SimulationError
from ..schedule import Schedule
from ..trajectory import Trajectory
from . import codes as C
from .encode import Encoded, encode_schedule
from .integrator import run_serial


def allocate(n_runs: int, enc: Encoded, samples: bool, event_capacity: int):
    """Output arrays of the compiled module's ``run_batch`` for ``n_runs`` runs."""
    ns = enc.ts.size if samples else 0
    out = np.empty((n_runs, ns, len(enc.columns)))
    res = np.empty((n_runs, C.N_RES))
    evlog = np.empty((n_runs, event_capacity, 4))
    diag = np.empty((n_runs, C.N_DIAG), dtype=np.int64)
    return out, res, evlog, diag


def stop_message(enc: Encoded, res_row: np.ndarray, opt_row: np.ndarray) -> str:
    """The message of a run that did not reach t_end ("" for one that did)."""
    status = int(res_row[C.RES_STATUS])
    t = res_row[C.RES_T_STOP]
    worst = int(res_row[C.RES_WORST])
    if status == C.STATUS_OK:
        return ""
    if status in (C.STATUS_ZENO, C.STATUS_MAX_EVENTS):
        if status == C.STATUS_ZENO:
            return (f"Zeno switching at t = {t:.9g}: slot {enc.slot_names[worst]!r} switches "
                    "without time advancing")
        return (f"more than {int(opt_row[C.OPT_MAX_EVENTS])} switching events by t = {t:.6g}; "
                "raise solver.max_events if this is expected")
    state = f"{enc.state_names[worst]} = {res_row[C.RES_WORST_VALUE]:.4g}"
    if status == C.STATUS_DIVERGED:
        return (f"diverged at t = {t:.6g}: {state} exceeds the divergence bound "
                f"{opt_row[C.OPT_BOUND]:g}")
    return (f"integration failed at t = {t:.6g} (the step size fell below the spacing of "
            f"floating-point numbers); largest state {state}")


def build_trajectory(enc: Encoded, out: np.ndarray, res_row: np.ndarray, evlog: np.ndarray,
                     diag_row: np.ndarray, opt_row: np.ndarray, name: str,
                     warn: bool = True) -> Trajectory:
    """The :class:`Trajectory` of one run from the kernel's output.

    ``warn`` emits a :class:`DivergenceWarning` for a diverged run (single runs do, batches
    report divergence in the trajectories' status instead).

    Raises
    ------
    SimulationError
        For Zeno switching or too many events (as the reference engine does); a diverged run
        returns its samples up to the divergence.
    """
    status = int(res_row[C.RES_STATUS])
    message = stop_message(enc, res_row, opt_row)
    if status in (C.STATUS_ZENO, C.STATUS_MAX_EVENTS):
        raise SimulationError(f"{name + ': ' if name else ''}{message}")
    ns = int(res_row[C.RES_N_SAMPLES])
    data = {col: out[:ns, j].copy() for j, col in enumerate(enc.columns)}
    n_events = int(diag_row[C.D_EVENTS])
    events = [(float(t), enc.slot_names[int(i)], int(a), int(b))
              for t, i, a, b in evlog[:min(n_events, evlog.shape[0])]]
    diagnostics = {key: int(v) for key, v in zip(C.DIAG_KEYS, diag_row)}
    traj = Trajectory(t=enc.ts[:ns].copy(), data=data,
                      status="ok" if status == C.STATUS_OK else "diverged", message=message,
                      t_stop=float(res_row[C.RES_T_STOP]), diagnostics=diagnostics, events=events,
                      name=name)
    if traj.diverged and warn:
        warnings.warn(f"{name + ': ' if name else ''}{message}", DivergenceWarning, stacklevel=3)
    return traj


def simulate_fast(schedule: Schedule, name: str = "") -> Trajectory:
    """Integrate ``schedule`` with the compiled engine.

    Dormand-Prince 5(4) (or Rodas4, see Notes) with scipy's step control at the schedule's
    rtol/atol, switching instants located inside steps on the dense output, sliding with
    Filippov's equivalent value, segment boundaries exact (see :mod:`oscadapt.sim.fast.kernel`).
    The first call in a process loads the compiled kernel from numba's on-disk cache, or
    compiles it (tens of seconds) when the cache is missing or stale.

    Parameters
    ----------
    schedule
        The segments, initial values, output grid and solver options.
    name
        The run's name for messages and the trajectory.

    Returns
    -------
    Trajectory
        The same columns, sample grid, events and diagnostics keys as the reference engine
        (``njev`` and ``nlu`` count Jacobians and LU factorisations, 0 for Dormand-Prince;
        ``rejected_steps`` is added).

    Notes
    -----
    ``schedule.options.method`` chooses the method: Radau, BDF and LSODA (the implicit scipy
    methods; the stick-slip scenario asks for Radau) select the Rosenbrock method Rodas4, every
    other value Dormand-Prince 5(4). On the stick-slip loop at rtol 1e-8 both agree with the
    reference to about 1e-9 in r; there accuracy, not stability, bounds the steps (about 4 200
    with Rodas4, 4 700 with DP5), so Rodas4 pays off only on stiffer variants.
    """
    enc = encode_schedule(schedule)
    out, res, evlog, diag = allocate(1, enc, samples=True,
                                     event_capacity=schedule.options.max_events + 1)
    run_serial(enc.code.functions, enc.code.slot, enc.ip, enc.fp[None], enc.tseg, enc.ts,
               enc.y0[None], enc.opt[None], out, res, evlog, diag)
    return build_trajectory(enc, out[0], res[0], evlog[0], diag[0], enc.opt, name)
