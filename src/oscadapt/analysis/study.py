"""Predicted limit cycles across a parameter: beside the simulated ones, and in a sweep's dataset.

:func:`cycle_study` varies one dotted key of a scenario (a non-linearity's parameter, say
``plant.stiffness.delta``), predicts the fixed loop's cycle at each value and simulates it to
steady state (:func:`~.check.check_prediction`); :func:`plot_cycle_study` overlays the two.
:func:`add_predictions` adds ``predicted_amplitude`` and ``predicted_frequency`` to the dataset
of an ``oscadapt sweep`` (whose runs are the adaptive ones, summarised), one per run.
"""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING

import numpy as np

from ..errors import OscadaptError, ParameterError
from .check import check_prediction
from .limitcycles import Prediction, limit_cycles

if TYPE_CHECKING:  # xarray is imported where a study is made (it costs a quarter of a second)
    import xarray as xr

#: The variables of a study, with their descriptions.
DESCRIPTIONS = {
    "predicted_amplitude": "amplitude of the non-linearity's input in the predicted stable cycle "
                           "of largest amplitude (NaN: none predicted)",
    "predicted_frequency": "frequency (rad/s) of that predicted cycle (NaN: none predicted)",
    "simulated_amplitude": "amplitude of the fundamental of the non-linearity's input in the "
                           "simulated steady state (NaN: not periodic)",
    "simulated_frequency": "frequency (rad/s) of the simulated steady state (NaN: not periodic)",
    "distortion": "total harmonic distortion of the simulated steady state",
    "simulated_status": "periodic, rest, not periodic or diverged",
}


def predicted_cycle(pred: Prediction) -> tuple[float, float]:
    """(amplitude, frequency) of the stable predicted cycle of largest amplitude, or NaNs."""
    stable = [c for c in pred.cycles if c.stable]
    if not stable:
        return math.nan, math.nan
    c = max(stable, key=lambda c: c.amplitude)
    return c.amplitude, c.frequency


def cycle_study(scenario, key: str, values, variant: str = "main", freeze_gains=None,
                engine: str = "reference", periods: float = 150.0,
                min_t_end: float = 100.0) -> xr.Dataset:
    """The predicted and the simulated cycle of a fixed loop at each value of ``key``.

    Returns
    -------
    xarray.Dataset
        On one dimension named ``key``: the variables of :data:`DESCRIPTIONS`; the attributes
        name the scenario and the non-linearity's input (``signal``).
    """
    from .. import _scenario

    sc = _scenario(scenario).variant(variant)
    values = np.atleast_1d(np.asarray(values, dtype=float))
    if values.ndim != 1 or values.size == 0 or not np.all(np.isfinite(values)):
        raise ParameterError("values", values, "a non-empty list of finite numbers")
    out = {k: [] for k in DESCRIPTIONS}
    signal = None
    for v in values:
        try:
            ch = check_prediction(sc.with_overrides({key: float(v)}), "main", freeze_gains,
                                  periods=periods, engine=engine, min_t_end=min_t_end)
        except OscadaptError as exc:
            raise exc.within(f"{key} = {v:g}") from None
        signal = ch.prediction.loop.signal
        a, w = predicted_cycle(ch.prediction)
        m = ch.measured
        out["predicted_amplitude"].append(a)
        out["predicted_frequency"].append(w)
        out["simulated_amplitude"].append(m.amplitude)
        out["simulated_frequency"].append(m.frequency)
        out["distortion"].append(m.distortion)
        out["simulated_status"].append(m.status)
    import xarray as xr

    data = {k: (key, np.asarray(v), {"description": DESCRIPTIONS[k]}) for k, v in out.items()}
    return xr.Dataset(data, coords={key: values},
                      attrs={"scenario": sc.name, "signal": signal, "engine": engine})


def add_predictions(ds: xr.Dataset, freeze_gains=None, variant: str = "main") -> xr.Dataset:
    """``ds`` (an ``oscadapt sweep`` dataset) with ``predicted_amplitude`` and
    ``predicted_frequency`` of each run's fixed loop (its scenario with the run's values; the
    gains frozen at ``freeze_gains``, or the scenario's own fixed gains), on the runs' dims.

    Only axes of dotted keys are supported (not array entries such as ``plant.A[0][1]``).
    """
    import xarray as xr

    from ..scenarios import Scenario

    if not isinstance(ds, xr.Dataset) or "scenario_data" not in ds.attrs:
        raise ParameterError("ds", type(ds).__name__, "the dataset of an oscadapt sweep")
    base = Scenario(json.loads(ds.attrs["scenario_data"])).variant(variant)
    like = ds["converged"]
    keys = [k for k in ds.coords if k != "sample"]
    for k in keys:
        if "[" in k:
            raise ParameterError("ds", k, "axes of dotted keys (not array entries)")
    amp = np.full(like.shape, np.nan)
    freq = np.full(like.shape, np.nan)
    for index in np.ndindex(*like.shape):
        point = like[index]
        sets = {k: float(point.coords[k]) for k in keys}
        try:
            pred = limit_cycles(base.with_overrides(sets), "main", freeze_gains)
        except OscadaptError as exc:
            raise exc.within(", ".join(f"{k} = {v:g}" for k, v in sets.items())) from None
        amp[index], freq[index] = predicted_cycle(pred)
    out = ds.copy()
    out["predicted_amplitude"] = (like.dims, amp, {"description": DESCRIPTIONS["predicted_amplitude"]})
    out["predicted_frequency"] = (like.dims, freq, {"description": DESCRIPTIONS["predicted_frequency"]})
    return out


def plot_cycle_study(ds: xr.Dataset, path):
    """Predicted (line) and simulated (dots) amplitude and frequency against the parameter,
    written to ``path`` (PNG) whole or not at all; returns the path."""
    from matplotlib.figure import Figure

    from ..output import atomic_file

    (key,) = ds["predicted_amplitude"].dims
    x = ds[key].values
    fig = Figure(figsize=(9.0, 3.8), dpi=110)
    for i, (what, label) in enumerate((("amplitude", f"amplitude of {ds.attrs.get('signal', 'v')}"),
                                       ("frequency", "frequency [rad/s]"))):
        ax = fig.add_subplot(1, 2, i + 1)
        ax.plot(x, ds[f"predicted_{what}"].values, "-", color="C3", label="describing function")
        ax.plot(x, ds[f"simulated_{what}"].values, "o", color="C0", ms=4, label="simulation")
        ax.set_xlabel(key)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{ds.attrs.get('scenario', '')}: predicted and simulated limit cycle", fontsize=9)
    fig.tight_layout()
    with atomic_file(path, "wb") as fh:
        fig.savefig(fh, format="png")
    return path
