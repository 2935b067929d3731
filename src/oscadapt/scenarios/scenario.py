"""Scenarios: experiments as data (TOML), with variants, scheduled events and claims."""

from __future__ import annotations

import copy
import functools
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..errors import OscadaptError, ParameterError, ScenarioError, shown
from ..sim.schedule import Schedule, Segment, SolverOptions
from . import schema
from .build import adapt_from, build_loop, built, construct

#: Scenario files larger than this are refused before they are read.
MAX_FILE_BYTES = 16 * 2**20
#: The tables that are built into the closed loop, its options and initial state (the top
#: level's checks, :func:`.schema.check_document`, look only at their type).
BUILT_TABLES = ("plant", "command", "controller", "initial", "solver", "model", "noise", "disturbance")
#: The most builds :meth:`Scenario.check_runs` keeps while it checks a batch (then it starts
#: afresh: memory stays bounded whatever the number of runs).
MAX_KEPT_BUILDS = 4096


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


def applied(data: dict, sets: Sequence[tuple[str, Any]]) -> dict:
    """``data`` with the dotted keys of ``sets`` set in order (:func:`set_dotted`), on a copy of
    the tables on the keys' paths only: the other tables are shared with ``data`` (the builds
    of :mod:`.build` never change a table)."""
    out = dict(data)
    for key, value in sets:
        node = out
        for part in key.split(".")[:-1] if isinstance(key, str) else ():
            if not isinstance(node.get(part), dict):
                break
            node[part] = dict(node[part])
            node = node[part]
        set_dotted(out, key, value)
    return out


