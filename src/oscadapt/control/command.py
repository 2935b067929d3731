"""Commands r_des(t) for step and time-varying command following, (25)-(26) and (33).

A command declares ``level(t, k, *params)``: the k-th time derivative of r_des at t, in numba's
subset of Python (see :mod:`oscadapt.parts`); both engines call it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from numba.extending import register_jitable

from ..parts import Part, param


@register_jitable
def sine_derivative(omega, arg, k):
    """The k-th time derivative of sin(omega t + phase) at arg = omega t + phase."""
    quarter = k % 4
    if quarter == 0:
        wave = math.sin(arg)
    elif quarter == 1:
        wave = math.cos(arg)
    elif quarter == 2:
        wave = -math.sin(arg)
    else:
        wave = -math.cos(arg)
    return omega ** k * wave


@dataclass(frozen=True)
class Command(Part):
    """Base of the commands: :meth:`derivatives` from the declared ``level``."""

    @staticmethod
    def level(t, k, *params):
        raise NotImplementedError

    def derivatives(self, t: float, order: int = 2) -> tuple[float, ...]:
        """(r_des, r_des', ..., r_des^(order)) at t."""
        return tuple(float(self.call("level", float(t), k)) for k in range(order + 1))


@dataclass(frozen=True)
class Constant(Command):
    """r_des = value (a step when an event changes ``value``)."""

    value: float = param(0.0, doc="the commanded position")

    @staticmethod
    def level(t, k, value):
        return value if k == 0 else 0.0


@dataclass(frozen=True)
class Sine(Command):
    """r_des = offset + amplitude sin(omega t + phase)."""

    amplitude: float = param(1.0, doc="the amplitude")
    omega: float = param(1.0, doc="the angular frequency")
    phase: float = param(0.0, doc="the phase at t = 0")
    offset: float = param(0.0, doc="the mean value")

    @staticmethod
    def level(t, k, amplitude, omega, phase, offset):
        out = amplitude * sine_derivative(omega, omega * t + phase, k)
        return out + offset if k == 0 else out


COMMANDS = {"constant": Constant, "sine": Sine}
