"""Describing functions of the catalogue's elements: closed forms, and the first harmonic of an
element's exact periodic response computed from its own declaration.

The describing function of an element at amplitude ``A`` and frequency ``omega`` is the complex
gain of the fundamental of its steady periodic response to ``v = A sin(omega t)``:

    N(A, omega) = (b1 + j a1) / A,   b1 = (1/pi) int_0^2pi w sin(theta) dtheta,
                                     a1 = (1/pi) int_0^2pi w cos(theta) dtheta,

with ``theta = omega t`` (Gelb & Vander Velde 1968, ch. 2; Slotine & Li 1991, sec. 5.1). A lag
of the output behind the input (hysteresis) gives ``Im N < 0``.

Closed forms (:data:`CLOSED_FORMS`) are used where they exist. Every other element -- tanh,
Bouc-Wen, and any element a user declares -- goes through :func:`numerical_describing_function`:
the element's modes are walked through its guards along the sinusoid, each switching instant is
located as a root of the guard's surface (Brent's method, to machine precision), and the Fourier
integrals are taken piece by piece over the smooth stretches between switches (adaptive
Gauss-Kronrod quadrature). Elements with internal states (Bouc-Wen) are integrated over whole
periods at tight tolerance, and their periodic orbit is found as a fixed point of the period map.
This is the response the engines compute, event by event, not a sampled one.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy import integrate, optimize

from ..errors import AnalysisError, ParameterError, check_real
from ..nonlinear import catalogue as cat
from ..nonlinear.base import KIND_OF, HybridElement

TWO_PI = 2.0 * math.pi
#: Grid points per period on which guard surfaces are scanned for sign changes before Brent's
#: method refines each crossing.
SCAN_POINTS = 2048
#: The most switches one period may have before the response is called chattering.
MAX_SWITCHES = 1000
#: The most periods walked (or period maps evaluated) in search of the periodic response.
MAX_PERIODS = 200
#: Relative tolerance of the state's return after one period (elements with internal states).
PERIODIC_TOL = 1e-11


# --------------------------------------------------------------------------------------------
# closed forms
# --------------------------------------------------------------------------------------------
def _g(x: float) -> float:
    """asin(x) + x sqrt(1 - x^2) for x in [0, 1], pi/2 beyond: the share of a half-period
    below the level ``x A`` of a sinusoid of amplitude A (Gelb & Vander Velde 1968, ch. 2)."""
    if x >= 1.0:
        return math.pi / 2
    return math.asin(x) + x * math.sqrt(1.0 - x * x)


def _relay_hysteresis(M: float, delta: float, A: float) -> complex:
    """M sign with hysteresis of half-width delta: (4M / (pi A)) (sqrt(1 - (delta/A)^2) -
    j delta/A) for A > delta (Gelb & Vander Velde 1968, ch. 2; Astrom & Murray, Feedback
    Systems, 2nd ed., Example 10.12)."""
    r = delta / A
    return 4.0 * M / (math.pi * A) * complex(math.sqrt(1.0 - r * r), -r)


def _play(h: float, A: float) -> complex:
    """The play (backlash) of half-width h, slope 1: for A > h, with beta = 1 - 2h/A,
    Re N = 1/2 + (asin beta + beta sqrt(1 - beta^2)) / pi, Im N = -(4h / (pi A)) (1 - h/A);
    0 for A <= h, where the play never engages (Gelb & Vander Velde 1968, ch. 2, backlash;
    python-control's ``friction_backlash_nonlinearity`` with b = 2h)."""
    if A <= h:
        return 0j
    beta = 1.0 - 2.0 * h / A
    re = 0.5 + (math.asin(beta) + beta * math.sqrt(max(0.0, 1.0 - beta * beta))) / math.pi
    return complex(re, -4.0 * h / (math.pi * A) * (1.0 - h / A))


def _deadzone(el: cat.Deadzone, A: float) -> complex:
    """Deadzone with edges e1 < 0 < e2, slope 1 outside: 1 - (g(e2/A) + g(-e1/A)) / pi, each
    edge taking its half-period (symmetric case: 1 - (2/pi)(asin(d/A) + (d/A) sqrt(1 - d^2/A^2)),
    Gelb & Vander Velde 1968, ch. 2). An asymmetric zone also has a mean output, which the
    describing function leaves out."""
    return complex(1.0 - (_g(el.e2 / A) + _g(-el.e1 / A)) / math.pi)


def _saturation(el: cat.Saturation, A: float) -> complex:
    """Saturation at +-a: 1 for A <= a, (2/pi)(asin(a/A) + (a/A) sqrt(1 - (a/A)^2)) beyond
    (Gelb & Vander Velde 1968, ch. 2; python-control's ``saturation_nonlinearity``)."""
    return complex(2.0 * _g(el.limit / A) / math.pi)


def _cubic(el: cat.Cubic, A: float) -> complex:
    """k1 v + k3 v^3: k1 + (3/4) k3 A^2, from sin^3 = (3 sin - sin 3 theta) / 4 (Slotine & Li
    1991, Example 5.3)."""
    return complex(el.k1 + 0.75 * el.k3 * A * A)


def _odd_quadratic(el: cat.OddQuadratic, A: float) -> complex:
    """sign(v) v^2: 8A / (3 pi), from (2/pi) int_0^pi sin^3 = 8/(3 pi) (Gelb & Vander Velde
    1968, ch. 2, odd power laws)."""
    return complex(8.0 * A / (3.0 * math.pi))


def _ideal_relay(M: float, A: float) -> complex:
    """M sign(v): 4M / (pi A), the fundamental of a square wave (Slotine & Li 1991, sec. 5.2)."""
    return complex(4.0 * M / (math.pi * A))


def _rate_sign(el: cat.RateSign, A: float) -> complex:
    """v - h sign(v'): sign(cos theta) is a square wave a quarter period ahead of the input,
    so N = 1 - j 4h / (pi A) (the ideal relay's fundamental, turned by 90 degrees)."""
    return complex(1.0, -4.0 * el.h / (math.pi * A))


def _prandtl_ishlinskii(el: cat.PrandtlIshlinskii, A: float) -> complex:
    """linear + sum_i weights[i] play_{widths[i]}: the operator is a weighted sum of plays
    driven by the same input, so its describing function is the same sum of theirs
    (Brokate & Sprekels 1996, ch. 2)."""
    return el.linear + sum(w * _play(h, A) for h, w in zip(el.widths, el.weights))


#: Closed-form describing functions N(A) by element class (rate-independent: omega unused).
CLOSED_FORMS: dict[type, Callable[[HybridElement, float], complex]] = {
    cat.Identity: lambda el, A: 1.0 + 0j,
    cat.Linear: lambda el, A: complex(el.k),
    cat.Cubic: _cubic,
    cat.Deadzone: _deadzone,
    cat.Saturation: _saturation,
    cat.OddQuadratic: _odd_quadratic,
    cat.IdealRelay: lambda el, A: _ideal_relay(el.M, A),
    cat.Sign: lambda el, A: _ideal_relay(1.0, A),
    cat.RateSign: _rate_sign,
    cat.HysteresisRelay: lambda el, A: _relay_hysteresis(el.M, el.delta, A),
    cat.LinearPlusRelay: lambda el, A: 1.0 + el.h * _relay_hysteresis(1.0, el.delta, A),
    cat.Play: lambda el, A: _play(el.h, A),
    cat.PrandtlIshlinskii: _prandtl_ishlinskii,
}


def element_name(element) -> str:
    """The element's scenario-file kind, or its class name for an element not in the catalogue."""
    return KIND_OF.get(type(element), type(element).__name__)


def switching_threshold(element: HybridElement) -> float:
    """The amplitude at or below which an element with memory never switches (0 for others).

    Below it the output of a relay with hysteresis (or of a play, or of every play of a
    Prandtl-Ishlinskii operator) stays at the constant its past left: there is no periodic
    response *to the sinusoid*, and the describing function is refused there, as
    python-control refuses the relay's (``nan``). The catalogue's thresholds are the relays'
    half-widths ``delta``, the play's ``h`` and the smallest of the plays' ``widths``.
    """
    if isinstance(element, (cat.HysteresisRelay, cat.LinearPlusRelay)):
        return float(element.delta)
    if isinstance(element, cat.Play):
        return float(element.h)
    if isinstance(element, cat.PrandtlIshlinskii):
        return float(min(element.widths))
    return 0.0


def check_amplitude(element: HybridElement, A) -> float:
    """``A`` as a float, or :class:`ParameterError` (not a finite number > 0, or at or below
    the element's :func:`switching_threshold`)."""
    A = check_real("A", A, positive=True)
    lo = switching_threshold(element)
    if A <= lo:
        raise ParameterError("A", A, f"an amplitude > {lo:g}, where the {element_name(element)} element "
                             "switches: below it its output is a constant set by its past, with "
                             "no periodic response to the sinusoid")
    return A


def describing_function(element: HybridElement, A: float, omega: float = 1.0) -> complex:
    """The describing function N(A, omega) of a catalogue (or user) element.

    Parameters
    ----------
    element
        A :class:`~oscadapt.nonlinear.base.HybridElement`.
    A
        The input's amplitude, a finite number > 0 (and above the element's
        :func:`switching_threshold`).
    omega
        The input's frequency in rad/s (> 0); the closed forms are rate-independent.

    Returns
    -------
    complex
        The closed form of :data:`CLOSED_FORMS` where there is one, else
        :func:`numerical_describing_function`.

    Raises
    ------
    ParameterError
        For a bad amplitude or frequency.
    AnalysisError
        When the element's response to the sinusoid does not become periodic.
    """
    if not isinstance(element, HybridElement):
        raise ParameterError("element", element, "a catalogue element (oscadapt.nonlinear)")
    A = check_amplitude(element, A)
    omega = check_real("omega", omega, positive=True)
    form = CLOSED_FORMS.get(type(element))
    if form is not None:
        return complex(form(element, A))
    return numerical_describing_function(element, A, omega)


# --------------------------------------------------------------------------------------------
# the numerical first harmonic, from the declaration
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PeriodicResponse:
    """One period (theta = omega t in [0, 2 pi]) of an element's steady response to A sin(theta).

    Attributes
    ----------
    N
        The describing function (b1 + j a1) / A.
    switches
        The switching instants theta in [0, 2 pi), each with the mode entered.
    periods
        How many periods were walked (or period maps evaluated) to reach it.
    mean
        The output's mean over the period (the bias a describing function leaves out).
    """

    N: complex
    switches: tuple[tuple[float, int], ...]
    periods: int
    mean: float


def numerical_describing_function(element: HybridElement, A: float, omega: float = 1.0) -> complex:
    """N(A, omega) from the element's declaration: :func:`periodic_response`'s ``N``."""
    return periodic_response(element, A, omega).N


def periodic_response(element: HybridElement, A: float, omega: float = 1.0) -> PeriodicResponse:
    """The steady periodic response of ``element`` to ``v = A sin(omega t)``, event-located.

    The walk starts at theta = 0 in the mode the element's ``start`` gives for v = 0,
    v' = A omega, and repeats periods until one ends in the discrete state (and, with internal
    states, the continuous state) it started in.

    Raises
    ------
    ParameterError
        For a bad amplitude or frequency.
    AnalysisError
        When no period returns to its start within :data:`MAX_PERIODS` (a response that drifts),
        or a period has more than :data:`MAX_SWITCHES` switches (chattering).
    """
    A = check_amplitude(element, A)
    omega = check_real("omega", omega, positive=True)
    walker = _Walker(element, A, omega)
    return walker.internal() if element.state_names() else walker.memoryless_or_latched()


class _Walker:
    """The hybrid automaton of one element driven by A sin(theta)."""

    def __init__(self, element: HybridElement, A: float, omega: float):
        self.el, self.A, self.omega = element, A, omega
        self.guards = {}

    def v(self, th: float) -> float:
        return self.A * math.sin(th)

    def vd(self, th: float) -> float:
        return self.A * self.omega * math.cos(th)

    def active(self, mode: int) -> list[tuple[int, int, int]]:
        """(j, direction, target) of the guards of ``mode``."""
        if mode not in self.guards:
            out = []
            for j in range(self.el.guard_count()):
                direction, target, _ = self.el.call("switch", int(mode), j)
                if direction != 0:
                    out.append((j, int(direction), int(target)))
            self.guards[mode] = out
        return self.guards[mode]

    def surface(self, mode, j, mem, z, th) -> float:
        return float(self.el.call("surface", int(mode), j, mem, z, self.v(th), self.vd(th)))

    def start(self):
        mem = np.zeros(self.el.memory_size())
        mode = self.el.call("start", 0.0, self.A * self.omega, mem) if self.el.declares("start") else 0
        return int(mode), mem

    def fire(self, mode, j, target, mem, z, th):
        """The mode and memory after guard j of ``mode`` fires at theta ``th``."""
        mem = mem.copy()
        if self.el.has_memory and self.el.declares("latch"):
            self.el.call("latch", int(mode), j, mem, z, self.v(th), self.vd(th))
        return target, mem

    # -- elements without internal states: explicit surfaces in theta -------------------------
    def next_switch(self, mode, mem, th0):
        """The first (theta, j, target) after ``th0`` in (th0, 2 pi] where a guard of ``mode``
        fires, or None."""
        guards = self.active(mode)
        if not guards or th0 >= TWO_PI:
            return None
        z = np.zeros(0)
        n = max(2, int(math.ceil((TWO_PI - th0) / TWO_PI * SCAN_POINTS)) + 1)
        # the input's extrema and zeros on the grid: a value surface that only touches zero
        # there (an amplitude just past a threshold) is not stepped over
        marks = [m for m in (0.5 * math.pi, math.pi, 1.5 * math.pi) if th0 < m < TWO_PI]
        grid = np.unique(np.r_[np.linspace(th0, TWO_PI, n), marks])
        # a surface within rounding of zero at the start (another guard fired at the same
        # instant, or theta = 0 = 2 pi where the walk starts) and left in the guard's
        # direction fires there
        on = 1e-12 * self.A * max(1.0, self.omega)
        best = None
        for j, direction, target in guards:
            g = np.array([self.surface(mode, j, mem, z, th) for th in grid]) * direction
            hit = np.flatnonzero(np.r_[g[0] <= on and g[1] > 0, (g[1:-1] < 0) & (g[2:] >= 0)])
            if hit.size == 0:
                continue
            k = int(hit[0])
            if best is not None and grid[k] >= best[0]:
                continue
            f = lambda th: self.surface(mode, j, mem, z, th) * direction  # noqa: E731
            if k == 0 and g[0] >= 0:
                root = grid[0]
            elif g[k + 1] == 0:
                root = grid[k + 1]
            else:
                root = optimize.brentq(f, grid[k], grid[k + 1], xtol=1e-15,
                                       rtol=4 * np.finfo(float).eps)
            if best is None or root < best[0]:
                best = (root, j, target)
        return best

    def fourier(self, pieces) -> tuple[complex, float]:
        """(N, mean) of the output over the pieces (theta_a, theta_b, mode, mem)."""
        z = np.zeros(0)
        b1 = a1 = a0 = 0.0
        opts = dict(epsabs=1e-15, epsrel=1e-13, limit=200)
        with warnings.catch_warnings():  # a roundoff warning at this tolerance is harmless
            warnings.simplefilter("ignore", integrate.IntegrationWarning)
            for ta, tb, mode, mem in pieces:
                if tb <= ta:
                    continue
                w = lambda th: float(self.el.call("map", int(mode), mem, z, self.v(th)))  # noqa: E731
                b1 += integrate.quad(lambda th: w(th) * math.sin(th), ta, tb, **opts)[0]
                a1 += integrate.quad(lambda th: w(th) * math.cos(th), ta, tb, **opts)[0]
                a0 += integrate.quad(w, ta, tb, **opts)[0]
        return complex(b1, a1) / (math.pi * self.A), a0 / TWO_PI

    def period(self, mode, mem):
        """One period from theta = 0: (pieces, switches, mode and memory at its end)."""
        pieces, switches, th = [], [], 0.0
        while True:
            hit = self.next_switch(mode, mem, th)
            if hit is None:
                pieces.append((th, TWO_PI, mode, mem))
                return pieces, switches, mode, mem
            thc, j, target = hit
            pieces.append((th, thc, mode, mem))
            mode, mem = self.fire(mode, j, target, mem, np.zeros(0), thc)
            switches.append((thc, mode))
            th = thc
            if len(switches) > MAX_SWITCHES:
                raise AnalysisError(f"the {element_name(self.el)} element switches more than {MAX_SWITCHES} "
                                    f"times in one period at A = {self.A:g}: a chattering response")

    def memoryless_or_latched(self) -> PeriodicResponse:
        mode, mem = self.start()
        for k in range(1, MAX_PERIODS + 1):
            pieces, switches, end_mode, end_mem = self.period(mode, mem)
            if end_mode == mode and np.allclose(end_mem, mem, rtol=1e-12, atol=1e-14 * self.A):
                if self.el.has_memory and not switches:
                    raise AnalysisError(f"the {element_name(self.el)} element never switches at A = "
                                        f"{self.A:g}: its output is a constant set by its past, "
                                        "with no periodic response to the sinusoid")
                N, mean = self.fourier(pieces)
                return PeriodicResponse(N, tuple(switches), k, mean)
            mode, mem = end_mode, end_mem
        raise self._no_periodic()

    # -- elements with internal states: integrate whole periods ------------------------------
    def internal(self) -> PeriodicResponse:
        mode0, mem0 = self.start()
        nz = len(self.el.state_names())
        z0 = np.zeros(nz)
        count = [0]

        def period_map(z):
            count[0] += 1
            return self.integrate_period(mode0, mem0, np.asarray(z, dtype=float))

        for _ in range(3):  # settle the discrete state and come near the orbit
            _, _, mode0, mem0, z0, _ = period_map(z0)
        if np.all(np.isfinite(z0)):
            sol = optimize.root(lambda z: period_map(z)[4] - z, z0, method="hybr",
                                options={"xtol": 1e-14})
            if np.all(np.isfinite(sol.x)):  # "success" or not: the check below decides
                z0 = sol.x
        for _ in range(MAX_PERIODS):
            out = period_map(z0)
            N, mean, mode, mem, z1, switches = out
            scale = max(1.0, float(np.max(np.abs(z0))))
            if (mode == mode0 and np.allclose(mem, mem0, rtol=1e-12, atol=1e-14)
                    and float(np.max(np.abs(z1 - z0))) <= PERIODIC_TOL * scale):
                return PeriodicResponse(N, tuple(switches), count[0], mean)
            if not np.all(np.isfinite(z1)) or float(np.max(np.abs(z1))) > 1e12 * max(1.0, self.A):
                break
            mode0, mem0, z0 = mode, mem, z1
        raise self._no_periodic()

    def integrate_period(self, mode, mem, z):
        """(N, mean, end mode, end memory, end states, switches) of one period from theta = 0
        with internal states ``z``; the Fourier integrals are integrated with the states."""
        nz = z.size
        y = np.concatenate([z, np.zeros(3)])
        th, switches = 0.0, []
        el, omega = self.el, self.omega

        while th < TWO_PI:
            guards = self.active(mode)
            m, mm = mode, mem

            def rhs(t, yy):
                zz = yy[:nz]
                v, vd = self.v(t), self.vd(t)
                dz = np.zeros(nz)
                el.call("rates", int(m), mm, zz, v, vd, dz)
                w = float(el.call("map", int(m), mm, zz, v))
                return np.concatenate([dz / omega, [w * math.sin(t), w * math.cos(t), w]])

            events = []
            for j, direction, target in guards:
                def ev(t, yy, j=j):
                    return self.surface(m, j, mm, yy[:nz], t)
                ev.terminal, ev.direction = True, direction
                events.append(ev)
            sol = integrate.solve_ivp(rhs, (th, TWO_PI), y, method="DOP853", rtol=1e-13,
                                      atol=1e-15, events=events or None,
                                      max_step=TWO_PI / 64)
            if sol.status == -1:
                raise AnalysisError(f"the {element_name(el)} element's response at A = {self.A:g} could "
                                    f"not be integrated: {sol.message}")
            fired = [(sol.t_events[i][0], i) for i in range(len(events)) if len(sol.t_events[i])]
            if sol.status == 1 and fired:
                thc, i = min(fired)
                y = sol.y_events[i][0].copy()
                j, _, target = guards[i]
                mode, mem = self.fire(mode, j, target, mem, y[:nz], thc)
                switches.append((thc, mode))
                th = thc
                if len(switches) > MAX_SWITCHES:
                    raise AnalysisError(f"the {element_name(el)} element switches more than {MAX_SWITCHES} "
                                        f"times in one period at A = {self.A:g}")
            else:
                y = sol.y[:, -1].copy()
                th = TWO_PI
        N = complex(y[nz], y[nz + 1]) / (math.pi * self.A)
        return N, y[nz + 2] / TWO_PI, mode, mem, y[:nz], switches

    def _no_periodic(self) -> AnalysisError:
        return AnalysisError(f"the {element_name(self.el)} element has no periodic response to "
                             f"{self.A:g} sin({self.omega:g} t): its state does not return after "
                             f"{MAX_PERIODS} periods")
