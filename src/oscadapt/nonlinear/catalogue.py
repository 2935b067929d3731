"""The non-linearity catalogue: stiffness laws and input maps of the paper and their relatives.

Each element is declared once (see :mod:`oscadapt.nonlinear.base`): its parameters as fields
with their checks, and its modes, guards, memory, internal states and per-mode smooth maps as
static methods in the subset of Python that numba compiles. Both engines run these same
methods. A declared method uses only its arguments, ``math`` and numpy; it calls no other
Python function (numba compiles each method on its own).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ParameterError
from ..parts import param
from .base import SLIDE, HybridElement, register


# --------------------------------------------------------------------------------------------
# smooth maps
# --------------------------------------------------------------------------------------------
@register("identity")
@dataclass(frozen=True)
class Identity(HybridElement):
    """f(v) = v."""

    @staticmethod
    def map(mode, mem, z, v):
        return v


@register("linear")
@dataclass(frozen=True)
class Linear(HybridElement):
    """f(v) = k v (a linear spring)."""

    k: float = param(1.0, doc="the slope")

    @staticmethod
    def map(mode, mem, z, v, k):
        return k * v


@register("cubic")
@dataclass(frozen=True)
class Cubic(HybridElement):
    """f(v) = k1 v + k3 v^3: the hardening (k3 > 0) or softening (k3 < 0) spring of eq. (29)."""

    k1: float = param(1.0, doc="the linear coefficient")
    k3: float = param(1.0, doc="the cubic coefficient")

    @staticmethod
    def map(mode, mem, z, v, k1, k3):
        return k1 * v + k3 * v * v * v


@register("tanh")
@dataclass(frozen=True)
class Tanh(HybridElement):
    """f(v) = k w tanh(v / w): a smooth saturating spring of slope k at 0 and limits +-k w."""

    k: float = param(1.0, doc="the slope at 0")
    w: float = param(1.0, "positive", doc="the width of the linear range")

    @staticmethod
    def map(mode, mem, z, v, k, w):
        return k * w * math.tanh(v / w)


# --------------------------------------------------------------------------------------------
# memoryless, piecewise smooth
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Band(HybridElement):
    """Common declaration of the memoryless elements with a band [lower, upper] between modes
    -1 (below), 0 (inside) and +1 (above): mode 0 has guard 0 up through the upper edge and
    guard 1 down through the lower edge; the outer modes have guard 0 back into the band."""

    modes = (-1, 0, 1)
    n_guards = 2

    @staticmethod
    def switch(mode, j):
        if mode == 0:
            return (1, 1, False) if j == 0 else (-1, -1, False)
        if j == 0:
            return -mode, 0, False
        return 0, mode, False


@register("deadzone")
@dataclass(frozen=True)
class Deadzone(_Band):
    """The deadzone of Fig. 2: v - e2 above e2, 0 on [e1, e2], v - e1 below e1 (e1 < 0 < e2).

    Modes: -1 below the zone, 0 inside, +1 above.
    """

    e1: float = param(-0.5, "negative", doc="the zone's lower edge")
    e2: float = param(0.5, "positive", doc="the zone's upper edge")

    @staticmethod
    def map(mode, mem, z, v, e1, e2):
        if mode > 0:
            return v - e2
        if mode < 0:
            return v - e1
        return 0.0

    @staticmethod
    def start(v, vd, mem, e1, e2):
        return 1 if v > e2 else (-1 if v < e1 else 0)

    @staticmethod
    def surface(mode, j, mem, z, v, vd, e1, e2):
        if mode > 0 or (mode == 0 and j == 0):
            return v - e2
        return v - e1


@register("saturation")
@dataclass(frozen=True)
class Saturation(_Band):
    """sat_limit(v) of eq. (41): v clipped to [-limit, limit]. Modes -1, 0 (linear), +1."""

    limit: float = param(1.0, "positive", doc="the output's magnitude limit")

    @staticmethod
    def map(mode, mem, z, v, limit):
        return v if mode == 0 else mode * limit

    @staticmethod
    def start(v, vd, mem, limit):
        return 1 if v >= limit else (-1 if v <= -limit else 0)

    @staticmethod
    def surface(mode, j, mem, z, v, vd, limit):
        if mode > 0 or (mode == 0 and j == 0):
            return v - limit
        return v + limit


@register("odd_quadratic")
@dataclass(frozen=True)
class OddQuadratic(HybridElement):
    """f(v) = sign(v) v^2 (Fig. 16). C^1 at 0; modes -1 and +1 split the second-derivative kink."""

    modes = (-1, 1)
    n_guards = 1

    @staticmethod
    def map(mode, mem, z, v):
        return mode * v * v

    @staticmethod
    def start(v, vd, mem):
        return 1 if v >= 0 else -1

    @staticmethod
    def switch(mode, j):
        return -mode, -mode, False

    @staticmethod
    def surface(mode, j, mem, z, v, vd):
        return v


# --------------------------------------------------------------------------------------------
# sign switches that can slide (modes -1, SLIDE, +1; mem[0] is the equivalent value alpha)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _SignSwitch(HybridElement):
    """Common declaration of the elements that switch on the sign of their input and may slide
    on it; the engine leaves a sliding motion when alpha reaches -1 or +1."""

    modes = (-1, SLIDE, 1)
    slides = True
    n_guards = 1

    @staticmethod
    def start(v, vd, mem):
        return 1 if v >= 0 else -1

    @staticmethod
    def switch(mode, j):
        if mode == 0:
            return 0, mode, False
        return -mode, -mode, False

    @staticmethod
    def surface(mode, j, mem, z, v, vd):
        return v


@register("ideal_relay")
@dataclass(frozen=True)
class IdealRelay(_SignSwitch):
    """M sign(v). Reached from both sides it slides (Filippov); the paper's Fig. 4 is not this."""

    M: float = param(1.0, "positive", doc="the relay's amplitude")

    @staticmethod
    def map(mode, mem, z, v, M):
        return M * (mem[0] if mode == 0 else float(mode))


