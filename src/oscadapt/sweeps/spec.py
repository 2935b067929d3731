"""What a sweep runs: its axes (grids, value lists, Monte-Carlo samples) and the runs' overrides.

A sweep is a scenario plus an ordered list of axes. Grid and value axes each add a dimension
named by their key; sample axes share one dimension, ``sample``, of ``n`` draws. The runs are
the points of the full grid in C order (the last dimension fastest), numbered 0 .. N-1, so any
range of run numbers can be built on its own (a chunk) and gives the same overrides whatever
the chunking. Monte-Carlo draws are made once, up front, from
``numpy.random.Generator(PCG64(seed))``: axis by axis in the order given, ``n`` draws each.

Keys are the scenario's dotted keys (``controller.lambda3``, ``plant.input.M``) or an entry of an
array-valued key, ``plant.A[0][1]``: all entries of one array vary together as one override of
the whole array (shape (N, ...) per run). An entry has one spelling: its indices are written
as plain decimal numbers (``plant.A[00][1]`` is ``plant.A[0][1]``).

Sizes are checked before anything is allocated: a grid's points are made only once the plan's
number of runs (:data:`MAX_RUNS`, ``--max-runs``) and the memory of its dataset
(:data:`MAX_MEMORY_MB`, ``--max-memory-mb``) are within their budgets.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping as MappingABC
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import FLOAT_MAX, BudgetError, ParameterError, ScenarioError, shown
from ..scenarios import Scenario
from .dataset import dataset_bytes

DISTRIBUTIONS = {"uniform": ("LO", "HI"), "normal": ("MEAN", "SD"), "lognormal": ("MEDIAN", "SIGMA")}
GRID_FORM = "KEY=START:STOP:NUM or KEY=START:STOP:NUM:log"
VALUES_FORM = "KEY=V1,V2,... with numbers V1, V2, ..."
SAMPLE_FORM = "KEY=uniform:LO:HI, KEY=normal:MEAN:SD or KEY=lognormal:MEDIAN:SIGMA"
_ENTRY = re.compile(r"^(?P<base>[^\[\]]+)(?P<index>(\[[0-9]+\])+)$")
#: Default budget of runs per sweep (``--max-runs``).
MAX_RUNS = 10_000_000
#: Default budget of a sweep's dataset in memory, in MiB (``--max-memory-mb``).
MAX_MEMORY_MB = 4096


def canonical_key(key: object, argument: str) -> str:
    """``key`` (a dotted key or an array entry) in its one spelling: stripped, with plain
    decimal indices; :class:`ParameterError` naming ``argument`` for a key that is not a string."""
    if not isinstance(key, str) or not key.strip():
        raise ParameterError(f"{argument} key", key, "a dotted key such as controller.p or plant.A[0][1]")
    key = key.strip()
    m = _ENTRY.match(key)
    if m is None:
        return key
    return m["base"] + "".join(f"[{int(i)}]" for i in re.findall(r"[0-9]+", m["index"]))


@dataclass(frozen=True)
class Axis:
    """One axis of a sweep.

    Attributes
    ----------
    key
        The dotted key it varies (``plant.A[0][1]`` for an array entry).
    kind
        ``"grid"`` (``--grid``), ``"values"`` (``--values``) or ``"sample"`` (``--sample``).
    spec
        Its definition as ``--grid``/``--values``/``--sample`` text after the ``=``.
    size
        The number of points of a grid or value axis (None for a sample axis).
    given
        A value list's points; for a grid, ``(start, stop, log)``.
    """

    key: str
    kind: str
    spec: str
    size: int | None = None
    given: tuple | None = None

    @cached_property
    def values(self) -> np.ndarray | None:
        """The grid's or value list's points (None for a sample axis), made when first asked
        for: after the plan has checked its size."""
        if self.kind == "values":
            return np.array(self.given, dtype=float)
        if self.kind == "grid":
            start, stop, log = self.given
            return (np.geomspace if log else np.linspace)(start, stop, self.size)
        return None

    @property
    def argument(self) -> str:
        """The command-line argument that defines it, e.g. ``--grid plant.b=1:3:5``."""
        return f"--{self.kind} {self.key}={self.spec}"

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` draws of a sample axis."""
        name, a, b = _split_sample(self.spec, self.argument)
        with np.errstate(all="ignore"):
            if name == "uniform":
                drawn = rng.uniform(a, b, n)
            elif name == "normal":
                drawn = rng.normal(a, b, n)
            else:
                drawn = rng.lognormal(math.log(a), b, n)
        if not np.all(np.isfinite(drawn)):
            raise ParameterError(self.argument.partition("=")[0], self.spec,
                                 "a distribution whose draws are finite numbers")
        return drawn


