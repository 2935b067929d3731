"""The result of a simulation: sampled signals, status and diagnostics."""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: The order of the column groups in CSV files: a name matching an earlier pattern comes first.
COLUMN_ORDER = (r"r", r"rdot", r"rddot|r_d\d+", r"r_des", r"rdot_des", r"x\d+", r"y\d+", r"K\d+(_\d+)?",
                r"phi\d*", r"u\d*", r"f_u", r"eta", r"kappa", r"zeta", r"F_f")
_PATTERNS = [re.compile(p + "$") for p in COLUMN_ORDER]


def _column_rank(name: str) -> tuple[int, int, str]:
    digits = re.findall(r"\d+", name)
    for rank, pattern in enumerate(_PATTERNS):
        if pattern.match(name):
            return rank, int(digits[0]) if digits else 0, name
    return len(_PATTERNS), 0, name


class EventLog(Sequence):
    """The switching events of a run as a read-only sequence of (time, slot, mode before, mode
    after) tuples, kept as the compiled engine's array and made into tuples only when read: a
    run can switch hundreds of thousands of times, and building the tuples would cost more
    than integrating.

    Parameters
    ----------
    log
        Rows (time, slot index, mode before, mode after), shape (n, 4).
    slot_names
        The slots' names by index.
    """

    def __init__(self, log: np.ndarray, slot_names: tuple[str, ...]):
        self._log = log
        self._names = slot_names

    def __len__(self) -> int:
        return self._log.shape[0]

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self._row(r) for r in self._log[index].tolist()]
        return self._row(self._log[index].tolist())

    def __iter__(self):
        return (self._row(r) for r in self._log.tolist())

    def _row(self, row: list) -> tuple[float, str, int, int]:
        return row[0], self._names[int(row[1])], int(row[2]), int(row[3])

    def columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(times, slot indices, modes before, modes after) as arrays, without tuples."""
        return self._log[:, 0], self._log[:, 1], self._log[:, 2], self._log[:, 3]

    def __eq__(self, other) -> bool:
        if isinstance(other, EventLog):
            return self._names == other._names and np.array_equal(self._log, other._log)
        return isinstance(other, Sequence) and list(self) == list(other)

    def __repr__(self) -> str:
        return repr(list(self))


@dataclass(eq=False)
class Trajectory:
    """Signals sampled on a grid, with how the run ended.

    Index it by signal name (``traj["r"]``); ``traj.t`` is the time grid. ``status`` is
    ``"ok"``, ``"diverged"`` (beyond the divergence bound, non-finite, or the integrator
    failed) or ``"failed"`` (a budget was spent: ``solver.max_steps``, ``solver.min_step``,
    ``solver.max_events``, or Zeno switching); a run that stopped keeps the samples up to
    there (at least the initial one), and says why and where in ``message``. ``diagnostics`` counts right-hand-side evaluations, steps and events;
    ``events`` lists the switching instants (time, slot, mode before, mode after).
    """

    t: np.ndarray
    data: dict[str, np.ndarray]
    status: str = "ok"
    message: str = ""
    t_stop: float = float("nan")
    diagnostics: dict[str, float] = field(default_factory=dict)
    events: Sequence[tuple[float, str, int, int]] = field(default_factory=list)
    name: str = ""

    def __getitem__(self, key: str) -> np.ndarray:
        if key == "t":
            return self.t
        try:
            return self.data[key]
        except KeyError:
            raise KeyError(f"no signal {key!r}; this trajectory has: "
                           + ", ".join(self.columns)) from None

    def __contains__(self, key: str) -> bool:
        return key == "t" or key in self.data

    @property
    def columns(self) -> list[str]:
        """The signal names in CSV order (states, command, errors, gains, inputs, the rest)."""
        return ["t"] + sorted(self.data, key=_column_rank)

    @property
    def diverged(self) -> bool:
        return self.status == "diverged"

    @property
    def stopped(self) -> bool:
        """True when the run ended before t_end (diverged or failed)."""
        return self.status != "ok"

    def window(self, a: float, b: float) -> np.ndarray:
        """Boolean mask of the samples with a <= t <= b."""
        return (self.t >= a - 1e-12) & (self.t <= b + 1e-12)

    def at(self, key: str, t: float) -> float:
        """The signal at the sample nearest to t."""
        return float(self[key][int(np.argmin(np.abs(self.t - t)))])

    def to_csv(self, path: str | os.PathLike) -> Path:
        """Write the samples as CSV (header row, one row per sample), whole or not at all."""
        path = Path(path)
        cols = self.columns
        table = np.column_stack([self[c] for c in cols]) if len(self.t) else np.empty((0, len(cols)))
        from ..output import atomic_file

        row = ",".join(["%.12g"] * len(cols)) + "\n"  # numpy.savetxt's format, on floats
        with atomic_file(path) as fh:
            fh.write(",".join(cols) + "\n")
            for k in range(0, len(table), 4096):  # in blocks: a long run's text is not held whole
                fh.write("".join([row % tuple(values) for values in table[k:k + 4096].tolist()]))
        return path

    def to_pandas(self):
        """The samples as a :class:`pandas.DataFrame` indexed by ``t``, one column per signal
        (the CSV's columns and order); ``attrs`` carries the name, status, message and t_stop."""
        import pandas as pd

        cols = self.columns[1:]
        frame = pd.DataFrame({c: self[c] for c in cols}, index=pd.Index(self.t, name="t"), columns=cols)
        frame.attrs.update(self._ending())
        return frame

    def to_xarray(self):
        """The run as an :class:`xarray.Dataset`: a variable per signal along the coordinate
        ``t`` and the event log along ``event`` (``event_t``, ``event_slot``, ``event_from``,
        ``event_to``), each with ``units`` and ``long_name`` (:mod:`oscadapt.names`); the
        name, status, message, t_stop and the diagnostics (JSON) as attributes. Written to
        NetCDF and read back, it gives the same values."""
        import json

        import xarray as xr

        from ..names import quantity

        events = np.asarray(self.events._log if isinstance(self.events, EventLog)
                            else [(t, 0, a, b) for t, _, a, b in self.events], dtype=float).reshape(-1, 4)
        slots = [slot for _, slot, _, _ in self.events]
        event_vars = {
            "event_t": (("event",), events[:, 0], {"units": "s", "long_name": "time of a switching event"}),
            "event_slot": (("event",), np.array(slots, dtype=str if slots else "<U1"),
                           {"units": "1", "long_name": "the switching slot"}),
            "event_from": (("event",), events[:, 2].astype(np.int64), {"units": "1", "long_name": "mode before"}),
            "event_to": (("event",), events[:, 3].astype(np.int64), {"units": "1", "long_name": "mode after"}),
        }
        signals = {c: (("t",), np.asarray(self[c]), quantity(c).attrs) for c in self.columns[1:]}
        attrs = {**self._ending(), "diagnostics": json.dumps(self.diagnostics, default=float)}
        return xr.Dataset({**signals, **event_vars}, coords={"t": ("t", self.t, quantity("t").attrs)},
                          attrs=attrs)

    def _ending(self) -> dict[str, object]:
        return {"name": self.name, "status": self.status, "message": self.message,
                "t_stop": float(self.t_stop)}


def note_excursions(traj: Trajectory) -> None:
    """Add to ``traj.diagnostics`` how short its switching excursions are, the sign of a result
    that is sensitive to the solver's tolerance.

    An *excursion* is a slot leaving a mode and coming back to it (an adaptation dead-zone
    gate opened and closed, say). One shorter than the run's mean step is resolved inside a
    step, on the dense output, and a shallow one nearly grazes its surface: whether it happens
    at all, and how long it lasts, then turns on errors of the size of ``solver.rtol``, and
    the trajectory after it can change by far more than the tolerance.
    Both engines get the same keys: ``short_excursions`` (how many are shorter than the mean
    step), and ``shortest_excursion`` and ``shortest_excursion_at`` (its length and end time)
    when there is one.
    """
    steps = max(int(traj.diagnostics.get("steps", 0)), 1)
    mean_step = (float(traj.t_stop) - float(traj.t[0])) / steps if len(traj.t) else 0.0
    t, slot, before, after = _event_columns(traj.events)
    # each slot's events together, in the order of the log: an event that takes its slot back to
    # the mode the slot's previous event left ends an excursion
    order = np.argsort(slot, kind="stable")
    t, slot, before, after = t[order], slot[order], before[order], after[order]
    back = (slot[1:] == slot[:-1]) & (before[:-1] == after[1:]) & (after[:-1] == before[1:])
    lengths = t[1:][back] - t[:-1][back]
    traj.diagnostics["short_excursions"] = int(np.count_nonzero(lengths < mean_step))
    if lengths.size:  # the shortest, the first in the log among equals
        k = np.lexsort((order[1:][back], lengths))[0]
        traj.diagnostics["shortest_excursion"] = float(lengths[k])
        traj.diagnostics["shortest_excursion_at"] = float(t[1:][back][k])


def _event_columns(events) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(times, slot numbers, modes before, modes after) of an event log or a list of events."""
    if isinstance(events, EventLog):
        return events.columns()
    slots: dict[str, int] = {}
    rows = [(t, slots.setdefault(name, len(slots)), b, a) for t, name, b, a in events]
    cols = np.array(rows, dtype=float).reshape(len(rows), 4)
    return cols[:, 0], cols[:, 1], cols[:, 2], cols[:, 3]
