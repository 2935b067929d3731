"""Theorem 1's Lyapunov function along a run, and a monitor of whether it ever rose.

With the ideal gains K_s (A_s = A + B K_s C Hurwitz) and phi_s (B phi_s = d), Khat = K - K_s
and phihat = phi + phi_s, the proof of Theorem 1 uses

    V = x^T P x + tr(Gamma^-1 Khat Lambda^-1 Khat^T) + phihat^T phihat / lambda,

whose derivative along the adapting loop is -x^T R x <= 0 (B^T P = M E makes the cross terms
cancel). A run that shows V rising beyond the integration tolerance therefore violates one of
the theorem's assumptions (or uses a modification of the law: a robust law's leakage adds its
own terms to V'; adaptation held before ``adapt_from`` leaves the cross terms).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np

#: V may rise by this multiple of rtol * max(1, max V) between samples before the monitor
#: reports it (the integration error of a run at relative tolerance rtol).
RISE_FACTOR = 1e3


@dataclass(frozen=True)
class LyapunovFunction:
    """V of Theorem 1 for one loop (the matrices of the module docstring)."""

    P: np.ndarray
    K_s: np.ndarray
    phi_s: np.ndarray
    Gamma: np.ndarray
    Lambda: np.ndarray
    lam: float
    A: np.ndarray
    B: np.ndarray
    d: np.ndarray

    def following(self, x_des: np.ndarray) -> "LyapunovFunction":
        """V for the error x - x_des of a loop holding a constant command: its dynamics
        x' = A x + B u + (d + A x_des) give phi_s from B phi_s = d + A x_des."""
        phi_s, *_ = np.linalg.lstsq(self.B, self.d + self.A @ x_des, rcond=None)
        return dataclasses.replace(self, phi_s=phi_s)

    def values(self, x: np.ndarray, K: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """V at each sample: ``x`` (T, n), ``K`` (T, nu, ny), ``phi`` (T, nu)."""
        return self.values_of_columns(x.T, K.reshape(K.shape[0], -1).T, phi.T)

    def values_of_columns(self, x: np.ndarray, k: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """V at each sample from the signals as rows: ``x`` (n, T), ``k`` (nu ny, T) (K's
        entries by rows), ``phi`` (nu, T)."""
        kh = k - self.K_s.reshape(-1, 1)
        ph = phi + self.phi_s.reshape(-1, 1)
        return (_quadratic(self.P, x) + _quadratic(self._gain_form, kh)
                + _quadratic(np.eye(ph.shape[0]) / self.lam, ph))

    @functools.cached_property
    def _gain_form(self) -> np.ndarray:
        """tr(Gamma^-1 Kh Lambda^-1 Kh^T) = vec(Kh)^T (Gamma^-1 kron Lambda^-T) vec(Kh), vec by
        rows: the matrix of the gains' quadratic form."""
        return np.kron(np.linalg.inv(self.Gamma), np.linalg.inv(self.Lambda).T)


def _quadratic(M: np.ndarray, z: np.ndarray) -> np.ndarray:
    """z_t^T M z_t for every column z_t of ``z`` (m, T), summed over the entries of M: the
    matrices are small and the samples many, where a matrix product per sample is slower."""
    total = np.zeros(z.shape[1])
    for i in range(M.shape[0]):
        for j in range(i, M.shape[0]):
            weight = M[i, i] if i == j else M[i, j] + M[j, i]
            if weight != 0.0:
                total += weight * (z[i] * z[j])
    return total


@dataclass(frozen=True)
class LyapunovReport:
    """Whether V rose by more than ``tolerance`` between two samples after ``t_from``, the
    largest rise and where it ended."""

    max_rise: float
    t_rise: float
    tolerance: float
    t_from: float

    @property
    def holds(self) -> bool:
        return self.max_rise <= self.tolerance

    def describe(self) -> str:
        """One line for ``oscadapt run``."""
        if self.holds:
            return (f"Lyapunov monitor: V of Theorem 1 never rose by more than the tolerance "
                    f"{self.tolerance:.3g} from t = {self.t_from:g} (largest rise {self.max_rise:.3g})")
        return (f"Lyapunov monitor: V of Theorem 1 rose by {self.max_rise:.4g} up to t = "
                f"{self.t_rise:.6g} (tolerance {self.tolerance:.3g}): an assumption of the theorem "
                "does not hold for this run (or the law is modified)")

    def to_dict(self) -> dict:
        return {"holds": self.holds, "max_rise": self.max_rise, "t_rise": self.t_rise,
                "tolerance": self.tolerance, "t_from": self.t_from}


def monitor(t: np.ndarray, V: np.ndarray, rtol: float, t_from: float = 0.0) -> LyapunovReport:
    """The largest rise of V between consecutive samples at or after ``t_from``."""
    keep = t >= t_from - 1e-12
    tt, vv = t[keep], V[keep]
    tol = RISE_FACTOR * rtol * max(1.0, float(np.max(np.abs(V)))) if V.size else 0.0
    if vv.size < 2:
        return LyapunovReport(0.0, float(t_from), tol, float(t_from))
    rises = np.diff(vv)
    k = int(np.argmax(rises))
    return LyapunovReport(max(0.0, float(rises[k])), float(tt[k + 1]), tol, float(t_from))


def attach_monitor(schedule, traj) -> None:
    """Add V (column ``V``) and the monitor's report (``traj.diagnostics["lyapunov"]``) to a
    run of a state-space loop whose scenario has a ``[model]`` (V of the loop at t = 0, checked
    from the time adaptation starts). A loop following a command uses its error x - x_des and
    needs the command to be constant (the theorem's V is for a fixed equilibrium); with any
    other command, events that change the loop, or measurement noise or a disturbance (which
    the [model]'s V does not account for), nothing is added."""
    if "lyapunov" not in schedule.memo:
        schedule.memo["lyapunov"] = _monitored(schedule)
    found = schedule.memo["lyapunov"]
    if found is None or not len(traj.t):
        return
    V_of, x_des, t_from = found
    loop = schedule.segments[0].loop
    n, (nu, ny) = loop.n_plant, V_of.K_s.shape
    Y = np.array([traj[name] for name in loop.state_names])  # one row per state
    x = Y[:n] if x_des is None else Y[:n] - x_des.reshape(-1, 1)
    V = V_of.values_of_columns(x, Y[n:n + nu * ny], Y[n + nu * ny:n + nu * ny + nu])
    traj.data["V"] = V
    traj.diagnostics["lyapunov"] = monitor(traj.t, V, schedule.options.rtol, t_from).to_dict()


def _monitored(schedule) -> tuple[LyapunovFunction, np.ndarray | None, float] | None:
    """What :func:`attach_monitor` needs of a schedule (its V, the command's equilibrium for a
    loop that follows one, when adaptation starts), or None where the monitor does not apply."""
    from .command import Constant

    loops = {id(seg.loop): seg.loop for seg in schedule.segments}
    loop = schedule.segments[0].loop
    V_of = getattr(loop, "lyapunov", None)
    if V_of is None or len({(lp.plant, lp.controller, lp.command) for lp in loops.values()}) > 1:
        return None
    if loop.noise is not None or loop.disturbance is not None:
        return None
    x_des = None
    if loop.plant.state_names[0] == "r":  # command following: the error, about x_des
        if not isinstance(loop.command, Constant):
            return None
        x_des = np.zeros(loop.n_plant)
        x_des[0] = loop.command.value
        V_of = V_of.following(x_des)
    t_from = next((seg.t_start for seg in schedule.segments if seg.loop.adapting), np.inf)
    return V_of, x_des, t_from
