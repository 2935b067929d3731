"""Commands r_des(t) for step and time-varying command following, (25)-(26) and (33)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import check_real


@dataclass(frozen=True)
class Constant:
    """r_des = value (a step when an event changes ``value``)."""

    value: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "value", check_real("value", self.value))

    def derivatives(self, t: float, order: int = 2) -> tuple[float, ...]:
        """(r_des, r_des', ..., r_des^(order)) at t."""
        return (self.value,) + (0.0,) * order


@dataclass(frozen=True)
class Sine:
    """r_des = offset + amplitude sin(omega t + phase)."""

    amplitude: float = 1.0
    omega: float = 1.0
    phase: float = 0.0
    offset: float = 0.0

    def __post_init__(self):
        for name in ("amplitude", "omega", "phase", "offset"):
            object.__setattr__(self, name, check_real(name, getattr(self, name)))

    def derivatives(self, t: float, order: int = 2) -> tuple[float, ...]:
        """(r_des, r_des', ..., r_des^(order)) at t."""
        a, w = self.amplitude, self.omega
        s = math.sin(w * t + self.phase)
        c = math.cos(w * t + self.phase)
        if order == 2:  # the oscillators' hot path
            return (self.offset + a * s, a * w * c, -a * w * w * s)
        cycle = (s, c, -s, -c)
        return tuple((self.offset if k == 0 else 0.0) + a * w**k * cycle[k % 4] for k in range(order + 1))


COMMANDS = {"constant": Constant, "sine": Sine}
