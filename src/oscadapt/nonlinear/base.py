"""The hybrid-element protocol: how a catalogue element is declared, once, for both engines.

A non-linearity maps an input signal ``v`` to an output ``w``. Hybrid ones (kinks, switches,
memory) are *declared*, not simulated, here. An element class is a frozen dataclass whose fields
are its parameters (:func:`oscadapt.parts.param`) and whose static methods, in the subset of
Python that numba compiles, say everything the engines need. Each takes the element's
parameters by name as its last arguments (scalars as floats, vectors as flat arrays):

``map(mode, mem, z, v, *params) -> w``
    The smooth map of the discrete ``mode`` at input ``v``, given the memory values ``mem`` (a
    float array, latched at switches) and the internal states ``z`` (integrated, e.g. Bouc-Wen).
``start(v, vd, mem, *params) -> mode``
    The mode at the start of a simulation with input ``v`` and rate ``vd``; writes ``mem``.
``switch(mode, j, *params) -> (direction, target, on_rate)``
    Guard ``j`` of ``mode`` (``j < guard_count()``): the direction of the crossing that fires
    it (+1 rising, -1 falling, 0: ``mode`` has no guard ``j``), the mode entered, and whether
    its surface depends on the input's rate.
``surface(mode, j, mem, z, v, vd, *params) -> g``
    The value of guard ``j``'s switching surface (zero on the surface).
``latch(mode, j, mem, z, v, vd, *params)``
    Writes the memory entered when guard ``j`` fires (elements with memory only).
``rates(mode, mem, z, v, vd, dz, *params)``
    Writes the rates of the internal states (elements with internal states only).

The engines locate each crossing inside an integration step and restart there, so the smooth
maps are only ever integrated where they are smooth. Mode, memory and internal states are part
of the closed loop's state, never hidden mutable state of the element: elements are immutable.

Elements whose switch is a sign (an ideal relay, ``v - h sign(v')``, the ``sgn`` of the
stick-slip friction) can be reached from both sides at once; they declare ``slides = True`` and
a sliding mode :data:`SLIDE` whose output takes the Filippov equivalent unit value ``alpha`` in
[-1, 1] (``mem[0]``) that the engine computes to keep the trajectory on the surface.

The reference-engine methods below (:meth:`HybridElement.output`, :meth:`~HybridElement.guards`,
:meth:`~HybridElement.initial_state`, :meth:`~HybridElement.respond`, ...) are derived from the
declaration; the compiled engine calls the same static methods (:mod:`oscadapt.sim.loopcode`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, ClassVar

import numpy as np

from ..hybrid import SLIDE
from ..parts import Part


@dataclass(frozen=True)
class Guard:
    """A switching surface ``surface(v, vdot, memory, z) = 0`` left by crossing it in ``direction``.

    Parameters
    ----------
    surface
        The guard function of the input value, its rate, the element's memory and internal states.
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

    surface: Callable[..., float]
    direction: int
    target: int
    latch: Callable[..., object] | None = None
    on_rate: bool = False
    #: The mode the guard leaves, and its index ``j`` there (``switch(mode, j)``).
    mode: int = 0
    index: int = 0


