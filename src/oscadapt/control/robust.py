"""Robust modifications of the adaptive update: leakage, projection and an adaptation dead-zone.

The paper's update is a pure integrator of a Lyapunov gradient, ``c' = g(e, c)`` for the
controller states ``c = [K (row by row), phi]``; with bounded noise or disturbances its gains
drift. A robust law changes that update, declared once (see :mod:`oscadapt.parts`) for both
engines, with the error ``e`` the controller adapts on (x for the oscillator family's full-state
law, z for Theorem 1's):

``modify(e, c, dc, w, *params)``
    Rewrites the update ``dc`` in place, given the outputs ``w`` of the law's gates.

A law that switches (projection, dead-zone) has *gates*: hybrid elements of the
:mod:`oscadapt.nonlinear` protocol whose output (1 adapting, 0 held) multiplies the update and
whose switches the engines locate exactly, as they do the plant's. Their inputs come from

``values(e, c, v, *params)``
    Writes each gate's input ``v`` (from the error and the gains; no derivative needed).
``rates(e, c, dc, vd, *params)``
    Writes each gate's input rate ``vd`` from the update before the modification.

The leakage laws follow Ioannou & Kokotovic (1983, sigma-modification) and Narendra &
Annaswamy (1987, e-modification); the projection and the dead-zone follow Ioannou & Sun,
*Robust Adaptive Control* (1996), sections 8.4.2 and 8.4.5. docs/robust.md gives each law's
Lyapunov argument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..jitable import helper
from ..nonlinear.base import HybridElement
from ..nonlinear.catalogue import Play, _SignSwitch
from ..parts import Part, param


@dataclass(frozen=True)
class RobustLaw(Part):
    """Base of the robust laws: no gates; ``modify`` is the law's own."""

    def gates(self, gain_names: tuple[str, ...]) -> tuple[tuple[str, HybridElement], ...]:
        """(name, element) of each gate, for a controller whose states are ``gain_names``."""
        return ()

    def declares(self, name: str) -> bool:
        """True when the law's class declares the static method ``name`` itself."""
        return getattr(type(self), name) is not getattr(RobustLaw, name)

    @staticmethod
    def values(e, c, v, *params):
        return None

    @staticmethod
    def rates(e, c, dc, vd, *params):
        return None

    @staticmethod
    def modify(e, c, dc, w, *params):
        raise NotImplementedError


def _centre(name: str, value, size: int) -> tuple[float, ...]:
    """A leakage centre: one number for every entry, or ``size`` numbers."""
    try:
        arr = np.atleast_1d(np.asarray(value, dtype=float)).ravel()
    except (TypeError, ValueError):
        raise ParameterError(name, value, f"a finite number or {size} finite numbers") from None
    if arr.size == 1:
        arr = np.full(size, arr[0])
    if arr.size != size or not np.all(np.isfinite(arr)):
        raise ParameterError(name, value, f"a finite number or {size} finite numbers")
    return tuple(float(v) for v in arr)


@helper
def leak(c, dc, rate, K0, phi0):
    """dc -= rate (c - c0), with c0 = [K0, phi0]: the leakage of sigma- and e-modification."""
    nk = K0.shape[0]
    for i in range(nk):
        dc[i] -= rate * (c[i] - K0[i])
    for i in range(phi0.shape[0]):
        dc[nk + i] -= rate * (c[nk + i] - phi0[i])


@helper
def norm(e):
    """|e|, the Euclidean norm of the error the law adapts on."""
    size = 0.0
    for i in range(e.shape[0]):
        size += e[i] * e[i]
    return math.sqrt(size)


@dataclass(frozen=True)
class _Leakage(RobustLaw):
    """The parameters of the leakage laws: the gain sigma and the centre c0 = [K0, phi0]."""

    sigma: float = param(check="positive", doc="the leakage gain sigma")
    K0: tuple = param(check="custom", shape="vector", doc="the gains' centre (row by row)")
    phi0: tuple = param(check="custom", shape="vector", doc="phi's centre")


@helper
def e_rate(e, sigma):
    """sigma |e|: e-modification's leakage rate."""
    return sigma * norm(e)


@dataclass(frozen=True)
class SigmaModification(_Leakage):
    """Leakage towards a centre: c' = g - sigma (c - c0) (Ioannou & Kokotovic 1983).

    ``leak_rate`` is the rate of the leakage, sigma (the sampled-data forms of
    :mod:`oscadapt.digital` integrate the leakage with it).
    """

    @staticmethod
    def leak_rate(e, sigma, K0, phi0):
        return sigma

    @staticmethod
    def modify(e, c, dc, w, sigma, K0, phi0):
        leak(c, dc, sigma, K0, phi0)


@dataclass(frozen=True)
class EModification(_Leakage):
    """Leakage scaled by the error: c' = g - sigma |e| (c - c0) (Narendra & Annaswamy 1987);
    ``leak_rate`` is sigma |e|."""

    @staticmethod
    def leak_rate(e, sigma, K0, phi0):
        return e_rate(e, sigma)

    @staticmethod
    def modify(e, c, dc, w, sigma, K0, phi0):
        leak(c, dc, e_rate(e, sigma), K0, phi0)


