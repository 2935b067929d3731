"""The scenario schema, checked before anything is built or run.

One layer, whatever the data came from (a file, ``--set``, :meth:`Scenario.with_overrides`, a
variant, an event, an array of ``simulate_many``):

1. :func:`clean` walks the whole document: only TOML data (tables with string keys, arrays,
   strings, booleans, finite numbers) passes; numpy scalars and arrays become Python numbers
   and lists, a complex number becomes an ``[re, im]`` pair; integers too large for a float,
   non-finite numbers, ``None``, other objects and nesting deeper than :data:`MAX_DEPTH` are
   errors naming the dotted key.
2. :func:`check_document` checks the top level: known and required keys, the type of every
   table, the ``id`` (a plain file name: it names the output files), ``t_end`` and
   ``output_dt``, ``[[events]]``, ``[variants.*]``, ``[[claims]]`` and ``[plot]``.
3. The tables ``plant``, ``controller``, ``command``, ``solver`` and ``model`` are checked by
   building them (:mod:`oscadapt.scenarios.build`: the catalogue's dataclasses are their
   schema), and ``[initial]`` against the closed loop by :func:`check_initial`.

Every error is an :class:`~oscadapt.errors.OscadaptError` whose message names the key, shows the
value cut short (:func:`~oscadapt.errors.shown`) and says what is allowed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..errors import FLOAT_MAX, ParameterError, ScenarioError, check_integer, shown
from ..output import check_file_name

TOP_KEYS = {"id", "title", "figure", "description", "t_end", "output_dt", "plant", "command",
            "controller", "initial", "solver", "events", "variants", "claims", "plot", "model",
            "noise", "disturbance"}
REQUIRED = ("id", "title", "t_end", "plant", "controller", "initial")
TABLES = ("plant", "command", "controller", "initial", "solver", "variants", "plot", "model",
          "noise", "disturbance")
EVENT_PREFIXES = ("plant.", "command.", "controller.", "disturbance.")
CLAIM_KEYS = {"id", "says", "run", "measure", "signal", "window", "open_start", "open_end", "t", "target", "op",
              "threshold", "expect", "reason"}
MEASURES = ("err", "max", "min", "max_abs", "abs_error_at", "phi_static_force_error",
            "limit_cycle_drift", "peak_relative_error", "circle_deviation", "sign_disagreement",
            "diverged_at", "slope", "fit_r2")
OPS = ("<", ">")
WINDOWS = ("final10", "held")
#: The figure layouts of :mod:`oscadapt.plot`, the values of ``plot.layout``.
LAYOUTS = ("gains", "phase", "stick-slip", "comparison", "quadratic", "statespace", "overlay")
PLOT_KEYS = {"layout", "main_label"}
#: Arrays and tables nest at most this deep (a matrix is 2 levels).
MAX_DEPTH = 16


def clean(value: Any, key: str, depth: int = 0) -> Any:
    """``value`` as plain TOML data (see the module docstring), or an error naming ``key``."""
    if depth > MAX_DEPTH:
        raise ScenarioError(f"{key}: arrays and tables nested deeper than {MAX_DEPTH} levels")
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, (bool, str)):
        return value
    if isinstance(value, int):
        if abs(value) > FLOAT_MAX:
            raise ParameterError(key, value, f"a number of magnitude at most {FLOAT_MAX:.4g}")
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ParameterError(key, value, "a finite number")
        return value
    if isinstance(value, complex):
        return [clean(value.real, key, depth + 1), clean(value.imag, key, depth + 1)]
    if isinstance(value, (list, tuple)):
        return [clean(v, f"{key}[{k}]", depth + 1) for k, v in enumerate(value)]
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str) or not k:
                raise ScenarioError(f"{key or 'the scenario'}: the key {shown(k)} is not allowed: "
                                    "expected a non-empty string")
            out[k] = clean(v, f"{key}.{k}" if key else k, depth + 1)
        return out
    raise ParameterError(key, value, "a number, true or false, a string, an array or a table")


def table(value: Any, key: str) -> dict:
    """``value`` if it is a table, else an error naming ``key``."""
    if not isinstance(value, dict):
        raise ScenarioError(f"{key}: expected a table, got {shown(value)}")
    return value


def number(value: Any, key: str, *, positive: bool = False) -> float:
    """``value`` as a float (clean data: finite already), else an error naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(key, value, "a number")
    if positive and not value > 0:
        raise ParameterError(key, value, "a number > 0")
    return float(value)


def string(value: Any, key: str, *, one_line: bool = False) -> str:
    """``value`` if it is a non-empty string (of one line), else an error naming ``key``."""
    if not isinstance(value, str) or not value or (one_line and "\n" in value):
        raise ParameterError(key, value, "a non-empty string" + (" of one line" if one_line else ""))
    return value


def _known(data: dict, key: str, allowed: set) -> None:
    for k in data:
        if k not in allowed:
            raise ScenarioError(f"{key}.{k} is not a known key: expected one of " + ", ".join(sorted(allowed)))


