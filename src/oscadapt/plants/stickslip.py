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

from ..errors import check_real
from ..nonlinear import Saturation, Sign
from .base import Slot


@dataclass(frozen=True)
class StickSlip:
    """Stick-slip friction plant (Canudas de Wit et al. 1993) as used in Fig. 12."""

    m: float = 1.0
    k: float = 100.0
    L: float = 10.0
    a0: float = 1.0
    a1: float = 1.5
    a2: float = 0.6
    tau_k: float = 0.01
    tau_r: float = 0.001
    ks: float = 1.0e4
    ds: float = 1100.0
    v_s: float = 0.04

    state_names = ("r", "rdot", "eta", "kappa")

    def __post_init__(self):
        for name in ("m", "k", "a0", "a1", "a2", "tau_k", "tau_r", "ks", "ds", "v_s"):
            object.__setattr__(self, name, check_real(name, getattr(self, name), positive=True))
        object.__setattr__(self, "L", check_real("L", self.L))
        object.__setattr__(self, "slots", (Slot("stick", Saturation(self.a0 + self.a1), "bristle"),
                                           Slot("slip_sign", Sign(), "eta_rate")))

    def eta_rate(self, y) -> float:
        """eta' of eq. (40)."""
        return (1.0 - y[3]) * y[1] - y[3] * y[2] / self.tau_r

    def slot_values(self, y, u):
        ed = self.eta_rate(y)
        return [self.ks * y[2] + self.ds * ed, ed]

    def slot_rates(self, y, dy, u, udot):
        # d/dt eta' from (40); only needed by rate guards, which these slots do not have
        edd = (1.0 - y[3]) * dy[1] - dy[3] * y[1] - (dy[3] * y[2] + y[3] * dy[2]) / self.tau_r
        return [self.ks * dy[2] + self.ds * edd, edd]

    def friction(self, y, w) -> float:
        """F_f of eq. (36) given the slot outputs (sat value, sgn value)."""
        kappa = y[3]
        ed = self.eta_rate(y)
        f_dyn = self.a0 * w[1] + self.a2 * ed
        return (1.0 - kappa) * w[0] + kappa * f_dyn

    def derivative(self, y, u, w):
        ed = self.eta_rate(y)
        kappa_dot = (-y[3] + 1.0 - math.exp(-(ed / self.v_s) ** 2)) / self.tau_k
        return [y[1], (u - self.friction(y, w)) / self.m, ed, kappa_dot]

    def outputs(self, y, u, w):
        return {"zeta": y[0] - self.L + u / self.k, "F_f": self.friction(y, w)}

    def static_force(self, r: float) -> float:
        return 0.0
