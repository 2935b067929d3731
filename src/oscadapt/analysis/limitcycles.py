"""Limit cycles of a scenario's fixed loop predicted by the describing function.

A *fixed loop* is a scenario's oscillator m r'' + D(r, r') + S(r) = b F(u) under a controller
whose gains do not move: a ``linear`` controller (a variant such as ``input-relay:linear``), the
adaptive law while adaptation is held (``adapt_from > 0``: the gains keep their initial values),
or the adaptive law with its gains frozen at values given. With u = K1 (r - r_des) + K2 r' + phi
and exactly one of D, S, F non-linear, the loop is a linear part G(s) closed through that one
element, v = -G(s) w, w = element(v):

- stiffness S (v = r):  G(s) = 1 / (m s^2 + (c - b k_in K2) s - b k_in K1);
- input F (v = u):      G(s) = -b (K2 s + K1) / (m s^2 + c s + k);
- damping D = g(r) r' (v = r): N(A, omega) = j omega n(A); the search runs on n(A) with
  s / (m s^2 - b k_in K2 s + k - b k_in K1) (the Van der Pol damping of Figs. 8-9).

A predicted cycle is a solution (A, omega) of the harmonic balance 1 + N(A) G(j omega) = 0,
the point where the Nyquist curve G(j omega) meets -1/N(A) (Slotine & Li 1991, sec. 5.4;
Gelb & Vander Velde 1968, ch. 4). Its stability follows Loeb's criterion (Loeb 1956; Gelb &
Vander Velde 1968, sec. 4.3): writing N(A) + 1/G(j omega) = U + j V, the cycle is stable when
dU/dA dV/domega - dU/domega dV/dA > 0 (an amplitude that grows makes the oscillation decay).
The criterion concerns the oscillation's own amplitude and frequency; the other modes of the
loop are not examined.

The method applies to an autonomous loop oscillating about the element's centre: a constant
command, no disturbance or noise, and u = 0 at r = r_des with the frozen phi (u = K1 r + K2 r');
anything else is refused with an :class:`~oscadapt.errors.AnalysisError` saying why.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy import integrate, optimize

from ..control.command import Constant
from ..errors import AnalysisError, ParameterError, check_real
from ..nonlinear import Identity, Linear
from ..plants.oscillator import LinearDamping, Oscillator
from ..sim.closedloop import ClosedLoop
from .describing import CLOSED_FORMS, describing_function, element_name, switching_threshold

#: Amplitudes on the -1/N curve scanned for intersections: closed forms, numerical elements.
N_AMPLITUDES, N_AMPLITUDES_NUMERICAL = 600, 80
#: Frequencies on the Nyquist curve scanned for intersections.
N_FREQUENCIES = 4000
#: |N + 1/G| (relative to max(1, |N|)) a refined intersection must reach to count as a cycle.
BALANCE_TOL = 1e-9


# --------------------------------------------------------------------------------------------
# the fixed loop
# --------------------------------------------------------------------------------------------
def damping_describing_function(law, A: float, omega: float = 1.0) -> complex:
    """N(A, omega) of a damping law D(r, r') (:mod:`oscadapt.plants.oscillator`) driven by
    r = A sin(omega t): the first harmonic of D(A sin theta, A omega cos theta) over A, by
    adaptive quadrature (the laws are smooth). Van der Pol's -eps (1 - r^2) r' gives
    -j omega eps (1 - A^2 / 4)."""
    A = check_real("A", A, positive=True)
    omega = check_real("omega", omega, positive=True)

    def d(th):
        return law.force(A * math.sin(th), A * omega * math.cos(th))

    opts = dict(epsabs=1e-15, epsrel=1e-13, limit=200)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", integrate.IntegrationWarning)
        b1 = integrate.quad(lambda th: d(th) * math.sin(th), 0.0, 2 * math.pi, **opts)[0]
        a1 = integrate.quad(lambda th: d(th) * math.cos(th), 0.0, 2 * math.pi, **opts)[0]
    return complex(b1, a1) / (math.pi * A)


@dataclass(frozen=True)
class FixedLoop:
    """A scenario's loop with fixed gains, as a linear part closed through one non-linearity.

    Attributes
    ----------
    name
        The scenario's name (``id`` or ``id:variant``).
    where
        Where the non-linearity sits: ``"stiffness"``, ``"input"`` or ``"damping"``.
    signal
        The non-linearity's input: ``"r"`` or ``"u"``.
    element
        The catalogue element (or, for ``"damping"``, the damping law).
    num, den
        G(s) = num(s) / den(s), coefficients highest power first; the loop is v = -G w. For a
        damping law this is the G(s) the search uses, s times the loop's.
    gains
        (K1, K2) of u = K1 (r - r_des) + K2 r' + phi.
    how
        How the gains were fixed, in words.
    """

    name: str
    where: str
    signal: str
    element: object
    num: tuple[float, ...]
    den: tuple[float, ...]
    gains: tuple[float, float]
    how: str

    def G(self, s) -> np.ndarray:
        """G(s) (vectorised; infinite at its poles)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.polyval(self.num, s) / np.polyval(self.den, s)

    def inverse_G(self, s) -> np.ndarray:
        """1 / G(s) = den(s) / num(s) (vectorised; finite at the poles of G)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.polyval(self.den, s) / np.polyval(self.num, s)

    def N(self, A: float) -> complex:
        """The describing function the search uses (for a damping law, n(A) = N(A, omega) /
        (j omega))."""
        if self.where == "damping":
            return damping_describing_function(self.element, A, 1.0) / 1j
        return describing_function(self.element, A)

    @property
    def threshold(self) -> float:
        """The smallest amplitude at which the element switches (0 for most)."""
        return 0.0 if self.where == "damping" else switching_threshold(self.element)

    @property
    def numerical(self) -> bool:
        """True when N comes from the numerical first harmonic (slower: fewer amplitudes)."""
        return self.where == "damping" or type(self.element) not in CLOSED_FORMS

    def signal_ratio(self, omega: float) -> float:
        """|v / r| at j omega: 1 for v = r, |K1 + j omega K2| for v = u."""
        return abs(complex(self.gains[0], omega * self.gains[1])) if self.signal == "u" else 1.0

    def element_text(self) -> str:
        """The element as ``kind(p=..., ...)``."""
        el = self.element
        kind = element_name(el)
        params = ", ".join(f"{k}={_fmt(v)}" for k, v in vars(el).items() if not k.startswith("_"))
        return f"{kind}({params})" if params else kind

    def transfer_text(self) -> str:
        """G(s) as text."""
        return f"({_poly_text(self.num)}) / ({_poly_text(self.den)})"


def _fmt(v) -> str:
    if isinstance(v, tuple):
        return "(" + ", ".join(_fmt(x) for x in v) + ")"
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _poly_text(coeffs) -> str:
    n = len(coeffs) - 1
    terms = []
    for i, c in enumerate(coeffs):
        p = n - i
        if c == 0:
            continue
        mag = abs(c)
        body = ("" if mag == 1 and p else f"{mag:.6g}") + ("" if p == 0 else ("s" if p == 1 else f"s^{p}"))
        terms.append(("- " if c < 0 else "+ ") + (body if body else "1"))
    text = " ".join(terms) or "0"
    return text[2:] if text.startswith("+ ") else "-" + text[2:]


def _is_linear(element) -> bool:
    return isinstance(element, (Identity, Linear))


def _slope(element) -> float:
    return 1.0 if isinstance(element, Identity) else float(element.k)


def fixed_loop(scenario, freeze_gains=None) -> FixedLoop:
    """The fixed loop of ``scenario`` (a :class:`~oscadapt.scenarios.Scenario`, in force at
    t = 0), with the adaptive gains frozen at ``freeze_gains`` (one value per controller state,
    e.g. (K1, K2, phi)) when given.

    Raises
    ------
    AnalysisError
        When the describing-function method does not apply (see the module docstring).
    ParameterError
        For ``freeze_gains`` of the wrong length or not finite numbers.
    """
    name = scenario.name
    sched = scenario.schedule()
    loop = sched.segments[0].loop
    if not isinstance(loop, ClosedLoop):
        raise AnalysisError(f"{name}: plant.kind = {scenario.data['plant']['kind']!r} is a linear "
                            "state-space plant with no catalogue non-linearity: a linear loop has "
                            "no limit cycle")
    plant = loop.plant
    if not isinstance(plant, Oscillator):
        raise AnalysisError(f"{name}: the {scenario.data['plant']['kind']} plant's friction is a "
                            "dynamic model with its own states, not one catalogue element in the "
                            "loop: the describing-function method does not apply")
    if not isinstance(loop.command, Constant):
        raise AnalysisError(f"{name}: the command ({scenario.data['command']['kind']}) is not "
                            "constant: the loop is forced, and its steady state is not an "
                            "autonomous cycle")
    if loop.disturbance is not None or loop.noise is not None:
        what = "a disturbance" if loop.disturbance is not None else "measurement noise"
        raise AnalysisError(f"{name}: the loop is driven by {what}, and its steady state is not "
                            "an autonomous cycle")
    controller = loop.controller
    names = tuple(controller.state_names)
    npl = len(plant.state_names)
    if freeze_gains is not None:
        values = tuple(freeze_gains) if isinstance(freeze_gains, (list, tuple, np.ndarray)) else None
        if values is None or len(values) != len(names):
            raise ParameterError("freeze_gains", freeze_gains,
                                 f"{len(names)} values, one per gain ({', '.join(names)})"
                                 if names else "nothing: this controller has no adaptive gains")
        c = [check_real(f"freeze_gains[{i}] ({n})", v) for i, (n, v) in enumerate(zip(names, values))]
        how = "gains frozen at " + ", ".join(f"{n} = {v:g}" for n, v in zip(names, c))
    elif not names:
        c = []
        how = "linear controller"
    elif not loop.adapting:
        c = [float(x) for x in sched.y0()[npl:npl + len(names)]]
        how = (f"adaptation held until t = {scenario.adapt_from:g}, gains at their initial values "
               + ", ".join(f"{n} = {v:g}" for n, v in zip(names, c)))
    else:
        linear = [v for v in scenario.variant_names
                  if scenario.data["variants"][v].get("set", {}).get("controller", {}).get("kind") == "linear"]
        hint = f" or a variant with a linear controller ({', '.join(linear)})" if linear else ""
        raise AnalysisError(f"{name}: the controller adapts from t = 0, so the loop has no fixed "
                            f"gains: freeze them ({', '.join(names)}){hint}")
    u0 = controller.control([0.0, 0.0], c)
    K1 = controller.control([1.0, 0.0], c) - u0
    K2 = controller.control([0.0, 1.0], c) - u0
    bias = u0 - K1 * loop.command.value
    if abs(bias) > 1e-12 * max(1.0, abs(u0), abs(K1 * loop.command.value)):
        raise AnalysisError(f"{name}: the loop oscillates about a biased point (u = {bias:g} at "
                            f"r = 0, r' = 0, with r_des = {loop.command.value:g}): a biased "
                            "oscillation needs a dual-input describing function, not implemented")
    nonlinear = [(w, el) for w, el in (("stiffness", plant.stiffness), ("input", plant.input_map))
                 if not _is_linear(el)]
    if not isinstance(plant.damping, LinearDamping):
        nonlinear.append(("damping", plant.damping))
    if not nonlinear:
        raise AnalysisError(f"{name}: the loop is linear (no non-linearity in the stiffness, the "
                            "damping or the input): a linear loop has no limit cycle")
    if len(nonlinear) > 1:
        listed = ", ".join(f"{w} {element_name(el)}" for w, el in nonlinear)
        raise AnalysisError(f"{name}: {len(nonlinear)} non-linearities in the loop ({listed}): the "
                            "describing-function method here takes one")
    where, element = nonlinear[0]
    m, b = float(plant.mass), float(plant.b)
    if where == "input":
        k, c_d = _slope(plant.stiffness), float(plant.damping.c)
        num, den, signal = (-b * K2, -b * K1), (m, c_d, k), "u"
    else:
        kin = _slope(plant.input_map)
        k = 0.0 if where == "stiffness" else _slope(plant.stiffness)
        c_d = float(plant.damping.c) if where == "stiffness" else 0.0
        den = (m, c_d - b * kin * K2, k - b * kin * K1)
        num, signal = ((1.0,) if where == "stiffness" else (1.0, 0.0)), "r"
        if where == "damping":
            n1, n2 = (damping_describing_function(element, 1.0, w) for w in (1.0, 2.0))
            if abs(n1.real) > 1e-9 * abs(n1) or abs(n2 - 2 * n1) > 1e-9 * abs(n1):
                raise AnalysisError(f"{name}: the damping law is not of the form g(r) r': its "
                                    "describing function is not j omega n(A)")
    if where != "damping" and type(element) not in CLOSED_FORMS and (element.uses_rate
                                                                     or element.state_names()):
        A = 2.0 * max(switching_threshold(element), 0.5)
        n1, n3 = describing_function(element, A, 1.0), describing_function(element, A, 3.0)
        if abs(n1 - n3) > 1e-9 * max(1.0, abs(n1)):
            raise AnalysisError(f"{name}: the {element_name(element)} element's describing "
                                f"function depends on the frequency (N({A:g}, 1) = {n1:.6g}, "
                                f"N({A:g}, 3) = {n3:.6g}): the search here takes N(A) alone")
    return FixedLoop(name, where, signal, element, tuple(float(x) for x in num),
                     tuple(float(x) for x in den), (float(K1), float(K2)), how)


# --------------------------------------------------------------------------------------------
# the harmonic balance
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LimitCycle:
    """One predicted limit cycle.

    Attributes
    ----------
    amplitude
        The amplitude of the non-linearity's input (``FixedLoop.signal``, r or u).
    frequency
        Its frequency in rad/s.
    amplitude_r
        The amplitude of r in the cycle.
    stable
        Loeb's verdict.
    loeb
        dU/dA dV/domega - dU/domega dV/dA (> 0: stable).
    N
        The describing function there (for a damping law, j omega n(A)).
    """

    amplitude: float
    frequency: float
    amplitude_r: float
    stable: bool
    loeb: float
    N: complex

    @property
    def period(self) -> float:
        return 2 * math.pi / self.frequency


@dataclass(frozen=True)
class Prediction:
    """The limit cycles of a fixed loop, with the curves they were found on."""

    loop: FixedLoop
    cycles: tuple[LimitCycle, ...]
    omega: np.ndarray = field(repr=False)
    amplitudes: np.ndarray = field(repr=False)
    minus_inverse_N: np.ndarray = field(repr=False)

    def describe(self) -> str:
        """The prediction in a few lines of text."""
        lp = self.loop
        lines = [f"{lp.name}: {lp.where} {lp.element_text()} in the loop; {lp.how}",
                 f"  linear part: {lp.signal} = -G(s) w, G(s) = {lp.transfer_text()}"
                 + (" (s times the loop's: N = j omega n(A))" if lp.where == "damping" else "")]
        if not self.cycles:
            lines.append("  no cycle predicted: G(j omega) does not meet -1/N(A)")
        for i, cy in enumerate(self.cycles, 1):
            amp = (f"amplitude of u {cy.amplitude:.6g} (of r {cy.amplitude_r:.6g})"
                   if lp.signal == "u" else f"amplitude of r {cy.amplitude:.6g}")
            lines.append(f"  cycle {i}: {amp}, frequency {cy.frequency:.6g} rad/s (period "
                         f"{cy.period:.6g} s), {'stable' if cy.stable else 'unstable'} by Loeb's criterion")
        return "\n".join(lines)

    def as_dict(self) -> dict:
        """The prediction as plain data (JSON-friendly)."""
        lp = self.loop
        return {"scenario": lp.name, "where": lp.where, "signal": lp.signal,
                "element": lp.element_text(), "how": lp.how, "gains": list(lp.gains),
                "G_num": list(lp.num), "G_den": list(lp.den),
                "cycles": [{"amplitude": c.amplitude, "amplitude_r": c.amplitude_r,
                            "frequency": c.frequency, "period": c.period, "stable": c.stable,
                            "loeb": c.loeb, "N": [c.N.real, c.N.imag]} for c in self.cycles]}


def _frequency_grid(lp: FixedLoop) -> np.ndarray:
    roots = np.r_[np.roots(lp.num) if len(lp.num) > 1 else [], np.roots(lp.den)]
    mags = np.abs(roots[np.abs(roots) > 1e-12]) if roots.size else np.zeros(0)
    lo, hi = (mags.min(), mags.max()) if mags.size else (1.0, 1.0)
    return np.logspace(math.log10(lo) - 3, math.log10(hi) + 3, N_FREQUENCIES)


def _amplitude_grid(lp: FixedLoop) -> np.ndarray:
    lo = lp.threshold
    n = N_AMPLITUDES_NUMERICAL if lp.numerical else N_AMPLITUDES
    if lo > 0:
        return lo * (1.0 + np.logspace(-6, 4, n))
    return np.logspace(-4, 4, n)


def _crossings(P: np.ndarray, Q: np.ndarray) -> list[tuple[int, float, int, float]]:
    """(i, s, k, t) where segment i of polyline P meets segment k of Q at P_i + s (P_i+1 - P_i)."""
    p0, dp = P[:-1, None], (P[1:] - P[:-1])[:, None]
    q0, dq = Q[None, :-1], (Q[1:] - Q[:-1])[None, :]
    cross = (dp.real * dq.imag - dp.imag * dq.real)
    r = q0 - p0
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (r.real * dq.imag - r.imag * dq.real) / cross
        t = (r.real * dp.imag - r.imag * dp.real) / cross
    ok = (cross != 0) & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
    ok &= np.isfinite(q0) & np.isfinite(q0 + dq) & np.isfinite(p0) & np.isfinite(p0 + dp)
    return [(int(i), float(s[i, k]), int(k), float(t[i, k])) for i, k in zip(*np.nonzero(ok))]


def harmonic_balance(lp: FixedLoop) -> Prediction:
    """The solutions of 1 + N(A) G(j omega) = 0 of ``lp``, each with Loeb's verdict."""
    omega = _frequency_grid(lp)
    amps = _amplitude_grid(lp)
    Nvals = np.array([lp.N(a) for a in amps])
    with np.errstate(divide="ignore", invalid="ignore"):
        minus_inv = np.where(Nvals != 0, -1.0 / Nvals, np.nan + 0j)
    cycles: list[LimitCycle] = []
    if any(lp.num):
        # N(A) against -1/G(j omega): both stay finite where G has a pole on the imaginary axis
        # (an integrator, Van der Pol's undamped s^2 + 1) and N a zero; a segment through
        # infinity only gives a candidate that the refinement then rejects
        with np.errstate(divide="ignore", invalid="ignore"):
            minus_inv_G = -lp.inverse_G(1j * omega)
        lo = lp.threshold
        for i, s, k, t in _crossings(minus_inv_G, Nvals):
            w0 = omega[i] * (omega[i + 1] / omega[i]) ** s
            a0 = amps[k] * (amps[k + 1] / amps[k]) ** t
            cy = _refine(lp, a0, w0, lo)
            if cy is not None and not any(abs(cy.amplitude - o.amplitude) <= 1e-7 * o.amplitude
                                          and abs(cy.frequency - o.frequency) <= 1e-7 * o.frequency
                                          for o in cycles):
                cycles.append(cy)
    cycles.sort(key=lambda c: c.frequency)
    return Prediction(lp, tuple(cycles), omega, amps, minus_inv)


def _refine(lp: FixedLoop, a0: float, w0: float, lo: float) -> LimitCycle | None:
    """The harmonic balance solved from (a0, w0) by Powell's hybrid method in (log(A - lo),
    log omega); None when it does not converge to a balance within :data:`BALANCE_TOL`."""

    def unpack(x):
        return lo + math.exp(min(x[0], 700.0)), math.exp(min(max(x[1], -700.0), 700.0))

    def residual(x):
        # N + 1/G: finite at a pole of G on the imaginary axis (Van der Pol: both vanish)
        A, w = unpack(x)
        try:
            r = lp.N(A) + complex(lp.inverse_G(1j * w))
        except (AnalysisError, ParameterError):
            return [1e3, 1e3]
        return [r.real, r.imag]

    x0 = [math.log(max(a0 - lo, 1e-300)), math.log(w0)]
    sol = optimize.root(residual, x0, method="hybr", options={"xtol": 1e-14})
    A, w = unpack(sol.x)
    if not (math.isfinite(A) and math.isfinite(w)) or A <= lo:
        return None
    res = residual(sol.x)
    N = lp.N(A)
    if not math.hypot(*res) <= BALANCE_TOL * max(1.0, abs(N)):
        return None
    # Loeb: H = N(A) + 1/G(j w) = U + jV
    h = 1e-5 * (A - lo) if lo > 0 else 1e-5 * A
    dN = (lp.N(A + h) - lp.N(A - h)) / (2 * h)
    num, den = np.poly1d(lp.num), np.poly1d(lp.den)
    s = 1j * w
    d_inv_G_ds = (den.deriv()(s) * num(s) - den(s) * num.deriv()(s)) / num(s) ** 2
    dH_dw = 1j * d_inv_G_ds
    loeb = float(dN.real * dH_dw.imag - dH_dw.real * dN.imag)
    N_shown = 1j * w * N if lp.where == "damping" else N
    return LimitCycle(A, w, A / lp.signal_ratio(w), loeb > 0, loeb, complex(N_shown))


def limit_cycles(scenario, variant: str = "main", freeze_gains=None) -> Prediction:
    """The limit cycles the describing function predicts for a scenario's fixed loop.

    Parameters
    ----------
    scenario
        A :class:`~oscadapt.scenarios.Scenario`, a packaged id or a TOML path.
    variant
        A variant of it (``"main"``: the scenario itself).
    freeze_gains
        The adaptive gains to freeze, one per controller state (e.g. (K1, K2, phi)); without,
        a linear controller's gains, or the initial gains while adaptation is held.

    Returns
    -------
    Prediction
        The loop, its predicted cycles (none: "no cycle predicted") and the curves.

    Raises
    ------
    AnalysisError
        Where the method does not apply: two non-linearities in the loop, a forced loop (a
        moving command, a disturbance, noise), a biased operating point, a dynamic friction
        plant, a linear loop, or adaptive gains that are not fixed.
    """
    from .. import _scenario

    sc = _scenario(scenario)
    if not isinstance(variant, str):
        raise ParameterError("variant", variant, "a variant name")
    return harmonic_balance(fixed_loop(sc.variant(variant), freeze_gains))


def plot_prediction(pred: Prediction, path) -> "object":
    """The Nyquist curve G(j omega) with -1/N(A) and the predicted cycles marked, written to
    ``path`` (PNG) whole or not at all; returns the path.

    Where a cycle sits at a pole of G on the imaginary axis (Van der Pol: G(j1) and -1/N(2)
    both infinite) the inverse plane is drawn instead: -1/G(j omega) with N(A), which meet at
    the same (A, omega).
    """
    from matplotlib.figure import Figure

    from ..output import atomic_file

    lp = pred.loop
    damping = lp.where == "damping"
    inverse = not all(np.isfinite(complex(lp.G(1j * c.frequency))) for c in pred.cycles)
    if inverse:
        curve, other = -lp.inverse_G(1j * pred.omega), -1.0 / pred.minus_inverse_N
        names = (r"$-1/G(j\omega)$", r"$N(A)$" if not damping else r"$n(A)$")
        pts = [complex(-lp.inverse_G(1j * c.frequency)) for c in pred.cycles]
    else:
        curve, other = lp.G(1j * pred.omega), pred.minus_inverse_N
        names = (r"$G(j\omega)$, $\omega > 0$" if not damping else r"$s\,G(s)$ at $s = j\omega$",
                 r"$-1/N(A)$" if not damping else r"$-1/n(A)$")
        pts = [complex(lp.G(1j * c.frequency)) for c in pred.cycles]
    R = max([2.0] + [3.0 * abs(p) for p in pts])
    fig = Figure(figsize=(7.0, 5.5), dpi=110)
    ax = fig.add_subplot()
    for values, name, style in ((curve, names[0], {"color": "C0"}),
                                (other, names[1], {"color": "C3", "ls": "--"})):
        keep = np.isfinite(values) & (np.abs(values) <= 4 * R)
        ax.plot(np.where(keep, values.real, np.nan), np.where(keep, values.imag, np.nan),
                label=name, **style)
    for n, (c, p) in enumerate(zip(pred.cycles, pts)):
        ax.plot(p.real, p.imag, "o", ms=8, mfc="C2" if c.stable else "white", mec="C2", mew=1.5,
                zorder=5)
        ax.annotate(f"A = {c.amplitude:.3g}, $\\omega$ = {c.frequency:.3g}\n"
                    f"({'stable' if c.stable else 'unstable'})", (p.real, p.imag),
                    textcoords="offset points", xytext=(8, 8 if n % 2 == 0 else -30), fontsize=8)
    ax.axhline(0, color="0.7", lw=0.6)
    ax.axvline(0, color="0.7", lw=0.6)
    if not inverse:
        ax.plot([-1], [0], "+", color="0.4")
    ax.set_xlim(-R, R)
    ax.set_ylim(-R, R)
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    title = f"{lp.name}: {lp.where} {element_name(lp.element)}"
    ax.set_title(title + ("" if pred.cycles else " (no cycle predicted)")
                 + (" (inverse plane)" if inverse else ""), fontsize=9)
    ax.legend(loc="lower right", fontsize=8)
    with atomic_file(path, "wb") as fh:
        fig.savefig(fh, format="png")
    return path
