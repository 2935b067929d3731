"""The general direct adaptive law of Theorem 1 (MIMO output feedback), and its design paths.

u = K y + phi,  K' = -Gamma M z y^T Lambda,  phi' = -lambda M z.

:func:`theorem1` takes M, Gamma, Lambda, lambda as given; :func:`corollary1` builds
M = B^T P for full-state feedback (C = E = I); :func:`corollary2` builds the controller for a
plant of any order n in controllable canonical form (13) from sign(b) and a chosen stable row
a_s (or closed-loop poles) and R, with P from the Lyapunov equation 0 = A_s^T P + P A_s + R and
M = B0^T P. None of these needs the plant; :mod:`oscadapt.control.design` checks a plant
against the theorem's assumptions when one is given.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from ..errors import DesignError, ParameterError, check_real
from ..parts import Part, param


def eigenvalues_text(eig: np.ndarray) -> str:
    """Eigenvalues as an error message shows them: on one line, at most six of them."""
    return np.array2string(np.asarray(eig), precision=4, max_line_width=10**6, threshold=6, edgeitems=3)


def _has_bool(value) -> bool:
    """True when nested lists hold a boolean (numpy would read True as 1)."""
    if isinstance(value, (list, tuple)):
        return any(_has_bool(v) for v in value)
    return isinstance(value, (bool, np.bool_))


def _real_array(name: str, value, what: str) -> np.ndarray:
    """``value`` as a float array, refusing strings, booleans, complex and ragged nesting."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, what) from None
    if arr.dtype.kind not in "iuf" or _has_bool(value):
        raise ParameterError(name, value, what)
    return arr.astype(float)


def as_matrix(name: str, value, shape: tuple[int | None, int | None] | None = None) -> np.ndarray:
    """``value`` as a finite 2-D float array (a scalar is 1 x 1, a list a row), checked."""
    arr = _real_array(name, value, "a matrix of real numbers (a list of rows)")
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2 or arr.size == 0:
        raise ParameterError(name, value, "a non-empty matrix (a list of rows)")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, value, "a matrix of finite numbers")
    if shape is not None:
        want = tuple(arr.shape[i] if s is None else s for i, s in enumerate(shape))
        if arr.shape != want:
            raise ParameterError(name, value, f"a {want[0]} x {want[1]} matrix (got {arr.shape[0]} x {arr.shape[1]})")
    return arr


def as_vector(name: str, value, size: int | None = None) -> np.ndarray:
    """``value`` as a finite 1-D float array, checked."""
    arr = _real_array(name, value, "a vector of real numbers").reshape(-1)
    if arr.size == 0 or not np.all(np.isfinite(arr)):
        raise ParameterError(name, value, "a non-empty vector of finite numbers")
    if size is not None and arr.size != size:
        raise ParameterError(name, value, f"a vector of {size} numbers (got {arr.size})")
    return arr


def check_positive_definite(name: str, value) -> np.ndarray:
    """A symmetric positive-definite matrix, or an error listing its eigenvalues."""
    mat = as_matrix(name, value)
    if mat.shape[0] != mat.shape[1]:
        raise ParameterError(name, value, "a square matrix")
    problem = _definiteness(np.ascontiguousarray(mat).tobytes(), mat.shape[0])
    if problem:
        raise ParameterError(name, value, problem)
    return mat


@functools.lru_cache(maxsize=64)
def _definiteness(data: bytes, n: int) -> str:
    """What an n x n matrix lacks to be symmetric positive definite ("" when nothing), kept for
    the last matrices asked about (a batch checks the same gains in every run)."""
    mat = np.frombuffer(data).reshape(n, n)
    if not np.allclose(mat, mat.T, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(mat).max())):
        return "a symmetric matrix"
    eig = np.linalg.eigvalsh(mat)
    if eig.min() <= 0:
        return f"a positive-definite matrix (eigenvalues {eigenvalues_text(eig)})"
    return ""