def _number(text: str, argument: str, what: str, form: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ParameterError(argument, text, f"a number for {what} ({form})") from None
    if not math.isfinite(value):
        raise ParameterError(argument, text, f"a finite number for {what}")
    return value


def _key_and_spec(text: str, argument: str, form: str) -> tuple[str, str]:
    key, sep, spec = str(text).partition("=")
    if not sep or not key.strip() or not spec.strip():
        raise ParameterError(argument, text, form)
    return key.strip(), spec.strip()


def _parts(key: str, spec: Any, argument: str, sep: str, form: str) -> list[str]:
    """The parts of an axis's text (split at ``sep``) or of a sequence of numbers."""
    if isinstance(spec, str):
        return spec.split(sep)
    if isinstance(spec, (list, tuple, np.ndarray)) and np.ndim(spec) == 1:
        return [str(p) for p in spec]
    raise ParameterError(f"{argument} {key}", spec, form)


def grid_axis(key: str, spec: str | Sequence[Any], argument: str = "--grid") -> Axis:
    """A grid axis from ``START:STOP:NUM[:log]`` (or a tuple ``(start, stop, num[, "log"])``)."""
    key = canonical_key(key, argument)
    where = f"{argument} {key}"
    parts = _parts(key, spec, argument, ":", "'START:STOP:NUM[:log]' or a tuple (start, stop, num[, 'log'])")
    text = ":".join(parts)
    if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3] != "log"):
        raise ParameterError(where, text, "START:STOP:NUM or START:STOP:NUM:log")
    start = _number(parts[0], where, "START", GRID_FORM)
    stop = _number(parts[1], where, "STOP", GRID_FORM)
    try:
        num = int(parts[2])
    except ValueError:
        raise ParameterError(f"{where} NUM", parts[2], "a whole number >= 1") from None
    if num < 1:
        raise ParameterError(f"{where} NUM", num, "a whole number >= 1")
    log = len(parts) == 4
    if log and not (start > 0 and stop > 0):
        raise ParameterError(where, text, "START > 0 and STOP > 0 on a log axis")
    if not log and num > 1 and not abs(stop / 2 - start / 2) <= FLOAT_MAX / 2:
        raise ParameterError(where, text, f"START and STOP at most {FLOAT_MAX:.4g} apart")
    return Axis(key, "grid", f"{parts[0]}:{parts[1]}:{num}" + (":log" if log else ""), num,
                (start, stop, log))


def values_axis(key: str, spec: str | Sequence[Any], argument: str = "--values") -> Axis:
    """A value-list axis from ``V1,V2,...`` (or a sequence of numbers)."""
    key = canonical_key(key, argument)
    where = f"{argument} {key}"
    parts = _parts(key, spec, argument, ",", "'V1,V2,...' or a list of numbers")
    if not parts or any(not p.strip() for p in parts):
        raise ParameterError(where, ",".join(parts), "V1,V2,... (numbers, at least one)")
    values = tuple(_number(p, where, "a value", VALUES_FORM) for p in parts)
    return Axis(key, "values", ",".join(repr(v) for v in values), len(values), values)


def _split_sample(spec: str, argument: str) -> tuple[str, float, float]:
    parts = spec.split(":")
    if parts[0] not in DISTRIBUTIONS:
        raise ParameterError(argument, spec, "a distribution uniform:LO:HI, normal:MEAN:SD or "
                             "lognormal:MEDIAN:SIGMA")
    names = DISTRIBUTIONS[parts[0]]
    form = f"{parts[0]}:{names[0]}:{names[1]}"
    if len(parts) != 3:
        raise ParameterError(argument, spec, form)
    a = _number(parts[1], argument, names[0], form)
    b = _number(parts[2], argument, names[1], form)
    if parts[0] == "uniform" and not a < b:
        raise ParameterError(argument, spec, "uniform:LO:HI with LO < HI")
    if parts[0] == "uniform" and not b / 2 - a / 2 <= FLOAT_MAX / 2:
        raise ParameterError(argument, spec, f"uniform:LO:HI with HI - LO at most {FLOAT_MAX:.4g}")
    if parts[0] == "normal" and not b > 0:
        raise ParameterError(argument, spec, "normal:MEAN:SD with SD > 0")
    if parts[0] == "lognormal" and not (a > 0 and b > 0):
        raise ParameterError(argument, spec, "lognormal:MEDIAN:SIGMA with MEDIAN > 0 and SIGMA > 0")
    return parts[0], a, b


