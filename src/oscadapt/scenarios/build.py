"""From validated scenario data to the objects the engines run.

The catalogue's dataclasses are the schema: a table's keys must be the fields of the class its
``kind`` names; missing required fields, unknown keys and bad values are errors that name the
dotted key and what is allowed.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from ..control import COMMANDS, AdaptiveStateFeedback, LinearStateFeedback
from ..errors import ParameterError, ScenarioError
from ..nonlinear import CATALOGUE
from ..plants import DAMPING, Oscillator, StickSlip
from ..sim.closedloop import ClosedLoop


def _table(data: Any, path: str) -> dict:
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: expected a table, got {data!r}")
    return data


def _kind(table: dict, path: str, allowed) -> str:
    if "kind" not in table:
        raise ScenarioError(f"{path}.kind is missing: expected one of {', '.join(sorted(allowed))}")
    kind = table["kind"]
    if kind not in allowed:
        raise ScenarioError(f"{path}.kind = {kind!r} is not allowed: expected one of "
                            + ", ".join(sorted(allowed)))
    return kind


def construct(cls, table: dict, path: str):
    """``cls(**table)`` with the table's keys checked against the dataclass fields of ``cls``."""
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    kwargs = {}
    for key, value in table.items():
        if key == "kind":
            continue
        if key not in fields:
            raise ScenarioError(f"{path}.{key} is not a known key: expected one of "
                                + ", ".join(sorted(set(fields) | {"kind"})))
        kwargs[key] = value
    for name, f in fields.items():
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING and name not in kwargs:
            raise ScenarioError(f"{path}.{name} is missing")
    try:
        return cls(**kwargs)
    except ParameterError as exc:
        raise exc.prefixed(path) from None
    except TypeError as exc:
        raise ScenarioError(f"{path}: {exc}") from None


def build_element(table: Any, path: str):
    """A catalogue element from a ``{kind = ..., params...}`` table."""
    table = _table(table, path)
    return construct(CATALOGUE[_kind(table, path, CATALOGUE)], table, path)


PLANT_KINDS = ("oscillator", "stick_slip")


def build_plant(table: Any, path: str = "plant"):
    table = _table(table, path)
    kind = _kind(table, path, PLANT_KINDS)
    if kind == "stick_slip":
        return construct(StickSlip, table, path)
    known = {"kind", "mass", "b", "damping", "stiffness", "input"}
    for key in table:
        if key not in known:
            raise ScenarioError(f"{path}.{key} is not a known key: expected one of " + ", ".join(sorted(known)))
    if "stiffness" not in table:
        raise ScenarioError(f"{path}.stiffness is missing (a table with a kind, e.g. kind = \"linear\")")
    if "b" not in table:
        raise ScenarioError(f"{path}.b is missing")
    damping_table = _table(table.get("damping", {"kind": "linear", "c": 0.0}), f"{path}.damping")
    damping = construct(DAMPING[_kind(damping_table, f"{path}.damping", DAMPING)], damping_table,
                        f"{path}.damping")
    kwargs = dict(stiffness=build_element(table["stiffness"], f"{path}.stiffness"), damping=damping,
                  input_map=build_element(table.get("input", {"kind": "identity"}), f"{path}.input"))
    try:
        return Oscillator(b=table["b"], mass=table.get("mass", 1.0), **kwargs)
    except ParameterError as exc:
        raise exc.prefixed(path) from None


CONTROLLER_KINDS = ("adaptive", "linear")


def build_controller(table: Any, path: str = "controller"):
    """The controller and the time adaptation starts (adaptive) or None (linear)."""
    table = _table(table, path)
    kind = _kind(table, path, CONTROLLER_KINDS)
    if kind == "linear":
        return construct(LinearStateFeedback, table, path), None
    params = {"p", "lambda1", "lambda2", "lambda12", "lambda3", "sign_b", "adapt_from", "kind"}
    for key in table:
        if key not in params:
            raise ScenarioError(f"{path}.{key} is not a known key: expected one of " + ", ".join(sorted(params)))
    for key in ("p", "lambda1", "lambda2", "lambda3"):
        if key not in table:
            raise ScenarioError(f"{path}.{key} is missing")
    adapt_from = table.get("adapt_from", 0.0)
    if isinstance(adapt_from, bool) or not isinstance(adapt_from, (int, float)) or not adapt_from >= 0 \
            or adapt_from != adapt_from or adapt_from == float("inf"):
        raise ParameterError(f"{path}.adapt_from", adapt_from, "a finite time >= 0")
    try:
        ctrl = AdaptiveStateFeedback.second_order(
            table["p"], table["lambda1"], table["lambda2"], table["lambda3"],
            lambda12=table.get("lambda12", 0.0), sign_b=table.get("sign_b", 1))
    except ParameterError as exc:
        raise exc.prefixed(path) from None
    return ctrl, float(adapt_from)


def build_command(table: Any, path: str = "command"):
    table = _table(table, path)
    return construct(COMMANDS[_kind(table, path, COMMANDS)], table, path)


def build_loop(data: dict, t: float) -> ClosedLoop:
    """The closed loop described by scenario ``data`` in force at time ``t``."""
    controller, adapt_from = build_controller(data.get("controller"), "controller")
    adapting = adapt_from is not None and t >= adapt_from
    return ClosedLoop(plant=build_plant(data.get("plant")), controller=controller,
                      command=build_command(data.get("command", {"kind": "constant", "value": 0.0})),
                      adapting=adapting)