@dataclass(frozen=True, eq=False)
class OutputFeedbackAdaptive(Part):
    """The controller of Theorem 1: u = K y + phi with K' = -Gamma M z y^T Lambda, phi' = -lam M z.

    Parameters
    ----------
    M
        The nu x nz matrix of the range (KYP) condition B^T P = M E.
    Gamma, Lambda
        Positive-definite adaptation gains, nu x nu and ny x ny.
    lam
        The disturbance-adaptation gain lambda > 0.

    The controller's states are K (nu x ny, row by row) and phi (nu), named K1, K2, ... and phi
    for a single input, K1_1, K1_2, ... and phi1, phi2, ... otherwise. The declared laws
    (static, numba-compilable, see :mod:`oscadapt.parts`) are ``feedback`` (u) and ``adapt``
    (K', phi').
    """

    M: np.ndarray = param(check="custom", shape="matrix", doc="the range-condition matrix M")
    Gamma: np.ndarray = param(check="custom", shape="matrix", doc="the input-side gain Gamma")
    Lambda: np.ndarray = param(check="custom", shape="matrix", doc="the output-side gain Lambda")
    lam: float = param(check="custom", doc="the disturbance-adaptation gain lambda")

    def __post_init__(self):
        M = as_matrix("M", self.M)
        Gamma = check_positive_definite("Gamma", self.Gamma)
        Lambda = check_positive_definite("Lambda", self.Lambda)
        if Gamma.shape[0] != M.shape[0]:
            raise ParameterError("Gamma", self.Gamma, f"a {M.shape[0]} x {M.shape[0]} matrix (M has {M.shape[0]} rows)")
        object.__setattr__(self, "M", M)
        object.__setattr__(self, "Gamma", Gamma)
        object.__setattr__(self, "Lambda", Lambda)
        object.__setattr__(self, "lam", check_real("lambda", self.lam, positive=True))
        nu, ny = self.nu, self.ny
        if nu == 1:
            names = [f"K{j + 1}" for j in range(ny)] + ["phi"]
        else:
            names = [f"K{i + 1}_{j + 1}" for i in range(nu) for j in range(ny)] + [f"phi{i + 1}" for i in range(nu)]
        object.__setattr__(self, "state_names", tuple(names))

    @property
    def nu(self) -> int:
        return self.M.shape[0]

    @property
    def nz(self) -> int:
        return self.M.shape[1]

    @property
    def ny(self) -> int:
        return self.Lambda.shape[0]

    def split(self, c) -> tuple[np.ndarray, np.ndarray]:
        """(K, phi) from the controller's state vector."""
        c = np.asarray(c, dtype=float)
        k = self.nu * self.ny
        return c[:k].reshape(self.nu, self.ny), c[k:k + self.nu]

    def initial_state(self, K=None, phi=None) -> np.ndarray:
        """The state vector from K(0) (nu x ny) and phi(0) (nu); zeros by default."""
        K0 = np.zeros((self.nu, self.ny)) if K is None else as_matrix("initial.K", K, (self.nu, self.ny))
        phi0 = np.zeros(self.nu) if phi is None else as_vector("initial.phi", phi, self.nu)
        return np.concatenate([K0.ravel(), phi0])

    # -- the declaration --------------------------------------------------------------------
    @staticmethod
    def feedback(yv, c, u, M, Gamma, Lambda, lam):
        nu = u.shape[0]
        ny = yv.shape[0]
        for i in range(nu):
            acc = c[nu * ny + i]
            for j in range(ny):
                acc += c[i * ny + j] * yv[j]
            u[i] = acc

    @staticmethod
    def adapt(yv, zv, c, dc, M, Gamma, Lambda, lam):
        ny = yv.shape[0]
        nz = zv.shape[0]
        nu = c.shape[0] // (ny + 1)
        off = nu * ny
        for i in range(nu):  # M z, kept in the phi' entries until the end
            acc = 0.0
            for k in range(nz):
                acc += M[i * nz + k] * zv[k]
            dc[off + i] = acc
        for i in range(nu):
            g = 0.0
            for k in range(nu):
                g += Gamma[i * nu + k] * dc[off + k]
            for j in range(ny):
                ly = 0.0
                for k in range(ny):
                    ly += Lambda[j * ny + k] * yv[k]
                dc[i * ny + j] = -g * ly
        for i in range(nu):
            dc[off + i] = -lam * dc[off + i]

    # -- the reference engine's view ---------------------------------------------------------
    def control(self, y, c) -> np.ndarray:
        """u = K y + phi."""
        u = np.zeros(self.nu)
        self.call("feedback", np.asarray(y, dtype=float), np.asarray(c, dtype=float), u)
        return u

    def derivative(self, y, z, c) -> np.ndarray:
        """[vec K', phi'] while adapting."""
        dc = np.zeros(len(c))
        self.call("adapt", np.asarray(y, dtype=float), np.asarray(z, dtype=float),
                  np.asarray(c, dtype=float), dc)
        return dc


