"""The oscillator family m r'' + g(r) r' + f(r) = b f_in(u) of sections 4, 5 and 7."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import ParameterError, check_real
from ..nonlinear import HybridElement, Identity
from .base import Slot


@dataclass(frozen=True)
class LinearDamping:
    """Viscous damping force c r'."""

    c: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "c", check_real("c", self.c))

    def force(self, r: float, rdot: float) -> float:
        return self.c * rdot


@dataclass(frozen=True)
class VanDerPolDamping:
    """Van der Pol damping g(r) r' with g(r) = -eps (1 - r^2).

    The sign is the classical one, with an attracting limit cycle of amplitude about 2; the
    paper's eq. (32) prints g = +eps (1 - r^2), which contradicts its Figs. 8 and 9
    (see docs/assumptions.md).
    """

    eps: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "eps", check_real("eps", self.eps, positive=True))

    def force(self, r: float, rdot: float) -> float:
        return -self.eps * (1.0 - r * r) * rdot


DAMPING = {"linear": LinearDamping, "vanderpol": VanDerPolDamping}


@dataclass(frozen=True)
class Oscillator:
    """m r'' + damping(r, r') + stiffness(r) = b input_map(u).

    Parameters
    ----------
    stiffness
        A catalogue element of r (linear, cubic, deadzone, relay with hysteresis, ...).
    damping
        :class:`LinearDamping` or :class:`VanDerPolDamping`.
    input_map
        A catalogue element of u (identity, deadzone, relay, odd quadratic, ...).
    b
        The input coefficient (non-zero; the controller knows only its sign).
    mass
        m > 0.
    """

    stiffness: HybridElement
    damping: LinearDamping | VanDerPolDamping = field(default_factory=LinearDamping)
    input_map: HybridElement = field(default_factory=Identity)
    b: float = 1.0
    mass: float = 1.0

    state_names = ("r", "rdot")

    def __post_init__(self):
        object.__setattr__(self, "b", check_real("b", self.b, nonzero=True))
        object.__setattr__(self, "mass", check_real("mass", self.mass, positive=True))
        for name in ("stiffness", "input_map"):
            if not isinstance(getattr(self, name), HybridElement):
                raise ParameterError(name, getattr(self, name), "a catalogue element")
        object.__setattr__(self, "slots", (Slot("stiffness", self.stiffness, "r"),
                                           Slot("input", self.input_map, "u")))

    def slot_values(self, y, u):
        return [y[0], u]

    def slot_rates(self, y, dy, u, udot):
        return [y[1], udot]

    def derivative(self, y, u, w):
        r, rdot = y[0], y[1]
        accel = (self.b * w[1] - self.damping.force(r, rdot) - w[0]) / self.mass
        return [rdot, accel]

    def outputs(self, y, u, w):
        return {"f_u": w[1]}

    def static_force(self, r: float) -> float:
        """f(r) for a memoryless stiffness: what b u must balance at rest at r."""
        return float(self.stiffness(r))
