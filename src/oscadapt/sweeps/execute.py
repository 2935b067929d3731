"""Where a sweep's chunks run: this process (the fast engine's threads) or a Dask cluster.

Each executor takes the chunks' run ranges and yields ``(start, stop, results)`` as chunks
finish (in any order). The runs of a chunk are independent and deterministic, so where a chunk
ran does not change its results. On Dask, the client builds each chunk's overrides (a few
numbers per run) and sends them with the scenario; at most :data:`IN_FLIGHT` chunks per worker
thread are submitted at a time, so the client's memory stays flat in the number of runs.
"""

from __future__ import annotations

import logging
import threading
from contextlib import contextmanager
from itertools import islice
from typing import Iterator, Sequence

import numpy as np

from ..errors import OscadaptError, ParameterError, ScenarioError
from ..scenarios import Scenario
from .dataset import run_chunk
from .spec import Plan

#: Seconds to wait for a scheduler given by address.
SCHEDULER_TIMEOUT = 5
#: Chunks submitted per worker thread ahead of the results.
IN_FLIGHT = 2
#: One chunk at a time per worker process: the fast engine's thread pool is not re-entrant.
_ENGINE_LOCK = threading.Lock()

Ranges = Sequence[tuple[int, int]]
Finished = Iterator[tuple[int, int, dict[str, np.ndarray]]]


def run_here(plan: Plan, ranges: Ranges) -> Finished:
    """Run the chunks one after the other in this process, each on the fast engine's threads."""
    for start, stop in ranges:
        yield start, stop, run_chunk(plan.scenario, plan.overrides(np.arange(start, stop)))


def _dask_task(scenario: Scenario, overrides: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """One chunk on a Dask worker, with as many engine threads as the worker has threads."""
    import numba
    from distributed import get_worker

    with _ENGINE_LOCK:
        numba.set_num_threads(max(1, min(get_worker().state.nthreads, numba.config.NUMBA_NUM_THREADS)))
        try:
            return run_chunk(scenario, overrides)
        except OscadaptError as exc:  # travels back as a plain message (picklable)
            raise ScenarioError(str(exc)) from None


@contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None):
    """A ``distributed.Client``: of a new LocalCluster of ``workers`` processes on 127.0.0.1
    (one thread each), or of the scheduler at ``scheduler``.

    Raises
    ------
    OscadaptError
        When the scheduler does not answer within :data:`SCHEDULER_TIMEOUT` seconds.
    """
    from distributed import Client, LocalCluster

    if workers is not None:
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                          host="127.0.0.1", dashboard_address=None,
                          silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
            yield client
        return
    try:
        client = Client(scheduler, timeout=SCHEDULER_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as exc:
        raise OscadaptError(f"--scheduler {scheduler!r}: no Dask scheduler answered within "
                            f"{SCHEDULER_TIMEOUT} s ({type(exc).__name__}: {exc})".replace("\n", " ")) from None
    with client:
        yield client


def run_on_dask(plan: Plan, ranges: Ranges, client) -> Finished:
    """Run the chunks as tasks of a Dask cluster, yielding each as it finishes."""
    from distributed import as_completed

    window = IN_FLIGHT * max(1, sum(client.nthreads().values()))
    todo = iter(ranges)
    running: dict = {}
    finished = as_completed()

    def submit(r: tuple[int, int]) -> None:
        future = client.submit(_dask_task, plan.scenario, plan.overrides(np.arange(*r)),
                               pure=False)
        running[future] = r
        finished.add(future)

    for r in islice(todo, window):
        submit(r)
    for future in finished:
        start, stop = running.pop(future)
        results = future.result()
        future.release()
        yield start, stop, results
        nxt = next(todo, None)
        if nxt is not None:
            submit(nxt)


def check_executor(workers: int | None, scheduler: str | None) -> None:
    """Refuse a bad ``workers`` / ``scheduler`` choice."""
    if workers is not None and scheduler is not None:
        raise ScenarioError("--workers and --scheduler exclude each other: give one (or neither, "
                            "to run in this process)")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, (int, np.integer))
                                or workers < 1):
        raise ParameterError("--workers", workers, "a whole number >= 1")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise ParameterError("--scheduler", scheduler, "an address such as tcp://127.0.0.1:8786")
