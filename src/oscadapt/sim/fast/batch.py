"""Batches: N variations of one scenario, run in parallel by the compiled integrator.

``overrides`` maps dotted scenario keys to N values each. The integrator's parameter rows are built
without building N scenarios: the first run's scenario and, per key, one probe scenario with
only that key changed are encoded; every packed parameter that the key changes must equal the
key's value (or its negative, e.g. ``sign_b``-scaled rows) in both, and is then filled straight
from the override array. Keys with any other effect (a derived parameter such as the stick-slip
saturation limit a0 + a1, or a change of segments, sample grid or element kinds) make the batch
encode every run from its own scenario (slower, same results) or, for structural changes, fail.
Every run is checked first as a single run is (:meth:`Scenario.check_runs
<oscadapt.scenarios.Scenario.check_runs>`: checks across keys included); the runs at the ends of
each override array (first, last, minimum, maximum) are built as full scenarios, which checks the
direct rows bit for bit.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ...errors import BudgetError, OscadaptError, ParameterError, ScenarioError
from ...scenarios import Scenario
from ..schedule import Schedule
from ..trajectory import Trajectory
from .. import codes as C
from .encode import Encoded, encode_schedule
from .engine import TRAJECTORY_STATUS, build_trajectory, run_encoded



@dataclass(frozen=True)
class BatchSummary:
    """Per-run metrics of a batch (arrays of length N, in the order of the overrides).

    Attributes
    ----------
    final_abs_x1, final_abs_x2
        |x1| and |x2| at the last output sample (of the samples reached, for stopped runs).
    err_final
        max over the samples of the final 10% of the run of max(|x1|, |x2|) (``inf`` for runs
        that stopped early), the ``err`` of the paper's *converged* check.
    max_abs_u
        max |u| over the samples.
    diverged
        True for runs that left the divergence bound or turned non-finite.
    t_diverged
        The time they stopped (``nan`` for the others).
    status
        As the runs' trajectories: "ok", "diverged" (the bound, a non-finite state, a step-size
        underflow) or "failed" (a budget: solver.max_steps, solver.min_step, solver.max_events,
        or switching without time advancing).
    steps, events
        Accepted steps and switching events per run.
    settle_time
        The last sample time at which max |performance variable| (x1, x2 of an oscillator, z
        of a state-space loop) exceeded 0.01; 0 if it never did; ``nan`` if it still exceeds
        it at the end or the run stopped early.
    max_abs_gain
        max over the samples of the largest |K entry| (phi excluded; a fixed law's gains).
    """

    final_abs_x1: np.ndarray
    final_abs_x2: np.ndarray
    err_final: np.ndarray
    max_abs_u: np.ndarray
    diverged: np.ndarray
    t_diverged: np.ndarray
    status: np.ndarray
    steps: np.ndarray
    events: np.ndarray
    settle_time: np.ndarray
    max_abs_gain: np.ndarray

    def __len__(self) -> int:
        return self.final_abs_x1.size

    def to_xarray(self):
        """The metrics as an :class:`xarray.Dataset` along ``run``, named and with ``units``
        and ``long_name`` as in :data:`oscadapt.names.PER_RUN` (``converged`` added)."""
        from ...names import CONVERGED_BELOW, per_run_dataset

        columns = {k: getattr(self, k) for k in self.__dataclass_fields__}
        columns["converged"] = self.err_final < CONVERGED_BELOW
        return per_run_dataset(columns, ("run",), (len(self),), {"run": np.arange(len(self))})


def _override_arrays(overrides: Mapping[str, object]) -> dict[str, np.ndarray]:
    if not overrides:
        raise ParameterError("overrides", dict(overrides), "at least one dotted key with an array of values")
    arrays, n = {}, None
    for key, values in overrides.items():
        a = np.asarray(values, dtype=float)
        if a.ndim < 1 or a.size == 0:
            raise ParameterError(key, values, "a non-empty array of numbers (one row per run)")
        if not np.all(np.isfinite(a)):
            raise ParameterError(key, a[~np.isfinite(a)][0], "finite numbers")
        if n is not None and a.shape[0] != n:
            raise ParameterError(key, f"an array of length {a.shape[0]}",
                                 f"the length {n} of the other override arrays")
        n = a.shape[0]
        arrays[key] = a
    return arrays


def _flat(enc: Encoded) -> np.ndarray:
    return np.concatenate([enc.fp.ravel(), enc.y0, enc.opt])


def _same_structure(a: Encoded, b: Encoded) -> bool:
    return (a.code.source == b.code.source and np.array_equal(a.ip, b.ip)
            and np.array_equal(a.tseg, b.tseg) and np.array_equal(a.ts, b.ts))


def _encode_run(scenario: Scenario, arrays: dict[str, np.ndarray], i: int,
                built: dict | None = None) -> Encoded:
    return encode_schedule(scenario.schedule_with({k: a[i].tolist() for k, a in arrays.items()},
                                                  built))


def _direct_map(scenario: Scenario, arrays: dict[str, np.ndarray], base: Encoded,
                built: dict | None = None):
    """[(flat index, key, sign)] when every key sets packed parameters directly, else None."""
    if any(a.ndim > 1 for a in arrays.values()):
        return None
    first = {k: float(a[0]) for k, a in arrays.items()}
    flat_base = _flat(base)
    mapping, seen = [], set()
    for key, a in arrays.items():
        others = a[a != a[0]]
        if others.size == 0:
            continue
        try:  # the first run with only this key changed: not a run of the batch, maybe not valid
            probe = encode_schedule(scenario.schedule_with({**first, key: float(others[0])}, built))
        except OscadaptError:
            return None  # every run was checked: encode each from its own scenario
        if not _same_structure(base, probe):
            raise ScenarioError(f"{key} changes the segments, sample grid or element kinds of the "
                                "scenario; it cannot vary within a batch")
        flat_probe = _flat(probe)
        for j in np.flatnonzero(flat_probe != flat_base):
            sign = next((s for s in (1.0, -1.0)
                         if flat_base[j] == s * a[0] and flat_probe[j] == s * others[0]), None)
            if sign is None or j in seen:
                return None
            seen.add(j)
            mapping.append((int(j), key, sign))
    return mapping


def batch_parameters(scenario: Scenario, overrides: Mapping[str, object], built: dict | None = None):
    """The representative encoding and the per-run arrays of a batch (``built``: schedules of
    runs already built, see :meth:`Scenario.schedule_with`).

    Returns
    -------
    enc : Encoded
        The first run's encoding (structure, names, grid).
    fp, y0, opt : ndarray
        Per-run parameters (N, nseg, N_FP), initial states (N, ny) and options (N, N_OPT).
    """
    arrays = _override_arrays(overrides)
    n = next(iter(arrays.values())).shape[0]
    scenario.check_runs({k: a.tolist() for k, a in arrays.items()})
    built = {} if built is None else built
    base = _encode_run(scenario, arrays, 0, built)
    flat_rows = [a.reshape(n, -1) for a in arrays.values()]
    representatives = sorted({0, n - 1, *(int(i) for a in flat_rows for i in np.argmin(a, axis=0)),
                              *(int(i) for a in flat_rows for i in np.argmax(a, axis=0))})
    checks = {i: _encode_run(scenario, arrays, i, built) for i in representatives}
    for i, enc in checks.items():
        if not _same_structure(base, enc):
            raise ScenarioError(f"the overrides ({', '.join(arrays)}) of run {i} change the segments, "
                                "sample grid or element kinds of the scenario; they cannot vary "
                                "within a batch")
    mapping = _direct_map(scenario, arrays, base, built)
    if mapping is None:
        flats = np.stack([_flat(_encode_run(scenario, arrays, i)) for i in range(n)])
    else:
        flats = np.tile(_flat(base), (n, 1))
        for j, key, sign in mapping:
            flats[:, j] = sign * arrays[key]
        for i, enc in checks.items():
            if not np.array_equal(flats[i], _flat(enc)):
                flats = np.stack([_flat(_encode_run(scenario, arrays, i)) for i in range(n)])
                break
    nfp = base.fp.size
    fp = np.ascontiguousarray(flats[:, :nfp]).reshape((n,) + base.fp.shape)
    y0 = np.ascontiguousarray(flats[:, nfp:nfp + base.y0.size])
    opt = np.ascontiguousarray(flats[:, nfp + base.y0.size:])
    return base, fp, y0, opt


def simulate_many(scenario: Scenario, overrides: Mapping[str, object],
                  summary: bool = False, built: dict | None = None) -> list[Trajectory] | BatchSummary:
    """Run N variations of ``scenario`` in parallel with the fast engine.

    Parameters
    ----------
    scenario
        The scenario every run starts from.
    overrides
        Dotted keys (``"controller.lambda3"``, ``"plant.b"``, ``"initial.r"``,
        ``"solver.rtol"``, ...) mapped to arrays of N finite values; run ``i`` is
        ``scenario.with_overrides({key: values[i], ...})``. Keys that change the segments, the
        sample grid or element kinds (``t_end``, a ``kind``) cannot vary.
    summary
        False: return the N trajectories (samples on the scenario's grid, and event lists, as
        single runs). True: return per-run metrics only, so memory stays O(N). The metrics are
        taken over the output samples, which are interpolated all the same (on hardening-spring,
        4001 a run, about half the batch's time): a sweep that needs only the final states
        runs about twice as fast with ``output_dt`` set to ``t_end``.
    built
        Schedules of some runs already built by the caller (:meth:`Scenario.schedule_with`).
        Every run is checked first as a single run is (:meth:`Scenario.check_runs`), and the
        trajectories' memory against ``solver.max_memory_mb`` (:func:`check_memory`).

    Returns
    -------
    list of Trajectory or BatchSummary

    Notes
    -----
    Runs are independent (each with its own step sizes) and spread over numba's threads
    (``numba.set_num_threads``); the results are bit-identical whatever the number of threads,
    and equal to :func:`~oscadapt.sim.fast.simulate_fast` on each run's scenario. Trajectory
    batches keep up to :data:`~oscadapt.sim.fast.engine.EVENTS_PER_RUN` events per run in a first pass and run the runs
    with more again, with room for all of their events.
    """
    built = {} if built is None else built
    groups = _sampling_groups(overrides)
    if groups is not None:
        return _in_groups(scenario, overrides, summary, built, groups)
    enc, fp, y0, opt = batch_parameters(scenario, overrides, built)
    n = fp.shape[0]
    if not summary:
        first = {k: np.asarray(v, dtype=float)[0].tolist() for k, v in overrides.items()}
        check_memory(n, scenario.schedule_with(first, built))
        return _trajectories(scenario.name, enc, fp, y0, opt)
    out, res, evlog, diag = run_encoded(enc, fp, y0, opt, samples=False, parallel=True)
    codes = res[:, C.RES_STATUS].astype(int)
    finished = codes == C.STATUS_OK
    status = np.array([TRAJECTORY_STATUS[c] for c in codes], dtype=object).astype(str)
    diverged = status == "diverged"
    settled = finished & (res[:, C.RES_ERR_LAST] <= 0.01)
    settle = np.where(settled, np.maximum(res[:, C.RES_LAST_ABOVE], 0.0), np.nan)
    return BatchSummary(
        final_abs_x1=res[:, C.RES_FINAL_X1].copy(), final_abs_x2=res[:, C.RES_FINAL_X2].copy(),
        err_final=np.where(finished, res[:, C.RES_ERR_FINAL], np.inf),
        max_abs_u=res[:, C.RES_MAX_U].copy(), diverged=diverged,
        t_diverged=np.where(diverged, res[:, C.RES_T_STOP], np.nan),
        status=status, steps=diag[:, C.D_STEPS].copy(), events=diag[:, C.D_EVENTS].copy(),
        settle_time=settle, max_abs_gain=res[:, C.RES_MAX_GAIN].copy())


#: The keys whose value sets a sampled controller's instants, hence the segments of a run.
SAMPLING_LAYOUT = ("controller.sample_period", "controller.delay")


def _sampling_groups(overrides: Mapping[str, object]) -> list[np.ndarray] | None:
    """The runs of a batch grouped by their sampling instants (each group one segment layout),
    when the overrides vary them; else None."""
    keys = [k for k in SAMPLING_LAYOUT if k in overrides]
    if not keys:
        return None
    arrays = _override_arrays(overrides)
    rows = np.stack([arrays[k].reshape(arrays[k].shape[0], -1)[:, 0] for k in keys], axis=1)
    _, inverse = np.unique(rows, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    if inverse.max() == 0:
        return None
    return [np.flatnonzero(inverse == g) for g in range(inverse.max() + 1)]


def _in_groups(scenario: Scenario, overrides: Mapping[str, object], summary: bool, built: dict,
               groups: list[np.ndarray]):
    """:func:`simulate_many` of each group of runs that share their sampling instants, put back
    in the order of the overrides."""
    arrays = _override_arrays(overrides)
    n = next(iter(arrays.values())).shape[0]
    parts = [(idx, simulate_many(scenario, {k: a[idx] for k, a in arrays.items()}, summary, built))
             for idx in groups]
    if not summary:
        out: list = [None] * n
        for idx, trajs in parts:
            for i, traj in zip(idx.tolist(), trajs):
                out[i] = traj
        return out
    fields = {}
    for f in dataclasses.fields(BatchSummary):
        first = getattr(parts[0][1], f.name)
        text = first.dtype.kind == "U"  # statuses: the groups' string widths differ
        merged = np.empty(n, dtype=object if text else first.dtype)
        for idx, part in parts:
            merged[idx] = getattr(part, f.name)
        fields[f.name] = merged.astype(str) if text else merged
    return BatchSummary(**fields)


def check_memory(n: int, schedule: Schedule) -> None:
    """Refuse, before anything runs, ``n`` trajectories of ``schedule``'s sample grid (the
    same for every run of a batch) whose samples would pass ``solver.max_memory_mb``.

    Raises
    ------
    BudgetError
        Naming the memory, the limit and the key that raises it.
    """
    mib = n * schedule.sample_bytes() / 2**20
    limit = schedule.options.max_memory_mb
    if mib > limit:
        raise BudgetError(f"{n} trajectories would take about {mib:.4g} MiB, more than "
                          f"solver.max_memory_mb = {limit:g}; use summary=True, fewer runs or "
                          "fewer samples, or raise solver.max_memory_mb")


def _trajectories(name: str, enc: Encoded, fp: np.ndarray, y0: np.ndarray,
                  opt: np.ndarray) -> list[Trajectory]:
    """The trajectories of a batch, each with its whole event list."""
    out, res, evlog, diag = run_encoded(enc, fp, y0, opt, samples=True, parallel=True)
    return [build_trajectory(enc, out[r], res[r], evlog[r], diag[r], opt[r], name, warn=False)
            for r in range(fp.shape[0])]
