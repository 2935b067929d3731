"""Corollary 2 with a Nussbaum gain: the direct adaptive law when the sign of b is unknown.

Corollary 2 needs sign(b) in its updates (15)-(16). Without it, the law keeps the paper's
updates written for b > 0 and multiplies the result by a Nussbaum gain N(k) whose argument k is
adapted too (Nussbaum 1983; Mudgett & Morse 1985; the Lyapunov form of Ye & Jiang 1998):

    s = m . x    (m = the last row of P: [p, 1] for n = 2, no sign)
    v = K x + phi,   u = N(k) v,   N(k) = k^2 cos k
    K' = -s (G x)^T,   phi' = -lam s,   k' = -gamma s v.

With W = x^T P x + (K - K*) G^-1 (K - K*)^T + (phi - phi*)^2 / lam, W' = -x^T R x + 2 (b N(k) - 1) s v
= -x^T R x + (2 / gamma) (1 - b N(k)) k', so W(t) <= W(0) + (2 / gamma) (k - k(0) - b int N): since
(1/k) int_0^k N swings between -inf and +inf, k stays bounded whatever the sign of b, hence W,
K, phi are bounded and R x -> 0 as in Corollary 2 (docs/unknown-sign.md).

The law is declared once, as numba-compilable helpers, and used by two parts with the call
conventions of the two loop families:

* :class:`NussbaumStateFeedback` (oscillator family, like
  :class:`~oscadapt.control.adaptive.AdaptiveStateFeedback`), states ``[K1, ..., Kn, phi, k]``;
* :class:`NussbaumOutputFeedback` (state-space plants, like
  :class:`~oscadapt.control.theorem1.OutputFeedbackAdaptive`, a single input), states
  ``[K1, ..., Kny, phi, k]``; :func:`nussbaum_corollary2` builds it for any order n.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError, check_real
from ..jitable import helper
from ..parts import param
from .adaptive import AdaptiveStateFeedback
from .theorem1 import OutputFeedbackAdaptive, corollary2

#: The name of the Nussbaum argument among the controller's states (a column of the output).
K_NAME = "k"


# -- the law, written once (numba-compilable; see docs/extending.md) ------------------------
@helper
def nussbaum(k):
    """The Nussbaum function N(k) = k^2 cos k."""
    return k * k * math.cos(k)


@helper
def nussbaum_slope(k):
    """dN/dk = 2 k cos k - k^2 sin k."""
    return 2.0 * k * math.cos(k) - k * k * math.sin(k)


@helper
def nominal(x, c):
    """v = K x + phi, the paper's control for b > 0 (c = [K1, ..., Kn, phi, k])."""
    n = x.shape[0]
    v = c[n]
    for i in range(n):
        v += c[i] * x[i]
    return v


@helper
def nussbaum_rates(x, s, v, gain, scale, lam, gamma, dc):
    """dc = [K', phi', k'] = [-scale s (gain x)^T, -lam s, -gamma s v] (gain n x n, row by row)."""
    n = x.shape[0]
    for i in range(n):
        gx = 0.0
        for j in range(n):
            gx += gain[i * n + j] * x[j]
        dc[i] = -scale * s * gx
    dc[n] = -lam * s
    dc[n + 1] = -gamma * s * v


@helper
def row_times(m, x):
    """s = m . x."""
    s = 0.0
    for i in range(x.shape[0]):
        s += m[i] * x[i]
    return s


def _gamma(value) -> float:
    return check_real("nussbaum_gain", value, positive=True)


