"""The oscillator family m r'' + g(r) r' + f(r) = b f_in(u) of sections 4, 5 and 7."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import ParameterError
from ..nonlinear import HybridElement, Identity
from ..parts import Part, param
from .base import Slot, SlotPlant


@dataclass(frozen=True)
class LinearDamping(Part):
    """Viscous damping force c r'."""

    c: float = param(0.0, doc="the damping coefficient")

    @staticmethod
    def law(y, c):
        return c * y[1]

    def force(self, r: float, rdot: float) -> float:
        """The damping force at (r, r')."""
        return float(self.call("law", [r, rdot]))


@dataclass(frozen=True)
class VanDerPolDamping(Part):
    """Van der Pol damping g(r) r' with g(r) = -eps (1 - r^2).

    The sign is the classical one, with an attracting limit cycle of amplitude about 2; the
    paper's eq. (32) prints g = +eps (1 - r^2), which contradicts its Figs. 8 and 9
    (see docs/assumptions.md).
    """

    eps: float = param(1.0, "positive", doc="the Van der Pol parameter")

    @staticmethod
    def law(y, eps):
        return -eps * (1.0 - y[0] * y[0]) * y[1]

    def force(self, r: float, rdot: float) -> float:
        """The damping force at (r, r')."""
        return float(self.call("law", [r, rdot]))


DAMPING = {"linear": LinearDamping, "vanderpol": VanDerPolDamping}


@dataclass(frozen=True)
class Oscillator(SlotPlant):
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
    b: float = param(1.0, "nonzero", doc="the input coefficient")
    mass: float = param(1.0, "positive", doc="the mass m")

    extra_names = ("f_u",)

    def __post_init__(self):
        super().__post_init__()
        for name in ("stiffness", "input_map"):
            if not isinstance(getattr(self, name), HybridElement):
                raise ParameterError(name, getattr(self, name), "a catalogue element")
        if not isinstance(self.damping, tuple(DAMPING.values())):
            raise ParameterError("damping", self.damping, "a damping law: " + ", ".join(DAMPING))
        object.__setattr__(self, "slots", (Slot("stiffness", self.stiffness, "r"),
                                           Slot("input", self.input_map, "u")))

    def subparts(self):
        return (self.damping,)

    @staticmethod
    def inputs(y, u, v):
        v[0] = y[0]
        v[1] = u

    @staticmethod
    def input_rates(y, dy, u, udot, vd):
        vd[0] = y[1]
        vd[1] = udot

    @staticmethod
    def field(y, u, w, aux, dy, b, mass):
        dy[0] = y[1]
        dy[1] = (b * w[1] - aux[0] - w[0]) / mass

    @staticmethod
    def extras(y, u, w, aux, out):
        out[0] = w[1]

    def static_force(self, r: float) -> float:
        """f(r) for a memoryless stiffness: what b u must balance at rest at r."""
        return float(self.stiffness(r))
