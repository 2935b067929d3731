"""``discretize``: a controller, loop or scenario as a sampled-data controller that steps.

The convention (docs/sampled.md): at each instant t_k = k Ts the controller measures, computes
u_k from its states at t_k, holds u_k on [t_k, t_k+1) (from t_k + delay with a computation
delay; the previous u before that) and advances its states to t_k+1 with the measurement held,
by the method chosen. :class:`DiscreteController` runs that step map
(:mod:`oscadapt.digital.forms`) on its own buffers, so a step allocates nothing.
"""

from __future__ import annotations

import math
import os
import types
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import ParameterError, ScenarioError, check_integer, check_real, shown
from ..parts import Part
from .forms import Form
from .laws import METHODS

#: The keys of a quantization table.
QUANTIZATION_KEYS = ("bits", "range")
#: The largest number of bits of the ADC (codes are held exactly as floats and 32-bit ints).
MAX_BITS = 31


def check_period(Ts: Any, t_end: float | None = None) -> float:
    """``Ts`` as a sampling period: a finite number > 0 (and at most ``t_end`` when given)."""
    Ts = check_real("Ts", Ts, positive=True)
    if t_end is not None and Ts > t_end:
        raise ParameterError("Ts", Ts, f"a period in (0, t_end = {t_end:g}]")
    return Ts


def check_method(method: Any) -> str:
    """``method`` as a method name: one of :data:`~oscadapt.digital.laws.METHODS`."""
    if not isinstance(method, str) or method not in METHODS:
        raise ParameterError("method", method, "one of " + ", ".join(METHODS))
    return method


def check_delay(delay: Any, Ts: float) -> float:
    """``delay`` as a computation delay: a finite number in [0, Ts]."""
    delay = check_real("delay", delay, nonnegative=True)
    if delay > Ts:
        raise ParameterError("delay", delay, f"a delay in [0, Ts = {Ts:g}]")
    return delay


def check_quantization(quantization: Any, channels: int) -> tuple[int, np.ndarray] | None:
    """``quantization`` as (bits, range per channel), or None for none.

    A mapping ``{"bits": b, "range": R}``: b an integer in [1, 31]; R a finite number > 0
    (every channel spans [-R, R]) or one such number per measured channel.
    """
    if quantization is None:
        return None
    if not isinstance(quantization, Mapping):
        raise ParameterError("quantization", quantization, "None or a table {bits = ..., range = ...}")
    for key in quantization:
        if key not in QUANTIZATION_KEYS:
            raise ParameterError(f"quantization.{key}", quantization[key],
                                 "no such key: a quantization table has bits and range")
    for key in QUANTIZATION_KEYS:
        if key not in quantization:
            raise ParameterError(f"quantization.{key}", None, "a value (the key is missing)")
    bits = check_integer("quantization.bits", quantization["bits"], minimum=1, maximum=MAX_BITS)
    given = quantization["range"]
    values = given if isinstance(given, (list, tuple, np.ndarray)) else [given]
    rule = (f"a finite number > 0, or {channels} of them (one per measured channel)")
    if len(values) not in (1, channels):
        raise ParameterError("quantization.range", given, rule)
    try:
        ranges = [check_real("quantization.range", v, positive=True) for v in values]
    except ParameterError:
        raise ParameterError("quantization.range", given, rule) from None
    return bits, np.array(ranges * channels if len(ranges) == 1 else ranges, dtype=float)


