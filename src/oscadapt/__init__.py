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

from .errors import (BudgetError, CacheWarning, DivergenceWarning, OscadaptError, ParameterError, ScenarioError,
                     SimulationError, SweepWarning, shown)
from .scenarios import Claim, Scenario, load_scenario, paper_ids
from .sim import ClosedLoop, Schedule, Segment, SolverOptions, Trajectory, simulate_reference
from .sim.trajectory import note_excursions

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
    :class:`OscadaptError` naming the key, before anything runs. Its ``diagnostics`` say how
    many switching excursions were shorter than the mean step (``short_excursions``,
    :func:`~oscadapt.sim.trajectory.note_excursions`): a result that can move by far more than
    ``solver.rtol``; compare a run at a tighter tolerance.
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
    note_excursions(traj)
    return traj


def _check_batch(overrides) -> dict[str, list]:
    """The override arrays of a batch as lists of Python numbers, their form checked before
    anything runs.

    ``overrides`` must map known dotted keys to non-empty arrays of N rows (lists, tuples or
    numpy arrays; numpy scalars are numbers): a row is a real number, or for an array-valued
    key (a matrix entry such as ``plant.A``) a nested list of them; all of one length N and
    one shape. Every run is then checked as a single run is, by the batch
    (:meth:`Scenario.check_runs`).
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
                if isinstance(x, int) and float(x) != x:
                    raise ParameterError(f"{key}[{k}]", x, "a number a float holds exactly "
                                         "(an integer of magnitude at most 2**53)")
        if n is not None and len(values) != n:
            raise ParameterError(key, f"an array of length {len(values)}",
                                 f"the length {n} of the other override arrays")
        n = len(values)
        try:
            np.asarray(values, dtype=float).reshape(n, -1)
        except ValueError:
            raise ParameterError(key, shown(values), "rows of one shape") from None
        arrays[key] = values
    return arrays


def simulate_many(scenario: Scenario | str, overrides, summary: bool = False):
    """Run N variations of a scenario in parallel with the fast engine.

    ``overrides`` maps dotted keys to arrays of equal length N (their form checked by
    :func:`_check_batch`, every run by :meth:`Scenario.check_runs`, before anything runs); see
    :func:`oscadapt.sim.fast.simulate_many`.
    """
    scenario = _scenario(scenario)
    if not isinstance(summary, bool):
        raise ParameterError("summary", summary, "True or False")
    arrays = _check_batch(overrides)
    from .sim.fast import simulate_many as _many

    return _many(scenario, arrays, summary=summary)


def sweep(scenario: Scenario | str, *args, **kwargs):
    """Run a scenario over grids and/or Monte-Carlo samples of its keys and return an
    :class:`xarray.Dataset`; see :func:`oscadapt.sweeps.sweep`."""
    from .sweeps import sweep as _sweep

    return _sweep(scenario, *args, **kwargs)


from . import analysis  # noqa: E402  (describing functions, limit cycles: oa.analysis)
from . import digital  # noqa: E402  (sampled-data controllers and their C code: oa.digital)

__all__ = [
    "CacheWarning", "Claim", "ClosedLoop", "DivergenceWarning", "ENGINES", "OscadaptError", "ParameterError",
    "Scenario", "ScenarioError", "Schedule", "Segment", "SimulationError", "SolverOptions",
    "SweepWarning", "Trajectory", "load_scenario", "paper_ids", "simulate", "simulate_many",
    "simulate_reference", "sweep", "analysis", "digital",
]
__version__ = "0.1.0"