def sample_axis(key: str, spec: str | Sequence[Any], argument: str = "--sample") -> Axis:
    """A sample axis from ``uniform:LO:HI`` | ``normal:MEAN:SD`` | ``lognormal:MEDIAN:SIGMA``
    (or a tuple ``("uniform", lo, hi)``)."""
    key = canonical_key(key, argument)
    text = ":".join(_parts(key, spec, argument, ":", "'uniform:LO:HI', 'normal:MEAN:SD', "
                           "'lognormal:MEDIAN:SIGMA' or a tuple such as ('uniform', lo, hi)"))
    name, a, b = _split_sample(text, f"{argument} {key}")
    return Axis(key, "sample", f"{name}:{a!r}:{b!r}")


_EXAMPLES = {"grid": "0.5:4:8", "values": [1.0, 2.0], "sample": "uniform:0.5:4"}
PARSERS = {"grid": (grid_axis, GRID_FORM), "values": (values_axis, VALUES_FORM),
           "sample": (sample_axis, SAMPLE_FORM)}


def parse_axis(kind: str, text: str) -> Axis:
    """An axis from a command-line argument ``KEY=FORM`` of ``--grid``, ``--values`` or ``--sample``."""
    parse, form = PARSERS[kind]
    key, spec = _key_and_spec(text, f"--{kind}", form)
    return parse(key, spec)


def _entry(key: str) -> tuple[str, tuple[int, ...]] | None:
    """``("plant.A", (0, 1))`` for ``plant.A[0][1]``; None for a plain dotted key."""
    m = _ENTRY.match(key)
    if m is None:
        if "[" in key or "]" in key:
            raise ScenarioError(f"{key} is not a dotted key or an array entry such as plant.A[0][1]")
        return None
    return m["base"], tuple(int(i) for i in re.findall(r"\d+", m["index"]))


def _lookup(data: dict, key: str) -> Any:
    node: Any = data
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise ScenarioError(f"{key} is not a key of this scenario, so it has no entries to vary")
        node = node[part]
    return node


