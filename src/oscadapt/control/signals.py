"""Deterministic signals of time entering the loop: measurement noise and disturbances.

Both are sums of sines, declared once (numba-compilable, see :mod:`oscadapt.parts`) so that both
engines evaluate the same smooth functions of t, switches stay located and runs are
reproducible: ``level(t, k, ch, nch, *params)`` is the k-th time derivative of channel ``ch``
of ``nch`` at t. A constant is a sine of frequency 0 and phase pi/2.

* :func:`band_limited_noise`: what the controller measures is the state plus, per state, a sum
  of sines with seeded random frequencies below the bandwidth and random phases, scaled so that
  |n(t)| <= amplitude for all t (a bounded, smooth, band-limited stand-in for sensor noise).
* :func:`disturbance`: ``kind = "sines"`` (amplitudes, frequencies, phases) or
  ``kind = "constant"`` (value), added to the input (matched) or to a state's derivative.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError, check_integer, check_real
from ..parts import Part, param
from .command import sine_derivative


@dataclass(frozen=True)
class SineSum(Part):
    """Channel ``ch`` of ``nch``: sum_j a_j sin(omega_j t + phase_j) over that channel's row.

    The matrices have one row per channel (packed row by row); frequencies are angular (rad/s).
    """

    amplitudes: tuple = param(shape="matrix", doc="the sines' amplitudes, one row per channel")
    frequencies: tuple = param(check="nonnegative", shape="matrix",
                               doc="the sines' angular frequencies (rad/s)")
    phases: tuple = param(shape="matrix", doc="the sines' phases at t = 0 (rad)")

    def __post_init__(self):
        super().__post_init__()
        shapes = {np.shape(self.amplitudes), np.shape(self.frequencies), np.shape(self.phases)}
        if len(shapes) != 1:
            raise ParameterError("frequencies", self.frequencies,
                                 f"the shape of amplitudes {np.shape(self.amplitudes)} (and of phases)")

    @property
    def channels(self) -> int:
        return len(self.amplitudes)

    @staticmethod
    def level(t, k, ch, nch, amplitudes, frequencies, phases):
        n = amplitudes.shape[0] // nch
        out = 0.0
        for j in range(ch * n, (ch + 1) * n):
            out += amplitudes[j] * sine_derivative(frequencies[j], frequencies[j] * t + phases[j], k)
        return out

    def value(self, t: float, k: int = 0) -> np.ndarray:
        """The k-th derivative of every channel at t."""
        n = self.channels
        return np.array([self.call("level", float(t), k, ch, n) for ch in range(n)])


def band_limited_noise(amplitude, bandwidth, seed, channels: int, components=16) -> SineSum:
    """Seeded noise on ``channels`` measured states: per channel ``components`` sines with
    frequencies uniform in (0, bandwidth] rad/s, uniform phases and random positive weights
    summing to ``amplitude`` (so |n(t)| <= amplitude). The same seed gives the same noise."""
    amplitude = check_real("amplitude", amplitude, nonnegative=True)
    bandwidth = check_real("bandwidth", bandwidth, positive=True)
    if bandwidth > MAX_FREQUENCY:
        raise ParameterError("bandwidth", bandwidth, f"a frequency in (0, {MAX_FREQUENCY:g}] rad/s")
    seed = check_integer("seed", seed, minimum=0, maximum=None)
    components = check_integer("components", components, minimum=1, maximum=MAX_SINES)
    rng = np.random.default_rng(seed)
    weights = rng.uniform(0.1, 1.0, (channels, components))
    amps = amplitude * weights / weights.sum(axis=1, keepdims=True)
    freqs = bandwidth * (1.0 - rng.uniform(0.0, 1.0, (channels, components)))
    phases = rng.uniform(0.0, 2.0 * math.pi, (channels, components))
    return SineSum(amps.tolist(), freqs.tolist(), phases.tolist())


#: The highest angular frequency (rad/s) of a noise or disturbance: beyond it the integrator's
#: steps cannot follow the signal within any sensible step budget.
MAX_FREQUENCY = 1e4
#: The most sines one signal may have (each is evaluated at every right-hand side).
MAX_SINES = 1000


def _row(name: str, value) -> np.ndarray:
    try:
        arr = np.atleast_1d(np.asarray(value, dtype=float)).ravel()
    except (TypeError, ValueError):
        raise ParameterError(name, value, "a list of real numbers") from None
    if arr.size == 0 or not np.all(np.isfinite(arr)):
        raise ParameterError(name, value, "a non-empty list of finite numbers")
    return arr


def disturbance(kind: str, **values) -> SineSum:
    """A one-channel disturbance: ``"sines"`` (amplitudes, frequencies, phases = 0) or
    ``"constant"`` (value)."""
    if kind == "constant":
        value = check_real("value", values.get("value"))
        return SineSum([[value]], [[0.0]], [[math.pi / 2]])
    amps = _row("amplitudes", values.get("amplitudes"))
    freqs = _row("frequencies", values.get("frequencies"))
    phases = _row("phases", values.get("phases", [0.0] * amps.size))
    if amps.size > MAX_SINES:
        raise ParameterError("amplitudes", values.get("amplitudes"), f"at most {MAX_SINES} sines")
    for name, arr in (("frequencies", freqs), ("phases", phases)):
        if arr.size != amps.size:
            raise ParameterError(name, values.get(name), f"{amps.size} numbers, one per amplitude")
    if np.any(np.abs(freqs) > MAX_FREQUENCY):
        raise ParameterError("frequencies", values.get("frequencies"),
                             f"angular frequencies in [0, {MAX_FREQUENCY:g}] rad/s")
    return SineSum([amps.tolist()], [freqs.tolist()], [phases.tolist()])