def theorem1(M, Gamma, Lambda, lam: float) -> OutputFeedbackAdaptive:
    """Theorem 1's controller from its matrices."""
    return OutputFeedbackAdaptive(M=M, Gamma=Gamma, Lambda=Lambda, lam=lam)


def check_controllable(A_s, R) -> None:
    """(A_s, R) controllable: rank [R, A_s R, ..., A_s^(n-1) R] = n."""
    A_s, R = np.asarray(A_s, dtype=float), np.asarray(R, dtype=float)
    n = A_s.shape[0]
    rank = _controllability_rank(A_s.tobytes(), R.tobytes(), R.shape)
    if rank < n:
        raise DesignError(f"(A_s, R) is not controllable: the controllability matrix has rank {rank} < {n}")


def lyapunov_P(A_s, R) -> np.ndarray:
    """The solution P of 0 = A_s^T P + P A_s + R (scipy.linalg)."""
    A_s = as_matrix("A_s", A_s)
    n = A_s.shape[0]
    R = as_matrix("R", R, (n, n))
    return _lyapunov(A_s.tobytes(), R.tobytes(), n).copy()


# The design's two costly steps, kept for the last 64 matrices they were asked for (at most
# about 15 MB each for n = 100): the runs of a batch that vary the controller's gains (Lambda,
# Gamma, lambda) share one plant and one design, and each run is checked as a single run would
# be (oscadapt.scenarios.Scenario.check_runs).
@functools.lru_cache(maxsize=64)
def _controllability_rank(a_s: bytes, r: bytes, r_shape: tuple[int, ...]) -> int:
    R = np.frombuffer(r).reshape(r_shape)
    A_s = np.frombuffer(a_s).reshape(R.shape[0], R.shape[0])
    blocks, block = [], R
    for _ in range(A_s.shape[0]):
        blocks.append(block)
        block = A_s @ block
    return int(np.linalg.matrix_rank(np.hstack(blocks)))


@functools.lru_cache(maxsize=64)
def _lyapunov(a_s: bytes, r: bytes, n: int) -> np.ndarray:
    A_s, R = np.frombuffer(a_s).reshape(n, n), np.frombuffer(r).reshape(n, n)
    P = solve_continuous_lyapunov(A_s.T, -R)
    P = 0.5 * (P + P.T)
    P.flags.writeable = False
    return P


def corollary1(B, P, Gamma, Lambda, lam: float) -> OutputFeedbackAdaptive:
    """Corollary 1 (full state, C = E = I): M = B^T P."""
    B = as_matrix("B", B)
    P = check_positive_definite("P", P)
    if B.shape[0] != P.shape[0] and B.shape == (1, P.shape[0]):  # a row given for a column
        B = B.T
    if P.shape[0] != B.shape[0]:
        raise ParameterError("P", P, f"a {B.shape[0]} x {B.shape[0]} matrix (B has {B.shape[0]} rows)")
    return OutputFeedbackAdaptive(M=B.T @ P, Gamma=Gamma, Lambda=Lambda, lam=lam)


def companion(a_s) -> np.ndarray:
    """A_s = [[0 I], [a_s]] of eq. (13) for the last row a_s."""
    a_s = as_vector("a_s", a_s)
    n = a_s.size
    A = np.zeros((n, n))
    A[:-1, 1:] = np.eye(n - 1)
    A[-1] = a_s
    return A


POLES_RULE = ("a list of poles, each a real number or an [re, im] pair, complex poles in "
              "complex-conjugate pairs")


