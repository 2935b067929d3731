"""The non-linearity catalogue: stiffness laws and input maps of the paper and their relatives.

Each element is an immutable dataclass whose fields are its parameters (validated on
construction, with errors that name the parameter) and which declares its modes, guards and
per-mode smooth maps (see :mod:`oscadapt.nonlinear.base`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError, check_real
from .base import SLIDE, Guard, HybridElement, register


def _sign(v: float) -> float:
    return 1.0 if v >= 0 else -1.0


# --------------------------------------------------------------------------------------------
# smooth maps
# --------------------------------------------------------------------------------------------
@register("identity")
@dataclass(frozen=True)
class Identity(HybridElement):
    """f(v) = v."""

    def output(self, mode, v, memory):
        return v

    def __call__(self, v):
        return np.asarray(v, dtype=float) * 1.0 if np.ndim(v) else float(v)


@register("linear")
@dataclass(frozen=True)
class Linear(HybridElement):
    """f(v) = k v (a linear spring)."""

    k: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "k", check_real("k", self.k))

    def output(self, mode, v, memory):
        return self.k * v

    def __call__(self, v):
        return self.k * np.asarray(v, dtype=float) if np.ndim(v) else self.k * float(v)


@register("cubic")
@dataclass(frozen=True)
class Cubic(HybridElement):
    """f(v) = k1 v + k3 v^3: the hardening (k3 > 0) or softening (k3 < 0) spring of eq. (29)."""

    k1: float = 1.0
    k3: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "k1", check_real("k1", self.k1))
        object.__setattr__(self, "k3", check_real("k3", self.k3))

    def output(self, mode, v, memory):
        return self.k1 * v + self.k3 * v * v * v

    def __call__(self, v):
        v = np.asarray(v, dtype=float)
        out = self.k1 * v + self.k3 * v**3
        return out if out.ndim else float(out)


# --------------------------------------------------------------------------------------------
# memoryless, piecewise smooth
# --------------------------------------------------------------------------------------------
@register("deadzone")
@dataclass(frozen=True)
class Deadzone(HybridElement):
    """The deadzone of Fig. 2: v - e2 above e2, 0 on [e1, e2], v - e1 below e1 (e1 < 0 < e2).

    Modes: -1 below the zone, 0 inside, +1 above.
    """

    e1: float = -0.5
    e2: float = 0.5
    modes = (-1, 0, 1)

    def __post_init__(self):
        e1 = check_real("e1", self.e1)
        e2 = check_real("e2", self.e2)
        if not e1 < 0:
            raise ParameterError("e1", e1, "a number < 0 (the zone's lower edge)")
        if not e2 > 0:
            raise ParameterError("e2", e2, "a number > 0 (the zone's upper edge)")
        object.__setattr__(self, "e1", e1)
        object.__setattr__(self, "e2", e2)

    def output(self, mode, v, memory):
        if mode > 0:
            return v - self.e2
        if mode < 0:
            return v - self.e1
        return 0.0

    def mode_of(self, v, vdot=0.0):
        return 1 if v > self.e2 else (-1 if v < self.e1 else 0)

    def guards(self, mode):
        e1, e2 = self.e1, self.e2
        if mode == 0:
            return (Guard(lambda v, vd, m: v - e2, +1, 1), Guard(lambda v, vd, m: v - e1, -1, -1))
        if mode > 0:
            return (Guard(lambda v, vd, m: v - e2, -1, 0),)
        return (Guard(lambda v, vd, m: v - e1, +1, 0),)


@register("saturation")
@dataclass(frozen=True)
class Saturation(HybridElement):
    """sat_limit(v) of eq. (41): v clipped to [-limit, limit]. Modes -1, 0 (linear), +1."""

    limit: float = 1.0
    modes = (-1, 0, 1)

    def __post_init__(self):
        object.__setattr__(self, "limit", check_real("limit", self.limit, positive=True))

    def output(self, mode, v, memory):
        return v if mode == 0 else mode * self.limit

    def mode_of(self, v, vdot=0.0):
        return 1 if v >= self.limit else (-1 if v <= -self.limit else 0)

    def guards(self, mode):
        a = self.limit
        if mode == 0:
            return (Guard(lambda v, vd, m: v - a, +1, 1), Guard(lambda v, vd, m: v + a, -1, -1))
        if mode > 0:
            return (Guard(lambda v, vd, m: v - a, -1, 0),)
        return (Guard(lambda v, vd, m: v + a, +1, 0),)


@register("odd_quadratic")
@dataclass(frozen=True)
class OddQuadratic(HybridElement):
    """f(v) = sign(v) v^2 (Fig. 16). C^1 at 0; modes -1 and +1 split the second-derivative kink."""

    modes = (-1, 1)

    def output(self, mode, v, memory):
        return mode * v * v

    def mode_of(self, v, vdot=0.0):
        return 1 if v >= 0 else -1

    def guards(self, mode):
        return (Guard(lambda v, vd, m: v, -mode, -mode),)


# --------------------------------------------------------------------------------------------
# sign switches that can slide
# --------------------------------------------------------------------------------------------
class _SignSwitch(HybridElement):
    """Common part of the elements that switch on a sign and may slide on it (modes -1, 0, +1)."""

    modes = (-1, SLIDE, 1)
    slides = True

    def unit(self, mode: int, memory: float) -> float:
        """The sign's value: ``mode`` in -1/+1, the equivalent value ``memory`` when sliding."""
        return memory if mode == SLIDE else float(mode)

    def mode_of(self, v, vdot=0.0):
        return int(_sign(self.switching_value(v, vdot)))

    def guards(self, mode):
        if mode == SLIDE:
            return ()  # the engine leaves a sliding motion when alpha reaches -1 or +1
        rate = self.uses_rate
        surface = (lambda v, vd, m: vd) if rate else (lambda v, vd, m: v)
        return (Guard(surface, -mode, -mode, on_rate=rate),)


