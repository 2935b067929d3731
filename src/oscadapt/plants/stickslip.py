"""The mass-spring system with stick-slip friction of section 6, eqs. (34)-(42).

States r, r', eta (bristle deflection) and kappa (slip fraction). With zeta eliminated,
m r'' = u - F_f, F_f = (1 - kappa) F_s + kappa F_d, F_s = sat_(a0 + a1)(ks eta + ds eta'),
F_d = a0 sgn(eta') + a2 eta', tau_k kappa' = -kappa + 1 - exp(-(eta'/v_s)^2),
eta' = (1 - kappa) r' - kappa eta / tau_r. The bar position zeta = r - L + u/k is an output.
The two switches (the saturation and sgn(eta')) are catalogue elements in slots, so the engine
locates their switching and handles sliding on eta' = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


from ..jitable import helper
from ..nonlinear import Saturation, Sign
from ..parts import param
from .base import Slot, SlotPlant


@helper
def eta_rate(y, tau_r):
    """eta' of eq. (40)."""
    return (1.0 - y[3]) * y[1] - y[3] * y[2] / tau_r


@helper
def friction(y, w, a0, a2, tau_r):
    """F_f of eq. (36) given the slot outputs w = (sat value, sgn value)."""
    kappa = y[3]
    return (1.0 - kappa) * w[0] + kappa * (a0 * w[1] + a2 * eta_rate(y, tau_r))


@dataclass(frozen=True)
class StickSlip(SlotPlant):
    """Stick-slip friction plant (Canudas de Wit et al. 1993) as used in Fig. 12."""

    m: float = param(1.0, "positive", doc="the mass")
    k: float = param(100.0, "positive", doc="the bar's spring constant")
    L: float = param(10.0, doc="the bar's rest length")
    a0: float = param(1.0, "positive", doc="the Coulomb friction level")
    a1: float = param(1.5, "positive", doc="the static friction excess")
    a2: float = param(0.6, "positive", doc="the viscous friction coefficient")
    tau_k: float = param(0.01, "positive", doc="the slip-fraction time constant")
    tau_r: float = param(0.001, "positive", doc="the bristle relaxation time")
    ks: float = param(1.0e4, "positive", doc="the bristle stiffness")
    ds: float = param(1100.0, "positive", doc="the bristle damping")
    v_s: float = param(0.04, "positive", doc="the Stribeck velocity scale")

    state_names = ("r", "rdot", "eta", "kappa")
    extra_names = ("zeta", "F_f")

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "slots", (Slot("stick", Saturation(self.a0 + self.a1), "bristle"),
                                           Slot("slip_sign", Sign(), "eta_rate")))

    def eta_rate(self, y) -> float:
        """eta' of eq. (40)."""
        return float(eta_rate(y, self.tau_r))

    @staticmethod
    def inputs(y, u, v, m, k, L, a0, a1, a2, tau_k, tau_r, ks, ds, v_s):
        ed = eta_rate(y, tau_r)
        v[0] = ks * y[2] + ds * ed
        v[1] = ed

    @staticmethod
    def input_rates(y, dy, u, udot, vd, m, k, L, a0, a1, a2, tau_k, tau_r, ks, ds, v_s):
        edd = (1.0 - y[3]) * dy[1] - dy[3] * y[1] - (dy[3] * y[2] + y[3] * dy[2]) / tau_r
        vd[0] = ks * dy[2] + ds * edd
        vd[1] = edd

    @staticmethod
    def field(y, u, w, aux, dy, m, k, L, a0, a1, a2, tau_k, tau_r, ks, ds, v_s):
        ed = eta_rate(y, tau_r)
        q = ed / v_s
        dy[0] = y[1]
        dy[1] = (u - friction(y, w, a0, a2, tau_r)) / m
        dy[2] = ed
        dy[3] = (-y[3] + 1.0 - math.exp(-(q * q))) / tau_k

    @staticmethod
    def extras(y, u, w, aux, out, m, k, L, a0, a1, a2, tau_k, tau_r, ks, ds, v_s):
        out[0] = y[0] - L + u / k
        out[1] = friction(y, w, a0, a2, tau_r)

    def friction(self, y, w) -> float:
        """F_f of eq. (36) given the slot outputs (sat value, sgn value)."""
        return float(friction(y, w, self.a0, self.a2, self.tau_r))
