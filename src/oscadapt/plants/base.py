"""What a plant of the closed loop provides to the engines."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence

from ..nonlinear import HybridElement


@dataclass(frozen=True)
class Slot:
    """A place in a plant where a catalogue element acts.

    ``source`` names the element's input: ``"r"`` (the position), ``"u"`` (the control input)
    or a plant-internal signal the plant computes in :meth:`Plant.slot_values`.
    """

    name: str
    element: HybridElement
    source: str


class Plant(Protocol):
    """A second-order plant in r with optional internal states, driven by a scalar input u.

    Its first two states are r and r'. Element outputs ``w`` (one per slot, in slot order) are
    computed by the engine in the element's current mode and passed in, so the plant's own
    maps are smooth.
    """

    state_names: tuple[str, ...]
    slots: tuple[Slot, ...]

    def slot_values(self, y: Sequence[float], u: float) -> list[float]:
        """The input of each slot's element."""

    def slot_rates(self, y: Sequence[float], dy: Sequence[float], u: float, udot: float) -> list[float]:
        """The rate of each slot's input."""

    def derivative(self, y: Sequence[float], u: float, w: Sequence[float]) -> list[float]:
        """The plant's state derivative."""

    def outputs(self, y: Sequence[float], u: float, w: Sequence[float]) -> dict[str, float]:
        """Named algebraic outputs beyond the states (f_u, zeta, ...)."""

    def static_force(self, r: float) -> float:
        """The force the input must supply to hold the plant at rest at r (for claims)."""