class DiscreteController:
    """A controller sampled with period ``Ts``: ``u = ctrl.step(meas)`` once per sample.

    Made by :func:`discretize`. Each call reads the measurement of t_k = k Ts (a float array of
    :attr:`measured_names`), returns u_k (a float; for several inputs, the controller's own
    output array, overwritten by the next call) and advances the states to t_k+1. A step runs
    the form's compiled step map on buffers the controller owns: nothing is allocated.

    Attributes
    ----------
    form
        The :class:`~oscadapt.digital.forms.Form` (its step map, layout and source).
    vector
        The parameter vector the step map reads (read-only).
    """

    def __init__(self, form: Form, vector: np.ndarray, initial: np.ndarray, compiled: bool = True):
        self.form = form
        self.vector = np.ascontiguousarray(vector, dtype=float)
        self.vector.flags.writeable = False
        self._c0 = np.array(initial, dtype=float)
        self._c0.flags.writeable = False
        self._c = self._c0.copy()
        self._work = np.zeros(max(form.n_work, 1))
        self._u = np.zeros(form.nu)
        self._meas = np.zeros(form.nm)
        self._k = 0
        self._ts = float(self.vector[form.offsets["Ts"].offset])
        self._fn = form.compiled if compiled else form.python
        self._single = form.nu == 1

    # -- stepping ------------------------------------------------------------------------------
    def step(self, meas) -> float | np.ndarray:
        """u_k from the measurement at t_k; the states advance to t_k+1."""
        try:
            self._meas[:] = meas
        except (ValueError, TypeError):
            raise ParameterError("meas", meas, f"{self.form.nm} numbers: "
                                 + ", ".join(self.form.measured_names)) from None
        self._fn(self._c, self._meas, self._k * self._ts, self.vector, self._work, self._u)
        self._k += 1
        return self._u.item(0) if self._single else self._u

    def reset(self) -> None:
        """Back to the initial states and t = 0."""
        self._c[:] = self._c0
        self._k = 0

    # -- views ---------------------------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """The controller's states now (a copy), in the order of :attr:`state_names`."""
        return self._c.copy()

    @property
    def state_names(self) -> tuple[str, ...]:
        return self.form.state_names

    @property
    def measured_names(self) -> tuple[str, ...]:
        return self.form.measured_names

    @property
    def t(self) -> float:
        """The instant of the next sample."""
        return self._k * self._ts

    @property
    def Ts(self) -> float:
        return self._ts

    @property
    def delay(self) -> float:
        return float(self.vector[self.form.offsets["delay"].offset])

    @property
    def method(self) -> str:
        code = self.vector[self.form.offsets["method"].offset]
        return next(name for name, value in METHODS.items() if value == code)

    @property
    def initial(self) -> np.ndarray:
        """The states :meth:`reset` returns to (read-only)."""
        return self._c0

    @property
    def params(self) -> Mapping[str, float | np.ndarray]:
        """Every entry of the parameter vector by name (read-only): the sampling settings and
        ``controller.NAME``, ``robust.NAME``, ``gate.GATE.NAME`` as the parts declare them."""
        out = {}
        for e in self.form.layout:
            if e.shape == "scalar":
                out[e.name] = float(self.vector[e.offset])
            else:
                out[e.name] = self.vector[e.offset:e.offset + e.size]
        return types.MappingProxyType(out)

    def __repr__(self) -> str:
        return (f"DiscreteController({type(self.form.controller).__name__}, Ts={self._ts:g}, "
                f"method={self.method!r}, states={dict(zip(self.state_names, self._c.tolist()))})")


def _from_loop(loop, adapt_from: float | None = None) -> dict:
    """The form's pieces of a closed loop (:class:`~oscadapt.sim.ClosedLoop` or
    :class:`~oscadapt.sim.statespace.StateSpaceLoop`); adaptation from ``adapt_from``, else
    from 0 when the loop adapts and never when it does not."""
    from ..plants.statespace import CanonicalPlant, LinearPlant
    from ..sim.closedloop import ClosedLoop

    if adapt_from is None:
        adapt_from = 0.0 if loop.adapting else math.inf
    out = {"controller": loop.controller, "robust": loop.robust, "adapt_from": adapt_from}
    if isinstance(loop, ClosedLoop):
        out["hold_limit"] = loop.hold_limit
    else:
        plant = loop.plant
        out["shared"] = isinstance(plant, CanonicalPlant) or (
            isinstance(plant, LinearPlant) and np.array_equal(plant.C, plant.E))
    return out


def _from_scenario(scenario) -> tuple[dict, float]:
    """The form's pieces and the initial controller states of a scenario (its first segment;
    refused when an event changes the controller), and its t_end."""
    schedule = scenario.schedule()
    first = schedule.segments[0].loop
    for seg in schedule.segments[1:]:
        loop = seg.loop
        if loop.controller != first.controller or loop.robust != first.robust:
            raise ScenarioError(f"{scenario.name}: an event changes the controller at t = "
                                f"{seg.t_start:g}; a discrete controller is made from one "
                                "controller (discretize the loop of each segment instead)")
    pieces = _from_loop(first)
    t_on = scenario.adapt_from
    pieces["adapt_from"] = math.inf if t_on is None else t_on
    y0 = first.initial_vector(schedule.initial)
    n = first.n_plant
    pieces["initial"] = y0[n:n + len(first.controller.state_names)]
    return pieces, scenario.t_end


