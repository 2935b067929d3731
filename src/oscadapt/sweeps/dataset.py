"""The per-run results of a sweep, and the labelled :class:`xarray.Dataset` they become."""

from __future__ import annotations

import json
from importlib import metadata
from typing import TYPE_CHECKING, Mapping

import numpy as np
import xarray as xr

from ..scenarios import Scenario

if TYPE_CHECKING:
    from .spec import Plan

#: A run has *converged* when err (max over the final 10% of the performance variables) is below.
CONVERGED_BELOW = 0.01
#: Packages whose versions are recorded in the dataset's attributes.
PACKAGES = ("oscadapt", "numpy", "numba", "scipy", "xarray", "h5netcdf", "dask", "distributed")
#: The per-run variables: dtype and description.
VARIABLES: dict[str, tuple[str, str]] = {
    "converged": ("bool", f"max |performance variable| over the final 10% of the run < {CONVERGED_BELOW}"),
    "err": ("float64", "max |performance variable| over the final 10% of the run (inf if it stopped early)"),
    "settle_time": ("float64", f"last sample time at which the error exceeded {CONVERGED_BELOW} "
                               "(0 if it never did; NaN if never settled or stopped early)"),
    "max_abs_u": ("float64", "max |u| over the samples"),
    "max_abs_gain": ("float64", "max over the samples of max |K_i| (phi excluded)"),
    "diverged": ("bool", "the run left the divergence bound or turned non-finite"),
    "diverged_at": ("float64", "time the diverged run stopped (NaN for the others)"),
    "status": ("<U16", "ok, diverged, failed, zeno or max_events"),
    "steps": ("int64", "accepted integration steps"),
    "events": ("int64", "switching events"),
}


def dataset_bytes(runs: int, sample_axes: int) -> int:
    """An estimate of the memory of a sweep's dataset: its variables (twice: the arrays, and
    their copy while the file is written) and the drawn values of ``sample_axes`` keys."""
    per_run = sum(np.dtype(d).itemsize for d, _ in VARIABLES.values())
    return runs * (2 * per_run + 8 * sample_axes)


def run_chunk(scenario: Scenario, overrides: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The per-run variables of one chunk of runs, by :func:`oscadapt.simulate_many`."""
    from .. import simulate_many

    s = simulate_many(scenario, overrides, summary=True)
    columns = {"converged": s.err_final < CONVERGED_BELOW, "err": s.err_final,
               "settle_time": s.settle_time, "max_abs_u": s.max_abs_u,
               "max_abs_gain": s.max_abs_gain, "diverged": s.diverged, "diverged_at": s.t_diverged,
               "status": s.status, "steps": s.steps, "events": s.events}
    return {k: np.asarray(v, dtype=VARIABLES[k][0]) for k, v in columns.items()}


def empty_results(n: int) -> dict[str, np.ndarray]:
    """Arrays for the variables of ``n`` runs, to be filled chunk by chunk."""
    return {k: np.empty(n, dtype=dtype) for k, (dtype, _) in VARIABLES.items()}


def _versions() -> str:
    found = {}
    for name in PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = "not installed"
    return json.dumps(found)


def to_dataset(plan: Plan, results: Mapping[str, np.ndarray]) -> xr.Dataset:
    """The labelled dataset: one dimension per grid axis (named by its key) and ``sample``."""
    dims, shape = plan.dims, plan.shape
    coords: dict[str, tuple] = {a.key: (a.key, a.values, {"axis": a.argument})
                                for a in plan.grid_axes}
    if plan.sample_axes:
        coords["sample"] = ("sample", np.arange(plan.n))
        for a in plan.sample_axes:
            coords[a.key] = ("sample", plan.draws[a.key], {"axis": a.argument})
    data = {k: (dims, np.asarray(results[k]).reshape(shape), {"description": VARIABLES[k][1]})
            for k in VARIABLES}
    definition = plan.definition()
    attrs = {"title": f"oscadapt sweep of {plan.scenario.name}",
             "scenario": plan.scenario.name,
             "scenario_data": json.dumps(definition.pop("scenario_data"), sort_keys=True),
             "sweep": json.dumps(definition),
             "engine": "fast (oscadapt.simulate_many)",
             "versions": _versions(),
             "converged_below": CONVERGED_BELOW}
    return xr.Dataset(data, coords=coords, attrs=attrs)
