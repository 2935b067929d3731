"""Theorem 1 and its corollaries: the closed forms against the general Lyapunov path, the design
checks (each failure mode with its numbers), and the state-space plants and loop.

Paper: Hong & Bernstein (2001), sections 2-3; SPEC sections 2 and 7.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from oscadapt.control import (
    AdaptiveStateFeedback, Constant, DesignError, Sine, check_theorem1,
    companion, corollary1, corollary2, lyapunov_P, row_from_poles, theorem1,
)
from oscadapt.control.design import check_controllable
from oscadapt.control.theorem1 import check_positive_definite, check_positive_semidefinite
from oscadapt.errors import OscadaptError, ParameterError
from oscadapt.plants import CallablePlant, CanonicalPlant, LinearPlant
from oscadapt.sim import Schedule, Segment, SolverOptions, StateSpaceLoop, simulate_reference

signs = st.sampled_from([1, -1])
unit = st.floats(-1.0, 1.0, allow_nan=False)
gains = st.floats(0.05, 20.0, allow_nan=False)

# The MIMO example (examples/mimo-theorem1.toml): A_s = A - 3 B B^T, R = -(A_s + A_s^T), so P = I.
MIMO_A = np.array([[0.5, 1.0, 0.0], [0.0, 0.2, 1.0], [0.0, -1.0, -1.0]])
MIMO_B = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
MIMO_C = MIMO_B.T.copy()
MIMO_d = np.array([0.8, -0.5, 0.0])
MIMO_Ks = -3.0 * np.eye(2)
MIMO_R = np.array([[5.0, -1.0, 0.0], [-1.0, 5.6, 0.0], [0.0, 0.0, 2.0]])


def numbers_in(text: str) -> list[float]:
    return [float(s) for s in re.findall(r"[-+]?\d+(?:\.\d*)?(?:e[-+]?\d+)?", text)]


def assert_lists_eigenvalues(message: str, eig) -> None:
    """Every eigenvalue's real part (and |imaginary part|) appears in the message, to 4 digits."""
    bracket = message[message.rindex("["):]
    found = numbers_in(bracket)
    for lam in np.atleast_1d(eig):
        assert any(abs(v - lam.real) <= 1e-3 * max(1.0, abs(lam.real)) for v in found), (lam, message)
        if abs(np.imag(lam)) > 1e-9:
            assert any(abs(abs(v) - abs(lam.imag)) <= 1e-3 * max(1.0, abs(lam.imag)) for v in found), (lam, message)


def stated_residual(message: str) -> float:
    """The residual number a KYP DesignError states."""
    return float(re.search(r"\|\| = ([0-9.e+-]+) \(allowed", message).group(1))


def lyap_residual(A_s, P, R) -> float:
    return float(np.linalg.norm(A_s.T @ P + P @ A_s + R))


# --------------------------------------------------------------------------------------------
# n = 1: eqs. (17)-(18)
# --------------------------------------------------------------------------------------------
@settings(max_examples=100, deadline=None)
@given(a_s=st.floats(-50.0, -0.01), G=gains, L=gains, lam=gains, x=st.floats(-10, 10), sb=signs,
       K=unit, phi=unit)
def test_first_order_closed_form_is_eqs_17_18(a_s, G, L, lam, x, sb, K, phi):
    R = [[-2.0 * a_s]]
    P = lyapunov_P(companion([a_s]), R)
    assert P == pytest.approx(np.ones((1, 1)), rel=1e-12)           # P = 1
    ctrl = corollary2(sb, L, lam, a_s=[a_s], R=R, Gamma=G)
    assert ctrl.M == pytest.approx(np.array([[sb]]), rel=1e-12)     # B0^T P = sign b
    dK, dphi = ctrl.derivative([x], [x], [K, phi])
    assert dK == pytest.approx(-sb * G * L * x * x, rel=1e-12, abs=1e-300)   # (17), lambda1 = Gamma Lambda
    assert dphi == pytest.approx(-sb * lam * x, rel=1e-12, abs=1e-300)       # (18), lambda2 = lambda
    assert ctrl.control([x], [K, phi]) == pytest.approx([K * x + phi])


def test_first_order_hand_values():
    # a_s = -2, R = 4: P = 1. Gamma = 2, Lambda = 3, lambda = 5, sign b = -1, x = 2:
    # K' = +2 * 3 * 4 = 24, phi' = +5 * 2 = 10.
    ctrl = corollary2(-1, 3.0, 5.0, a_s=[-2.0], R=[[4.0]], Gamma=2.0)
    assert ctrl.derivative([2.0], [2.0], [0.0, 0.0]) == pytest.approx([24.0, 10.0])


# --------------------------------------------------------------------------------------------
# n = 2: P = [[-p a_s2 - a_s1, p], [p, 1]] and eqs. (19)-(21)
# --------------------------------------------------------------------------------------------
@st.composite
def second_order_designs(draw):
    p = draw(st.floats(0.1, 10.0))
    a_s1 = draw(st.floats(-20.0, -0.01))
    a_s2 = -p - draw(st.floats(0.01, 20.0))               # a_s2 < -p
    l1, l2 = draw(gains), draw(gains)
    l12 = draw(st.floats(-0.99, 0.99)) * math.sqrt(l1 * l2)   # lambda12^2 < lambda1 lambda2
    if draw(st.booleans()):
        l12 = 0.0
    l3 = draw(gains)
    G = draw(st.floats(0.1, 10.0))
    return p, a_s1, a_s2, l1, l2, l12, l3, G