@dataclass(frozen=True)
class HybridElement(Part):
    """Base class of the catalogue: a (possibly hybrid, memory- or state-carrying) map.

    Subclasses declare :attr:`modes` and the static methods of the module docstring; the
    defaults here describe a smooth, memoryless element with one mode.
    """

    #: The discrete modes; a smooth element has the single mode 0.
    modes: ClassVar[tuple[int, ...]] = (0,)
    #: True when the output depends on the past of the input (relay with hysteresis, play).
    has_memory: ClassVar[bool] = False
    #: True when the element switches on a sign that can be reached from both sides (sliding).
    slides: ClassVar[bool] = False
    #: True when a guard or the sliding surface depends on the input's rate.
    uses_rate: ClassVar[bool] = False
    #: The most guards any mode has (see :meth:`guard_count`).
    n_guards: ClassVar[int] = 0

    # -- the declaration (static, numba-compilable; parameters by name last) -----------------
    @staticmethod
    def map(mode, mem, z, v, *params):
        raise NotImplementedError

    @staticmethod
    def start(v, vd, mem, *params):
        return 0

    @staticmethod
    def switch(mode, j, *params):
        return 0, mode, False

    @staticmethod
    def surface(mode, j, mem, z, v, vd, *params):
        return 0.0

    @staticmethod
    def latch(mode, j, mem, z, v, vd, *params):
        return None

    @staticmethod
    def rates(mode, mem, z, v, vd, dz, *params):
        return None

    # -- sizes (from parameter values; part of the compiled loop's structure) ---------------
    def guard_count(self) -> int:
        """How many guard indices ``j`` :meth:`switch` takes (the most any mode has)."""
        return self.n_guards

    def memory_size(self) -> int:
        """How many memory values the element latches (at least 1: sliding uses ``mem[0]``)."""
        return 1

    def state_names(self) -> tuple[str, ...]:
        """Names of the internal states integrated with the loop (none by default)."""
        return ()

    def provisional_mode(self) -> int:
        """A mode to evaluate the loop in before the element's initial state is known."""
        return 1 if self.slides else self.modes[0]

    def declares(self, name: str) -> bool:
        """True when the element's class declares the static method ``name`` itself."""
        return getattr(type(self), name) is not getattr(HybridElement, name)

    # -- the reference engine's view, derived from the declaration ---------------------------
    def memory_array(self, memory) -> np.ndarray:
        """The memory as the declared functions take it (a float array)."""
        if isinstance(memory, float) and self.memory_size() == 1:
            return np.array((memory,))
        mem = np.zeros(self.memory_size())
        given = np.atleast_1d(np.asarray(memory, dtype=float)).ravel()
        mem[:min(given.size, mem.size)] = given[:mem.size]
        return mem

    def memory_value(self, mem: np.ndarray):
        """The memory as the reference engine keeps it: a float, or a tuple for several."""
        return float(mem[0]) if mem.size == 1 else tuple(float(x) for x in mem)

    def output(self, mode: int, v: float, memory, z=()) -> float:
        """The smooth map of ``mode`` at input ``v``."""
        return float(self.call("map", int(mode), self.memory_array(memory),
                               np.asarray(z, dtype=float), float(v)))

    def guards(self, mode: int) -> tuple[Guard, ...]:
        """The switching surfaces that leave ``mode`` (made once per element and mode)."""
        cache = self.__dict__.setdefault("_guards", {})
        mode = int(mode)
        if mode not in cache:
            cache[mode] = self._make_guards(mode)
        return cache[mode]

    def _make_guards(self, mode: int) -> tuple[Guard, ...]:
        out = []
        for j in range(self.guard_count()):
            direction, target, on_rate = self.call("switch", int(mode), j)
            if direction == 0:
                continue

            def surface(v, vd, memory, z=(), j=j):
                return float(self.call("surface", int(mode), j, self.memory_array(memory),
                                       np.asarray(z, dtype=float), float(v), float(vd)))

            latch = None
            if self.has_memory and self.declares("latch"):
                def latch(v, vd, memory, z=(), j=j):
                    mem = self.memory_array(memory)
                    self.call("latch", int(mode), j, mem, np.asarray(z, dtype=float), float(v),
                              float(vd))
                    return self.memory_value(mem)
            out.append(Guard(surface, int(direction), int(target), latch, bool(on_rate), mode, j))
        return tuple(out)

    def initial_state(self, v: float, vdot: float = 0.0) -> tuple[int, object]:
        """The mode and memory at the start of a simulation with input ``v`` and rate ``vdot``."""
        mem = np.zeros(self.memory_size())
        mode = self.call("start", float(v), float(vdot), mem) if self.declares("start") else 0
        return int(mode), self.memory_value(mem)

    def mode_of(self, v: float, vdot: float = 0.0) -> int:
        """The mode at input ``v`` of a memoryless element."""
        return self.initial_state(v, vdot)[0]

    def switching_value(self, v: float, vdot: float) -> float:
        """The quantity whose sign a sliding element switches on (``v``, or ``vdot``)."""
        return vdot if self.uses_rate else v

    def state_rates(self, mode: int, memory, z, v: float, vdot: float) -> np.ndarray:
        """The internal states' rates (empty for elements without internal states)."""
        dz = np.zeros(len(self.state_names()))
        if dz.size:
            self.call("rates", int(mode), self.memory_array(memory), np.asarray(z, dtype=float),
                      float(v), float(vdot), dz)
        return dz

    # -- evaluation outside a simulation -----------------------------------------------------
    def __call__(self, v):
        """The static map, vectorised over ``v`` (memoryless elements only)."""
        if self.has_memory or self.state_names():
            raise TypeError(f"{type(self).__name__} has memory: use respond(v) on a sequence")
        arr = np.asarray(v, dtype=float)
        out = np.array([self.output(self.mode_of(x), x, 0.0) for x in arr.ravel()])
        return out.reshape(arr.shape) if arr.ndim else float(out[0])

    def respond(self, v, t=None) -> np.ndarray:
        """The output for a sampled input sequence, walking the modes through the guards.

        The input is taken as piecewise linear between samples (``t`` defaults to 0, 1, 2, ...),
        so its rate is the backward difference. A value guard that changes sign between two
        samples fires at the linearly interpolated crossing; a rate guard fires at the earlier
        sample, where the slope changed. Internal states advance by the explicit Euler rule
        (exact for rate-independent laws sampled finely). This is the same mode logic the
        engines use, and the way to drive an element from a sampled (real-time) loop.
        """
        v = np.asarray(v, dtype=float)
        t = np.arange(v.size, dtype=float) if t is None else np.asarray(t, dtype=float)
        out = np.empty_like(v)
        z = np.zeros(len(self.state_names()))
        vdot_prev = (v[1] - v[0]) / (t[1] - t[0]) if v.size > 1 else 0.0
        mode, memory = self.initial_state(v[0], vdot_prev)
        if self.slides and mode == SLIDE:
            memory = 0.0
        out[0] = self.output(mode, v[0], memory, z)
        for k in range(1, v.size):
            vdot = (v[k] - v[k - 1]) / (t[k] - t[k - 1])
            for _ in range(self.guard_count() + 2):
                fired = self._first_crossing(mode, memory, z, v[k - 1], vdot_prev, v[k], vdot)
                if fired is None:
                    break
                guard, v_cross, vdot_cross = fired
                if guard.latch is not None:
                    memory = guard.latch(v_cross, vdot_cross, memory, z)
                mode = guard.target
            if z.size:
                z = z + (t[k] - t[k - 1]) * self.state_rates(mode, memory, z, v[k - 1], vdot)
            out[k] = self.output(mode, v[k], memory, z)
            vdot_prev = vdot
        return out

    def _first_crossing(self, mode, memory, z, v0, vdot0, v1, vdot1):
        for guard in self.guards(mode):
            g0 = guard.surface(v0, vdot0, memory, z)
            g1 = guard.surface(v1, vdot1, memory, z)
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
        known = CATALOGUE.get(kind)
        if known is not None and (known.__module__, known.__qualname__) != (cls.__module__, cls.__qualname__):
            raise TypeError(f"the catalogue kind {kind!r} is {known.__module__}.{known.__qualname__} "
                            f"already: register {cls.__qualname__} under another name")
        KIND_OF[cls] = kind
        CATALOGUE[kind] = cls
        return cls

    return deco
