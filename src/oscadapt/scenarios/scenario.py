"""Scenarios: experiments as data (TOML), with variants, scheduled events and claims."""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from ..errors import OscadaptError, ParameterError, ScenarioError, shown
from ..sim.schedule import Schedule, Segment, SolverOptions
from . import schema
from .build import adapt_from, build_loop, construct

#: Scenario files larger than this are refused before they are read.
MAX_FILE_BYTES = 16 * 2**20


def set_dotted(data: dict, key: str, value: Any) -> None:
    """Set ``data[a][b][c] = value`` for ``key = "a.b.c"``, creating tables on the way
    (``value = None`` removes the key)."""
    if not isinstance(key, str) or not key or any(not part for part in key.split(".")):
        raise ScenarioError(f"{shown(key)} is not a dotted key such as controller.lambda3")
    parts = key.split(".")
    node = data
    for depth, part in enumerate(parts[:-1]):
        nxt = node.get(part)
        if nxt is None:
            nxt = node[part] = {}
        elif not isinstance(nxt, dict):
            raise ScenarioError(f"{'.'.join(parts[:depth + 1])} is a value, not a table: cannot set {key}")
        node = nxt
    if value is None:
        node.pop(parts[-1], None)
    else:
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
    :meth:`variant`. The data is kept as the nested dict of the TOML file. The schedule built
    when the scenario is validated is kept and returned by :meth:`schedule` while the data is
    unchanged (an edit of ``data`` in place is seen, validated and rebuilt on the next call).
    """

    def __init__(self, data: dict, source: str | None = None, path: Path | None = None,
                 variant_name: str = "main"):
        self.data = schema.clean(schema.table(data, "the scenario"), "")
        self.source = source
        self.path = path
        self.variant_name = variant_name
        self._schedule: tuple[dict, Schedule] | None = None
        self._validate()

    def __getstate__(self) -> dict:
        """Pickled without the kept schedule (rebuilt on first use: sweeps send scenarios to
        their workers)."""
        return {**self.__dict__, "_schedule": None}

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
        """When adaptation starts (None for a linear controller)."""
        ctrl = self.data["controller"]
        return None if ctrl.get("kind") == "linear" else adapt_from(ctrl, "controller")

    # -- derivation ---------------------------------------------------------------------------
    def with_overrides(self, overrides: Mapping[str, Any]) -> "Scenario":
        """A copy with dotted keys set (``{"controller.lambda3": 10.0, "t_end": 20}``; a value
        ``None`` removes the key). The result is validated whole, as a file is."""
        if not isinstance(overrides, Mapping):
            raise ScenarioError(f"overrides: expected a mapping of dotted keys to values, got {shown(overrides)}")
        data = copy.deepcopy(self.data)
        for key, value in overrides.items():
            if not isinstance(key, str) or key.split(".")[0] not in schema.TOP_KEYS:
                raise ScenarioError(f"{shown(key)} is not a known key: its first part must be one of "
                                    + ", ".join(sorted(schema.TOP_KEYS)))
            set_dotted(data, key, None if value is None else schema.clean(value, key))
        return Scenario(data, source=None, path=self.path, variant_name=self.variant_name)

    def schedule_with(self, overrides: Mapping[str, Any], built: dict | None = None) -> Schedule:
        """``self.with_overrides(overrides).schedule()``, kept in ``built`` (a dict the caller
        owns) under the overrides' repr, so that the runs of a batch checked once are not built
        again (schedules are immutable: sharing one is safe)."""
        if built is not None and not isinstance(built, dict):
            raise ParameterError("built", built, "a dict filled by Scenario.schedule_with, or None")
        key = repr(list(overrides.items()))
        if built is not None and key in built:
            if not isinstance(built[key], Schedule):
                raise ParameterError(f"built[{key}]", built[key], "a Schedule")
            return built[key]
        sched = self.with_overrides(overrides).schedule()
        if built is not None:
            built[key] = sched
        return sched

    def variant(self, name: str) -> "Scenario":
        """The scenario with the named variant's settings applied ("main" is the scenario)."""
        if name == "main":
            return self
        variants = self.data.get("variants", {})
        if not isinstance(name, str) or name not in variants:
            raise ScenarioError(f"{self.id} has no variant {shown(name)}: expected one of "
                                + ", ".join(["main", *variants]))
        base = copy.deepcopy(self.data)
        base.pop("variants", None)
        base.pop("claims", None)
        for key, value in variants[name].get("set", {}).items():
            set_dotted(base, key, value)
        base["title"] = variants[name].get("title", f"{self.title} ({name})")
        try:
            return Scenario(base, path=self.path, variant_name=name)
        except OscadaptError as exc:
            raise exc.within(f"variants.{name}") from None

    # -- what the engines run -----------------------------------------------------------------
    def schedule(self) -> Schedule:
        """The segments between scheduled changes, each with its closed loop (the schedule is
        immutable: one built for the same data is returned again)."""
        if self._schedule is not None:
            data, sched = self._schedule
            if data == self.data:
                return sched
            self._schedule = None  # data edited in place: clean and validate it as a file is
            self.data = schema.clean(schema.table(self.data, "the scenario"), "")
            self._validate()
            return self._schedule[1]
        sched = self._build_schedule()
        self._schedule = (copy.deepcopy(self.data), sched)
        return sched

    def _build_schedule(self) -> Schedule:
        t_end = self.t_end
        events = sorted(self.data.get("events", []), key=lambda e: e["t"])
        cuts = {0.0, t_end, *[float(e["t"]) for e in events]}
        t_on = self.adapt_from
        if t_on is not None and 0 < t_on < t_end:
            cuts.add(t_on)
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
        return Schedule(tuple(segments), copy.deepcopy(self.data["initial"]),
                        output_dt=float(self.data.get("output_dt", 0.01)), options=options)

    # -- validation ---------------------------------------------------------------------------
    def _validate(self) -> None:
        """The whole scenario, before anything runs: the schema (:mod:`.schema`), every closed
        loop of the schedule and its budgets, the initial state and every variant."""
        schema.check_document(self.data)
        sched = self.schedule()  # builds every closed loop: validates plant, controller, command
        schema.check_initial(self.data["initial"], sched.segments[0].loop)
        sched.y0()
        for name in self.variant_names:
            self.variant(name)


