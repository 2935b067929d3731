"""The fast engine: a numba-compiled hybrid integrator for single runs and parallel batches.

``simulate_fast(schedule)`` runs one closed loop (:mod:`oscadapt.sim.fast.engine`);
``simulate_many(scenario, overrides)`` runs N variations of a scenario in parallel
(:mod:`oscadapt.sim.fast.batch`). Each loop structure's functions are generated from the
parts' declarations (:mod:`oscadapt.sim.loopcode`) and compiled by :mod:`.codegen`; the integrator that runs them is
:mod:`oscadapt.sim.fast.integrator`. numba's cache of both is read by :mod:`.numba_cache`, which
treats a corrupt entry as a miss.

The integrator is compiled (or loaded from numba's cache) when the engine's entry points are
first named (``simulate_fast``, ``simulate_many``, ``BatchSummary``), not on import of this
package: a process may compile loop structures (:mod:`.codegen`) without it, as
:func:`oscadapt.reproduce.reproduce` does on a second core while the integrator compiles.
"""

from ...jitable import register_helpers
from . import numba_cache

numba_cache.install()  # before the integrator is compiled or loaded (on import of .batch)
register_helpers()  # the declared methods' helpers, compiled into the code that calls them

__all__ = ["BatchSummary", "simulate_fast", "simulate_many"]


def __getattr__(name: str) -> object:
    """The engine's entry points, imported (and the integrator compiled) on first use."""
    if name in ("BatchSummary", "simulate_many"):
        from . import batch

        return getattr(batch, name)
    if name == "simulate_fast":
        from .engine import simulate_fast

        return simulate_fast
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