def as_poles(poles) -> np.ndarray:
    """Closed-loop poles as a complex array: a real number, or a list whose items are real
    numbers, ``[re, im]`` pairs (how TOML writes a complex pole) or complex numbers; complex
    poles must come in complex-conjugate pairs."""
    if isinstance(poles, np.ndarray):
        poles = poles.tolist()
    items = poles if isinstance(poles, (list, tuple)) else [poles]
    out = []
    for item in items:
        if isinstance(item, (complex, np.complexfloating)):
            out.append(complex(item))
            continue
        re, im = item if isinstance(item, (list, tuple)) and len(item) == 2 else (item, 0.0)
        try:
            out.append(complex(check_real("poles", re), check_real("poles", im)))
        except ParameterError as exc:  # not a number: the rule; a bad number: what is wrong
            raise ParameterError("poles", poles, POLES_RULE if exc.allowed == "a real number"
                                 else exc.allowed) from None
    arr = np.array(out, dtype=complex)
    if arr.size == 0:
        raise ParameterError("poles", poles, "a non-empty list of poles")
    unmatched = list(arr[arr.imag != 0])
    while unmatched:
        p = unmatched.pop()
        k = next((k for k, q in enumerate(unmatched)
                  if abs(q - p.conjugate()) <= 1e-9 * max(1.0, abs(p))), None)
        if k is None:
            raise ParameterError("poles", poles, f"poles in complex-conjugate pairs ({p:g} has no "
                                 "conjugate)")
        unmatched.pop(k)
    return arr


def row_from_poles(poles) -> np.ndarray:
    """The stable row a_s whose companion matrix has the given closed-loop poles (see
    :func:`as_poles` for the forms accepted)."""
    coeffs = np.poly(as_poles(poles))  # s^n + c1 s^(n-1) + ... + cn
    return -coeffs.real[1:][::-1]


def corollary2(sign_b: int, Lambda, lam: float, *, a_s=None, poles=None, R=None,
               Gamma: float = 1.0) -> OutputFeedbackAdaptive:
    """Corollary 2 for a plant of any order n in controllable canonical form (13).

    Only sign(b) of the plant is needed. Give the stable last row ``a_s`` of A_s (or the
    desired closed-loop ``poles``) and R (default the identity, which makes (A_s, R)
    controllable); P solves the Lyapunov equation, M = B0^T P = sign(b) P[n-1, :].
    ``Lambda`` is n x n (or a scalar for n = 1), ``Gamma`` a positive scalar.
    """
    if sign_b not in (1, -1) or isinstance(sign_b, bool):
        raise ParameterError("sign_b", sign_b, "+1 or -1")
    if (a_s is None) == (poles is None):
        raise ParameterError("a_s", a_s, "exactly one of a_s and poles")
    if a_s is None:
        if np.max(as_poles(poles).real) >= 0:
            raise ParameterError("poles", poles, "poles with negative real parts")
        a_s = row_from_poles(poles)
    a_s = as_vector("a_s", a_s)
    A_s = companion(a_s)
    eig = np.linalg.eigvals(A_s)
    if np.max(eig.real) >= 0:
        raise ParameterError("a_s", a_s, "a row that makes A_s Hurwitz (its eigenvalues are "
                             f"{eigenvalues_text(eig)})")
    n = a_s.size
    R = np.eye(n) if R is None else check_positive_semidefinite("R", R, n)
    check_controllable(A_s, R)
    P = lyapunov_P(A_s, R)
    M = sign_b * P[-1:, :]
    Gamma = as_matrix("Gamma", Gamma, (1, 1))
    return OutputFeedbackAdaptive(M=M, Gamma=Gamma, Lambda=as_matrix("Lambda", Lambda, (n, n)), lam=lam)


def check_positive_semidefinite(name: str, value, n: int) -> np.ndarray:
    """A symmetric positive-semidefinite n x n matrix, or an error with its eigenvalues."""
    mat = as_matrix(name, value, (n, n))
    if not np.allclose(mat, mat.T):
        raise ParameterError(name, value, "a symmetric matrix")
    eig = np.linalg.eigvalsh(mat)
    if eig.min() < -1e-12 * max(1.0, abs(eig).max()):
        raise ParameterError(name, value, f"a positive-semidefinite matrix (eigenvalues {eigenvalues_text(eig)})")
    return mat
