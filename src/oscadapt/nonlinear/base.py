"""The hybrid-element protocol shared by every non-linearity of the catalogue.

A non-linearity maps an input signal ``v`` to an output ``w``. Hybrid ones (kinks, switches,
memory) are described, not simulated, here: each declares

* its discrete **modes** (integers),
* per mode a **smooth map** ``output(mode, v, memory)``, and
* per mode its **guards**: switching surfaces ``g(v, vdot, memory) = 0`` crossed in a given
  direction, the mode entered and, for elements with memory, the value latched on entry.

The engines read these declarations, locate each crossing inside an integration step and
restart there, so the smooth maps are only ever integrated where they are smooth. The memory
(``memory``, a float latched at switches) and the mode are part of the closed loop's state, never
hidden mutable state of the element: elements are immutable.

Elements whose switch is a sign (an ideal relay, ``v - h sign(v')``, the ``sgn`` of the
stick-slip friction) can be reached from both sides at once; they declare ``slides = True`` and
a sliding mode :data:`SLIDE` whose output takes the Filippov equivalent unit value ``alpha`` in
[-1, 1] (passed as ``memory``) that the engine computes to keep the trajectory on the surface.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, ClassVar

import numpy as np

#: The sliding mode of elements with ``slides = True``.
SLIDE = 0


@dataclass(frozen=True)
class Guard:
    """A switching surface ``surface(v, vdot, memory) = 0`` left by crossing it in ``direction``.

    Parameters
    ----------
    surface
        The guard function of the input value, its rate and the element's memory.
    direction
        ``+1`` when the guard fires as ``surface`` rises through zero, ``-1`` as it falls.
    target
        The mode entered.
    latch
        For elements with memory, the memory entered with ``target``, from ``(v, vdot, memory)``
        at the crossing; ``None`` keeps the memory.
    on_rate
        True when the surface is a function of the input's rate ``vdot`` (engines must then
        evaluate the closed loop's derivative to evaluate the guard).
    """

    surface: Callable[[float, float, float], float]
    direction: int
    target: int
    latch: Callable[[float, float, float], float] | None = None
    on_rate: bool = False


class HybridElement:
    """Base class of the catalogue: a (possibly hybrid, possibly memory-carrying) static map.

    Subclasses set :attr:`modes`, implement :meth:`output`, :meth:`guards` and
    :meth:`initial_state`; memoryless ones also implement :meth:`mode_of`.
    """

    #: The discrete modes; a smooth element has the single mode 0.
    modes: ClassVar[tuple[int, ...]] = (0,)
    #: True when the output depends on the past of the input (relay with hysteresis, play).
    has_memory: ClassVar[bool] = False
    #: True when the element switches on a sign that can be reached from both sides (sliding).
    slides: ClassVar[bool] = False
    #: True when a guard or the sliding surface depends on the input's rate.
    uses_rate: ClassVar[bool] = False

    # -- the per-mode description -----------------------------------------------------------
    def output(self, mode: int, v: float, memory: float) -> float:
        """The smooth map of ``mode`` at input ``v``."""
        raise NotImplementedError

    def guards(self, mode: int) -> tuple[Guard, ...]:
        """The switching surfaces that leave ``mode`` (none for a smooth element)."""
        return ()

    def mode_of(self, v: float, vdot: float = 0.0) -> int:
        """The mode at input ``v`` of a memoryless element."""
        return 0

    def initial_state(self, v: float, vdot: float = 0.0) -> tuple[int, float]:
        """The mode and memory at the start of a simulation with input ``v`` and rate ``vdot``."""
        return self.mode_of(v, vdot), 0.0

    def reconcile(self, mode: int, memory: float, v: float, vdot: float) -> tuple[int, float]:
        """The state after the element's parameters change at a scheduled time.

        Memoryless elements recompute their mode from the input; elements with memory keep it.
        """
        if self.has_memory or (self.slides and mode == SLIDE):
            return mode, memory
        return self.initial_state(v, vdot)

    # -- sliding (only for ``slides = True``) ------------------------------------------------
    def switching_value(self, v: float, vdot: float) -> float:
        """The quantity whose sign the element switches on (``v``, or ``vdot`` for rate signs)."""
        return v

    # -- evaluation outside a simulation -----------------------------------------------------
    def __call__(self, v):
        """The static map, vectorised over ``v`` (memoryless elements only)."""
        if self.has_memory:
            raise TypeError(f"{type(self).__name__} has memory: use respond(v) on a sequence")
        arr = np.asarray(v, dtype=float)
        out = np.array([self.output(self.mode_of(x), x, 0.0) for x in arr.ravel()])
        return out.reshape(arr.shape) if arr.ndim else float(out[0])

    def respond(self, v, t=None) -> np.ndarray:
        """The output for a sampled input sequence, walking the modes through the guards.

        The input is taken as piecewise linear between samples (``t`` defaults to 0, 1, 2, ...),
        so its rate is the backward difference. A value guard that changes sign between two
        samples fires at the linearly interpolated crossing; a rate guard fires at the earlier
        sample, where the slope changed. This is the same mode logic the engines use, and the
        way to drive an element from a sampled (real-time) loop.
        """
        v = np.asarray(v, dtype=float)
        t = np.arange(v.size, dtype=float) if t is None else np.asarray(t, dtype=float)
        out = np.empty_like(v)
        vdot_prev = (v[1] - v[0]) / (t[1] - t[0]) if v.size > 1 else 0.0
        mode, memory = self.initial_state(v[0], vdot_prev)
        if self.slides and mode == SLIDE:
            memory = 0.0
        out[0] = self.output(mode, v[0], memory)
        for k in range(1, v.size):
            vdot = (v[k] - v[k - 1]) / (t[k] - t[k - 1])
            for _ in range(len(self.modes) + 1):
                fired = self._first_crossing(mode, memory, v[k - 1], vdot_prev, v[k], vdot)
                if fired is None:
                    break
                guard, v_cross, vdot_cross = fired
                if guard.latch is not None:
                    memory = guard.latch(v_cross, vdot_cross, memory)
                mode = guard.target
            out[k] = self.output(mode, v[k], memory)
            vdot_prev = vdot
        return out

    def _first_crossing(self, mode, memory, v0, vdot0, v1, vdot1):
        for guard in self.guards(mode):
            g0 = guard.surface(v0, vdot0, memory)
            g1 = guard.surface(v1, vdot1, memory)
            crossed = (g0 < 0 <= g1) if guard.direction > 0 else (g0 > 0 >= g1)
            if not crossed:
                continue
            if guard.on_rate:
                return guard, v0, vdot0
            theta = g0 / (g0 - g1)
            return guard, v0 + theta * (v1 - v0), vdot1
        return None

    # -- description -------------------------------------------------------------------------
    @property
    def kind(self) -> str:
        """The name of the element in scenario files."""
        return KIND_OF[type(self)]


#: Scenario-file name of each element class; filled by :func:`register`.
KIND_OF: dict[type, str] = {}
#: Element class of each scenario-file name.
CATALOGUE: dict[str, type] = {}


def register(kind: str):
    """Class decorator that enters an element in the catalogue under ``kind``."""

    def deco(cls):
        KIND_OF[cls] = kind
        CATALOGUE[kind] = cls
        return cls

    return deco