@dataclass(frozen=True)
class ProjectionGate(HybridElement):
    """One gain kept in [-bound, bound]: mode 0 adapts, +1 / -1 hold it at the upper / lower
    bound while its update points outwards.

    Input v is the gain, vd its update before projection. Mode 0 leaves through the upper
    bound rising (to +1) or the lower bound falling (to -1); mode +1 leaves when vd falls
    through 0, mode -1 when vd rises through 0. The output is 1 in mode 0 and 0 at a bound.

    The memory latches the gain at every switch. A held gain sits where the root finder put
    the crossing, a rounding error beyond the bound; mode 0's surfaces are measured from that
    latched value (``max(bound, mem)``, ``min(-bound, mem)``), so a gain leaving the bound
    starts exactly on its surface instead of just past it, and a return to the bound within
    the same integration step is still a sign change the engines see.
    """

    bound: float = param(check="positive", doc="the bound on the gain's magnitude")

    modes = (-1, 0, 1)
    has_memory = True
    uses_rate = True
    n_guards = 2

    @staticmethod
    def map(mode, mem, z, v, bound):
        return 1.0 if mode == 0 else 0.0

    @staticmethod
    def start(v, vd, mem, bound):
        mem[0] = 0.0
        if v >= bound and vd > 0.0:
            return 1
        if v <= -bound and vd < 0.0:
            return -1
        return 0

    #: the play's modes and guards: 0 leaves through either bound, a bound leaves on the rate
    switch = staticmethod(Play.switch)

    @staticmethod
    def surface(mode, j, mem, z, v, vd, bound):
        if mode == 0:
            return v - max(bound, mem[0]) if j == 0 else v - min(-bound, mem[0])
        return vd

    @staticmethod
    def latch(mode, j, mem, z, v, vd, bound):
        mem[0] = v


@dataclass(frozen=True)
class Projection(RobustLaw):
    """Each gain kept in a box, |K_ij| <= K_max and |phi_i| <= phi_max, by projection: a gain
    at its bound is held while its update points outwards (Ioannou & Sun 1996, sec. 8.4.5)."""

    K_max: float = param(check="positive", doc="the bound on each gain's magnitude")
    phi_max: float = param(check="positive", doc="the bound on each phi's magnitude")

    def gates(self, gain_names):
        return tuple((f"projection_{name}",
                      ProjectionGate(self.phi_max if name.startswith("phi") else self.K_max))
                     for name in gain_names)

    @staticmethod
    def values(e, c, v, K_max, phi_max):
        for i in range(v.shape[0]):
            v[i] = c[i]

    @staticmethod
    def rates(e, c, dc, vd, K_max, phi_max):
        for i in range(vd.shape[0]):
            vd[i] = dc[i]

    @staticmethod
    def modify(e, c, dc, w, K_max, phi_max):
        for i in range(w.shape[0]):
            dc[i] *= w[i]


@dataclass(frozen=True)
class AdaptationGate(HybridElement):
    """Adapting (mode 1, output 1) while the input |e| exceeds the width, held (mode 0,
    output 0) inside it; each crossing of v = width is a guard."""

    width: float = param(check="positive", doc="the dead-zone's width")

    modes = (0, 1)
    n_guards = 1

    @staticmethod
    def map(mode, mem, z, v, width):
        return 1.0 if mode == 1 else 0.0

    @staticmethod
    def start(v, vd, mem, width):
        return 1 if v > width else 0

    @staticmethod
    def switch(mode, j, width):
        return (1, 1, False) if mode == 0 else (-1, 0, False)

    @staticmethod
    def surface(mode, j, mem, z, v, vd, width):
        return v - width


@dataclass(frozen=True)
class AdaptationDeadzone(RobustLaw):
    """No adaptation while |e| < width (Peterson & Narendra 1982; Ioannou & Sun sec. 8.4.2)."""

    width: float = param(check="positive", doc="the dead-zone's width on |e|")

    def gates(self, gain_names):
        return (("adaptation_deadzone", AdaptationGate(self.width)),)

    @staticmethod
    def values(e, c, v, width):
        v[0] = norm(e)

    @staticmethod
    def modify(e, c, dc, w, width):
        for i in range(dc.shape[0]):
            dc[i] *= w[0]


@dataclass(frozen=True)
class HoldGate(_SignSwitch):
    """Adaptation held while the command is beyond the input saturation's limit.

    A sign switch on v = limit - |u|: mode +1 (inside, output 1) adapts, mode -1 (beyond,
    output 0) holds K and phi. Where adapting drives u out and holding lets it come back, the
    loop slides on |u| = limit with the Filippov equivalent value alpha (``mem[0]``) and the
    output (1 + alpha) / 2: the update is held just enough to keep the command at the limit
    (a practical implementation chatters there at its sampling rate).
    """

    limit: float = param(check="positive", doc="the saturation's limit")

    @staticmethod
    def signal(u, limit):
        return limit - abs(u)

    @staticmethod
    def map(mode, mem, z, v, limit):
        if mode == 0:
            return 0.5 * (1.0 + max(-1.0, min(1.0, mem[0])))
        return 1.0 if mode > 0 else 0.0


@dataclass(frozen=True)
class GatedSaturation(HybridElement):
    """sat_limit(v) with no guards of its own: with adaptation hold, the loop's
    :class:`HoldGate` switches on the same surface |v| = limit, so that gate locates the kink
    (two slots switching on one surface would race at rounding level)."""

    limit: float = param(check="positive", doc="the output's magnitude limit")

    @staticmethod
    def map(mode, mem, z, v, limit):
        return max(-limit, min(limit, v))


#: The robust laws by their scenario-file kind.
ROBUST = {"sigma": SigmaModification, "e": EModification, "projection": Projection,
          "deadzone": AdaptationDeadzone}


def robust_law(kind: str, n_gains: int, n_phi: int, **values) -> RobustLaw:
    """The robust law ``kind`` for a controller with ``n_gains`` gains and ``n_phi`` phi's
    (the leakage centres K0, phi0 default to 0 and may be one number for all)."""
    cls = ROBUST[kind]
    if issubclass(cls, _Leakage):
        values["K0"] = _centre("K0", values.get("K0", 0.0), n_gains)
        values["phi0"] = _centre("phi0", values.get("phi0", 0.0), n_phi)
    return cls(**values)