def discretize(controller, Ts: float, method: str = "exact", delay: float = 0.0,
               quantization: Mapping | None = None, *, robust: Part | None = None,
               adapt_from: float | None = None, initial=None,
               compiled: bool = True) -> DiscreteController:
    """The sampled-data form of a controller, a closed loop or a scenario.

    Parameters
    ----------
    controller
        A controller of :mod:`oscadapt.control` (the n = 2 law, Corollaries 1 and 2, Theorem 1,
        their Nussbaum forms, the linear baseline), a closed loop, or a scenario (a
        :class:`~oscadapt.Scenario`, id or TOML path: its controller, robust law, adaptation
        hold, ``adapt_from`` and initial gains).
    Ts
        The sampling period, a finite number > 0 (at most the scenario's t_end).
    method
        How the states advance over a sample interval with the measurement held: ``"exact"``
        (the controller's ODE solved exactly), ``"euler"`` (one explicit step) or ``"tustin"``
        (the trapezoidal rule). docs/sampled.md says what each does for each law.
    delay
        The computation delay, in [0, Ts]: u_k is applied from t_k + delay (for the plant
        simulation; the step map does not depend on it).
    quantization
        None, or ``{"bits": b, "range": R}``: an ADC of b bits (1 to 31) on every measured
        channel, spanning [-R, R] (R a number, or one per channel).
    robust, initial
        For a bare controller: its robust law (:mod:`oscadapt.control.robust`) and the initial
        states (by name, as a mapping, or a vector in the order of ``state_names``; zeros by
        default).
    adapt_from
        The time adaptation starts, a finite number >= 0: for a bare controller (default 0)
        and for a loop (default 0 if the loop adapts, never if not: an engine that steps the
        loops of a schedule passes the scenario's ``adapt_from``, so that the sample interval
        holding it adapts over its part after it). A scenario has its own.
    compiled
        Step with the numba-compiled map (True) or the same map as plain Python.

    Raises
    ------
    ParameterError, ScenarioError
        For bad input, naming the key: a period that is not a finite number > 0, a delay
        outside [0, Ts], bad quantization, an unknown method, a controller kind without a
        discrete form.
    """
    from ..scenarios import Scenario, load_scenario
    from ..sim.closedloop import ClosedLoop
    from ..sim.statespace import StateSpaceLoop

    t_end = None
    if isinstance(controller, (str, os.PathLike)):
        controller = load_scenario(controller)
    t_on = None if adapt_from is None else check_real("adapt_from", adapt_from, nonnegative=True)
    if isinstance(controller, Scenario):
        if t_on is not None:
            raise ParameterError("adapt_from", adapt_from, "none for a scenario: it has its own "
                                 "controller.adapt_from")
        pieces, t_end = _from_scenario(controller)
    elif isinstance(controller, (ClosedLoop, StateSpaceLoop)):
        pieces = _from_loop(controller, t_on)
    elif isinstance(controller, Part):
        pieces = {"controller": controller, "robust": robust, "adapt_from": t_on or 0.0}
    else:
        raise ParameterError("controller", type(controller).__name__,
                             "a controller, a closed loop, a Scenario, a scenario id or a TOML path")
    Ts = check_period(Ts, t_end)
    method = check_method(method)
    delay = check_delay(delay, Ts)
    initial_given = pieces.pop("initial", None)
    form = Form(**{k: pieces[k] for k in ("controller", "robust", "hold_limit", "shared") if k in pieces})
    adc = check_quantization(quantization, form.nm)
    p = form.part_values()
    settings = {"Ts": Ts, "method": METHODS[method], "delay": delay, "adapt_from": pieces["adapt_from"]}
    if adc is not None:
        bits, ranges = adc
        settings.update(bits=float(bits), code_lo=-2.0 ** (bits - 1), code_hi=2.0 ** (bits - 1) - 1.0)
        for name, values in (("range", ranges), ("lsb", 2.0 * ranges / 2.0 ** bits)):
            e = form.offsets[name]
            p[e.offset:e.offset + e.size] = values
    for name, value in settings.items():
        p[form.offsets[name].offset] = value
    c0 = initial_given if initial_given is not None else _initial(form, initial)
    return DiscreteController(form, p, c0, compiled=compiled)


def _initial(form: Form, initial) -> np.ndarray:
    """The initial states from a mapping by name or a vector (zeros by default)."""
    names = form.state_names
    if initial is None:
        return np.zeros(len(names))
    if isinstance(initial, Mapping):
        for key in initial:
            if key not in names:
                raise ParameterError(f"initial.{key}", initial[key],
                                     "no such state: the states are " + (", ".join(names) or "none"))
        return np.array([check_real(f"initial.{n}", initial.get(n, 0.0)) for n in names])
    try:
        arr = np.asarray(initial, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.size != len(names) or not np.all(np.isfinite(arr)):
        raise ParameterError("initial", shown(initial), f"{len(names)} finite numbers "
                             f"({', '.join(names)}) or a mapping by name")
    return arr