@register("sign")
@dataclass(frozen=True)
class Sign(_SignSwitch):
    """sgn(v) (the unit ideal relay), as in the dynamic friction (38)."""

    @staticmethod
    def map(mode, mem, z, v):
        return mem[0] if mode == 0 else float(mode)


@register("rate_sign")
@dataclass(frozen=True)
class RateSign(_SignSwitch):
    """f(v) = v - h sign(v'): a linear map with a Coulomb-like step on the input's rate."""

    h: float = param(1.0, "positive", doc="the step's height")
    uses_rate = True

    @staticmethod
    def map(mode, mem, z, v, h):
        return v - h * (mem[0] if mode == 0 else float(mode))

    @staticmethod
    def start(v, vd, mem):
        return 1 if vd >= 0 else -1

    @staticmethod
    def switch(mode, j):
        if mode == 0:
            return 0, mode, True
        return -mode, -mode, True

    @staticmethod
    def surface(mode, j, mem, z, v, vd):
        return vd


# --------------------------------------------------------------------------------------------
# elements with memory
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _HysteresisBase(HybridElement):
    """A unit relay with hysteresis of half-width ``delta``: modes -1 and +1. Subclasses put
    ``delta`` last among their parameters."""

    modes = (-1, 1)
    has_memory = True
    n_guards = 1

    @staticmethod
    def switch(mode, j):
        return -mode, -mode, False


@register("relay_hysteresis")
@dataclass(frozen=True)
class HysteresisRelay(_HysteresisBase):
    """The relay of Fig. 4: +M once v exceeds +delta, -M once it falls below -delta.

    Inside the band it keeps its previous value; it starts at M sign(v(0)) (+M at 0) there.
    """

    M: float = param(1.0, "positive", doc="the relay's amplitude")
    delta: float = param(0.1, "positive", doc="the half-width of the hysteresis band")

    @staticmethod
    def map(mode, mem, z, v, M, delta):
        return M * mode

    @staticmethod
    def start(v, vd, mem, M, delta):
        if v > delta:
            return 1
        if v < -delta:
            return -1
        return 1 if v >= 0 else -1

    @staticmethod
    def surface(mode, j, mem, z, v, vd, M, delta):
        return v + delta if mode > 0 else v - delta