class Plan:
    """The runs of a sweep: its axes over a scenario, and the overrides of any range of runs.

    Parameters
    ----------
    scenario
        The scenario every run starts from (variant and ``--set`` keys applied).
    axes
        Grid, value and sample axes, in the order of the dataset's dimensions (samples last).
    n
        Number of Monte-Carlo draws (required with sample axes, refused without).
    seed
        Seed of the draws.
    max_runs, max_memory_mb
        Budgets of the number of runs and of the dataset's memory (an estimate), checked before
        anything is allocated; :class:`BudgetError` names the number and the option.
    """

    def __init__(self, scenario: Scenario, axes: Sequence[Axis], n: int | None = None,
                 seed: int = 0, max_runs: int = MAX_RUNS, max_memory_mb: int = MAX_MEMORY_MB):
        if not axes:
            raise ScenarioError("a sweep needs at least one --grid, --values or --sample axis")
        keys = [a.key for a in axes]
        for k in keys:
            if keys.count(k) > 1:
                raise ScenarioError(f"{k} is given as more than one axis")
        sampled = [a for a in axes if a.kind == "sample"]
        if sampled and n is None:
            raise ScenarioError("--sample needs --samples N, the number of Monte-Carlo runs")
        if n is not None and not sampled:
            raise ScenarioError("--samples needs at least one --sample KEY=DISTRIBUTION")
        if n is not None and (isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1):
            raise ParameterError("--samples", n, "a whole number >= 1")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ParameterError("--seed", seed, "a whole number >= 0")
        for name, value in (("--max-runs", max_runs), ("--max-memory-mb", max_memory_mb)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ParameterError(name, value, "a whole number >= 1")
        self.scenario = scenario
        self.grid_axes = tuple(a for a in axes if a.kind != "sample")
        self.sample_axes = tuple(sampled)
        self.n = int(n) if n is not None else None
        self.seed = int(seed)
        if self.size > max_runs:
            shape = f" ({' x '.join(map(shown, self.shape))})" if len(self.shape) > 1 else ""
            raise BudgetError(f"the sweep has {shown(self.size)} runs{shape}, more than "
                              f"--max-runs {max_runs}; raise --max-runs to run it")
        mib = dataset_bytes(self.size, len(self.sample_axes)) // 2**20
        if mib > max_memory_mb:
            raise BudgetError(f"the dataset of the sweep's {shown(self.size)} runs would take about "
                              f"{shown(mib)} MiB, more than --max-memory-mb {max_memory_mb}; raise "
                              "--max-memory-mb to run it")
        rng = np.random.Generator(np.random.PCG64(self.seed))
        self.draws = {a.key: a.draw(rng, self.n) for a in self.sample_axes}
        self._entries = {a.key: _entry(a.key) for a in self.axes}
        self._bases = {}
        for key, entry in self._entries.items():
            if entry is not None:
                self._bases.setdefault(entry[0], self._base_array(key, *entry))

    @property
    def axes(self) -> tuple[Axis, ...]:
        return self.grid_axes + self.sample_axes

    @property
    def dims(self) -> tuple[str, ...]:
        """The dataset's dimensions: one per grid or value axis, then ``sample``."""
        return tuple(a.key for a in self.grid_axes) + (("sample",) if self.sample_axes else ())

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(a.size for a in self.grid_axes) + ((self.n,) if self.sample_axes else ())

    @property
    def size(self) -> int:
        """N, the number of runs."""
        return math.prod(self.shape)

    def definition(self) -> dict:
        """What identifies the sweep (JSON-able): two sweeps with equal definitions give the
        same dataset."""
        return {"scenario": self.scenario.name, "scenario_data": self.scenario.data,
                "axes": [a.argument for a in self.axes], "samples": self.n, "seed": self.seed}

    def _base_array(self, key: str, base: str, index: tuple[int, ...]) -> np.ndarray:
        for axis in self.axes:
            if axis.key == base:
                raise ScenarioError(f"{key} and {base} cannot both be axes")
        found = _lookup(self.scenario.data, base)
        try:
            value = np.asarray(found, dtype=float)
        except (TypeError, ValueError):
            raise ScenarioError(f"{base} is not an array of numbers, so {key} is not an entry") from None
        if value.ndim != len(index) or any(i >= s for i, s in zip(index, value.shape)):
            raise ScenarioError(f"{key} is not an entry of {base}, an array of shape "
                                f"{'x'.join(map(str, value.shape)) or 'scalar'}")
        return value

    def overrides(self, runs: np.ndarray) -> dict[str, np.ndarray]:
        """The ``simulate_many`` overrides of the given run numbers: one array per key, of
        shape (len(runs),) for dotted keys, (len(runs), ...) for a whole array whose entries
        vary."""
        index = np.unravel_index(runs, self.shape)
        out: dict[str, np.ndarray] = {}
        for base, value in self._bases.items():
            out[base] = np.broadcast_to(value, (len(runs),) + value.shape).copy()
        for d, axis in enumerate(self.axes):
            column = (axis.values[index[d]] if axis.kind != "sample"
                      else self.draws[axis.key][index[-1]])
            entry = self._entries[axis.key]
            if entry is None:
                out[axis.key] = column
            else:
                out[entry[0]][(slice(None),) + entry[1]] = column
        return out

    def axis_runs(self) -> list[tuple[Axis, np.ndarray]]:
        """Per axis, runs that reach each of its values (the other axes at their first point);
        for a sample axis, its smallest and largest draw. Built before the sweep, they check
        every key and value."""
        shape = self.shape
        out = []
        for d, axis in enumerate(self.axes):
            dim = min(d, len(shape) - 1)  # sample axes share the last dimension
            if axis.kind == "sample":
                column = self.draws[axis.key]
                picks = np.unique([np.argmin(column), np.argmax(column)])
            else:
                picks = np.arange(axis.size)
            point = np.zeros((len(shape), picks.size), dtype=np.int64)
            point[dim] = picks
            out.append((axis, np.ravel_multi_index(tuple(point), shape)))
        return out

    def probe_runs(self) -> np.ndarray:
        """The first and last run and those at both ends of every axis: run together before the
        sweep, they check that no key changes the loop's structure and that the fast engine
        runs the loop."""
        ends = [runs[[0, -1]] for _, runs in self.axis_runs()]
        return np.unique(np.concatenate([[0, self.size - 1], *ends]))


def axes_from_mappings(grid: Mapping[str, Any] | None, values: Mapping[str, Any] | None,
                       samples: Mapping[str, Any] | None) -> list[Axis]:
    """The axes of :func:`oscadapt.sweep`'s ``grid``, ``values`` and ``samples`` arguments, in
    that order."""
    axes = []
    for kind, mapping in (("grid", grid), ("values", values), ("sample", samples)):
        parse = PARSERS[kind][0]
        argument = kind if kind != "sample" else "samples"
        if mapping is not None and not isinstance(mapping, MappingABC):
            raise ParameterError(argument, mapping, "a mapping of dotted keys to axes, e.g. "
                                 f"{{'controller.p': {_EXAMPLES[kind]!r}}}")
        for key, spec in (mapping or {}).items():
            axes.append(parse(key, spec, argument=argument))
    return axes
