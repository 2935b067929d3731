"""Running a sweep's plan: check it, resume from its folder, run what is missing, label, write."""

from __future__ import annotations

import math
import os
import sys
import time
import warnings
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from .. import __version__
from ..errors import OscadaptError, ParameterError, ScenarioError, SimulationError, SweepWarning
from ..output import atomic_file
from .dataset import empty_results, run_chunk, to_dataset
from .execute import ClusterLost, check_executor, dask_client, run_here, run_on_dask
from .spec import Plan
from .store import Store, missing

#: Bounds of the default chunk size (runs per task): about 64 chunks per sweep, within these.
CHUNK_MIN, CHUNK_MAX = 500, 5000


@dataclass(frozen=True)
class Outcome:
    """What one call did, for the command line's final line."""

    runs: int
    resumed: int
    seconds: float
    files: tuple[Path, ...]


def default_chunk(size: int) -> int:
    """Runs per chunk when none is given: about 64 chunks, between CHUNK_MIN and CHUNK_MAX."""
    return min(CHUNK_MAX, max(CHUNK_MIN, math.ceil(size / 64)))


def _run_probe(plan: Plan, runs: np.ndarray, where: str) -> None:
    try:
        run_chunk(plan.scenario, plan.overrides(runs))
    except OscadaptError as exc:
        raise ScenarioError(f"{where}: {exc}") from None


def probe(plan: Plan) -> None:
    """Check the sweep in this process before anything is written.

    The scenario is built at every value of every axis, then the first run is run alone (is the
    loop one the fast engine runs?), then the two ends of each axis together (does the key
    change the loop's structure?), then all those ends at once; each message names the axis.
    """
    axis_runs = plan.axis_runs()
    for axis, runs in axis_runs:
        over = plan.overrides(runs)
        for i in range(runs.size):
            try:
                plan.scenario.with_overrides({k: v[i].tolist() for k, v in over.items()})
            except OscadaptError as exc:
                raise ScenarioError(f"{axis.argument}: {exc}") from None
    try:
        run_chunk(plan.scenario, plan.overrides(np.array([0])))
    except SimulationError as exc:
        raise SimulationError(f"{plan.scenario.name}: sweeps run on the fast engine, which cannot "
                              f"run this one: {exc}") from None
    for axis, runs in axis_runs:
        _run_probe(plan, runs[[0, -1]], axis.argument)
    _run_probe(plan, plan.probe_runs(), f"{plan.scenario.name}, the axes together")


class _Progress:
    """A tqdm bar on stderr when it is a terminal, else nothing (the caller prints a last line)."""

    def __init__(self, enabled: bool, total: int, initial: int):
        self.bar = None
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, unit="run", unit_scale=total >= 10_000,
                            file=sys.stderr, dynamic_ncols=True, desc="sweep")

    def update(self, n: int) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


#: The most chunk files a sweep may write (``--chunk`` raises the runs per file).
MAX_CHUNKS = 100_000


def _check_out(out) -> Path | None:
    if out is None:
        return None
    if not isinstance(out, (str, os.PathLike)) or not str(os.fspath(out)).strip():
        raise ParameterError("--out", out, "a folder: a non-empty path (str or os.PathLike)")
    path = os.fspath(out)
    if isinstance(path, bytes) or "\0" in path:
        raise ParameterError("--out", out, "a folder: a path as text, without NUL characters")
    return Path(path)


def run_plan(plan: Plan, workers: int | None = None, scheduler: str | None = None,
             chunk: int | None = None, out=None, progress: bool = False) -> tuple[xr.Dataset, Outcome]:
    """Run ``plan`` (see :func:`oscadapt.sweep`) and return its dataset and what was done.

    Everything is checked before anything is written: the arguments, the runs (:func:`probe`),
    the folder (:class:`Store`) and a scheduler given by address; then the folder is created,
    the missing chunks run, and the dataset is written before its figure (a figure that cannot
    be drawn is a :class:`SweepWarning`, never a lost study).
    """
    t0 = time.perf_counter()
    check_executor(workers, scheduler)
    out = _check_out(out)
    if chunk is None:
        chunk = default_chunk(plan.size)
    elif isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ParameterError("--chunk", chunk, "a whole number >= 1")
    if out is not None and math.ceil(plan.size / chunk) > MAX_CHUNKS:
        raise ParameterError("--chunk", chunk, f"at least {math.ceil(plan.size / MAX_CHUNKS)} "
                             f"runs per chunk, so that the {plan.size} runs make at most "
                             f"{MAX_CHUNKS} chunk files")
    probe(plan)
    store = Store(out, {**plan.definition(), "oscadapt": __version__}, plan.size) if out else None
    done = store.done() if store else []
    resumed = plan.size - sum(b - a for a, b in missing(done, plan.size, plan.size))
    todo = missing(done, plan.size, int(chunk))
    results = None if store else empty_results(plan.size)
    bar = _Progress(progress, plan.size, resumed)
    try:
        with ExitStack() as stack:
            client = None
            if scheduler is not None and todo:  # refused before the folder is created
                client = stack.enter_context(dask_client(scheduler=scheduler))
            if store:
                store.prepare()
            if workers is not None and todo:
                scratch = stack.enter_context(store.scratch()) if store else None
                client = stack.enter_context(dask_client(workers=workers, scratch=scratch))
            chunks = run_on_dask(plan, todo, client) if client is not None else run_here(plan, todo)
            for start, stop, res in chunks:
                if store:
                    store.write_chunk(start, stop, res)
                else:
                    for k, v in res.items():
                        results[k][start:stop] = v
                bar.update(stop - start)
    except ClusterLost as exc:
        kept = (f"; the finished chunks are kept in {store.chunks}: the same command again "
                "resumes" if store else "")
        raise ClusterLost(f"--scheduler {scheduler!r}: {exc}{kept}" if scheduler else f"{exc}{kept}") from None
    finally:
        bar.close()
    ds = to_dataset(plan, store.read_all() if store else results)
    files: tuple[Path, ...] = ()
    if store:
        files = (store.write_dataset(ds),)
        figure = store.figure()
        try:
            from .plot import plot_sweep

            with atomic_file(figure, "wb") as fh:
                plot_sweep(ds, fh)
            files += (figure,)
        except Exception as exc:  # a figure error must not lose the study: the dataset is written
            warnings.warn(f"{figure} could not be drawn ({type(exc).__name__}: {exc}); the dataset "
                          f"is in {files[0]}".replace("\n", " "), SweepWarning, stacklevel=2)
    return ds, Outcome(plan.size, resumed, time.perf_counter() - t0, files)