@register("linear_relay")
@dataclass(frozen=True)
class LinearPlusRelay(_HysteresisBase):
    """f(v) = v + h R_delta(v): the reading of Fig. 6's backlash/hysteresis that reproduces
    Figs. 7 and 15 (R_delta the unit relay with hysteresis)."""

    h: float = param(1.0, "positive", doc="the relay's weight")
    delta: float = param(0.1, "positive", doc="the half-width of the hysteresis band")

    @staticmethod
    def map(mode, mem, z, v, h, delta):
        return v + h * mode

    @staticmethod
    def start(v, vd, mem, h, delta):
        if v > delta:
            return 1
        if v < -delta:
            return -1
        return 1 if v >= 0 else -1

    @staticmethod
    def surface(mode, j, mem, z, v, vd, h, delta):
        return v + delta if mode > 0 else v - delta


@register("play")
@dataclass(frozen=True)
class Play(HybridElement):
    """The backlash (play) operator of half-width h (python-control's friction_backlash).

    Modes: +1 engaged moving up (w = v - h), -1 engaged moving down (w = v + h), 0 free
    (w = mem[0], the output latched when the input turned).
    """

    h: float = param(1.0, "positive", doc="the half-width of the play")
    modes = (-1, 0, 1)
    has_memory = True
    uses_rate = True
    n_guards = 2

    @staticmethod
    def map(mode, mem, z, v, h):
        if mode > 0:
            return v - h
        if mode < 0:
            return v + h
        return mem[0]

    @staticmethod
    def start(v, vd, mem, h):
        w = min(max(0.0, v - h), v + h)
        mem[0] = w
        if w == v - h and vd > 0:
            return 1
        if w == v + h and vd < 0:
            return -1
        return 0

    @staticmethod
    def switch(mode, j):
        if mode == 0:
            return (1, 1, False) if j == 0 else (-1, -1, False)
        if j == 0:
            return -mode, 0, True
        return 0, mode, False

    @staticmethod
    def surface(mode, j, mem, z, v, vd, h):
        if mode != 0:
            return vd
        return v - mem[0] - h if j == 0 else v - mem[0] + h

    @staticmethod
    def latch(mode, j, mem, z, v, vd, h):
        if mode != 0:
            mem[0] = v - mode * h


