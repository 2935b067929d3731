"""oscadapt: direct adaptive control of non-linear oscillators (Hong & Bernstein 2001).

    import oscadapt as oa
    sc = oa.load_scenario("hardening-spring").with_overrides({"controller.lambda3": 10.0})
    traj = oa.simulate(sc)                      # engine="reference" (scipy) or "fast" (numba)
    traj.t, traj["r"], traj["K1"]
"""

from __future__ import annotations

import os
from typing import Mapping

import numpy as np

from .errors import (BudgetError, DivergenceWarning, OscadaptError, ParameterError, ScenarioError,
                     SimulationError, shown)
from .scenarios import Claim, Scenario, load_scenario, paper_ids
from .sim import ClosedLoop, Schedule, Segment, SolverOptions, Trajectory, simulate_reference

ENGINES = ("reference", "fast")


def _scenario(scenario) -> Scenario:
    """``scenario``, or the scenario its id or path names."""
    if isinstance(scenario, Scenario):
        return scenario
    if not isinstance(scenario, (str, os.PathLike)):
        raise ParameterError("scenario", scenario, "a Scenario, a scenario id or the path of a TOML file")
    return load_scenario(scenario)


def simulate(scenario: Scenario | str, engine: str = "reference") -> Trajectory:
    """Simulate a scenario (or a scenario id / TOML path) and return its :class:`Trajectory`.

    A run that stops early (``status`` ``"diverged"`` or ``"failed"``) returns the trajectory
    up to there with a message, and emits a :class:`DivergenceWarning`. Bad input raises an
    :class:`OscadaptError` naming the key, before anything runs.
    """
    scenario = _scenario(scenario)
    if not isinstance(engine, str) or engine not in ENGINES:
        raise ParameterError("engine", engine, "one of " + ", ".join(ENGINES))
    from .control.lyapunov import attach_monitor

    schedule = scenario.schedule()
    if engine == "fast":
        from .sim.fast import simulate_fast

        traj = simulate_fast(schedule, name=scenario.name)
    else:
        traj = simulate_reference(schedule, name=scenario.name)
    attach_monitor(schedule, traj)
    return traj


def _check_batch(scenario: Scenario, overrides, summary: bool = False,
                 built: dict | None = None) -> dict[str, list[float]]:
    """The override arrays of a batch, checked before anything runs.

    ``overrides`` must map known dotted keys to non-empty arrays of N rows (lists, tuples or
    numpy arrays; numpy scalars are numbers): a row is a real number, or for an array-valued
    key (a matrix entry such as ``plant.A``) a nested list of them; all of one length N.
    For each key, its smallest, largest, smallest-magnitude and first non-integral values are
    validated as full scenarios (the checks of a value are ranges, sometimes without 0, or
    integrality); unless ``summary``, the memory of the N trajectories' samples is checked
    against ``solver.max_memory_mb``. The schedules built go into ``built``
    (:meth:`Scenario.schedule_with`), for the batch to use again.

    Returns
    -------
    dict
        The arrays as lists of Python numbers.
    """
    from .scenarios import schema

    if not isinstance(overrides, Mapping) or not overrides:
        raise ParameterError("overrides", overrides, "a non-empty mapping of dotted keys to arrays of values")
    arrays, n = {}, None
    for key, values in overrides.items():
        if not isinstance(key, str) or key.split(".")[0] not in schema.TOP_KEYS:
            raise ScenarioError(f"{shown(key)} is not a known key: its first part must be one of "
                                + ", ".join(sorted(schema.TOP_KEYS)))
        values = schema.clean(values, key) if isinstance(values, (list, tuple, np.ndarray)) else values
        if not isinstance(values, list) or not values:
            raise ParameterError(key, values, "a non-empty array of numbers (one row per run)")
        for k, v in enumerate(values):
            for x in (np.ravel(np.asarray(v, dtype=object)) if isinstance(v, list) else (v,)):
                if isinstance(x, bool) or not isinstance(x, (int, float)):
                    raise ParameterError(f"{key}[{k}]", v, "a real number, or a (nested) list of them")
        if n is not None and len(values) != n:
            raise ParameterError(key, f"an array of length {len(values)}",
                                 f"the length {n} of the other override arrays")
        n = len(values)
        arrays[key] = values
    worst = 0
    for key, values in arrays.items():
        try:
            a = np.asarray(values, dtype=float).reshape(n, -1)
        except ValueError:
            raise ParameterError(key, shown(values), "rows of one shape") from None
        picks = {int(i) for f in (np.argmin, np.argmax) for i in f(a, axis=0)}
        picks |= {int(i) for i in np.argmin(np.abs(a), axis=0)}
        picks |= {int(i) for i in np.flatnonzero(np.any(a != np.round(a), axis=1))[:1]}
        for i in sorted(picks):
            try:
                worst = max(worst, scenario.schedule_with({key: values[i]}, built).sample_bytes())
            except OscadaptError as exc:
                raise exc.within(f"{key}[{i}] (run {i} of the overrides)") from None
    limit = scenario.schedule().options.max_memory_mb
    if not summary and n * worst / 2**20 > limit:
        raise BudgetError(f"{n} trajectories would take about {n * worst / 2**20:.4g} MiB, more than "
                          f"solver.max_memory_mb = {limit:g}; use summary=True, fewer runs or "
                          "fewer samples, or raise solver.max_memory_mb")
    return arrays


def simulate_many(scenario: Scenario | str, overrides, summary: bool = False):
    """Run N variations of a scenario in parallel with the fast engine.

    ``overrides`` maps dotted keys to arrays of equal length N (checked by
    :func:`_check_batch` before anything runs); see :func:`oscadapt.sim.fast.simulate_many`.
    """
    scenario = _scenario(scenario)
    if not isinstance(summary, bool):
        raise ParameterError("summary", summary, "True or False")
    built: dict = {}
    arrays = _check_batch(scenario, overrides, summary, built)
    from .sim.fast import simulate_many as _many

    return _many(scenario, arrays, summary=summary, built=built)


def sweep(scenario: Scenario | str, *args, **kwargs):
    """Run a scenario over grids and/or Monte-Carlo samples of its keys and return an
    :class:`xarray.Dataset`; see :func:`oscadapt.sweeps.sweep`."""
    from .sweeps import sweep as _sweep

    return _sweep(scenario, *args, **kwargs)


from . import analysis  # noqa: E402  (describing functions, limit cycles: oa.analysis)

__all__ = [
    "Claim", "ClosedLoop", "DivergenceWarning", "ENGINES", "OscadaptError", "ParameterError",
    "Scenario", "ScenarioError", "Schedule", "Segment", "SimulationError", "SolverOptions",
    "Trajectory", "load_scenario", "paper_ids", "simulate", "simulate_many", "simulate_reference",
    "sweep", "analysis",
]
__version__ = "0.1.0"
