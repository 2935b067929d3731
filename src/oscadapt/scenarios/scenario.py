"""Scenarios: experiments as data (TOML), with variants, scheduled events and claims."""

from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from ..errors import OscadaptError, ParameterError, ScenarioError
from ..sim.schedule import Schedule, Segment, SolverOptions
from .build import build_loop, construct

TOP_KEYS = {"id", "title", "figure", "description", "t_end", "output_dt", "plant", "command",
            "controller", "initial", "solver", "events", "variants", "claims", "plot", "model"}
REQUIRED = ("id", "title", "t_end", "plant", "controller", "initial")
EVENT_PREFIXES = ("plant.", "command.", "controller.")
CLAIM_KEYS = {"id", "says", "run", "measure", "signal", "window", "open_start", "open_end", "t", "target", "op",
              "threshold", "expect", "reason"}
MEASURES = ("err", "max", "min", "max_abs", "abs_error_at", "phi_static_force_error",
            "limit_cycle_drift", "peak_relative_error", "circle_deviation", "sign_disagreement",
            "diverged_at")
OPS = ("<", ">")


def _number(value: Any, key: str, *, positive=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(key, value, "a number")
    if not math.isfinite(value):
        raise ParameterError(key, value, "a finite number")
    if positive and not value > 0:
        raise ParameterError(key, value, "a number > 0")
    return float(value)


def _string(value: Any, key: str) -> str:
    if not isinstance(value, str) or not value:
        raise ParameterError(key, value, "a non-empty string")
    return value


def set_dotted(data: dict, key: str, value: Any) -> None:
    """Set ``data[a][b][c] = value`` for ``key = "a.b.c"``, creating tables on the way."""
    if not isinstance(key, str) or not key or any(not part for part in key.split(".")):
        raise ScenarioError(f"{key!r} is not a dotted key such as controller.lambda3")
    parts = key.split(".")
    node = data
    for depth, part in enumerate(parts[:-1]):
        nxt = node.get(part)
        if nxt is None:
            nxt = node[part] = {}
        elif not isinstance(nxt, dict):
            raise ScenarioError(f"{'.'.join(parts[:depth + 1])} is a value, not a table: cannot set {key}")
        node = nxt
    node[parts[-1]] = copy.deepcopy(value)


@dataclass(frozen=True)
class Claim:
    """A claim of the paper as a check on a run: ``measure(run) op threshold`` is expected to be
    ``expect`` (False for a claim that is expected not to reproduce, with its ``reason``)."""

    id: str
    says: str
    measure: str
    op: str
    threshold: float
    run: str = "main"
    signal: str = "r"
    window: Any = "final10"
    open_start: bool = False
    open_end: bool = False
    t: float | None = None
    target: float | None = None
    expect: bool = True
    reason: str = ""


class Scenario:
    """A validated experiment: the closed loop, its schedule, variants and claims.

    Build one with :func:`load_scenario`; derive others with :meth:`with_overrides` and
    :meth:`variant`. The data is kept as the nested dict of the TOML file.
    """

    def __init__(self, data: dict, source: str | None = None, path: Path | None = None,
                 variant_name: str = "main"):
        self.data = data
        self.source = source
        self.path = path
        self.variant_name = variant_name
        self._validate()

    # -- identity -----------------------------------------------------------------------------
    @property
    def id(self) -> str:
        return self.data["id"]

    @property
    def title(self) -> str:
        return self.data["title"]

    @property
    def name(self) -> str:
        """``id`` for the main run, ``id:variant`` for a variant."""
        return self.id if self.variant_name == "main" else f"{self.id}:{self.variant_name}"

    @property
    def t_end(self) -> float:
        return float(self.data["t_end"])

    @property
    def variant_names(self) -> list[str]:
        return list(self.data.get("variants", {}))

    @property
    def claims(self) -> list[Claim]:
        return [Claim(**c) for c in self.data.get("claims", [])]

    @property
    def adapt_from(self) -> float | None:
        ctrl = self.data["controller"]
        return None if ctrl.get("kind") == "linear" else float(ctrl.get("adapt_from", 0.0))

    # -- derivation ---------------------------------------------------------------------------
    def with_overrides(self, overrides: Mapping[str, Any]) -> "Scenario":
        """A copy with dotted keys set (``{"controller.lambda3": 10.0, "t_end": 20}``)."""
        data = copy.deepcopy(self.data)
        for key, value in overrides.items():
            if key.split(".")[0] not in TOP_KEYS:
                raise ScenarioError(f"{key} is not a known key: its first part must be one of "
                                    + ", ".join(sorted(TOP_KEYS)))
            set_dotted(data, key, value)
        return Scenario(data, source=None, path=self.path, variant_name=self.variant_name)

    def variant(self, name: str) -> "Scenario":
        """The scenario with the named variant's settings applied ("main" is the scenario)."""
        if name == "main":
            return self
        variants = self.data.get("variants", {})
        if name not in variants:
            raise ScenarioError(f"{self.id} has no variant {name!r}: expected one of "
                                + ", ".join(["main", *variants]))
        base = copy.deepcopy(self.data)
        base.pop("variants", None)
        base.pop("claims", None)
        for key, value in variants[name].get("set", {}).items():
            set_dotted(base, key, value)
        base["title"] = variants[name].get("title", f"{self.title} ({name})")
        return Scenario(base, path=self.path, variant_name=name)

    # -- what the engines run -----------------------------------------------------------------
    def schedule(self) -> Schedule:
        """The segments between scheduled changes, each with its closed loop."""
        t_end = self.t_end
        events = sorted(self.data.get("events", []), key=lambda e: e["t"])
        cuts = {0.0, t_end, *[float(e["t"]) for e in events]}
        if self.adapt_from is not None and 0 < self.adapt_from < t_end:
            cuts.add(self.adapt_from)
        cuts = sorted(cuts)
        segments, prev = [], None
        for ta, tb in zip(cuts[:-1], cuts[1:]):
            data = copy.deepcopy(self.data)
            for k, ev in enumerate(events):
                if ev["t"] <= ta:
                    for key, value in ev["set"].items():
                        set_dotted(data, key, value)
            try:
                loop = build_loop(data, ta)
            except OscadaptError as exc:
                if ta > 0:
                    raise ScenarioError(f"after the events at t <= {ta:g}: {exc}") from None
                raise
            if prev is not None and loop == prev.loop:
                loop = prev.loop
            segments.append(prev := Segment(ta, tb, loop))
        options = construct(SolverOptions, self.data.get("solver", {}), "solver")
        return Schedule(tuple(segments), dict(self.data["initial"]),
                        output_dt=float(self.data.get("output_dt", 0.01)), options=options)

    # -- validation ---------------------------------------------------------------------------
    def _validate(self) -> None:
        d = self.data
        for key in d:
            if key not in TOP_KEYS:
                raise ScenarioError(f"{key} is not a known key: expected one of " + ", ".join(sorted(TOP_KEYS)))
        for key in REQUIRED:
            if key not in d:
                raise ScenarioError(f"{key} is missing")
        _string(d["id"], "id")
        _string(d["title"], "title")
        t_end = _number(d["t_end"], "t_end", positive=True)
        dt = _number(d.get("output_dt", 0.01), "output_dt", positive=True)
        if dt > t_end:
            raise ParameterError("output_dt", dt, f"a step <= t_end = {t_end:g}")
        if not isinstance(d["initial"], dict):
            raise ScenarioError("initial: expected a table such as {r = 0.0, rdot = 0.0}")
        self._validate_events(t_end)
        for name, var in d.get("variants", {}).items():
            if not isinstance(var, dict) or set(var) - {"title", "set"}:
                raise ScenarioError(f"variants.{name}: expected a table with the keys title and set")
        for k, claim in enumerate(d.get("claims", [])):
            self._validate_claim(k, claim)
        sched = self.schedule()  # builds every closed loop: validates plant, controller, command
        loop = sched.segments[0].loop
        for key, value in d["initial"].items():
            if key not in loop.initial_keys:
                raise ScenarioError(f"initial.{key} is not a state of this closed loop: expected one of "
                                    + ", ".join(loop.initial_keys))
            if key in loop.state_names:
                _number(value, f"initial.{key}")
        for key in loop.required_initial:
            if key not in d["initial"]:
                raise ScenarioError(f"initial.{key} is missing")
        sched.y0()
        for name in self.variant_names:
            self.variant(name)

    def _validate_events(self, t_end: float) -> None:
        events = self.data.get("events", [])
        if not isinstance(events, list):
            raise ScenarioError("events: expected an array of tables [[events]] with t and set")
        for k, ev in enumerate(events):
            where = f"events[{k}]"
            if not isinstance(ev, dict) or set(ev) != {"t", "set"}:
                raise ScenarioError(f"{where}: expected exactly the keys t and set")
            t = _number(ev["t"], f"{where}.t")
            if not 0 < t < t_end:
                raise ParameterError(f"{where}.t", t, f"a time in (0, t_end = {t_end:g})")
            if not isinstance(ev["set"], dict):
                raise ScenarioError(f"{where}.set: expected a table of dotted keys")
            for key in ev["set"]:
                if not key.startswith(EVENT_PREFIXES):
                    raise ScenarioError(f"{where}.set.{key}: only plant.*, command.* and controller.* "
                                        "keys can change during a run")

    def _validate_claim(self, k: int, claim: Any) -> None:
        where = f"claims[{k}]"
        if not isinstance(claim, dict):
            raise ScenarioError(f"{where}: expected a table")
        for key in claim:
            if key not in CLAIM_KEYS:
                raise ScenarioError(f"{where}.{key} is not a known key: expected one of " + ", ".join(sorted(CLAIM_KEYS)))
        for key in ("id", "says", "measure", "op", "threshold"):
            if key not in claim:
                raise ScenarioError(f"{where}.{key} is missing")
        if claim["measure"] not in MEASURES:
            raise ParameterError(f"{where}.measure", claim["measure"], "one of " + ", ".join(MEASURES))
        if claim["op"] not in OPS:
            raise ParameterError(f"{where}.op", claim["op"], "'<' or '>'")
        _number(claim["threshold"], f"{where}.threshold")
        run = claim.get("run", "main")
        if run != "main" and run not in self.data.get("variants", {}):
            raise ScenarioError(f"{where}.run = {run!r}: no such variant")
        if not isinstance(claim.get("expect", True), bool):
            raise ParameterError(f"{where}.expect", claim["expect"], "true or false")


def _read(path: Path) -> tuple[dict, str]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"no scenario file {str(path)!r}") from None
    except OSError as exc:
        raise ScenarioError(f"cannot read {str(path)!r}: {exc.strerror}") from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: malformed TOML: {exc}") from None


def paper_ids() -> list[str]:
    """The ids of the paper's experiments, in figure order."""
    files = [p for p in resources.files(__package__).joinpath("paper").iterdir() if p.name.endswith(".toml")]
    found = []
    for p in files:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
        found.append((data.get("figure", 999), data["id"]))
    return [i for _, i in sorted(found)]


def load_scenario(id_or_path: str | Path) -> Scenario:
    """A paper scenario by id (see ``oscadapt list``), or a scenario TOML file by path."""
    text_id = str(id_or_path)
    packaged = resources.files(__package__).joinpath("paper", f"{text_id}.toml")
    if "/" not in text_id and not text_id.endswith(".toml") and packaged.is_file():
        path = Path(str(packaged))
    elif text_id.endswith(".toml") or "/" in text_id or Path(text_id).exists():
        path = Path(text_id)
    else:
        raise ScenarioError(f"unknown scenario {text_id!r}: expected a file path or one of "
                            + ", ".join(paper_ids()))
    data, text = _read(path)
    try:
        return Scenario(data, source=text, path=path)
    except OscadaptError as exc:
        raise type(exc)(f"{path.name}: {exc}") if isinstance(exc, ScenarioError) else exc