@register("prandtl_ishlinskii")
@dataclass(frozen=True)
class PrandtlIshlinskii(HybridElement):
    """The Prandtl-Ishlinskii operator: w = linear v + sum_i weights[i] play_{widths[i]}(v).

    A weighted sum of N play operators with their own half-widths (Brokate & Sprekels 1996,
    ch. 2; Kuhnen 2003 for its use in actuator models). Each play i has the modes of
    :class:`Play` (-1, 0, +1) and its latched output ``mem[i]``; the element's mode holds them
    all as base-3 digits, ``mode = sum_i (mode_i + 1) 3^i``. Play i owns guards ``2 i`` and
    ``2 i + 1``.
    """

    widths: tuple = param((0.1, 0.3, 0.6), "positive", "vector", doc="the plays' half-widths")
    weights: tuple = param((1.0, 0.5, 0.25), shape="vector", doc="the plays' weights")
    linear: float = param(0.0, doc="the weight of the input itself")
    has_memory = True
    uses_rate = True

    def __post_init__(self):
        super().__post_init__()
        if len(self.weights) != len(self.widths):
            n = len(self.widths)
            raise ParameterError("weights", [float(w) for w in self.weights],
                                 f"{n} weight{'s' if n != 1 else ''}, one per width")
        if len(self.widths) > 30:
            raise ParameterError("widths", f"{len(self.widths)} widths", "at most 30 plays")

    @property
    def modes(self) -> tuple[int, ...]:
        return tuple(range(3 ** len(self.widths)))

    def guard_count(self) -> int:
        return 2 * len(self.widths)

    def memory_size(self) -> int:
        return len(self.widths)

    def provisional_mode(self) -> int:
        return (3 ** len(self.widths) - 1) // 2  # every play free

    @staticmethod
    def map(mode, mem, z, v, widths, weights, linear):
        out = linear * v
        rest = mode
        for i in range(widths.shape[0]):
            digit = rest % 3 - 1
            rest //= 3
            if digit > 0:
                out += weights[i] * (v - widths[i])
            elif digit < 0:
                out += weights[i] * (v + widths[i])
            else:
                out += weights[i] * mem[i]
        return out

    @staticmethod
    def start(v, vd, mem, widths, weights, linear):
        mode = 0
        scale = 1
        for i in range(widths.shape[0]):
            h = widths[i]
            w = min(max(0.0, v - h), v + h)
            mem[i] = w
            digit = 0
            if w == v - h and vd > 0:
                digit = 1
            elif w == v + h and vd < 0:
                digit = -1
            mode += (digit + 1) * scale
            scale *= 3
        return mode

    @staticmethod
    def switch(mode, j, widths, weights, linear):
        i = j // 2
        scale = 1
        for _ in range(i):
            scale *= 3
        digit = (mode // scale) % 3 - 1
        if digit == 0:
            if j % 2 == 0:
                return 1, mode + scale, False
            return -1, mode - scale, False
        if j % 2 == 0:
            return -digit, mode - digit * scale, True
        return 0, mode, False

    @staticmethod
    def surface(mode, j, mem, z, v, vd, widths, weights, linear):
        i = j // 2
        scale = 1
        for _ in range(i):
            scale *= 3
        digit = (mode // scale) % 3 - 1
        if digit != 0:
            return vd
        return v - mem[i] - widths[i] if j % 2 == 0 else v - mem[i] + widths[i]

    @staticmethod
    def latch(mode, j, mem, z, v, vd, widths, weights, linear):
        i = j // 2
        scale = 1
        for _ in range(i):
            scale *= 3
        digit = (mode // scale) % 3 - 1
        if digit != 0:
            mem[i] = v - digit * widths[i]


# --------------------------------------------------------------------------------------------
# elements with internal states
# --------------------------------------------------------------------------------------------
@register("bouc_wen")
@dataclass(frozen=True)
class BoucWen(HybridElement):
    """The Bouc-Wen hysteresis: w = alpha k v + (1 - alpha) k z with the internal state z,

        z' = A v' - beta |v'| |z|^(n-1) z - gamma v' |z|^n

    (Wen 1976; Ismail, Ikhouane & Rodellar 2009, eq. (1)). Modes +1 and -1 are the signs of v',
    so |v'| = mode v' and each mode's rate law is smooth in v'; the reversals are rate guards.
    """

    k: float = param(1.0, doc="the stiffness scale")
    alpha: float = param(0.5, "nonnegative", doc="the share of the linear part, in [0, 1]")
    A: float = param(1.0, "positive", doc="the initial slope of z against v")
    beta: float = param(0.5, doc="the shape parameter beta")
    gamma: float = param(0.5, doc="the shape parameter gamma")
    n: float = param(1.0, "positive", doc="the sharpness exponent (>= 1)")
    modes = (-1, 1)
    uses_rate = True
    n_guards = 1

    def __post_init__(self):
        super().__post_init__()
        if self.alpha > 1:
            raise ParameterError("alpha", self.alpha, "a number in [0, 1]")
        if self.n < 1:
            raise ParameterError("n", self.n, "a number >= 1")
        if not self.beta + self.gamma > 0:
            raise ParameterError("gamma", self.gamma, f"beta + gamma > 0 (beta = {self.beta:g}): "
                                 "a bounded hysteresis loop")

    def state_names(self) -> tuple[str, ...]:
        return ("z",)

    @staticmethod
    def map(mode, mem, z, v, k, alpha, A, beta, gamma, n):
        return alpha * k * v + (1.0 - alpha) * k * z[0]

    @staticmethod
    def start(v, vd, mem):
        return 1 if vd >= 0 else -1

    @staticmethod
    def switch(mode, j):
        return -mode, -mode, True

    @staticmethod
    def surface(mode, j, mem, z, v, vd):
        return vd

    @staticmethod
    def rates(mode, mem, z, v, vd, dz, k, alpha, A, beta, gamma, n):
        a = abs(z[0])
        dz[0] = vd * (A - (mode * beta * z[0] * a ** (n - 1.0) + gamma * a ** n))


def make_element(kind: str, **params) -> HybridElement:
    """Build a catalogue element from its scenario-file ``kind`` and parameters."""
    from .base import CATALOGUE

    try:
        cls = CATALOGUE[kind]
    except KeyError:
        raise ParameterError("kind", kind, "one of " + ", ".join(sorted(CATALOGUE))) from None
    return cls(**params)


__all__ = [
    "BoucWen", "Cubic", "Deadzone", "HysteresisRelay", "IdealRelay", "Identity", "Linear",
    "LinearPlusRelay", "OddQuadratic", "Play", "PrandtlIshlinskii", "RateSign", "Saturation",
    "Sign", "Tanh", "make_element",
]