@dataclass(frozen=True)
class NussbaumStateFeedback(AdaptiveStateFeedback):
    """u = N(k) (K x + phi): Corollary 2 for the oscillator family without the sign of b.

    Parameters
    ----------
    m
        The row B0^T P for b > 0 (the last row of P; ``[p, 1]`` for the n = 2 closed form).
    gain
        The n x n symmetric positive-definite matrix Gamma Lambda.
    lam
        The disturbance-adaptation gain lambda > 0 (lambda3 of the paper).
    nussbaum_gain
        The adaptation gain gamma > 0 of the Nussbaum argument k (k' = -gamma s v).

    The controller's states are ``c = [K1, ..., Kn, phi, k]``; k(0) is the initial value
    ``k`` of a scenario's ``[initial]`` table (0 by default).
    """

    nussbaum_gain: float = param(1.0, check="custom", doc="the adaptation gain gamma of k")

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "nussbaum_gain", _gamma(self.nussbaum_gain))
        object.__setattr__(self, "state_names", self.state_names + (K_NAME,))

    @classmethod
    def second_order(cls, p: float, lambda1: float, lambda2: float, lambda3: float,
                     lambda12: float = 0.0, nussbaum_gain: float = 1.0) -> "NussbaumStateFeedback":
        """The n = 2 closed form: the updates (19)-(21) for b > 0 (m = [p, 1]) under a Nussbaum
        gain (with lambda12 = 0 they are (22)-(24))."""
        base = AdaptiveStateFeedback.second_order(p, lambda1, lambda2, lambda3, lambda12=lambda12)
        return cls(m=base.m, gain=base.gain, lam=base.lam, nussbaum_gain=nussbaum_gain)

    def to_theorem1(self) -> "NussbaumOutputFeedback":
        """The same law in Theorem 1's form: M = m, Gamma = 1, Lambda = gain."""
        return NussbaumOutputFeedback(M=[list(self.m)], Gamma=[[1.0]], Lambda=self.gain,
                                      lam=self.lam, nussbaum_gain=self.nussbaum_gain)

    # -- the declaration --------------------------------------------------------------------
    @staticmethod
    def feedback(x, c, m, gain, lam, nussbaum_gain):
        return nussbaum(c[x.shape[0] + 1]) * nominal(x, c)

    @staticmethod
    def adapt(x, c, dc, m, gain, lam, nussbaum_gain):
        nussbaum_rates(x, row_times(m, x), nominal(x, c), gain, 1.0, lam, nussbaum_gain, dc)

    @staticmethod
    def feedback_rate(x, xdot, c, dc):
        n = x.shape[0]
        k = c[n + 1]
        vdot = dc[n]
        for i in range(n):
            vdot += dc[i] * x[i] + c[i] * xdot[i]
        return nussbaum_slope(k) * dc[n + 1] * nominal(x, c) + nussbaum(k) * vdot


@dataclass(frozen=True, eq=False)
class NussbaumOutputFeedback(OutputFeedbackAdaptive):
    """u = N(k) (K y + phi) with K' = -Gamma s (Lambda y)^T, phi' = -lam s, k' = -gamma s v,
    s = M z: Theorem 1's form of the Nussbaum law, for a single input.

    Parameters
    ----------
    M
        The 1 x nz row of the range condition for b > 0 (``B^T P = |b| M E``; for Corollary 2
        the last row of P).
    Gamma, Lambda
        Positive-definite adaptation gains, 1 x 1 and ny x ny.
    lam
        The disturbance-adaptation gain lambda > 0.
    nussbaum_gain
        The adaptation gain gamma > 0 of the Nussbaum argument k.

    The controller's states are ``[K1, ..., Kny, phi, k]``.
    """

    nussbaum_gain: float = param(1.0, check="custom", doc="the adaptation gain gamma of k")

    def __post_init__(self):
        super().__post_init__()
        if self.nu != 1:
            raise ParameterError("M", self.M.tolist(), "a single row (the Nussbaum gain is for a "
                                 f"single input; M has {self.nu} rows)")
        object.__setattr__(self, "nussbaum_gain", _gamma(self.nussbaum_gain))
        object.__setattr__(self, "state_names", self.state_names + (K_NAME,))

    def initial_state(self, K=None, phi=None, k=None) -> np.ndarray:
        """The state vector from K(0), phi(0) and k(0); zeros by default."""
        k0 = 0.0 if k is None else check_real("initial.k", k)
        return np.concatenate([super().initial_state(K, phi), [k0]])

    # -- the declaration --------------------------------------------------------------------
    @staticmethod
    def feedback(yv, c, u, M, Gamma, Lambda, lam, nussbaum_gain):
        u[0] = nussbaum(c[yv.shape[0] + 1]) * nominal(yv, c)

    @staticmethod
    def adapt(yv, zv, c, dc, M, Gamma, Lambda, lam, nussbaum_gain):
        nussbaum_rates(yv, row_times(M, zv), nominal(yv, c), Lambda, Gamma[0], lam,
                       nussbaum_gain, dc)


def nussbaum_corollary2(Lambda, lam: float, *, a_s=None, poles=None, R=None, Gamma: float = 1.0,
                        nussbaum_gain: float = 1.0) -> NussbaumOutputFeedback:
    """Corollary 2 for a plant of any order n in controllable canonical form (13), the sign of
    b unknown: P and M = P[n-1, :] as :func:`~oscadapt.control.theorem1.corollary2` makes them
    for b > 0 (same arguments, same checks), under a Nussbaum gain with adaptation gain
    ``nussbaum_gain``."""
    base = corollary2(1, Lambda, lam, a_s=a_s, poles=poles, R=R, Gamma=Gamma)
    return NussbaumOutputFeedback(M=base.M, Gamma=base.Gamma, Lambda=base.Lambda, lam=base.lam,
                                  nussbaum_gain=nussbaum_gain)
