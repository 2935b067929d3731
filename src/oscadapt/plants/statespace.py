"""Plants in state-space form for the general controllers of Theorem 1 and its corollaries.

* :class:`LinearPlant`: x' = A x + B u + d, y = C x, z = E x (eqs. (1)-(3)).
* :class:`CanonicalPlant`: r^(n) - a_n r^(n-1) - ... - a_1 r = b u + d0 (eq. (25)), whose
  command-following error x = [r - r_des, (r - r_des)', ...] is measured (y = z = x, eq. (26)).
* :class:`CallablePlant`: any x' = f(t, x, u, params), python-control's ``updfcn`` convention,
  with optional output maps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..control.theorem1 import as_matrix, as_vector
from ..errors import ParameterError, check_real
from ..parts import Part, param


@dataclass(frozen=True, eq=False)
class LinearPlant(Part):
    """x' = A x + B u + d with y = C x and z = E x (C and E default to the identity).

    Declared (numba-compilable, see :mod:`oscadapt.parts`): ``field`` (x') and ``measure``
    (y and z).
    """

    A: Any = param(check="custom", shape="matrix", doc="the state matrix")
    B: Any = param(check="custom", shape="matrix", doc="the input matrix")
    d: Any = param(None, "custom", "vector", doc="the constant disturbance")
    C: Any = param(None, "custom", "matrix", doc="the measured output y = C x")
    E: Any = param(None, "custom", "matrix", doc="the performance variable z = E x")

    def __post_init__(self):
        A = as_matrix("A", self.A)
        n = A.shape[0]
        if A.shape != (n, n):
            raise ParameterError("A", self.A, f"a square matrix (got {A.shape[0]} x {A.shape[1]})")
        B = as_matrix("B", self.B)
        if B.shape[0] != n and B.shape == (1, n):
            B = B.T
        B = as_matrix("B", B, (n, None))
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "d", np.zeros(n) if self.d is None else as_vector("d", self.d, n))
        object.__setattr__(self, "C", np.eye(n) if self.C is None else as_matrix("C", self.C, (None, n)))
        object.__setattr__(self, "E", np.eye(n) if self.E is None else as_matrix("E", self.E, (None, n)))
        object.__setattr__(self, "state_names", tuple(f"x{i + 1}" for i in range(n)))

    @property
    def nu(self) -> int:
        return self.B.shape[1]

    @staticmethod
    def field(t, x, u, dx, A, B, d, C, E):
        n = x.shape[0]
        nu = u.shape[0]
        for i in range(n):
            acc = d[i]
            for j in range(n):
                acc += A[i * n + j] * x[j]
            for j in range(nu):
                acc += B[i * nu + j] * u[j]
            dx[i] = acc

    @staticmethod
    def measure(t, x, rd, yv, zv, A, B, d, C, E):
        n = x.shape[0]
        for i in range(yv.shape[0]):
            acc = 0.0
            for j in range(n):
                acc += C[i * n + j] * x[j]
            yv[i] = acc
        for i in range(zv.shape[0]):
            acc = 0.0
            for j in range(n):
                acc += E[i * n + j] * x[j]
            zv[i] = acc

    def derivative(self, t, x, u) -> np.ndarray:
        dx = np.zeros(len(x))
        self.call("field", float(t), np.asarray(x, dtype=float), np.asarray(u, dtype=float), dx)
        return dx

    def measured(self, t, x, command=None) -> tuple[np.ndarray, np.ndarray]:
        """(y, z) at state x."""
        yv, zv = np.zeros(self.C.shape[0]), np.zeros(self.E.shape[0])
        self.call("measure", float(t), np.asarray(x, dtype=float), np.zeros(len(x)), yv, zv)
        return yv, zv


def _derivative_names(n: int) -> tuple[str, ...]:
    base = ("r", "rdot", "rddot")
    return tuple(base[k] if k < 3 else f"r_d{k}" for k in range(n))


@dataclass(frozen=True, eq=False)
class CanonicalPlant(Part):
    """r^(n) = a_1 r + a_2 r' + ... + a_n r^(n-1) + b u + d0 (eq. (25), with a disturbance d0).

    The states are r and its first n - 1 derivatives; the controller measures the tracking
    error x = [r - r_des, ..., (r - r_des)^(n-1)] (y = z = x).
    """

    a: Any = param(check="custom", shape="vector", doc="the coefficients a_1 ... a_n")
    b: float = param(1.0, "custom", doc="the input coefficient")
    d0: float = param(0.0, "custom", doc="the constant disturbance")

    def __post_init__(self):
        object.__setattr__(self, "a", as_vector("a", self.a))
        object.__setattr__(self, "b", check_real("b", self.b, nonzero=True))
        object.__setattr__(self, "d0", check_real("d0", self.d0))
        object.__setattr__(self, "state_names", _derivative_names(self.a.size))

    nu = 1

    @staticmethod
    def field(t, x, u, dx, a, b, d0):
        n = x.shape[0]
        acc = b * u[0] + d0
        for i in range(n):
            acc += a[i] * x[i]
        for i in range(n - 1):
            dx[i] = x[i + 1]
        dx[n - 1] = acc

    @staticmethod
    def measure(t, x, rd, yv, zv):
        for i in range(x.shape[0]):
            yv[i] = x[i] - rd[i]
            zv[i] = x[i] - rd[i]

    def derivative(self, t, x, u) -> np.ndarray:
        dx = np.zeros(len(x))
        self.call("field", float(t), np.asarray(x, dtype=float), np.asarray(u, dtype=float), dx)
        return dx

    def measured(self, t, x, command) -> tuple[np.ndarray, np.ndarray]:
        n = len(x)
        yv, zv = np.zeros(n), np.zeros(n)
        rd = np.asarray(command.derivatives(t, n - 1)[:n], dtype=float)
        self.call("measure", float(t), np.asarray(x, dtype=float), rd, yv, zv)
        return yv, zv

    def companion(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, d) of the error dynamics (26) for a constant command r_des = 0 (a model to
        check designs against)."""
        n = self.a.size
        A = np.zeros((n, n))
        A[:-1, 1:] = np.eye(n - 1)
        A[-1] = self.a
        B = np.zeros((n, 1))
        B[-1, 0] = self.b
        d = np.zeros(n)
        d[-1] = self.d0
        return A, B, d


@dataclass(frozen=True, eq=False)
class CallablePlant:
    """Any plant x' = f(t, x, u, params) (python-control's ``updfcn`` convention).

    ``output(t, x, params)`` gives y and ``performance(t, x, params)`` gives z; both default to
    the full state. Neither may depend on u (the loop u = K y + phi would be algebraic).

    A plain Python ``f`` runs in the reference engine and gets ``params`` as the dict. A
    ``numba.njit`` function (and ``output``, ``performance`` if given) also runs in the fast
    engine: both engines then pass ``params`` as a float64 array of the dict's values, in its
    order, so the same function gives the same result in both.
    """

    f: Callable
    n_states: int
    nu: int = 1
    params: dict = field(default_factory=dict)
    output: Callable | None = None
    performance: Callable | None = None
    names: tuple[str, ...] | None = None

    def __post_init__(self):
        if not callable(self.f):
            raise ParameterError("f", self.f, "a function f(t, x, u, params) -> dx")
        for key in ("n_states", "nu"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ParameterError(key, value, "an integer >= 1")
        names = self.names or tuple(f"x{i + 1}" for i in range(self.n_states))
        if len(names) != self.n_states:
            raise ParameterError("names", self.names, f"{self.n_states} state names")
        for name in names:  # they name columns, and the generated loop code's comments
            if not isinstance(name, str) or not name.strip() or not name.isprintable():
                raise ParameterError("names", self.names, "state names of printable characters "
                                     "(no line breaks or other control characters)")
        object.__setattr__(self, "state_names", tuple(names))
        if self.compiled:
            values = [check_real(f"params.{k}", v) for k, v in dict(self.params).items()]
            object.__setattr__(self, "_values", np.array(values, dtype=float))

    @property
    def compiled(self) -> bool:
        """True when f, output and performance are numba-compiled (the fast engine runs them)."""
        return all(fn is None or hasattr(fn, "py_func")
                   for fn in (self.f, self.output, self.performance))

    def _params(self):
        return self._values if self.compiled else self.params

    def packed(self) -> np.ndarray:
        """The parameter values as the fast engine passes them (compiled functions only)."""
        return self._values if self.compiled else np.zeros(0)

    def structure(self) -> tuple:
        """What the fast engine's code for this plant depends on besides parameter values."""
        return (type(self), self.f, self.output, self.performance, self.n_states, self.nu,
                len(self.params))

    def derivative(self, t, x, u) -> np.ndarray:
        dx = np.asarray(self.f(t, x, u, self._params()), dtype=float).reshape(-1)
        if dx.size != self.n_states:
            raise ParameterError("f", self.f, f"a function returning {self.n_states} derivatives (got {dx.size})")
        return dx

    def measured(self, t, x, command=None) -> tuple[np.ndarray, np.ndarray]:
        y = x if self.output is None else np.atleast_1d(np.asarray(self.output(t, x, self._params()), dtype=float))
        z = x if self.performance is None else np.atleast_1d(np.asarray(self.performance(t, x, self._params()), dtype=float))
        return y, z