def _read(path: Path) -> tuple[dict, str]:
    """The TOML data and text of a scenario file: at most :data:`MAX_FILE_BYTES`, UTF-8."""
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ScenarioError(f"{path}: the file has {size} bytes; a scenario file has at most "
                                f"{MAX_FILE_BYTES} ({MAX_FILE_BYTES // 2**20} MiB)")
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(f"no scenario file {str(path)!r}") from None
    except OSError as exc:
        raise ScenarioError(f"cannot read {str(path)!r}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); "
                            "save the scenario file as UTF-8") from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: malformed TOML: {exc}") from None
    except ValueError as exc:  # an integer literal longer than Python converts
        raise ScenarioError(f"{path}: {exc}") from None


#: The packaged scenario folders: the paper's experiments, and the studies beyond the paper
#: (robust laws, unknown sign of b, noise, disturbances, actuator limits).
COLLECTIONS = ("paper", "beyond")


def scenario_ids(collection: str = "paper") -> list[str]:
    """The ids of a packaged collection (:data:`COLLECTIONS`), in figure order."""
    folder = resources.files(__package__).joinpath(collection)
    files = [p for p in folder.iterdir() if p.name.endswith(".toml")] if folder.is_dir() else []
    found = []
    for p in files:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
        found.append((data.get("figure", 999), data["id"]))
    return [i for _, i in sorted(found)]


def paper_ids() -> list[str]:
    """The ids of the paper's experiments, in figure order."""
    return scenario_ids("paper")


def all_ids() -> list[str]:
    """The ids of every packaged scenario: the paper's, then those beyond it."""
    return [i for c in COLLECTIONS for i in scenario_ids(c)]


def _packaged(text_id: str):
    for collection in COLLECTIONS:
        path = resources.files(__package__).joinpath(collection, f"{text_id}.toml")
        if path.is_file():
            return path
    return None


def load_scenario(id_or_path: str | Path) -> Scenario:
    """A packaged scenario by id (see ``oscadapt list``), or a scenario TOML file by path."""
    text_id = str(id_or_path)
    packaged = None if "/" in text_id or text_id.endswith(".toml") else _packaged(text_id)
    if packaged is not None:
        path = Path(str(packaged))
    elif text_id.endswith(".toml") or "/" in text_id or Path(text_id).exists():
        path = Path(text_id)
    else:
        raise ScenarioError(f"unknown scenario {text_id!r}: expected a file path or one of "
                            + ", ".join(all_ids()))
    data, text = _read(path)
    try:
        return Scenario(data, source=text, path=path)
    except OscadaptError as exc:
        raise exc.within(path.name) if isinstance(exc, ScenarioError) else exc