@register("ideal_relay")
@dataclass(frozen=True)
class IdealRelay(_SignSwitch):
    """M sign(v). Reached from both sides it slides (Filippov); the paper's Fig. 4 is not this."""

    M: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "M", check_real("M", self.M, positive=True))

    def output(self, mode, v, memory):
        return self.M * self.unit(mode, memory)


@register("rate_sign")
@dataclass(frozen=True)
class RateSign(_SignSwitch):
    """f(v) = v - h sign(v'): a linear map with a Coulomb-like step on the input's rate."""

    h: float = 1.0
    uses_rate = True

    def __post_init__(self):
        object.__setattr__(self, "h", check_real("h", self.h, positive=True))

    def switching_value(self, v, vdot):
        return vdot

    def output(self, mode, v, memory):
        return v - self.h * self.unit(mode, memory)


@register("sign")
@dataclass(frozen=True)
class Sign(_SignSwitch):
    """sgn(v) (the unit ideal relay), as in the dynamic friction (38)."""

    def output(self, mode, v, memory):
        return self.unit(mode, memory)


# --------------------------------------------------------------------------------------------
# elements with memory
# --------------------------------------------------------------------------------------------
class _HysteresisBase(HybridElement):
    """A unit relay with hysteresis of half-width ``delta``: modes -1 and +1."""

    modes = (-1, 1)
    has_memory = True
    delta: float

    def initial_state(self, v, vdot=0.0):
        if v > self.delta:
            return 1, 0.0
        if v < -self.delta:
            return -1, 0.0
        return int(_sign(v)), 0.0

    def guards(self, mode):
        d = self.delta
        if mode > 0:
            return (Guard(lambda v, vd, m: v + d, -1, -1),)
        return (Guard(lambda v, vd, m: v - d, +1, 1),)


@register("relay_hysteresis")
@dataclass(frozen=True)
class HysteresisRelay(_HysteresisBase):
    """The relay of Fig. 4: +M once v exceeds +delta, -M once it falls below -delta.

    Inside the band it keeps its previous value; it starts at M sign(v(0)) (+M at 0) there.
    """

    M: float = 1.0
    delta: float = 0.1

    def __post_init__(self):
        object.__setattr__(self, "M", check_real("M", self.M, positive=True))
        object.__setattr__(self, "delta", check_real("delta", self.delta, positive=True))

    def output(self, mode, v, memory):
        return self.M * mode


@register("linear_relay")
@dataclass(frozen=True)
class LinearPlusRelay(_HysteresisBase):
    """f(v) = v + h R_delta(v): the reading of Fig. 6's backlash/hysteresis that reproduces
    Figs. 7 and 15 (R_delta the unit relay with hysteresis)."""

    h: float = 1.0
    delta: float = 0.1

    def __post_init__(self):
        object.__setattr__(self, "h", check_real("h", self.h, positive=True))
        object.__setattr__(self, "delta", check_real("delta", self.delta, positive=True))

    def output(self, mode, v, memory):
        return v + self.h * mode


@register("play")
@dataclass(frozen=True)
class Play(HybridElement):
    """The backlash (play) operator of half-width h (python-control's friction_backlash).

    Modes: +1 engaged moving up (w = v - h), -1 engaged moving down (w = v + h), 0 free
    (w = memory, the output latched when the input turned).
    """

    h: float = 1.0
    modes = (-1, 0, 1)
    has_memory = True
    uses_rate = True

    def __post_init__(self):
        object.__setattr__(self, "h", check_real("h", self.h, positive=True))

    def output(self, mode, v, memory):
        if mode > 0:
            return v - self.h
        if mode < 0:
            return v + self.h
        return memory

    def initial_state(self, v, vdot=0.0):
        w = min(max(0.0, v - self.h), v + self.h)
        if w == v - self.h and vdot > 0:
            return 1, w
        if w == v + self.h and vdot < 0:
            return -1, w
        return 0, w

    def guards(self, mode):
        h = self.h
        if mode > 0:
            return (Guard(lambda v, vd, m: vd, -1, 0, latch=lambda v, vd, m: v - h, on_rate=True),)
        if mode < 0:
            return (Guard(lambda v, vd, m: vd, +1, 0, latch=lambda v, vd, m: v + h, on_rate=True),)
        return (Guard(lambda v, vd, m: v - m - h, +1, 1), Guard(lambda v, vd, m: v - m + h, -1, -1))


def make_element(kind: str, **params) -> HybridElement:
    """Build a catalogue element from its scenario-file ``kind`` and parameters."""
    from .base import CATALOGUE

    try:
        cls = CATALOGUE[kind]
    except KeyError:
        raise ParameterError("kind", kind, "one of " + ", ".join(sorted(CATALOGUE))) from None
    return cls(**params)


__all__ = [
    "Identity", "Linear", "Cubic", "Deadzone", "Saturation", "OddQuadratic", "IdealRelay",
    "RateSign", "Sign", "HysteresisRelay", "LinearPlusRelay", "Play", "make_element",
]
