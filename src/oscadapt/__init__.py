"""oscadapt: direct adaptive control of non-linear oscillators (Hong & Bernstein 2001).

    import oscadapt as oa
    sc = oa.load_scenario("hardening-spring").with_overrides({"controller.lambda3": 10.0})
    traj = oa.simulate(sc)
    traj.t, traj["r"], traj["K1"]
"""

from __future__ import annotations

from .errors import DivergenceWarning, OscadaptError, ParameterError, ScenarioError, SimulationError
from .scenarios import Claim, Scenario, load_scenario, paper_ids
from .sim import ClosedLoop, Schedule, Segment, SolverOptions, Trajectory, simulate_reference

ENGINES = ("reference",)


def simulate(scenario: Scenario | str, engine: str = "reference") -> Trajectory:
    """Simulate a scenario (or a scenario id / TOML path) and return its :class:`Trajectory`.

    A run that diverges returns the trajectory up to the divergence with
    ``status == "diverged"`` and a message, and emits a :class:`DivergenceWarning`.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if engine not in ENGINES:
        raise ParameterError("engine", engine, "one of " + ", ".join(ENGINES))
    return simulate_reference(scenario.schedule(), name=scenario.name)


__all__ = [
    "Claim", "ClosedLoop", "DivergenceWarning", "ENGINES", "OscadaptError", "ParameterError",
    "Scenario", "ScenarioError", "Schedule", "Segment", "SimulationError", "SolverOptions",
    "Trajectory", "load_scenario", "paper_ids", "simulate", "simulate_reference",
]
__version__ = "0.1.0"