@settings(max_examples=200, deadline=None)
@given(design=second_order_designs(), sb=signs, x=st.lists(st.floats(-10, 10), min_size=2, max_size=2),
       c=st.lists(st.floats(-5, 5), min_size=3, max_size=3))
def test_second_order_closed_form_equals_lyapunov_path(design, sb, x, c):
    p, a_s1, a_s2, l1, l2, l12, l3, G = design
    A_s = companion([a_s1, a_s2])
    R = np.diag([-2 * p * a_s1, -2 * p - 2 * a_s2])
    P = lyapunov_P(A_s, R)
    closed = np.array([[-p * a_s2 - a_s1, p], [p, 1.0]])
    scale = np.abs(closed).max()
    assert lyap_residual(A_s, P, R) <= 1e-10 * max(1.0, np.linalg.norm(R))
    assert lyap_residual(A_s, closed, R) <= 1e-10 * max(1.0, np.linalg.norm(R))
    np.testing.assert_allclose(P, closed, rtol=0, atol=1e-10 * scale)
    assert np.linalg.eigvalsh(P).min() > 0

    gain = np.array([[l1, l12], [l12, l2]])              # Gamma Lambda
    ctrl = corollary2(sb, gain / G, l3, a_s=[a_s1, a_s2], R=R, Gamma=G)
    np.testing.assert_allclose(ctrl.M, [[sb * p, sb * 1.0]], rtol=0, atol=1e-10 * scale)

    closed_form = AdaptiveStateFeedback.second_order(p, l1, l2, l3, lambda12=l12, sign_b=sb)
    expected = np.array(closed_form.derivative(x, c))
    got = ctrl.derivative(x, x, c)
    size = (1 + p) * max(l1, l2, l3, abs(l12)) * (1 + x[0] ** 2 + x[1] ** 2)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9 * size)
    np.testing.assert_allclose(closed_form.to_theorem1().derivative(x, x, c), expected, rtol=0, atol=1e-12 * size)
    assert ctrl.control(x, c) == pytest.approx([closed_form.control(x, c)], rel=1e-12, abs=1e-12)


