"""The describing function's prediction checked against the exact hybrid simulation.

:func:`fixed_scenario` turns a scenario into a run of its fixed loop (the gains held, frozen or
linear throughout, no scheduled events); :func:`measure_oscillation` measures the steady state
of a simulated signal: whether it is periodic, the amplitude and frequency of its fundamental
and its harmonic distortion; :func:`check_prediction` puts the two side by side with the
prediction's error in %.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import AnalysisError, DivergenceWarning, ParameterError
from .limitcycles import LimitCycle, Prediction, fixed_loop, harmonic_balance

#: The share of the run, at its end, that is measured as the steady state.
STEADY_SHARE = 0.3
#: A steady state is periodic when its periods and fundamentals vary by less than this (relative).
PERIODIC_SPREAD = 1e-3
#: Harmonics counted in the distortion.
HARMONICS = 25


def fixed_scenario(scenario, freeze_gains=None, t_end: float | None = None, output_dt: float | None = None):
    """The scenario run with its loop fixed as :func:`~.limitcycles.fixed_loop` reads it: the
    gains frozen (``freeze_gains``, written into the initial values) or held (adaptation
    starts at ``t_end``: never), the scheduled events, variants and claims removed, over
    ``t_end``."""
    names = tuple(scenario.schedule().segments[0].loop.controller.state_names)
    t_end = float(scenario.t_end if t_end is None else t_end)
    sets: dict = {"t_end": t_end, "events": None, "variants": None, "claims": None}
    if output_dt is not None:
        sets["output_dt"] = float(output_dt)
    if names:
        sets["controller.adapt_from"] = t_end
    if freeze_gains is not None:
        if len(freeze_gains) != len(names):
            raise ParameterError("freeze_gains", freeze_gains, f"{len(names)} values ({', '.join(names)})")
        sets.update({f"initial.{n}": float(v) for n, v in zip(names, freeze_gains)})
    return scenario.with_overrides(sets)


@dataclass(frozen=True)
class Oscillation:
    """The measured steady state of a signal.

    Attributes
    ----------
    status
        ``"periodic"``, ``"rest"`` (no oscillation: the signal settles), ``"not periodic"``
        or ``"diverged"``.
    amplitude, frequency
        The fundamental's amplitude and frequency (rad/s) of a periodic steady state (NaN else).
    distortion
        The total harmonic distortion: the rms of harmonics 2..:data:`HARMONICS` over the
        fundamental's amplitude.
    mean
        The signal's mean over the steady window (its rest value, for ``"rest"``).
    """

    status: str
    amplitude: float = math.nan
    frequency: float = math.nan
    distortion: float = math.nan
    mean: float = math.nan


def measure_oscillation(t: np.ndarray, x: np.ndarray, share: float = STEADY_SHARE) -> Oscillation:
    """The steady state of the samples ``x(t)`` over the final ``share`` of the run.

    The periods are the intervals between upward crossings of the mean (located by linear
    interpolation); each whole period of the window, interpolated on a uniform grid of 64
    points or more, is split into its harmonics by an FFT. The steady state is periodic when
    the periods and the fundamental's amplitudes vary by at most :data:`PERIODIC_SPREAD`.
    """
    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    keep = t >= t[-1] - share * (t[-1] - t[0])
    t, x = t[keep], x[keep]
    mean = float(np.mean(x))
    y = x - mean
    up = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    if float(np.ptp(x)) <= 1e-6 * max(1.0, abs(mean)):
        return Oscillation("rest", 0.0, mean=mean)
    if up.size < 4:
        return Oscillation("not periodic", mean=mean)
    tc = t[up] - y[up] * (t[up + 1] - t[up]) / (y[up + 1] - y[up])
    periods = np.diff(tc)
    n_per = len(periods)
    samples_per = max(64, int(2 ** math.ceil(math.log2(max(64, len(x) / n_per)))))
    # each period on its own uniform grid: its harmonics by an FFT
    grid = tc[:-1, None] + periods[:, None] * np.arange(samples_per)[None, :] / samples_per
    c = np.fft.rfft(np.interp(grid, t, x), axis=1) * 2.0 / samples_per
    fundamental = np.abs(c[:, 1])
    spread_T = float(np.ptp(periods) / np.mean(periods))
    spread_A = float(np.ptp(fundamental) / np.mean(fundamental))
    if spread_T > PERIODIC_SPREAD or spread_A > PERIODIC_SPREAD:
        return Oscillation("not periodic", mean=mean)
    c = np.mean(np.abs(c), axis=0)
    harm = c[2:HARMONICS + 1]
    return Oscillation("periodic", float(c[1]), float(2 * math.pi / np.mean(periods)),
                       float(math.sqrt(float(np.sum(harm * harm))) / c[1]), mean)


@dataclass(frozen=True)
class Check:
    """A prediction beside the simulation of the same fixed loop."""

    prediction: Prediction
    measured: Oscillation
    t_end: float

    @property
    def predicted(self) -> LimitCycle | None:
        """The stable predicted cycle closest in frequency to the measured one (or the first
        stable one), None when none is predicted stable."""
        stable = [c for c in self.prediction.cycles if c.stable]
        if not stable:
            return None
        if self.measured.status != "periodic":
            return stable[0]
        return min(stable, key=lambda c: abs(math.log(c.frequency / self.measured.frequency)))

    @property
    def amplitude_error(self) -> float:
        """(predicted - measured) / measured amplitude of the non-linearity's input, in %."""
        c = self.predicted
        if c is None or self.measured.status != "periodic":
            return math.nan
        return 100.0 * (c.amplitude - self.measured.amplitude) / self.measured.amplitude

    @property
    def frequency_error(self) -> float:
        """(predicted - measured) / measured frequency, in %."""
        c = self.predicted
        if c is None or self.measured.status != "periodic":
            return math.nan
        return 100.0 * (c.frequency - self.measured.frequency) / self.measured.frequency

    @property
    def agrees(self) -> bool:
        """True when the prediction and the simulation agree on whether there is a cycle."""
        return (self.predicted is not None) == (self.measured.status == "periodic")


