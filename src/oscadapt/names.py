"""The names, units and long names of oscadapt's quantities: one table that every writer reads.

A quantity has one name wherever it appears: a :class:`~oscadapt.sim.trajectory.Trajectory`'s
signals and its pandas / xarray forms, a batch's :class:`~oscadapt.sim.fast.batch.BatchSummary`,
the dataset of a sweep, the CSV files and the HTML report. :data:`SIGNALS` names the sampled
signals (by pattern: ``K1_2`` is a gain), :data:`PER_RUN` the per-run metrics of a batch or a
sweep. Units are those of the paper's normalised equations: seconds for time, ``"1"``
(dimensionless, as in CF conventions) for the rest.

The sweep dataset called two metrics by other names before (``err``, ``diverged_at``); they are
kept for one release as deprecated aliases (:data:`DEPRECATED`): ``ds.err`` still reads
``ds.err_final``, with a :class:`DeprecationWarning`.
"""

from __future__ import annotations

import re
import sys
import warnings
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Quantity:
    """A quantity's name, its units and the words that say what it is."""

    name: str
    units: str
    long_name: str

    @property
    def attrs(self) -> dict[str, str]:
        """The ``units`` and ``long_name`` attributes of its xarray variable."""
        return {"units": self.units, "long_name": self.long_name}

    @property
    def label(self) -> str:
        """An axis label: the long name with its units, ``time [s]``."""
        return self.long_name if self.units == "1" else f"{self.long_name} [{self.units}]"


#: The sampled signals, by pattern (a pattern's ``{}`` is filled with the digits of the name).
SIGNALS: tuple[tuple[str, str, str], ...] = (
    (r"t", "s", "time"),
    (r"r", "1", "position r"),
    (r"rdot", "1", "velocity r'"),
    (r"rddot", "1", "acceleration r''"),
    (r"r_d(\d+)", "1", "derivative {} of r"),
    (r"r_des", "1", "command r_des"),
    (r"rdot_des", "1", "rate of the command r_des'"),
    (r"x(\d+)", "1", "state (error) x{}"),
    (r"y(\d+)", "1", "output y{}"),
    (r"K(\d+(?:_\d+)?)", "1", "adaptive gain K{}"),
    (r"phi(\d*)", "1", "adaptive offset phi{}"),
    (r"u(\d*)", "1", "control u{}"),
    (r"f_u", "1", "input after the actuator f(u)"),
    (r"eta", "1", "state eta of a non-linear element"),
    (r"kappa", "1", "state kappa of a non-linear element"),
    (r"zeta", "1", "bar position zeta"),
    (r"F_f", "1", "friction force F_f"),
    (r"V", "1", "Lyapunov function V of Theorem 1"),
    (r"d", "1", "disturbance d"),
    (r"k", "1", "Nussbaum gain k"),
)
_SIGNALS = [(re.compile(p + "$"), units, long) for p, units, long in SIGNALS]

#: A run has *converged* when err_final (max over the final 10% of the run of the performance
#: variables) is below this (the claims' definition, docs/assumptions.md).
CONVERGED_BELOW = 0.01

#: The per-run metrics of a batch summary and of a sweep dataset: name -> (dtype, units, long name).
PER_RUN: dict[str, tuple[str, str, str]] = {
    "converged": ("bool", "1", f"max |performance variable| over the final 10% of the run < {CONVERGED_BELOW}"),
    "err_final": ("float64", "1", "max |performance variable| over the final 10% of the run "
                                  "(inf if it stopped early)"),
    "settle_time": ("float64", "s", f"last sample time at which the error exceeded {CONVERGED_BELOW} (0 if it never "
                                    "did; NaN if never settled or stopped early)"),
    "max_abs_u": ("float64", "1", "max |u| over the samples"),
    "max_abs_gain": ("float64", "1", "max over the samples of max |K_i| (phi excluded)"),
    "diverged": ("bool", "1", "the run left the divergence bound or turned non-finite"),
    "t_diverged": ("float64", "s", "time the diverged run stopped (NaN for the others)"),
    "status": ("<U16", "1", "ok, diverged, failed, zeno or max_events"),
    "steps": ("int64", "1", "accepted integration steps"),
    "events": ("int64", "1", "switching events"),
    "final_abs_x1": ("float64", "1", "|x1| at the last sample reached"),
    "final_abs_x2": ("float64", "1", "|x2| at the last sample reached"),
}

#: Names used before, kept one release as aliases: old -> new.
DEPRECATED: dict[str, str] = {"err": "err_final", "diverged_at": "t_diverged"}


def quantity(name: str) -> Quantity:
    """The :class:`Quantity` called ``name``: a per-run metric, a signal (matched by pattern)
    or, for a name the table does not know (a signal of a user's element), the name itself,
    dimensionless."""
    if name in PER_RUN:
        _, units, long_name = PER_RUN[name]
        return Quantity(name, units, long_name)
    for pattern, units, long_name in _SIGNALS:
        m = pattern.match(name)
        if m:
            return Quantity(name, units, long_name.format(*[g.replace("_", ",") for g in m.groups()]))
    return Quantity(name, "1", name)


def renamed(name: str, stacklevel: int = 3) -> str:
    """The current name for ``name``: itself, or (with a :class:`DeprecationWarning`) the name
    that replaced a deprecated one."""
    if name in DEPRECATED:
        new = DEPRECATED[name]
        warnings.warn(f"{name!r} is now called {new!r}; the old name goes in the next release",
                      DeprecationWarning, stacklevel=stacklevel)
        return new
    return name


def per_run_dataset(columns: dict[str, np.ndarray], dims: tuple[str, ...], shape: tuple[int, ...],
                    coords: dict | None = None, attrs: dict | None = None):
    """An :class:`xarray.Dataset` of per-run metrics (the names of :data:`PER_RUN` present in
    ``columns``, in its order), reshaped to ``shape`` along ``dims``, each with its ``units``
    and ``long_name``."""
    import xarray as xr

    register_deprecated_aliases()
    data = {k: (dims, np.asarray(columns[k], dtype=dtype).reshape(shape), quantity(k).attrs)
            for k, (dtype, _, _) in PER_RUN.items() if k in columns}
    return xr.Dataset(data, coords=coords or {}, attrs=attrs or {})


def register_deprecated_aliases() -> None:
    """``ds.err`` and ``ds.diverged_at`` on a dataset that has ``err_final`` / ``t_diverged``:
    the renamed variable, with a DeprecationWarning (a dataset with a variable of the old name
    gets that variable, as before). Registered when this package makes or reads its first
    dataset (:func:`per_run_dataset`, :mod:`oscadapt.sweeps`), or at import where xarray is
    already loaded: importing xarray costs a quarter of a second that most commands do not need."""
    import xarray as xr

    for old, new in DEPRECATED.items():
        def alias(ds, old=old, new=new):
            if old in ds.variables:
                return ds[old]
            if new in ds.variables:
                return ds[renamed(old, stacklevel=4)]
            raise KeyError(f"no variable {old!r} (nor {new!r}) in this dataset")

        if old not in xr.Dataset.__dict__:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                xr.register_dataset_accessor(old)(alias)


if "xarray" in sys.modules:
    register_deprecated_aliases()