def check_document(d: dict) -> None:
    """Check the top level of clean scenario data (everything but the built tables)."""
    for key in d:
        if key not in TOP_KEYS:
            raise ScenarioError(f"{key} is not a known key: expected one of " + ", ".join(sorted(TOP_KEYS)))
    for key in REQUIRED:
        if key not in d:
            raise ScenarioError(f"{key} is missing")
    for key in TABLES:
        if key in d:
            table(d[key], key)
    check_file_name("id", d["id"])
    string(d["title"], "title", one_line=True)
    if "description" in d:
        string(d["description"], "description")
    if "figure" in d:
        check_integer("figure", d["figure"], minimum=0, maximum=9999)
    t_end = number(d["t_end"], "t_end", positive=True)
    dt = number(d.get("output_dt", 0.01), "output_dt", positive=True)
    if dt > t_end:
        raise ParameterError("output_dt", dt, f"a step <= t_end = {t_end:g}")
    _check_events(d.get("events", []), t_end)
    variants = d.get("variants", {})
    for name, var in variants.items():
        _check_variant(name, var)
    claims = d.get("claims", [])
    if not isinstance(claims, list):
        raise ScenarioError(f"claims: expected an array of tables [[claims]], got {shown(claims)}")
    for k, claim in enumerate(claims):
        _check_claim(f"claims[{k}]", claim, variants)
    plot = d.get("plot", {})
    _known(plot, "plot", PLOT_KEYS)
    if "layout" in plot and plot["layout"] not in LAYOUTS:
        raise ParameterError("plot.layout", plot["layout"], "one of " + ", ".join(LAYOUTS))
    if "main_label" in plot and (not isinstance(plot["main_label"], str) or not 0 < len(plot["main_label"]) <= 80):
        raise ParameterError("plot.main_label", plot["main_label"], "a text of 1 to 80 characters")


def _check_events(events: Any, t_end: float) -> None:
    if not isinstance(events, list):
        raise ScenarioError(f"events: expected an array of tables [[events]] with t and set, got {shown(events)}")
    for k, ev in enumerate(events):
        where = f"events[{k}]"
        if not isinstance(ev, dict) or set(ev) != {"t", "set"}:
            raise ScenarioError(f"{where}: expected a table with exactly the keys t and set")
        t = number(ev["t"], f"{where}.t")
        if not 0 < t < t_end:
            raise ParameterError(f"{where}.t", t, f"a time in (0, t_end = {t_end:g})")
        for key in table(ev["set"], f"{where}.set"):
            if not key.startswith(EVENT_PREFIXES):
                raise ScenarioError(f"{where}.set.{key}: only plant.*, command.* and controller.* "
                                    "keys can change during a run")


def _check_variant(name: str, var: Any) -> None:
    where = f"variants.{name}"
    if name == "main":
        raise ScenarioError(f"{where}: 'main' names the scenario itself; choose another variant name")
    check_file_name(f"{where} (the variant's name)", name)
    if not isinstance(var, dict) or set(var) - {"title", "set"}:
        raise ScenarioError(f"{where}: expected a table with the keys title and set")
    if "title" in var:
        string(var["title"], f"{where}.title", one_line=True)
    for key in table(var.get("set", {}), f"{where}.set"):
        if key.split(".")[0] not in TOP_KEYS - {"variants", "claims"}:
            raise ScenarioError(f"{where}.set.{key} is not a key a variant can set")


def _check_claim(where: str, claim: Any, variants: dict) -> None:
    claim = table(claim, where)
    _known(claim, where, CLAIM_KEYS)
    for key in ("id", "says", "measure", "op", "threshold"):
        if key not in claim:
            raise ScenarioError(f"{where}.{key} is missing")
    for key in ("id", "says", "signal", "reason"):
        if key in claim and not (key == "reason" and claim[key] == ""):
            string(claim[key], f"{where}.{key}")
    if claim["measure"] not in MEASURES:
        raise ParameterError(f"{where}.measure", claim["measure"], "one of " + ", ".join(MEASURES))
    if claim["op"] not in OPS:
        raise ParameterError(f"{where}.op", claim["op"], "'<' or '>'")
    for key in ("threshold", "t", "target"):
        if key in claim:
            number(claim[key], f"{where}.{key}")
    for key in ("open_start", "open_end", "expect"):
        if not isinstance(claim.get(key, True), bool):
            raise ParameterError(f"{where}.{key}", claim[key], "true or false")
    window = claim.get("window", "final10")
    if window not in WINDOWS and not (isinstance(window, list) and len(window) == 2
                                      and all(isinstance(w, (int, float)) and not isinstance(w, bool)
                                              for w in window) and window[0] < window[1]):
        raise ParameterError(f"{where}.window", window, "'final10', 'held' or a time window [a, b] with a < b")
    run = claim.get("run", "main")
    if run != "main" and run not in variants:
        raise ScenarioError(f"{where}.run = {shown(run)}: no such variant")
    if claim["measure"] == "abs_error_at":
        for key in ("t", "target"):
            if key not in claim:
                raise ScenarioError(f"{where}.{key} is missing (measure abs_error_at needs t and target)")


def check_initial(initial: dict, loop) -> None:
    """``[initial]`` against the closed loop: known keys, numbers for the states, the required
    keys, and the plant's state given once (as ``x`` or by name, not both)."""
    for key, value in initial.items():
        if key not in loop.initial_keys:
            raise ScenarioError(f"initial.{key} is not a state of this closed loop: expected one of "
                                + ", ".join(loop.initial_keys))
        if key in loop.state_names:
            number(value, f"initial.{key}")
    for key in loop.required_initial:
        if key not in initial:
            raise ScenarioError(f"initial.{key} is missing")
    named = [k for k in initial if k in loop.state_names[:loop.n_plant]]
    if "x" in initial and named:
        raise ScenarioError(f"initial.x and initial.{named[0]}: give the plant's state once, as x or "
                            "by name (" + ", ".join(loop.state_names[:loop.n_plant]) + ")")
