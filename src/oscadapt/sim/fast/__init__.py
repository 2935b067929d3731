"""The fast engine: a numba-compiled hybrid integrator for single runs and parallel batches.

``simulate_fast(schedule)`` runs one closed loop; ``simulate_many(scenario, overrides)`` runs N
variations of a scenario in parallel (see :mod:`oscadapt.sim.fast.batch`).
"""

from .engine import simulate_fast

__all__ = ["simulate_fast"]
