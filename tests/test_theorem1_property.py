"""Theorem 1 holds in simulation (SPEC section 7, "Truth"): random canonical plants under Corollary 2.

For the plant r^(n) = a . [r, ..., r^(n-1)] + b u + d0 (command 0, so x = [r, ..., r^(n-1)]),
i.e. x' = A x + B u + d with B = b e_n, d = d0 e_n, under Corollary 2's law

    u = K x + phi,   K' = -Gamma (B0^T P x) x^T Lambda,   phi' = -lambda B0^T P x,

with B0 = sign(b) e_n and P from 0 = A_s^T P + P A_s + R (R = I). By the proof of Corollary 2
this is Theorem 1 with M = B^T P, Lambda_T = Lambda / |b| and lambda_T = lambda / |b|. With
K_s = (a_s - a) / b, phi_s = d0 / b (B phi_s = d), Khat = K - K_s and phihat = phi + phi_s the
closed loop is x' = A_s x + B Khat x + B phihat, and Theorem 1's Lyapunov function is

    V = x^T P x + |b| Khat Lambda^-1 Khat^T / Gamma + |b| phihat^2 / lambda,   V' = -x^T R x.

V' = -x^T R x is checked pointwise from the loop's own right-hand side (no integration), then
along simulated runs: V never increases, V(0) - V(T) equals the integral of x^T R x, and
x^T R x ends below its initial value.

The initial gains are drawn as K(0) = K_s + Khat(0), phi(0) = -phi_s + phihat(0) with Khat(0),
phihat(0) in [-1, 1]: "random initial K, phi" measured from the ideal gains, so that every run
converges well within t_end = 20 (with K(0) drawn independently of K_s, which for n = 4 can be
~100, x^T R x can still be growing at t = 20 although V decreases: the theorem gives no rate).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from oscadapt.control import companion, corollary2, lyapunov_P, row_from_poles
from oscadapt.plants import CanonicalPlant
from oscadapt.sim import Schedule, Segment, SolverOptions, StateSpaceLoop, simulate_reference

T_END = 20.0
DT = 0.01
OPTIONS = SolverOptions(rtol=1e-10, atol=1e-12)

# Tolerances (relative):
# * V never increases by more than V_RISE * V(0): the integrator's local error is ~1e-10 relative
#   per step, the dense-output samples carry about that too; 1e-6 leaves four orders of margin.
V_RISE = 1e-6
# * V(0) - V(T) against the integral of x^T R x on the samples (h = 0.01). The composite
#   trapezoid rule has the Euler-Maclaurin error (h^2 / 12) [f'(T) - f'(0)] + O(h^4) for
#   f = x^T R x; we subtract that leading term, with f' = 2 x^T R x' evaluated exactly from the
#   loop's right-hand side at both ends, leaving O(h^4). Where a fast adaptive transient is not
#   resolved by the grid (large P from slow poles, high gains: x^T R x can fall by 99% within
#   0.04 s) that remainder is not small, so the allowance adds the rule's own error estimate,
#   the Richardson difference |I_h - I_2h| (about 15 times the error of I_h for an O(h^4) rule,
#   3 times for the plain trapezoid's O(h^2)), and 1e-7 V(0) for the integrator's global error
#   in V (rtol 1e-10 per step, ~1e3 steps; V(0) - V(T) can be 1e-5 V(0) when adaptation is
#   fast). Measured: 300 numpy-random cases, corrected <= 3e-7 relative, plain <= 8e-4; 1500
#   hypothesis cases (which find the fast transients), corrected <= 6.1e-5, plain <= 1.3e-3.
INTEGRAL_CORRECTED = 1e-4
INTEGRAL_PLAIN = 1e-2
INTEGRATOR = 1e-7


def trapezoid(t, f, fprime=None):
    """The composite trapezoid rule, with the Euler-Maclaurin end correction if f'(0), f'(T) given."""
    h = np.diff(t)
    total = float(np.sum(0.5 * (f[1:] + f[:-1]) * h))
    if fprime is not None:
        total -= float(h[0] * h[-1] / 12 * (fprime[1] - fprime[0]))
    return total


@dataclass
class Case:
    a: np.ndarray
    b: float
    d0: float
    poles: list
    Gamma: float
    Lambda: np.ndarray
    lam: float
    x0: np.ndarray
    Khat0: np.ndarray
    phihat0: float

    @property
    def n(self) -> int:
        return self.a.size


def make_case(n, a, b_abs, sign, d0, reals, pairs, Gamma, Q, eps, lam, x_dir, x_norm, Khat0, phihat0) -> Case:
    poles = list(reals) + [complex(re, s * im) for re, im in pairs for s in (1, -1)]
    assert len(poles) == n
    Q = np.asarray(Q, dtype=float).reshape(n, n)
    x = np.asarray(x_dir, dtype=float)
    if np.linalg.norm(x) < 1e-3:
        x = np.eye(n)[0]
    x = x * (x_norm / np.linalg.norm(x))
    return Case(np.asarray(a, dtype=float), sign * b_abs, d0, poles, Gamma, Q @ Q.T + eps * np.eye(n), lam,
                x, np.asarray(Khat0, dtype=float), float(phihat0))


def random_case(rng: np.random.Generator) -> Case:
    n = int(rng.integers(1, 5))
    k = int(rng.integers(0, n // 2 + 1))
    return make_case(n, rng.uniform(-3, 3, n), rng.uniform(0.5, 3), rng.choice([-1, 1]), rng.uniform(-2, 2),
                     -rng.uniform(0.3, 3, n - 2 * k), [(-rng.uniform(0.3, 3), rng.uniform(0.1, 2)) for _ in range(k)],
                     rng.uniform(0.2, 5), rng.uniform(-1, 1, n * n), rng.uniform(0.2, 3), rng.uniform(0.2, 5),
                     rng.uniform(-1, 1, n), rng.uniform(0.5, 2), rng.uniform(-1, 1, n), rng.uniform(-1, 1))


@st.composite
def cases(draw) -> Case:
    fl = lambda lo, hi: st.floats(lo, hi, allow_nan=False, allow_infinity=False)  # noqa: E731
    n = draw(st.integers(1, 4))
    k = draw(st.integers(0, n // 2))
    vec = lambda m, lo, hi: draw(st.lists(fl(lo, hi), min_size=m, max_size=m))  # noqa: E731
    return make_case(
        n, vec(n, -3, 3), draw(fl(0.5, 3)), draw(st.sampled_from([1, -1])), draw(fl(-2, 2)),
        [-p for p in vec(n - 2 * k, 0.3, 3)], [(-draw(fl(0.3, 3)), draw(fl(0.1, 2))) for _ in range(k)],
        draw(fl(0.2, 5)), vec(n * n, -1, 1), draw(fl(0.2, 3)), draw(fl(0.2, 5)),
        vec(n, -1, 1), draw(fl(0.5, 2)), vec(n, -1, 1), draw(fl(-1, 1)))


class Lyapunov:
    """Theorem 1's V for a case, and its derivative along the loop's vector field."""

    def __init__(self, case: Case):
        n = case.n
        self.case = case
        self.a_s = row_from_poles(case.poles)
        self.P = lyapunov_P(companion(self.a_s), np.eye(n))
        self.K_s = (self.a_s - case.a) / case.b
        self.phi_s = case.d0 / case.b
        self.Linv = np.linalg.inv(case.Lambda)
        self.controller = corollary2(int(np.sign(case.b)), case.Lambda, case.lam, poles=case.poles, Gamma=case.Gamma)
        self.loop = StateSpaceLoop(CanonicalPlant(case.a, case.b, case.d0), self.controller)

    def split(self, y):
        n = self.case.n
        return y[..., :n], y[..., n:2 * n] - self.K_s, y[..., 2 * n] + self.phi_s

    def V(self, y) -> np.ndarray:
        c = self.case
        x, Kh, ph = self.split(np.asarray(y))
        return (np.einsum("...i,ij,...j->...", x, self.P, x)
                + abs(c.b) / c.Gamma * np.einsum("...i,ij,...j->...", Kh, self.Linv, Kh)
                + abs(c.b) * ph ** 2 / c.lam)

    def Vdot_terms(self, t, y):
        """(x-term, K-term, phi-term) of dV/dt = grad V . f(y), and x^T R x."""
        c, n = self.case, self.case.n
        f = self.loop.derivative(t, y)
        x, Kh, ph = self.split(y)
        return (2 * x @ self.P @ f[:n], 2 * abs(c.b) / c.Gamma * Kh @ self.Linv @ f[n:2 * n],
                2 * abs(c.b) * ph * f[2 * n] / c.lam, x @ x)

    def y0(self) -> np.ndarray:
        c = self.case
        return np.concatenate([c.x0, self.K_s + c.Khat0, [-self.phi_s + c.phihat0]])

    def simulate(self):
        c = self.case
        init = {"x": c.x0, "K": [self.K_s + c.Khat0], "phi": [-self.phi_s + c.phihat0]}
        sched = Schedule((Segment(0.0, T_END, self.loop),), initial=init, output_dt=DT, options=OPTIONS)
        np.testing.assert_array_equal(sched.y0(), self.y0())
        traj = simulate_reference(sched)
        Y = np.column_stack([traj[name] for name in self.loop.state_names])
        return traj, Y


def check_case(case: Case) -> dict:
    """Every assertion for one case; returns the measured figures."""
    lyap = Lyapunov(case)
    n = case.n

    # V' = -x^T R x pointwise, from the loop's vector field (the signs of Khat, phihat, Lambda / |b|)
    rng = np.random.default_rng(0)
    for y in [lyap.y0()] + [lyap.y0() + rng.normal(size=2 * n + 1) for _ in range(3)]:
        tx, tK, tphi, xRx = lyap.Vdot_terms(0.0, y)
        scale = abs(tx) + abs(tK) + abs(tphi) + xRx
        assert tx + tK + tphi == pytest.approx(-xRx, abs=1e-10 * scale)

    traj, Y = lyap.simulate()
    assert traj.status == "ok", traj.message
    assert traj.t[-1] == pytest.approx(T_END)
    np.testing.assert_allclose(Y[:, :n], np.column_stack([traj[f"x{i + 1}"] for i in range(n)]), rtol=0, atol=0)
    V = lyap.V(Y)
    V0 = V[0]
    assert V0 > 0

    # V never increases (beyond the integration tolerance)
    running_min = np.minimum.accumulate(V)
    rise = float(np.max(V[1:] - running_min[:-1]) / V0)
    step_rise = float(np.max(np.diff(V)) / V0)
    assert rise <= V_RISE, f"V rose by {rise:.3g} V(0)"

    # V(0) - V(T) = integral of x^T R x (R = I)
    f = np.einsum("ti,ti->t", Y[:, :n], Y[:, :n])
    assert np.allclose(np.diff(traj.t), DT, rtol=1e-9) and (traj.t.size - 1) % 2 == 0
    fprime = [2 * Y[k, :n] @ lyap.loop.derivative(traj.t[k], Y[k])[:n] for k in (0, -1)]
    corrected, corrected_2h = trapezoid(traj.t, f, fprime), trapezoid(traj.t[::2], f[::2], fprime)
    plain, plain_2h = trapezoid(traj.t, f), trapezoid(traj.t[::2], f[::2])
    drop = float(V0 - V[-1])
    assert drop > 0
    assert abs(corrected - drop) <= INTEGRAL_CORRECTED * drop + abs(corrected - corrected_2h) + INTEGRATOR * V0
    assert abs(plain - drop) <= INTEGRAL_PLAIN * drop + abs(plain - plain_2h) + INTEGRATOR * V0

    # R x -> 0: x^T R x ends below its initial value
    assert f[-1] < f[0], f"x^T R x went from {f[0]:.3g} to {f[-1]:.3g}"
    return {"rise": rise, "step_rise": step_rise, "integral": abs(corrected - drop) / drop,
            "plain": abs(plain - drop) / drop, "final_ratio": float(f[-1] / f[0])}


@settings(max_examples=200, deadline=None)
@given(case=cases())
def test_theorem1_lyapunov_function_decreases(case):
    check_case(case)


def test_lyapunov_function_on_a_seeded_batch():
    """50 seeded cases; prints the worst figures (run with -s to see them)."""
    rng = np.random.default_rng(20010601)
    figures = [check_case(random_case(rng)) for _ in range(50)]
    worst = {key: max(f[key] for f in figures) for key in figures[0]}
    print(f"\nTheorem 1 on 50 seeded canonical plants (n = 1..4, t_end = {T_END:g}, rtol 1e-10): "
          f"worst V rise above its running minimum {worst['rise']:.3g} V(0); largest one-sample change "
          f"of V {worst['step_rise']:.3g} V(0); "
          f"integral identity error {worst['integral']:.3g} (corrected trapezoid), {worst['plain']:.3g} "
          f"(plain); largest final / initial x^T R x {worst['final_ratio']:.3g}")
    assert worst["rise"] <= V_RISE
    assert worst["integral"] <= INTEGRAL_CORRECTED     # on these resolved cases, without allowances


def test_unresolved_fast_transient_case():
    """A case hypothesis found: slow repeated poles make P large (eigenvalue ~ 1e3), adaptation
    kills x4 within ~0.04 s, and V(0) - V(T) is 5e-5 V(0); the identity still holds within the
    quadrature's own error estimate."""
    case = Case(np.zeros(4), 1.0, 0.0, [-0.375, -0.375, -0.3125, -0.3125], 4.0, np.eye(4), 1.0,
                np.array([0.0, 0.0, 0.0, 2.0]), np.zeros(4), 0.0)
    figures = check_case(case)
    assert figures["integral"] < 1e-3


def test_lyapunov_check_detects_a_wrong_sign():
    """The pointwise check can fail: with sign_b of the wrong sign, V' = -x^T R x breaks."""
    case = make_case(2, [1.0, -0.5], 2.0, 1, 0.5, [-1.0, -2.0], [], 1.0, [1, 0, 0, 1], 0.5, 1.0,
                     [1.0, 0.0], 1.0, [0.5, -0.5], 0.5)
    lyap = Lyapunov(case)
    lyap.controller = corollary2(-1, case.Lambda, case.lam, poles=case.poles, Gamma=case.Gamma)
    lyap.loop = StateSpaceLoop(CanonicalPlant(case.a, case.b, case.d0), lyap.controller)
    tx, tK, tphi, xRx = lyap.Vdot_terms(0.0, lyap.y0())
    assert abs(tx + tK + tphi + xRx) > 1e-3
