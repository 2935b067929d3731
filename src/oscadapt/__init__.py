"""oscadapt: direct adaptive control of non-linear oscillators (Hong & Bernstein 2001).

    import oscadapt as oa
    sc = oa.load_scenario("hardening-spring").with_overrides({"controller.lambda3": 10.0})
    traj = oa.simulate(sc)                      # engine="reference" (scipy) or "fast" (numba)
    traj.t, traj["r"], traj["K1"]
"""

from __future__ import annotations

from .errors import DivergenceWarning, OscadaptError, ParameterError, ScenarioError, SimulationError
from .scenarios import Claim, Scenario, load_scenario, paper_ids
from .sim import ClosedLoop, Schedule, Segment, SolverOptions, Trajectory, simulate_reference

ENGINES = ("reference", "fast")


def simulate(scenario: Scenario | str, engine: str = "reference") -> Trajectory:
    """Simulate a scenario (or a scenario id / TOML path) and return its :class:`Trajectory`.

    A run that diverges returns the trajectory up to the divergence with
    ``status == "diverged"`` and a message, and emits a :class:`DivergenceWarning`.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if engine not in ENGINES:
        raise ParameterError("engine", engine, "one of " + ", ".join(ENGINES))
    if engine == "fast":
        from .sim.fast import simulate_fast

        return simulate_fast(scenario.schedule(), name=scenario.name)
    return simulate_reference(scenario.schedule(), name=scenario.name)


def simulate_many(scenario: Scenario | str, overrides, summary: bool = False):
    """Run N variations of a scenario in parallel with the fast engine.

    ``overrides`` maps dotted keys to arrays of equal length N; see
    :func:`oscadapt.sim.fast.simulate_many`.
    """
    from .sim.fast import simulate_many as _many

    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    return _many(scenario, overrides, summary=summary)


def sweep(scenario: Scenario | str, *args, **kwargs):
    """Run a scenario over grids and/or Monte-Carlo samples of its keys and return an
    :class:`xarray.Dataset`; see :func:`oscadapt.sweeps.sweep`."""
    from .sweeps import sweep as _sweep

    return _sweep(scenario, *args, **kwargs)


__all__ = [
    "Claim", "ClosedLoop", "DivergenceWarning", "ENGINES", "OscadaptError", "ParameterError",
    "Scenario", "ScenarioError", "Schedule", "Segment", "SimulationError", "SolverOptions",
    "Trajectory", "load_scenario", "paper_ids", "simulate", "simulate_many", "simulate_reference",
    "sweep",
]
__version__ = "0.1.0"