def test_second_order_hand_values_through_corollary2():
    # p = 2, a_s = [-1, -3]: R = diag(4, 2), P = [[7, 2], [2, 1]]; Gamma Lambda = [[3, 1], [1, 5]].
    # sign b = -1, x = (1, 1): K1' = 3*2 + (3 + 2) + 1 = 12, K2' = 2 + 11 + 5 = 18, phi' = 7 * 3.
    P = lyapunov_P(companion([-1.0, -3.0]), np.diag([4.0, 2.0]))
    np.testing.assert_allclose(P, [[7.0, 2.0], [2.0, 1.0]], atol=1e-12)
    ctrl = corollary2(-1, [[1.5, 0.5], [0.5, 2.5]], 7.0, a_s=[-1.0, -3.0], R=np.diag([4.0, 2.0]), Gamma=2.0)
    np.testing.assert_allclose(ctrl.derivative([1.0, 1.0], [1.0, 1.0], [0, 0, 0]), [12.0, 18.0, 21.0], atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(n=st.integers(1, 4), b=st.floats(0.5, 3.0), sb=signs, data=st.data())
def test_corollary2_is_theorem1_with_gains_over_abs_b(n, b, sb, data):
    """Proof of Corollary 2: Theorem 1 with M = B^T P, Lambda / |b| and lambda / |b|."""
    b = sb * b
    poles = [-data.draw(st.floats(0.3, 3.0)) for _ in range(n)]
    Q = np.array(data.draw(st.lists(unit, min_size=n * n, max_size=n * n))).reshape(n, n)
    L = Q @ Q.T + np.eye(n)
    G, lam = data.draw(gains), data.draw(gains)
    x = np.array(data.draw(st.lists(st.floats(-3, 3), min_size=n, max_size=n)))
    c = np.array(data.draw(st.lists(st.floats(-3, 3), min_size=n + 1, max_size=n + 1)))
    cor = corollary2(sb, L, lam, poles=poles, Gamma=G)
    B = np.zeros((n, 1))
    B[-1, 0] = b
    P = lyapunov_P(companion(row_from_poles(poles)), np.eye(n))
    thm = theorem1(B.T @ P, [[G]], L / abs(b), lam / abs(b))
    size = (1 + np.abs(P).max()) * max(G, lam, np.abs(L).max()) * (1 + x @ x)
    np.testing.assert_allclose(cor.derivative(x, x, c), thm.derivative(x, x, c), rtol=0, atol=1e-10 * size)


# --------------------------------------------------------------------------------------------
# poles, companion, corollary 1
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("poles", [[-2.0], [-1.0, -3.0], [-1 + 2j, -1 - 2j], [-0.5, -1 + 1j, -1 - 1j],
                                   [-1.0, -1.5, -2.0], [-0.3 + 0.1j, -0.3 - 0.1j, -2 + 3j, -2 - 3j]])
def test_row_from_poles_gives_companion_with_those_poles(poles):
    a_s = row_from_poles(poles)
    assert a_s.shape == (len(poles),) and np.isrealobj(a_s)
    eig = np.linalg.eigvals(companion(a_s))
    assert np.sort_complex(eig) == pytest.approx(np.sort_complex(np.array(poles, dtype=complex)), abs=1e-8)


def test_row_from_poles_hand_values_and_errors():
    # (s + 1)(s + 1.5)(s + 2) = s^3 + 4.5 s^2 + 6.5 s + 3: a_s = [-3, -6.5, -4.5].
    assert row_from_poles([-1.0, -1.5, -2.0]) == pytest.approx([-3.0, -6.5, -4.5])
    A = companion([-3.0, -6.5, -4.5])
    np.testing.assert_array_equal(A, [[0, 1, 0], [0, 0, 1], [-3.0, -6.5, -4.5]])
    with pytest.raises(ParameterError, match="complex-conjugate pairs"):
        row_from_poles([-1 + 1j, -2.0])
    with pytest.raises(ParameterError, match="poles"):
        row_from_poles([])


@pytest.mark.parametrize("n, nu", [(1, 1), (2, 1), (3, 2), (4, 3)])
def test_corollary1_is_b_transpose_p(n, nu):
    rng = np.random.default_rng(n * 10 + nu)
    B = rng.normal(size=(n, nu))
    Q = rng.normal(size=(n, n))
    P = Q @ Q.T + np.eye(n)
    ctrl = corollary1(B, P, np.eye(nu) * 2.0, np.eye(n), 3.0)
    np.testing.assert_allclose(ctrl.M, B.T @ P, rtol=1e-14)
    assert (ctrl.nu, ctrl.ny, ctrl.nz) == (nu, n, n)
    if nu == 1 and n > 1:  # a single-input B may be given as a row
        np.testing.assert_allclose(corollary1(B.ravel().tolist(), P, 2.0, np.eye(n), 3.0).M, B.T @ P, rtol=1e-14)


def test_corollary1_rejects_bad_P():
    with pytest.raises(ParameterError, match=r"(?s)P = .*2 x 2 matrix \(B has 2 rows\)"):
        corollary1([[0.0], [1.0]], np.eye(3), 1.0, np.eye(2), 1.0)
    with pytest.raises(ParameterError, match=r"(?s)P = .*positive-definite.*eigenvalues \[-1\.\s+3\.\]"):
        corollary1([[0.0], [1.0]], [[1.0, 2.0], [2.0, 1.0]], 1.0, np.eye(2), 1.0)


def test_corollary1_one_state_two_inputs():
    """A 1 x 2 B of a one-state, two-input plant is not mistaken for a row given for a column."""
    ctrl = corollary1([[1.0, 2.0]], [[3.0]], np.eye(2), [[1.0]], 1.0)
    np.testing.assert_allclose(ctrl.M, [[3.0], [6.0]])


# --------------------------------------------------------------------------------------------
# Theorem 1's controller: construction errors
# --------------------------------------------------------------------------------------------
def test_theorem1_controller_shapes_names_and_law():
    rng = np.random.default_rng(3)
    M, G, L = rng.normal(size=(2, 3)), np.array([[2.0, 0.5], [0.5, 1.0]]), np.array([[3.0, 1.0], [1.0, 2.0]])
    ctrl = theorem1(M, G, L, 4.0)
    assert (ctrl.nu, ctrl.ny, ctrl.nz) == (2, 2, 3)
    assert ctrl.state_names == ("K1_1", "K1_2", "K2_1", "K2_2", "phi1", "phi2")
    y, z = rng.normal(size=2), rng.normal(size=3)
    K, phi = rng.normal(size=(2, 2)), rng.normal(size=2)
    c = ctrl.initial_state(K, phi)
    np.testing.assert_array_equal(c, np.concatenate([K.ravel(), phi]))
    np.testing.assert_allclose(ctrl.control(y, c), K @ y + phi, rtol=1e-14)
    dK = -G @ M @ np.outer(z, y) @ L
    np.testing.assert_allclose(ctrl.derivative(y, z, c), np.concatenate([dK.ravel(), -4.0 * M @ z]), rtol=1e-12)
    np.testing.assert_array_equal(ctrl.initial_state(), np.zeros(6))
    with pytest.raises(ParameterError, match="initial.K"):
        ctrl.initial_state(K=np.zeros((2, 3)))
    with pytest.raises(ParameterError, match="initial.phi"):
        ctrl.initial_state(phi=[1.0])


@pytest.mark.parametrize("which, value", [("Gamma", [[1.0, 0.0], [0.0, -2.0]]), ("Lambda", [[1.0, 3.0], [3.0, 1.0]])])
def test_theorem1_rejects_indefinite_gains_with_eigenvalues(which, value):
    kwargs = dict(M=np.eye(2), Gamma=np.eye(2), Lambda=np.eye(2), lam=1.0)
    kwargs[which] = value
    with pytest.raises(ParameterError, match=which) as exc:
        theorem1(**kwargs)
    assert "positive-definite" in str(exc.value)
    assert_lists_eigenvalues(str(exc.value), np.linalg.eigvalsh(value))


@pytest.mark.parametrize("lam", [0.0, -1.0, float("nan"), float("inf"), "5"])
def test_theorem1_rejects_bad_lambda(lam):
    with pytest.raises(ParameterError, match=r"^lambda = "):
        theorem1(np.eye(2), np.eye(2), np.eye(2), lam)


def test_theorem1_rejects_bad_shapes():
    with pytest.raises(ParameterError, match=r"(?s)Gamma = .*2 x 2 matrix \(M has 2 rows\)"):
        theorem1(np.eye(2), [[1.0]], np.eye(2), 1.0)
    with pytest.raises(ParameterError, match="(?s)Gamma = .*square"):
        theorem1(np.eye(2), np.ones((2, 3)), np.eye(2), 1.0)
    with pytest.raises(ParameterError, match="(?s)Lambda = .*symmetric"):
        theorem1(np.eye(2), np.eye(2), [[1.0, 0.5], [0.0, 1.0]], 1.0)
    with pytest.raises(ParameterError, match="^M = "):
        theorem1([[1.0, float("nan")]], [[1.0]], np.eye(2), 1.0)
    with pytest.raises(ParameterError, match="^M = "):
        theorem1("not a matrix", [[1.0]], np.eye(2), 1.0)


def test_check_positive_definite():
    np.testing.assert_array_equal(check_positive_definite("P", [[2.0, 1.0], [1.0, 2.0]]), [[2.0, 1.0], [1.0, 2.0]])
    with pytest.raises(ParameterError, match="(?s)P = .*positive-definite.*eigenvalues") as exc:
        check_positive_definite("P", [[1.0, 2.0], [2.0, 1.0]])
    assert_lists_eigenvalues(str(exc.value), [-1.0, 3.0])
    with pytest.raises(ParameterError, match="positive-definite"):      # semidefinite is not enough
        check_positive_definite("P", [[1.0, 1.0], [1.0, 1.0]])
    with pytest.raises(ParameterError, match="symmetric"):
        check_positive_definite("P", [[1.0, 1.0], [0.0, 1.0]])
    with pytest.raises(ParameterError, match="square"):
        check_positive_definite("P", [[1.0, 0.0]])
    np.testing.assert_array_equal(check_positive_semidefinite("R", [[1.0, 0.0], [0.0, 0.0]], 2), np.diag([1.0, 0.0]))
    with pytest.raises(ParameterError, match=r"(?s)R = .*positive-semidefinite.*eigenvalues"):
        check_positive_semidefinite("R", [[1.0, 0.0], [0.0, -0.5]], 2)


# --------------------------------------------------------------------------------------------
# corollary2: errors
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("sign_b", [0, 2, -2, 0.5, True, "+"])
def test_corollary2_rejects_bad_sign_b(sign_b):
    with pytest.raises(ParameterError, match=r"(?s)^sign_b = .*\+1 or -1"):
        corollary2(sign_b, np.eye(2), 1.0, a_s=[-1.0, -2.0])


def test_corollary2_needs_exactly_one_of_a_s_and_poles():
    with pytest.raises(ParameterError, match="exactly one of a_s and poles"):
        corollary2(1, np.eye(2), 1.0)
    with pytest.raises(ParameterError, match="exactly one of a_s and poles"):
        corollary2(1, np.eye(2), 1.0, a_s=[-1.0, -2.0], poles=[-1.0, -1.0])


@pytest.mark.parametrize("a_s", [[0.5], [1.0, -2.0], [-1.0, 0.0], [-1.0, -1.0, 1.0], [-3.0, -6.5, 4.5]])
def test_corollary2_rejects_non_hurwitz_a_s_with_eigenvalues(a_s):
    with pytest.raises(ParameterError, match=r"(?s)^a_s = .*Hurwitz") as exc:
        corollary2(1, np.eye(len(a_s)), 1.0, a_s=a_s)
    assert_lists_eigenvalues(str(exc.value), np.linalg.eigvals(companion(a_s)))


def test_corollary2_non_hurwitz_poles_error_names_poles():
    """The error names the key the user gave (poles), not the row derived from it."""
    with pytest.raises(ParameterError, match=r"^poles = \[1\.0, -1\.5, -2\.0\] .*negative real parts"):
        corollary2(1, np.eye(3), 1.0, poles=[1.0, -1.5, -2.0])
    with pytest.raises(ParameterError, match=r"^poles = .*negative real parts"):
        corollary2(1, np.eye(2), 1.0, poles=[0.5j, -0.5j])


def test_corollary2_accepts_a_scalar_pole():
    np.testing.assert_allclose(corollary2(1, 1.0, 1.0, poles=-2.0).M, [[0.25]])   # P = 1 / (2 * 2)


def test_corollary2_non_hurwitz_scalar_pole_is_a_parameter_error():
    with pytest.raises(ParameterError, match=r"^poles = .*negative real parts"):
        corollary2(1, 1.0, 1.0, poles=1.0)


def test_corollary2_rejects_bad_R_lambda_gamma_and_shapes():
    with pytest.raises(ParameterError, match="(?s)R = .*positive-semidefinite.*eigenvalues"):
        corollary2(1, np.eye(2), 1.0, a_s=[-1.0, -2.0], R=[[1.0, 0.0], [0.0, -1.0]])
    with pytest.raises(ParameterError, match=r"(?s)R = .*2 x 2"):
        corollary2(1, np.eye(2), 1.0, a_s=[-1.0, -2.0], R=np.eye(3))
    # R = v v^T with v = [1, -1], an eigenvector of A_s (poles -1, -2): (A_s, R) not controllable.
    with pytest.raises(DesignError, match=r"(?s)\(A_s, R\) is not controllable.*rank 1 < 2"):
        corollary2(1, np.eye(2), 1.0, poles=[-1.0, -2.0], R=[[1.0, -1.0], [-1.0, 1.0]])
    with pytest.raises(ParameterError, match=r"(?s)^Lambda = .*3 x 3 matrix \(got 2 x 2\)"):
        corollary2(1, np.eye(2), 1.0, a_s=[-1.0, -2.0, -3.0])
    with pytest.raises(ParameterError, match="(?s)^Lambda = .*positive-definite"):
        corollary2(1, -np.eye(2), 1.0, a_s=[-1.0, -2.0])
    with pytest.raises(ParameterError, match="(?s)^Gamma = .*positive-definite"):
        corollary2(1, np.eye(2), 1.0, a_s=[-1.0, -2.0], Gamma=-1.0)
    with pytest.raises(ParameterError, match=r"(?s)^Gamma = .*1 x 1"):
        corollary2(1, np.eye(2), 1.0, a_s=[-1.0, -2.0], Gamma=np.eye(2))
    for lam in (0.0, -2.0):
        with pytest.raises(ParameterError, match="^lambda = "):
            corollary2(1, np.eye(2), lam, a_s=[-1.0, -2.0])
    with pytest.raises(ParameterError, match="^a_s = "):
        corollary2(1, np.eye(2), 1.0, a_s=[-1.0, float("inf")])


def test_corollary2_default_R_is_identity_and_poles_equal_a_s():
    by_poles = corollary2(-1, np.eye(3), 2.0, poles=[-1.0, -1.5, -2.0])
    by_row = corollary2(-1, np.eye(3), 2.0, a_s=[-3.0, -6.5, -4.5], R=np.eye(3))
    np.testing.assert_allclose(by_poles.M, by_row.M, rtol=1e-12)
    P = lyapunov_P(companion([-3.0, -6.5, -4.5]), np.eye(3))
    np.testing.assert_allclose(by_poles.M, -P[-1:, :], rtol=1e-12)


# --------------------------------------------------------------------------------------------
# check_theorem1: the design checks and each failure mode
# --------------------------------------------------------------------------------------------
def test_check_theorem1_passes_the_mimo_example():
    rep = check_theorem1(MIMO_A, MIMO_B, MIMO_C, MIMO_C, np.eye(2), MIMO_Ks, R=MIMO_R, d=MIMO_d)
    np.testing.assert_allclose(rep.A_s, MIMO_A - 3 * MIMO_B @ MIMO_B.T, atol=1e-15)
    np.testing.assert_allclose(rep.P, np.eye(3), atol=1e-12)
    assert rep.kyp_residual < 1e-12
    np.testing.assert_allclose(rep.phi_s, [0.8, -0.5], atol=1e-14)     # B phi_s = d
    assert np.max(rep.eigenvalues.real) < 0
    assert lyap_residual(rep.A_s, rep.P, MIMO_R) < 1e-12


def test_check_theorem1_non_hurwitz_lists_eigenvalues():
    with pytest.raises(DesignError, match=r"A_s = A \+ B K_s C is not Hurwitz: eigenvalues") as exc:
        check_theorem1(MIMO_A, MIMO_B, MIMO_C, MIMO_C, np.eye(2), np.zeros((2, 2)), R=MIMO_R, d=MIMO_d)
    assert_lists_eigenvalues(str(exc.value), [0.5, -0.4 + 0.8j, -0.4 - 0.8j])


def test_check_theorem1_marginally_stable_is_not_hurwitz():
    with pytest.raises(DesignError, match="not Hurwitz"):
        check_theorem1([[0.0, 1.0], [-1.0, 0.0]], [[0.0], [1.0]], np.eye(2), np.eye(2), [[0.0, 1.0]], [[0.0, 0.0]])


def test_check_theorem1_not_controllable():
    A = np.diag([-1.0, -2.0])
    with pytest.raises(DesignError, match=r"\(A_s, R\) is not controllable: the controllability matrix has rank 1 < 2"):
        check_theorem1(A, np.eye(2), np.eye(2), np.eye(2), np.eye(2), np.zeros((2, 2)), R=np.diag([1.0, 0.0]))
    check_controllable(A, np.ones((2, 2)))      # R = [[1, 1], [1, 1]] couples the modes: controllable


A0 = np.array([[0.0, 1.0], [0.0, 0.0]])   # a double integrator in canonical form


def test_check_theorem1_kyp_residual():
    A_s = companion([-2.0, -3.0])
    B = np.array([[0.0], [1.0]])
    P = lyapunov_P(A_s, np.eye(2))
    M = 2.0 * B.T @ P
    with pytest.raises(DesignError, match="KYP condition B\\^T P = M E fails") as exc:
        check_theorem1(A0, B, np.eye(2), np.eye(2), M, [[-2.0, -3.0]])
    stated = stated_residual(str(exc.value))
    # ||B^T P - M E|| / ||B^T P|| = ||-B^T P|| / ||B^T P|| = 1
    assert stated == pytest.approx(1.0, rel=2e-3)
    assert "allowed 1e-08" in str(exc.value)
    # and the right M passes, with the residual reported
    rep = check_theorem1(A0, B, np.eye(2), np.eye(2), B.T @ P, [[-2.0, -3.0]])
    assert rep.kyp_residual < 1e-14


def test_check_theorem1_kyp_residual_is_the_stated_ratio():
    """With ||B^T P|| < 1 the stated number is still ||B^T P - M E|| / ||B^T P|| (not over max(1, .))."""
    B = np.array([[0.0], [0.2]])                  # ||B^T P|| < 1
    A_s = companion([-2.0, -3.0])
    P = lyapunov_P(A_s, np.eye(2))
    assert np.linalg.norm(B.T @ P) < 1
    M = 2.0 * B.T @ P                              # ||B^T P - M E|| / ||B^T P|| = 1
    with pytest.raises(DesignError) as exc:
        check_theorem1(A0, B, np.eye(2), np.eye(2), M, [[-10.0, -15.0]])
    assert stated_residual(str(exc.value)) == pytest.approx(1.0, rel=2e-3)


def test_check_theorem1_unmatched_disturbance():
    A_s = companion([-2.0, -3.0])
    B = np.array([[0.0], [1.0]])
    P = lyapunov_P(A_s, np.eye(2))
    with pytest.raises(DesignError, match=r"(?s)B phi_s = d has no solution .*residual 1\b"):
        check_theorem1(A0, B, np.eye(2), np.eye(2), B.T @ P, [[-2.0, -3.0]], d=[1.0, 0.5])
    rep = check_theorem1(A0, B, np.eye(2), np.eye(2), B.T @ P, [[-2.0, -3.0]], d=[0.0, 0.5])
    assert rep.phi_s == pytest.approx([0.5])


def test_check_theorem1_bad_shapes():
    ok = dict(A=MIMO_A, B=MIMO_B, C=MIMO_C, E=MIMO_C, M=np.eye(2), K_s=MIMO_Ks, R=MIMO_R, d=MIMO_d)

    def check(**change):
        check_theorem1(**{**ok, **change})

    with pytest.raises(DesignError, match="A must be square, got 2 x 3"):
        check(A=np.ones((2, 3)))
    with pytest.raises(ParameterError, match=r"(?s)^B = .*3 x 2 matrix \(got 2 x 2\)"):
        check(B=np.eye(2))
    with pytest.raises(ParameterError, match=r"(?s)^C = .*\(got 2 x 2\)"):
        check(C=np.eye(2))
    with pytest.raises(ParameterError, match=r"(?s)^M = .*2 x 2 matrix \(got 2 x 3\)"):
        check(M=np.ones((2, 3)))
    with pytest.raises(ParameterError, match=r"(?s)^K_s = .*2 x 2 matrix \(got 1 x 2\)"):
        check(K_s=[[-3.0, 0.0]])
    with pytest.raises(ParameterError, match=r"(?s)^R = .*3 x 3"):
        check(R=np.eye(2))
    with pytest.raises(ParameterError, match=r"(?s)^d = .*3 numbers \(got 2\)"):
        check(d=[1.0, 2.0])
    assert issubclass(DesignError, OscadaptError) and issubclass(DesignError, ValueError)


# --------------------------------------------------------------------------------------------
# plants
# --------------------------------------------------------------------------------------------
def test_linear_plant_by_hand():
    A = [[0.0, 1.0, 0.0], [-2.0, -0.5, 1.0], [0.3, 0.0, -1.0]]
    B = [[0.0, 1.0], [1.0, 0.0], [2.0, -1.0]]
    C = [[1.0, 0.0, 0.0]]
    E = [[0.0, 1.0, 1.0], [1.0, 0.0, 0.0]]
    pl = LinearPlant(A, B, d=[0.1, 0.2, 0.3], C=C, E=E)
    x, u = np.array([1.0, -2.0, 3.0]), np.array([0.5, -1.0])
    # row 1: -2 + (-1) + 0.1; row 2: -2 + 1 + 3 + 0.5 + 0.2; row 3: 0.3 - 3 + 1 + 1 + 0.3
    np.testing.assert_allclose(pl.derivative(0.0, x, u), [-2.9, 2.7, -0.4], atol=1e-14)
    y, z = pl.measured(0.0, x)
    np.testing.assert_allclose(y, [1.0])
    np.testing.assert_allclose(z, [1.0, 1.0])
    assert pl.nu == 2 and pl.state_names == ("x1", "x2", "x3")
    single = LinearPlant([[0.0, 1.0], [-1.0, 0.0]], [0.0, 2.0])        # a row B for one input
    assert single.B.shape == (2, 1) and single.nu == 1
    np.testing.assert_allclose(single.derivative(0.0, np.array([1.0, 1.0]), np.array([3.0])), [1.0, 5.0])
    np.testing.assert_array_equal(single.C, np.eye(2))
    np.testing.assert_array_equal(single.d, np.zeros(2))


def test_linear_plant_errors():
    with pytest.raises(ParameterError, match="(?s)^A = .*square"):
        LinearPlant(np.ones((2, 3)), np.ones((2, 1)))
    with pytest.raises(ParameterError, match=r"(?s)^B = .*2 x 1 matrix \(got 3 x 1\)"):
        LinearPlant(np.eye(2), np.ones((3, 1)))
    with pytest.raises(ParameterError, match=r"^C = "):
        LinearPlant(np.eye(2), np.ones((2, 1)), C=np.ones((1, 3)))
    with pytest.raises(ParameterError, match=r"^E = "):
        LinearPlant(np.eye(2), np.ones((2, 1)), E=np.ones((1, 3)))
    with pytest.raises(ParameterError, match=r"^d = "):
        LinearPlant(np.eye(2), np.ones((2, 1)), d=[1.0])


def test_canonical_plant_by_hand():
    pl = CanonicalPlant([1.0, -0.5, 0.2], 2.0, 0.7)
    assert pl.state_names == ("r", "rdot", "rddot") and pl.nu == 1
    x = np.array([1.0, 2.0, -1.0])
    # r''' = 1*1 - 0.5*2 + 0.2*(-1) + 2*0.3 + 0.7 = 1.1
    np.testing.assert_allclose(pl.derivative(0.0, x, np.array([0.3])), [2.0, -1.0, 1.1], atol=1e-14)
    y, z = pl.measured(0.0, x, Constant(1.0))
    np.testing.assert_allclose(y, [0.0, 2.0, -1.0])
    np.testing.assert_allclose(z, y)
    s = Sine(amplitude=2.0, omega=3.0, offset=0.5)
    t = 0.4
    want = x - np.array([0.5 + 2 * math.sin(1.2), 6 * math.cos(1.2), -18 * math.sin(1.2)])
    np.testing.assert_allclose(pl.measured(t, x, s)[0], want, atol=1e-14)
    A, B, d = pl.companion()
    np.testing.assert_array_equal(A, [[0, 1, 0], [0, 0, 1], [1.0, -0.5, 0.2]])
    np.testing.assert_array_equal(B, [[0], [0], [2.0]])
    np.testing.assert_array_equal(d, [0, 0, 0.7])
    u = np.array([0.3])
    np.testing.assert_allclose(pl.derivative(0.0, x, u), A @ x + B @ u + d, atol=1e-14)
    assert CanonicalPlant([1.0]).state_names == ("r",)
    assert CanonicalPlant([1.0, 2.0, 3.0, 4.0, 5.0]).state_names == ("r", "rdot", "rddot", "r_d3", "r_d4")
    one = CanonicalPlant([-2.0], -1.0, 0.5)
    np.testing.assert_allclose(one.derivative(0.0, np.array([3.0]), np.array([1.0])), [-6.0 - 1.0 + 0.5])


def test_canonical_plant_errors():
    with pytest.raises(ParameterError, match=r"(?s)^b = 0.* non-zero"):
        CanonicalPlant([1.0, 2.0], 0.0)
    with pytest.raises(ParameterError, match="^a = "):
        CanonicalPlant([])
    with pytest.raises(ParameterError, match="^d0 = "):
        CanonicalPlant([1.0], 1.0, float("nan"))


def test_callable_plant_by_hand():
    def f(t, x, u, params):
        return [x[1], -params["k"] * math.sin(x[0]) + params["b"] * u[0] + t]

    pl = CallablePlant(f, 2, params={"k": 2.0, "b": 3.0}, output=lambda t, x, p: x[0],
                       performance=lambda t, x, p: [x[0] + x[1]])
    x = np.array([0.5, -1.0])
    np.testing.assert_allclose(pl.derivative(0.25, x, np.array([2.0])), [-1.0, -2 * math.sin(0.5) + 6.0 + 0.25])
    y, z = pl.measured(0.0, x)
    np.testing.assert_allclose(y, [0.5])
    np.testing.assert_allclose(z, [-0.5])
    assert pl.state_names == ("x1", "x2")
    full = CallablePlant(f, 2, params={"k": 1.0, "b": 1.0}, names=("theta", "omega"))
    assert full.state_names == ("theta", "omega")
    np.testing.assert_array_equal(full.measured(0.0, x)[0], x)


def test_callable_plant_errors():
    pl = CallablePlant(lambda t, x, u, p: [x[0], x[1]], 3)
    with pytest.raises(ParameterError, match=r"(?s)^f = .*3 derivatives \(got 2\)"):
        pl.derivative(0.0, np.zeros(3), np.zeros(1))
    with pytest.raises(ParameterError, match="^f = "):
        CallablePlant("not callable", 2)
    for key, kwargs in [("n_states", dict(n_states=0)), ("n_states", dict(n_states=2.0)),
                        ("n_states", dict(n_states=True)), ("nu", dict(n_states=2, nu=0))]:
        with pytest.raises(ParameterError, match=f"^{key} = "):
            CallablePlant(lambda t, x, u, p: x, **kwargs)
    with pytest.raises(ParameterError, match=r"(?s)^names = .*2 state names"):
        CallablePlant(lambda t, x, u, p: x, 2, names=("a",))
    for names in (("a", "b\nimport os"), ("a", ""), ("a", 3)):  # a line break would end a comment of the generated code
        with pytest.raises(ParameterError, match=r"(?s)^names = .*printable characters"):
            CallablePlant(lambda t, x, u, p: x, 2, names=names)


# --------------------------------------------------------------------------------------------
# StateSpaceLoop
# --------------------------------------------------------------------------------------------
def test_state_space_loop_derivative_by_hand():
    pl = LinearPlant(MIMO_A, MIMO_B, d=MIMO_d, C=MIMO_C, E=MIMO_C)
    ctrl = theorem1(np.eye(2), 5 * np.eye(2), [[2.0, 0.5], [0.5, 2.0]], 5.0)
    loop = StateSpaceLoop(pl, ctrl)
    assert loop.state_names == ("x1", "x2", "x3", "K1_1", "K1_2", "K2_1", "K2_2", "phi1", "phi2")
    rng = np.random.default_rng(5)
    yv = rng.normal(size=9)
    x, K, phi = yv[:3], yv[3:7].reshape(2, 2), yv[7:]
    y = MIMO_C @ x
    u = K @ y + phi
    dx = MIMO_A @ x + MIMO_B @ u + MIMO_d
    dK = -5 * np.outer(y, np.array([[2.0, 0.5], [0.5, 2.0]]) @ y)
    want = np.concatenate([dx, dK.ravel(), -5.0 * y])
    np.testing.assert_allclose(loop.derivative(0.0, yv), want, rtol=1e-12, atol=1e-14)
    held = StateSpaceLoop(pl, ctrl, adapting=False)
    np.testing.assert_allclose(held.derivative(0.0, yv), np.concatenate([dx, np.zeros(6)]), rtol=1e-12, atol=1e-14)
    out = loop.outputs(0.0, yv)
    assert set(out) == {"y1", "y2", "u1", "u2"}
    assert out["u1"] == pytest.approx(u[0]) and out["y2"] == pytest.approx(y[1])
    np.testing.assert_array_equal(loop.initial_vector({"x": [1, 2, 3]}), [1, 2, 3, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(loop.initial_vector({"x2": 4.0, "phi": [1.0, 2.0]}), [0, 4, 0, 0, 0, 0, 0, 1, 2])
    with pytest.raises(ParameterError, match=r"(?s)initial.x = .*3 numbers"):
        loop.initial_vector({"x": [1.0, 2.0]})


def test_state_space_loop_shape_mismatches():
    pl = LinearPlant(MIMO_A, MIMO_B, C=MIMO_C, E=MIMO_C)
    with pytest.raises(ParameterError, match=r"(?s)^controller = .*1 input.*2 input\(s\), as the plant has"):
        StateSpaceLoop(pl, theorem1([[1.0, 0.0]], [[1.0]], np.eye(2), 1.0))
    with pytest.raises(ParameterError, match=r"(?s)^controller.Lambda = '3 x 3' .*2 x 2 \(y has 2 entries\)"):
        StateSpaceLoop(pl, theorem1(np.ones((2, 2)), np.eye(2), np.eye(3), 1.0))
    with pytest.raises(ParameterError, match=r"(?s)^controller.M = '2 x 3' .*2 x 2 \(z has 2 entries\)"):
        StateSpaceLoop(pl, theorem1(np.ones((2, 3)), np.eye(2), np.eye(2), 1.0))
    with pytest.raises(ParameterError, match=r"(?s)^controller = 'AdaptiveStateFeedback' .*Theorem 1 controller"):
        StateSpaceLoop(CanonicalPlant([0.0, 0.0]), AdaptiveStateFeedback.second_order(1.0, 1.0, 1.0, 1.0))
    ok = StateSpaceLoop(CanonicalPlant([0.0, 0.0]), AdaptiveStateFeedback.second_order(1.0, 1.0, 1.0, 1.0).to_theorem1())
    assert ok.state_names == ("r", "rdot", "K1", "K2", "phi")


def test_callable_plant_loop_equals_linear_plant_loop():
    """The same linear plant as a LinearPlant and as a CallablePlant gives the same run."""
    A, B, d = MIMO_A, MIMO_B, MIMO_d
    lin = LinearPlant(A, B, d=d, C=MIMO_C, E=MIMO_C)
    call = CallablePlant(lambda t, x, u, p: p["A"] @ x + p["B"] @ u + p["d"], 3, nu=2,
                         params={"A": A, "B": B, "d": d}, output=lambda t, x, p: MIMO_C @ x,
                         performance=lambda t, x, p: MIMO_C @ x)
    ctrl = theorem1(np.eye(2), 5 * np.eye(2), [[2.0, 0.5], [0.5, 2.0]], 5.0)
    opts = SolverOptions(rtol=1e-10, atol=1e-12)
    runs = [simulate_reference(Schedule((Segment(0.0, 5.0, StateSpaceLoop(p, ctrl)),),
                                        initial={"x": [1.0, -1.0, 0.5]}, output_dt=0.05, options=opts))
            for p in (lin, call)]
    for key in ("x1", "x2", "x3", "K1_2", "phi1", "phi2", "u1", "y2"):
        np.testing.assert_allclose(runs[0][key], runs[1][key], rtol=0, atol=1e-12)
