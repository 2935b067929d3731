"""Design checks: does a plant satisfy what Theorem 1 assumes?

The adaptive law runs without a plant model; when the user has one, these checks say whether
the theorem's guarantee applies, and if not, which assumption fails and by how much.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DesignError
from .theorem1 import as_matrix, as_vector, check_controllable, eigenvalues_text, lyapunov_P


@dataclass(frozen=True)
class DesignReport:
    """What the checks computed: A_s, its eigenvalues, P, the KYP residual and phi_s."""

    A_s: np.ndarray
    eigenvalues: np.ndarray
    P: np.ndarray
    kyp_residual: float
    phi_s: np.ndarray


def check_theorem1(A, B, C, E, M, K_s, R=None, d=None, tol: float = 1e-8) -> DesignReport:
    """Check Theorem 1's assumptions for x' = A x + B u + d, y = C x, z = E x.

    Raises :class:`DesignError` when A_s = A + B K_s C is not Hurwitz (with its eigenvalues),
    P is not positive definite, (A_s, R) is not controllable, B^T P = M E fails (with the
    residual), or B phi_s = d has no solution; shapes are checked first.
    """
    A = as_matrix("A", A)
    n = A.shape[0]
    if A.shape != (n, n):
        raise DesignError(f"A must be square, got {A.shape[0]} x {A.shape[1]}")
    B = as_matrix("B", B, (n, None))
    nu = B.shape[1]
    C = as_matrix("C", C, (None, n))
    E = as_matrix("E", E, (None, n))
    M = as_matrix("M", M, (nu, E.shape[0]))
    K_s = as_matrix("K_s", K_s, (nu, C.shape[0]))
    R = np.eye(n) if R is None else as_matrix("R", R, (n, n))
    A_s = A + B @ K_s @ C
    eig = np.linalg.eigvals(A_s)
    if np.max(eig.real) >= 0:
        raise DesignError("A_s = A + B K_s C is not Hurwitz: eigenvalues "
                          + eigenvalues_text(eig))
    check_controllable(A_s, R)
    P = lyapunov_P(A_s, R)
    p_eig = np.linalg.eigvalsh(P)
    if p_eig.min() <= 0:
        raise DesignError("P of 0 = A_s^T P + P A_s + R is not positive definite: eigenvalues "
                          + eigenvalues_text(p_eig))
    scale = float(np.linalg.norm(B.T @ P))
    residual = float(np.linalg.norm(B.T @ P - M @ E)) / (scale if scale > 0 else 1.0)
    if residual > tol:
        raise DesignError(f"the KYP condition B^T P = M E fails: relative residual "
                          f"||B^T P - M E|| / ||B^T P|| = {residual:.3g} (allowed {tol:g})")
    d = np.zeros(n) if d is None else as_vector("d", d, n)
    phi_s, *_ = np.linalg.lstsq(B, d, rcond=None)
    miss = float(np.linalg.norm(B @ phi_s - d))
    if miss > tol * max(1.0, float(np.linalg.norm(d))):
        raise DesignError(f"B phi_s = d has no solution (the disturbance is not matched): "
                          f"residual {miss:.3g}")
    return DesignReport(A_s=A_s, eigenvalues=eig, P=P, kyp_residual=residual, phi_s=phi_s)