def check_prediction(scenario, variant: str = "main", freeze_gains=None, periods: float = 150.0,
                     engine: str = "reference", min_t_end: float = 100.0,
                     initial: dict | None = None) -> Check:
    """Predict the fixed loop's cycles and simulate it to steady state.

    The run lasts ``periods`` periods of the slowest stable predicted cycle, at least
    ``min_t_end`` s, with 400 samples per period of the fastest one (1 ms when none is
    predicted; the scenario's ``output_dt`` if finer), from the scenario's initial state (``initial`` replaces values by
    name, e.g. ``{"r": -2.5}``); the signal measured is the non-linearity's input (r or u).
    """
    from .. import _scenario, simulate

    sc = _scenario(scenario).variant(variant)
    pred = harmonic_balance(fixed_loop(sc, freeze_gains))
    stable = [c for c in pred.cycles if c.stable]
    t_end = max(min_t_end, periods * max((c.period for c in stable), default=0.0))
    # 400 samples per period of a predicted cycle; 1 ms when none is predicted (a chattering
    # cycle the method misses is then still resolved)
    dt = min([float(sc.data.get("output_dt", 0.01))]
             + ([c.period / 400 for c in stable] if stable else [1e-3]))
    run = fixed_scenario(sc, freeze_gains, t_end, dt)
    if initial:
        run = run.with_overrides({f"initial.{k}": v for k, v in initial.items()})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DivergenceWarning)
        traj = simulate(run, engine=engine)
    if traj.stopped:
        return Check(pred, Oscillation("diverged"), t_end)
    signal = pred.loop.signal
    if signal not in traj:
        raise AnalysisError(f"{sc.name}: the run has no signal {signal!r} to measure")
    return Check(pred, measure_oscillation(traj.t, traj[signal]), t_end)
