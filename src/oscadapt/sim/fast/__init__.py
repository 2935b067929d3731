"""The fast engine: a numba-compiled hybrid integrator for single runs and parallel batches.

``simulate_fast(schedule)`` runs one closed loop (:mod:`oscadapt.sim.fast.engine`);
``simulate_many(scenario, overrides)`` runs N variations of a scenario in parallel
(:mod:`oscadapt.sim.fast.batch`). Each loop structure's functions are generated from the
parts' declarations (:mod:`oscadapt.sim.loopcode`) and compiled by :mod:`.codegen`; the integrator that runs them is
:mod:`oscadapt.sim.fast.integrator`. numba's cache of both is read by :mod:`.numba_cache`, which
treats a corrupt entry as a miss.
"""

from ...jitable import register_helpers
from . import numba_cache

numba_cache.install()  # before the integrator is compiled or loaded (on import of .batch)
register_helpers()  # the declared methods' helpers, compiled into the code that calls them

from .batch import BatchSummary, simulate_many  # noqa: E402
from .engine import simulate_fast

__all__ = ["BatchSummary", "simulate_fast", "simulate_many"]
