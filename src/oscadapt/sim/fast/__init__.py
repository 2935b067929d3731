"""The fast engine: a numba-compiled hybrid integrator for single runs and parallel batches.

``simulate_fast(schedule)`` runs one closed loop (:mod:`oscadapt.sim.fast.engine`);
``simulate_many(scenario, overrides)`` runs N variations of a scenario in parallel
(:mod:`oscadapt.sim.fast.batch`). The kernel is :mod:`oscadapt.sim.fast.kernel`.
"""

from .batch import BatchSummary, simulate_many
from .engine import simulate_fast

__all__ = ["BatchSummary", "simulate_fast", "simulate_many"]