def build_schedule(data: dict, memo: dict | None = None) -> Schedule:
    """The schedule of validated scenario ``data``: the segments between scheduled changes, each
    with its closed loop (the parts' builds kept in ``memo``, see :func:`.build.built`)."""
    t_end = float(data["t_end"])
    events = sorted(data.get("events", []), key=lambda e: e["t"])
    cuts = {0.0, t_end, *[float(e["t"]) for e in events]}
    ctrl = data["controller"]
    t_on = None if ctrl.get("kind") == "linear" else adapt_from(ctrl, "controller")
    if t_on is not None and 0 < t_on < t_end:
        cuts.add(t_on)
    cuts = sorted(cuts)
    segments, prev = [], None
    for ta, tb in zip(cuts[:-1], cuts[1:]):
        sets = [item for ev in events if ev["t"] <= ta for item in ev["set"].items()]
        if memo is None:
            seg_data = copy.deepcopy(data)
            for key, value in sets:
                set_dotted(seg_data, key, value)
        else:
            seg_data = applied(data, sets)
        try:
            loop = build_loop(seg_data, ta, memo)
        except OscadaptError as exc:
            if ta > 0:
                raise ScenarioError(f"after the events at t <= {ta:g}: {exc}") from None
            raise
        if prev is not None and loop == prev.loop:
            loop = prev.loop
        segments.append(prev := Segment(ta, tb, loop))
    options = built(memo, construct, SolverOptions, data.get("solver", {}), "solver")
    return Schedule(tuple(segments), copy.deepcopy(data["initial"]),
                    output_dt=float(data.get("output_dt", 0.01)), options=options)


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
    ``check_variants`` (a file as loaded) also checks every variant at once; a scenario derived
    by :meth:`with_overrides` checks each when it is asked for (:meth:`variant`).
    """

    def __init__(self, data: dict, source: str | None = None, path: Path | None = None,
                 variant_name: str = "main", check_variants: bool = True):
        self.data = schema.clean(schema.table(data, "the scenario"), "")
        self.source = source
        self.path = path
        self.variant_name = variant_name
        self.check_variants = check_variants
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
        ``None`` removes the key). The result is validated whole, as a file is, but for its
        variants: each is checked when it is asked for (:meth:`variant`), so that an override
        for the main run (``t_end = 5``) is not refused for a variant that is not run (one
        with an event at t = 20)."""
        if not isinstance(overrides, Mapping):
            raise ScenarioError(f"overrides: expected a mapping of dotted keys to values, got {shown(overrides)}")
        data = copy.deepcopy(self.data)
        for key, value in overrides.items():
            if not isinstance(key, str) or key.split(".")[0] not in schema.TOP_KEYS:
                raise ScenarioError(f"{shown(key)} is not a known key: its first part must be one of "
                                    + ", ".join(sorted(schema.TOP_KEYS)))
            set_dotted(data, key, None if value is None else schema.clean(value, key))
        return Scenario(data, source=None, path=self.path, variant_name=self.variant_name,
                        check_variants=False)

    def check_runs(self, overrides: Mapping[str, Sequence]) -> None:
        """Check every run of a batch as a single run is checked, before anything runs.

        Run ``i`` is ``self.with_overrides({key: values[i], ...})``: every run passes the whole
        validation of a scenario (the schema, every closed loop of the schedule, its budgets
        and the initial state), checks across keys included (Bouc-Wen's beta + gamma > 0, with
        beta and gamma varied together; ``solver.min_step <= solver.max_step``). Runs with the
        same values are checked once, and a part whose tables a run leaves as they are is
        built once per batch (:func:`.build.built`), so a run costs the builds of what it
        changes.

        Parameters
        ----------
        overrides
            Dotted keys mapped to sequences of N values (Python numbers or nested lists of
            them), one per run.

        Raises
        ------
        OscadaptError
            The first run that fails, its message prefixed by the run's number and values.
        """
        keys = list(overrides)
        for key in keys:
            if not isinstance(key, str) or key.split(".")[0] not in schema.TOP_KEYS:
                raise ScenarioError(f"{shown(key)} is not a known key: its first part must be one of "
                                    + ", ".join(sorted(schema.TOP_KEYS)))
        n = len(overrides[keys[0]]) if keys else 0
        # the top level's checks read no table's contents: only keys outside the tables change them
        document = any(key.split(".")[0] not in BUILT_TABLES or "." not in key for key in keys)
        memo: dict = {}
        seen: set[str] = set()
        for i in range(n):
            row = [(key, overrides[key][i]) for key in keys]
            signature = repr(row)
            if signature in seen:
                continue
            seen.add(signature)
            if len(memo) > MAX_KEPT_BUILDS:
                memo.clear()
            try:
                data = applied(self.data, [(k, schema.clean(v, k)) for k, v in row])
                if document:
                    schema.check_document(data)
                sched = build_schedule(data, memo)
                schema.check_initial(data["initial"], sched.segments[0].loop)
                sched.y0()
            except OscadaptError as exc:
                values = ", ".join(f"{k}[{i}] = {shown(v)}" for k, v in row)
                raise exc.within(f"run {i} of the overrides ({values})") from None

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
        return build_schedule(self.data)

    # -- validation ---------------------------------------------------------------------------
    def _validate(self) -> None:
        """The whole scenario, before anything runs: the schema (:mod:`.schema`), every closed
        loop of the schedule and its budgets, the initial state and every variant."""
        schema.check_document(self.data)
        sched = self.schedule()  # builds every closed loop: validates plant, controller, command
        schema.check_initial(self.data["initial"], sched.segments[0].loop)
        sched.y0()
        if getattr(self, "check_variants", True):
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
    return list(_packaged_ids(collection))


@functools.lru_cache(maxsize=8)
def _packaged_ids(collection: str) -> tuple[str, ...]:
    """:func:`scenario_ids`, read once per process (every packaged file is parsed)."""
    folder = resources.files(__package__).joinpath(collection)
    files = [p for p in folder.iterdir() if p.name.endswith(".toml")] if folder.is_dir() else []
    found = []
    for p in files:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
        found.append((data.get("figure", 999), data["id"]))
    return tuple(i for _, i in sorted(found))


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
