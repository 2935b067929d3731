"""Commands r_des(t) for step and time-varying command following, (25)-(26) and (33).

A command declares ``level(t, k, *params)``: the k-th time derivative of r_des at t, in numba's
subset of Python (see :mod:`oscadapt.parts`); both engines call it.

A command that jumps (a square wave, a staircase of steps) also declares *when*:
:meth:`Command.jumps` gives its discontinuities in a time interval and :meth:`Command.between`
the smooth command it is between two of them. A :class:`~oscadapt.sim.schedule.Schedule` cuts
its segments at those instants, so both engines stop exactly there, as at a scheduled
``[[events]]`` change, instead of stepping over the jump with error control.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import BudgetError, ParameterError, check_real
from ..jitable import helper
from ..parts import Part, param


@helper
def sine_derivative(omega, arg, k):
    """The k-th time derivative of sin(omega t + phase) at arg = omega t + phase."""
    quarter = k % 4
    if quarter == 0:
        wave = math.sin(arg)
    elif quarter == 1:
        wave = math.cos(arg)
    elif quarter == 2:
        wave = -math.sin(arg)
    else:
        wave = -math.cos(arg)
    return omega ** k * wave


@dataclass(frozen=True)
class Command(Part):
    """Base of the commands: :meth:`derivatives` from the declared ``level``."""

    @staticmethod
    def level(t, k, *params):
        raise NotImplementedError

    def derivatives(self, t: float, order: int = 2) -> tuple[float, ...]:
        """(r_des, r_des', ..., r_des^(order)) at t."""
        return tuple(float(self.call("level", float(t), k)) for k in range(order + 1))

    def jumps(self, t0: float, t1: float) -> np.ndarray:
        """The instants in (t0, t1), increasing, where r_des or a derivative jumps (none: a
        smooth command)."""
        return np.zeros(0)

    def between(self, t0: float, t1: float) -> "Command":
        """The command on (t0, t1), an interval without jumps, as a smooth command (itself for
        a smooth command)."""
        return self


@dataclass(frozen=True)
class Constant(Command):
    """r_des = value (a step when an event changes ``value``)."""

    value: float = param(0.0, doc="the commanded position")

    @staticmethod
    def level(t, k, value):
        return value if k == 0 else 0.0


@dataclass(frozen=True)
class Sine(Command):
    """r_des = offset + amplitude sin(omega t + phase)."""

    amplitude: float = param(1.0, doc="the amplitude")
    omega: float = param(1.0, doc="the angular frequency")
    phase: float = param(0.0, doc="the phase at t = 0")
    offset: float = param(0.0, doc="the mean value")

    @staticmethod
    def level(t, k, amplitude, omega, phase, offset):
        out = amplitude * sine_derivative(omega, omega * t + phase, k)
        return out + offset if k == 0 else out


@dataclass(frozen=True)
class _Piecewise(Command):
    """A piecewise-constant command: between its jumps, the constant it holds there."""

    def between(self, t0: float, t1: float) -> Command:
        return Constant(float(self.call("level", 0.5 * (t0 + t1), 0)))


@dataclass(frozen=True)
class Square(_Piecewise):
    """r_des = offset + amplitude for the first ``duty`` fraction of each period (from t = 0),
    offset - amplitude for the rest (``scipy.signal.square``'s convention)."""

    amplitude: float = param(1.0, doc="the half height of the wave")
    period: float = param(1.0, "positive", doc="the period")
    duty: float = param(0.5, "custom", doc="the fraction of each period at the high value, in (0, 1)")
    offset: float = param(0.0, doc="the mean of the high and low values")

    def __post_init__(self):
        super().__post_init__()
        duty = check_real("duty", self.duty)
        if not 0.0 < duty < 1.0:
            raise ParameterError("duty", self.duty, "a fraction in (0, 1)")
        object.__setattr__(self, "duty", duty)

    @staticmethod
    def level(t, k, amplitude, period, duty, offset):
        if k > 0:
            return 0.0
        cycles = t / period
        if cycles - math.floor(cycles) < duty:
            return offset + amplitude
        return offset - amplitude

    def jumps(self, t0: float, t1: float) -> np.ndarray:
        _check_jump_count(2.0 * (t1 - t0) / self.period, "command.period", self.period)
        first, last = math.floor(t0 / self.period), math.ceil(t1 / self.period)
        n = np.arange(first, last + 1, dtype=float)
        edges = np.concatenate([n * self.period, (n + self.duty) * self.period])
        edges = np.unique(edges)
        return edges[(edges > t0) & (edges < t1)]


@dataclass(frozen=True)
class Steps(_Piecewise):
    """r_des = values[k] from times[k] on (values[0] before times[0]): a staircase."""

    times: tuple = param(check="custom", shape="vector", doc="the instants of the steps, increasing")
    values: tuple = param(check="custom", shape="vector", doc="the value from each instant on")

    def __post_init__(self):
        super().__post_init__()
        times = _finite_vector("times", self.times)
        values = _finite_vector("values", self.values)
        if np.any(np.diff(times) <= 0.0):
            raise ParameterError("times", self.times, "strictly increasing instants")
        if values.size != times.size:
            raise ParameterError("values", self.values, f"{times.size} numbers, one per instant in times")
        _check_jump_count(float(times.size), "command.times", f"{times.size} instants")
        object.__setattr__(self, "times", tuple(times.tolist()))
        object.__setattr__(self, "values", tuple(values.tolist()))

    @staticmethod
    def level(t, k, times, values):
        if k > 0:
            return 0.0
        out = values[0]
        for i in range(times.shape[0]):
            if t >= times[i]:
                out = values[i]
        return out

    def jumps(self, t0: float, t1: float) -> np.ndarray:
        times = np.asarray(self.times)
        return times[(times > t0) & (times < t1)]


#: The most jumps a command may have in one run: each is a restart of the integration.
MAX_JUMPS = 100_000


def _check_jump_count(count: float, key: str, value) -> None:
    if count > MAX_JUMPS:
        raise BudgetError(f"{key} = {value} gives about {count:.3g} jumps of the command in the run, more than "
                          f"{MAX_JUMPS} (each is a restart of the integration); lengthen it or shorten t_end")


def _finite_vector(name: str, value) -> np.ndarray:
    try:
        arr = np.atleast_1d(np.asarray(value, dtype=float))
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(name, value, "a list of real numbers") from None
    if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
        raise ParameterError(name, value, "a non-empty list of finite numbers")
    return arr


COMMANDS = {"constant": Constant, "sine": Sine, "square": Square, "steps": Steps}
