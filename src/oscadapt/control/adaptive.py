"""The direct adaptive law of Hong & Bernstein, full-state form (Corollaries 1 and 2).

u = K x + phi,  K' = -s (G x)^T,  phi' = -lam s,  with s = m . x.

For Corollary 2, ``m = B0^T P`` (the last row of P times sign b) and ``G = Gamma Lambda`` (K' = -Gamma B0^T P x x^T Lambda, eq. (15));
the second-order closed form (19)-(21), and (22)-(24) with lambda12 = 0, is
:meth:`AdaptiveStateFeedback.second_order`. Theorem 1 (output feedback, MIMO) generalises this
with y, z and matrix gains; it will be a sibling class with the same interface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError, check_real
from ..parts import Part, param


@dataclass(frozen=True)
class AdaptiveStateFeedback(Part):
    """u = K x + phi with the adaptive updates of Corollary 2 (scalar input, state x of size n).

    Parameters
    ----------
    m
        The row B0^T P, length n (sign b is in it).
    gain
        The n x n symmetric positive-definite matrix Gamma Lambda (the update is K' = -s (G x)^T).
    lam
        The disturbance-adaptation gain lambda > 0 (lambda3 of the paper).

    The declared laws (static, numba-compilable, see :mod:`oscadapt.parts`) are ``feedback``
    (u), ``adapt`` (K', phi') and ``feedback_rate`` (u'); the controller's states are
    ``c = [K1, ..., Kn, phi]``.
    """

    m: tuple = param(check="custom", shape="vector", doc="the row B0^T P")
    gain: tuple = param(check="custom", shape="matrix", doc="the matrix Gamma Lambda")
    lam: float = param(check="custom", doc="the disturbance-adaptation gain lambda3")

    def __post_init__(self):
        m = np.asarray(self.m, dtype=float)
        if m.ndim != 1 or m.size < 1 or not np.all(np.isfinite(m)):
            raise ParameterError("m", self.m, "a finite row vector")
        g = np.asarray(self.gain, dtype=float)
        if g.shape != (m.size, m.size) or not np.all(np.isfinite(g)):
            raise ParameterError("gain", self.gain, f"a finite {m.size} x {m.size} matrix")
        # np.allclose(g, g.T) for finite g, without its general-case cost (checked per run
        # of a batch)
        if not np.all(np.abs(g - g.T) <= 1e-8 + 1e-5 * np.abs(g.T)) or np.linalg.eigvalsh(g).min() <= 0:
            raise ParameterError("gain", self.gain, "a symmetric positive-definite matrix")
        object.__setattr__(self, "m", tuple(float(v) for v in m))
        object.__setattr__(self, "gain", tuple(tuple(float(v) for v in row) for row in g))
        object.__setattr__(self, "lam", check_real("lambda3", self.lam, positive=True))
        n = m.size
        object.__setattr__(self, "state_names", tuple(f"K{i + 1}" for i in range(n)) + ("phi",))

    @classmethod
    def second_order(cls, p: float, lambda1: float, lambda2: float, lambda3: float,
                     lambda12: float = 0.0, sign_b: int = 1) -> "AdaptiveStateFeedback":
        """The n = 2 closed form (19)-(21); with lambda12 = 0 it is (22)-(24).

        It follows from P = [[-p a_s2 - a_s1, p], [p, 1]], so B0^T P = sign(b) [p, 1].
        """
        p = check_real("p", p, positive=True)
        l1 = check_real("lambda1", lambda1, positive=True)
        l2 = check_real("lambda2", lambda2, positive=True)
        l12 = check_real("lambda12", lambda12)
        if not l12 * l12 < l1 * l2:
            raise ParameterError("lambda12", l12, f"lambda12^2 < lambda1 lambda2 = {l1 * l2:g}")
        if sign_b not in (1, -1):
            raise ParameterError("sign_b", sign_b, "+1 or -1")
        return cls(m=(sign_b * p, float(sign_b)), gain=((l1, l12), (l12, l2)), lam=lambda3)

    @property
    def n(self) -> int:
        return len(self.m)

    def to_theorem1(self):
        """The same law as Theorem 1's controller: M = m, Gamma = 1, Lambda = gain."""
        from .theorem1 import OutputFeedbackAdaptive

        return OutputFeedbackAdaptive(M=[list(self.m)], Gamma=[[1.0]], Lambda=self.gain, lam=self.lam)

    # -- the declaration --------------------------------------------------------------------
    @staticmethod
    def feedback(x, c, m, gain, lam):
        u = c[x.shape[0]]
        for i in range(x.shape[0]):
            u += c[i] * x[i]
        return u

    @staticmethod
    def adapt(x, c, dc, m, gain, lam):
        n = x.shape[0]
        s = 0.0
        for i in range(n):
            s += m[i] * x[i]
        for i in range(n):
            gx = 0.0
            for j in range(n):
                gx += gain[i * n + j] * x[j]
            dc[i] = -s * gx
        dc[n] = -lam * s

    @staticmethod
    def feedback_rate(x, xdot, c, dc):
        n = x.shape[0]
        udot = dc[n]
        for i in range(n):
            udot += dc[i] * x[i] + c[i] * xdot[i]
        return udot

    # -- the reference engine's view ---------------------------------------------------------
    def initial_state(self, values: dict[str, float]) -> list[float]:
        return [float(values.get(name, 0.0)) for name in self.state_names]

    def control(self, x, c) -> float:
        """u = K x + phi."""
        return float(self.call("feedback", np.asarray(x, dtype=float), np.asarray(c, dtype=float)))

    def derivative(self, x, c) -> list[float]:
        """[K', phi'] while adapting."""
        dc = np.zeros(len(c))
        self.call("adapt", np.asarray(x, dtype=float), np.asarray(c, dtype=float), dc)
        return dc.tolist()

    def fixed_gains(self) -> dict[str, float]:
        """Gains that are not states (none: K and phi are the adaptive states)."""
        return {}

    def control_rate(self, x, xdot, c, cdot) -> float:
        """u' from the states and their derivatives (for guards on the input's rate)."""
        return float(self.call("feedback_rate", np.asarray(x, dtype=float),
                               np.asarray(xdot, dtype=float), np.asarray(c, dtype=float),
                               np.asarray(cdot, dtype=float)))


@dataclass(frozen=True)
class LinearStateFeedback(Part):
    """The fixed baseline u = K x (the paper's u = -2 x1 - 4 x2)."""

    gains: tuple = param(check="custom", shape="vector", doc="the fixed gains K")
    state_names = ()

    def __post_init__(self):
        g = np.asarray(self.gains, dtype=float)
        if g.ndim != 1 or g.size < 1 or not np.all(np.isfinite(g)):
            raise ParameterError("gains", self.gains, "a finite row vector such as [-2.0, -4.0]")
        object.__setattr__(self, "gains", tuple(float(v) for v in g))

    @property
    def n(self) -> int:
        return len(self.gains)

    @property
    def fixed_names(self) -> tuple[str, ...]:
        """K1, K2, ... and phi: a linear run has the same columns as an adaptive one."""
        return tuple(f"K{i + 1}" for i in range(self.n)) + ("phi",)

    # -- the declaration --------------------------------------------------------------------
    @staticmethod
    def feedback(x, c, gains):
        u = 0.0
        for i in range(x.shape[0]):
            u += gains[i] * x[i]
        return u

    @staticmethod
    def feedback_rate(x, xdot, c, dc, gains):
        udot = 0.0
        for i in range(x.shape[0]):
            udot += gains[i] * xdot[i]
        return udot

    @staticmethod
    def fixed(out, gains):
        for i in range(gains.shape[0]):
            out[i] = gains[i]
        out[gains.shape[0]] = 0.0

    # -- the reference engine's view ---------------------------------------------------------
    def initial_state(self, values):
        return []

    def control(self, x, c) -> float:
        return float(self.call("feedback", np.asarray(x, dtype=float), np.zeros(0)))

    def derivative(self, x, c):
        return []

    def fixed_gains(self) -> dict[str, float]:
        """K1, K2, ... and phi = 0, so a linear run has the same columns as an adaptive one."""
        out = np.zeros(self.n + 1)
        self.call("fixed", out)
        return dict(zip(self.fixed_names, out.tolist()))

    def control_rate(self, x, xdot, c, cdot) -> float:
        return float(self.call("feedback_rate", np.asarray(x, dtype=float),
                               np.asarray(xdot, dtype=float), np.zeros(0), np.zeros(0)))
