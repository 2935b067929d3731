"""The per-run results of a sweep, and the labelled :class:`xarray.Dataset` they become."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Mapping

import numpy as np
import xarray as xr

from ..names import CONVERGED_BELOW, PER_RUN, per_run_dataset
from ..scenarios import Scenario

if TYPE_CHECKING:
    from .spec import Plan

#: Packages whose versions are recorded in the dataset's attributes.
PACKAGES = ("oscadapt", "numpy", "numba", "scipy", "xarray", "h5netcdf", "dask", "distributed")
#: The per-run variables: dtype and long name (from :data:`oscadapt.names.PER_RUN`, the one table
#: of names and units).
VARIABLES: dict[str, tuple[str, str]] = {
    k: (PER_RUN[k][0], PER_RUN[k][2]) for k in (
        "converged", "err_final", "settle_time", "max_abs_u", "max_abs_gain", "diverged", "t_diverged",
        "status", "steps", "events")}


def dataset_bytes(runs: int, sample_axes: int) -> int:
    """An estimate of the memory of a sweep's dataset: its variables (twice: the arrays, and
    their copy while the file is written) and the drawn values of ``sample_axes`` keys."""
    per_run = sum(np.dtype(d).itemsize for d, _ in VARIABLES.values())
    return runs * (2 * per_run + 8 * sample_axes)


def run_chunk(scenario: Scenario, overrides: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The per-run variables of one chunk of runs, by :func:`oscadapt.simulate_many`."""
    from .. import simulate_many

    s = simulate_many(scenario, overrides, summary=True)
    columns = {"converged": s.err_final < CONVERGED_BELOW,
               **{k: getattr(s, k) for k in VARIABLES if k != "converged"}}
    return {k: np.asarray(v, dtype=VARIABLES[k][0]) for k, v in columns.items()}


def empty_results(n: int) -> dict[str, np.ndarray]:
    """Arrays for the variables of ``n`` runs, to be filled chunk by chunk."""
    return {k: np.empty(n, dtype=dtype) for k, (dtype, _) in VARIABLES.items()}


def _versions() -> str:
    from ..report import package_versions

    return json.dumps(package_versions(PACKAGES))


def to_dataset(plan: Plan, results: Mapping[str, np.ndarray]) -> xr.Dataset:
    """The labelled dataset: one dimension per grid axis (named by its key) and ``sample``."""
    dims, shape = plan.dims, plan.shape
    coords: dict[str, tuple] = {a.key: (a.key, a.values, {"axis": a.argument})
                                for a in plan.grid_axes}
    if plan.sample_axes:
        coords["sample"] = ("sample", np.arange(plan.n))
        for a in plan.sample_axes:
            coords[a.key] = ("sample", plan.draws[a.key], {"axis": a.argument})
    definition = plan.definition()
    attrs = {"title": f"oscadapt sweep of {plan.scenario.name}",
             "scenario": plan.scenario.name,
             "scenario_data": json.dumps(definition.pop("scenario_data"), sort_keys=True),
             "sweep": json.dumps(definition),
             "engine": "fast (oscadapt.simulate_many)",
             "versions": _versions(),
             "converged_below": CONVERGED_BELOW}
    return per_run_dataset({k: results[k] for k in VARIABLES}, dims, shape, coords, attrs)
