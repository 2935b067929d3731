"""Sweeps and Monte-Carlo studies of a scenario, in this process or on a Dask cluster.

    import oscadapt as oa
    ds = oa.sweep("hardening-spring", grid={"controller.lambda3": "1:100:20:log",
                                             "controller.p": "0.5:4:8"})
    ds.settle_time.plot()

:mod:`~oscadapt.sweeps.spec` defines the axes and the runs, :mod:`~oscadapt.sweeps.execute`
where chunks of runs go, :mod:`~oscadapt.sweeps.store` the folder that makes a sweep resumable,
:mod:`~oscadapt.sweeps.dataset` the labelled result, :mod:`~oscadapt.sweeps.plot` its figure.
"""

from __future__ import annotations

from typing import Any, Mapping

import xarray as xr

from ..names import register_deprecated_aliases
from ..scenarios import Scenario, load_scenario
from .dataset import VARIABLES
from .run import run_plan
from .spec import MAX_MEMORY_MB, MAX_RUNS, Axis, Plan, axes_from_mappings, parse_axis

register_deprecated_aliases()  # ds.err, ds.diverged_at on the datasets of sweeps (oscadapt.names)


def sweep(scenario: Scenario | str, grid: Mapping[str, Any] | None = None,
          values: Mapping[str, Any] | None = None, samples: Mapping[str, Any] | None = None,
          n: int | None = None, seed: int = 0, workers: int | None = None,
          scheduler: str | None = None, chunk: int | None = None, out=None, *,
          progress: bool = False, max_runs: int = MAX_RUNS,
          max_memory_mb: int = MAX_MEMORY_MB) -> xr.Dataset:
    """Run a scenario over a grid and/or Monte-Carlo samples of its dotted keys.

    Parameters
    ----------
    scenario
        A :class:`Scenario` (variant and overrides applied), an id or a TOML path.
    grid
        ``{key: "START:STOP:NUM"}`` (linear), ``"START:STOP:NUM:log"`` or a tuple
        ``(start, stop, num[, "log"])``: one dimension per key.
    values
        ``{key: [v1, v2, ...]}`` (or ``"v1,v2,..."``): one dimension per key.
    samples
        ``{key: "uniform:LO:HI" | "normal:MEAN:SD" | "lognormal:MEDIAN:SIGMA"}`` (or a tuple
        ``("uniform", lo, hi)``): ``n`` draws from ``Generator(PCG64(seed))`` made up front, on
        one dimension ``sample``.
    n, seed
        Number of draws and their seed.
    workers
        Run on a new ``dask.distributed`` LocalCluster of this many processes on 127.0.0.1
        (at most the CPUs this process may use); their scratch space is inside ``out``.
    scheduler
        Run on the Dask scheduler at this address, ``tcp://HOST:PORT`` or ``HOST:PORT``
        (refused after 5 s without a Dask scheduler's answer, or without a worker).
    chunk
        Runs per task (default: about 64 chunks, 500 to 5000 runs each); the results do not
        depend on it.
    out
        A folder: checkpoint each chunk there, resume what a previous call left, and write
        ``sweep.nc`` and ``sweep.png``. None: keep everything in memory.
    progress
        Show a progress bar on stderr when it is a terminal.
    max_runs, max_memory_mb
        Budgets, checked before anything is allocated: the number of runs (default 10 000 000)
        and an estimate of the dataset's memory in MiB (default 4096).

    Returns
    -------
    xarray.Dataset
        Dimensions: one per grid or value key (in the order given: grid, then values), then
        ``sample``; variables :data:`~oscadapt.sweeps.dataset.VARIABLES` per run; the drawn
        values as coordinates along ``sample``; the scenario, the sweep's definition, the
        engine and package versions as attributes. Bit-identical for any executor and chunk.

    Raises
    ------
    OscadaptError
        For a malformed axis, an unknown key, a key that changes the loop's structure (it cannot
        vary in a batch), a loop the fast engine cannot run, a sweep beyond a budget
        (:class:`~oscadapt.errors.BudgetError`), an unreachable scheduler or one lost mid-sweep,
        or a folder that holds something else; the message names the argument.

    Warns
    -----
    SweepWarning
        For a chunk file in ``out`` that is corrupt or from another sweep (its runs are
        recomputed), or a figure that cannot be drawn (the dataset is written first).

    Notes
    -----
    Keys are the scenario's dotted keys, or entries of an array-valued key such as
    ``plant.A[0][1]`` (one spelling: ``plant.A[00][1]`` is the same key).
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    plan = Plan(scenario, axes_from_mappings(grid, values, samples), n=n, seed=seed,
                max_runs=max_runs, max_memory_mb=max_memory_mb)
    return run_plan(plan, workers=workers, scheduler=scheduler, chunk=chunk, out=out,
                    progress=progress)[0]


__all__ = ["Axis", "Plan", "VARIABLES", "parse_axis", "run_plan", "sweep"]
