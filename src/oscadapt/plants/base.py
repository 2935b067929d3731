"""What a plant of the oscillator family declares, once, for both engines.

A :class:`SlotPlant` is a second-order plant in r (its first two states are r and r'), with
optional internal states, driven by a scalar input u, with catalogue elements acting in its
:class:`Slot`\\ s. Besides its parameters (:func:`oscadapt.parts.param` fields) it declares, as
static methods in numba's subset of Python, its parameters by name last:

``inputs(y, u, v, *params)``
    Writes each slot's input into ``v``.
``input_rates(y, dy, u, udot, vd, *params)``
    Writes each slot's input rate along the flow into ``vd``.
``field(y, u, w, aux, dy, *params)``
    Writes the plant's state derivative, given the slots' outputs ``w`` and the values ``aux``
    of its :meth:`~SlotPlant.subparts` (each a part with ``law(y, *params)``, e.g. a damping).
``extras(y, u, w, aux, out, *params)``
    Writes the named outputs :attr:`~SlotPlant.extra_names` (f_u, zeta, F_f, ...).

The methods below give the reference engine its view of the plant from that declaration; the
compiled engine calls the same static methods (:mod:`oscadapt.sim.loopcode`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..nonlinear import HybridElement
from ..parts import Part


@dataclass(frozen=True)
class Slot:
    """A place in a plant where a catalogue element acts.

    ``source`` names the element's input: ``"r"`` (the position), ``"u"`` (the control input)
    or a plant-internal signal the plant computes in its declared ``inputs``.
    """

    name: str
    element: HybridElement
    source: str


@dataclass(frozen=True)
class SlotPlant(Part):
    """Base of the oscillator-family plants (see the module docstring)."""

    state_names: ClassVar[tuple[str, ...]] = ("r", "rdot")
    extra_names: ClassVar[tuple[str, ...]] = ()

    def subparts(self) -> tuple[Part, ...]:
        """Parts whose ``law(y, *params)`` values the plant's field takes as ``aux``."""
        return ()

    def _aux(self, y) -> np.ndarray:
        y = np.asarray(y, dtype=float)
        return np.array([sp.call("law", y) for sp in self.subparts()], dtype=float)

    def slot_values(self, y, u) -> list[float]:
        """The input of each slot's element."""
        v = np.zeros(len(self.slots))
        self.call("inputs", np.asarray(y, dtype=float), float(u), v)
        return v.tolist()

    def slot_rates(self, y, dy, u, udot) -> list[float]:
        """The rate of each slot's input."""
        vd = np.zeros(len(self.slots))
        self.call("input_rates", np.asarray(y, dtype=float), np.asarray(dy, dtype=float),
                  float(u), float(udot), vd)
        return vd.tolist()

    def derivative(self, y, u, w) -> list[float]:
        """The plant's state derivative given the slots' outputs ``w``."""
        y = np.asarray(y, dtype=float)
        dy = np.zeros(len(self.state_names))
        self.call("field", y, float(u), np.asarray(w, dtype=float), self._aux(y), dy)
        return dy.tolist()

    def outputs(self, y, u, w) -> dict[str, float]:
        """Named algebraic outputs beyond the states (f_u, zeta, ...)."""
        y = np.asarray(y, dtype=float)
        out = np.zeros(len(self.extra_names))
        self.call("extras", y, float(u), np.asarray(w, dtype=float), self._aux(y), out)
        return dict(zip(self.extra_names, out.tolist()))

    def static_force(self, r: float) -> float:
        """The force the input must supply to hold the plant at rest at r (for claims)."""
        return 0.0
