"""What users read says what the project measures.

- No shipped file (README.md, docs/, src/, examples/, the benchmark results) cites the
  project's internal specification: a decision cites the paper, a section of
  docs/assumptions.md or the outside source; nor an issue of the project's tracker.
- Every number in a claim's ``says`` and ``reason`` is part of its check (threshold, target,
  time, window), a setting of its scenario, or a number measured on a run: those are listed in
  :data:`QUOTES` with what they measure, and measured again here.
- Every time, speed or size the README states comes from the benchmark file its section names
  (benchmarks/*.md), or is a setting of the code, checked against the code (:data:`SETTINGS`).
- docs/assumptions.md's measured numbers of the paper's runs are measured again
  (:data:`ASSUMPTIONS`).
"""

from __future__ import annotations

import dataclasses
import math
import re
import warnings
from decimal import Decimal
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.claims import measure
from oscadapt.scenarios import all_ids
from oscadapt.sim.schedule import SolverOptions

from conftest import scenario_runs

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def runs(sid: str) -> dict:
    """The runs of a packaged scenario on the reference engine, cached for the session."""
    return scenario_runs(sid, "reference")


# -- no internal specification ----------------------------------------------------------------
def shipped_files() -> list[Path]:
    files = [README, ROOT / "pyproject.toml", *sorted((ROOT / "docs").rglob("*")),
             *sorted((ROOT / "src").rglob("*")), *sorted((ROOT / "examples").rglob("*")),
             *sorted((ROOT / "benchmarks").glob("*.md"))]
    return [p for p in files if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".png"]


def test_no_shipped_file_cites_the_internal_specification():
    assert len(shipped_files()) > 20
    hits = [f"{p.relative_to(ROOT)}:{n}: {line.strip()}"
            for p in shipped_files()
            for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), start=1)
            if re.search(r"\bSPEC\b", line)]
    assert hits == []


def test_what_users_read_cites_no_internal_issue():
    """The README, docs/ and the scenario files (which ``oscadapt show`` prints) cite no
    issue of the project's tracker, which users cannot open."""
    files = [README, *sorted((ROOT / "docs").rglob("*.md")), *sorted((ROOT / "src").rglob("*.toml"))]
    hits = [f"{p.relative_to(ROOT)}:{n}: {line.strip()}"
            for p in files
            for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), start=1)
            if re.search(r"\bissues? \d+", line, flags=re.I)]
    assert hits == []


# -- the claims' texts --------------------------------------------------------------------------
#: A number: not part of a name (x1, K2, lambda3), optionally signed, decimal or e-notation.
NUMBER = re.compile(r"(?<![\w.^])[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?(%?)")


def numbers(text: str) -> list[tuple[str, float]]:
    """(as written, value) of each number in ``text``; a percentage as its fraction."""
    found = []
    for m in NUMBER.finditer(text):
        written = m.group().rstrip("%")
        found.append((m.group(), float(written) / (100 if m.group(1) else 1)))
    return found


def setting_numbers(data) -> set[float]:
    """The absolute values of every number in a scenario's data (its claims left out)."""
    if isinstance(data, dict):
        return set().union(*(setting_numbers(v) for k, v in data.items() if k != "claims"))
    if isinstance(data, (list, tuple)):
        return set().union(set(), *(setting_numbers(v) for v in data))
    if isinstance(data, (int, float)) and not isinstance(data, bool):
        return {abs(float(data))}
    return set()


def check_numbers(claim) -> set[float]:
    """The absolute values of the numbers of a claim's check."""
    found = {abs(x) for x in (claim.threshold, claim.target, claim.t) if x is not None}
    if claim.window == "final10":
        found.add(0.1)  # "the final 10%"
    elif not isinstance(claim.window, str):
        found |= {abs(float(x)) for x in claim.window}
    return found


@dataclasses.dataclass(frozen=True)
class Quote:
    """A measured number in a claim's text: the words (verbatim), the relation to the run, and
    what it measures: the claim's own check with ``overrides`` of its fields (run, window, ...)."""

    scenario: str
    claim: str
    words: str
    number: str
    relation: str  # "about": rounds to ``number`` at its last digit; "above" / "below"
    overrides: dict = dataclasses.field(default_factory=dict)

    @property
    def id(self) -> str:
        return f"{self.scenario}:{self.claim}:{self.number}"


QUOTES = [
    Quote("input-quadratic", "linear-input-u-negative", "its minimum over (0, 60] is 0.06", "0.06", "about"),
    Quote("input-quadratic", "linear-input-u-negative", "over [1, 60] it stays above 1.2", "1.2", "above",
          {"window": [1.0, 60.0], "open_start": False}),
    *[Quote("drift", f"{law}-K1-bounded", "the plain law's reaches 0.52 there", "0.52", "about", {"run": "main"})
      for law in ("sigma", "e", "deadzone")],
    *[Quote("disturbance", f"{law}-K2-smaller", "the plain law's reaches 7.4", "7.4", "about", {"run": "main"})
      for law in ("sigma", "e")],
    Quote("saturation", "hold-smaller-gains", "without it, above 20", "20", "above", {"run": "main"}),
]

CLAIMS = [(sid, c) for sid in all_ids() for c in oa.load_scenario(sid).claims]


@pytest.mark.parametrize("sid, claim", CLAIMS, ids=[f"{s}:{c.id}" for s, c in CLAIMS])
def test_claim_text_carries_only_accounted_numbers(sid, claim):
    """Each number is the check's, a setting, or a :data:`QUOTES` entry (measured below)."""
    scenario = oa.load_scenario(sid)
    allowed = check_numbers(claim) | setting_numbers(scenario.data)
    quotes = [q for q in QUOTES if (q.scenario, q.claim) == (sid, claim.id)]
    text = f"{claim.says} || {claim.reason}"
    for q in quotes:
        assert q.words in text, f"{q.id}: the words {q.words!r} are not in the claim's text"
        assert q.number in [w for w, _ in numbers(q.words)], f"{q.id}: {q.number} is not in {q.words!r}"
        text = text.replace(q.words, "")
    stray = [w for w, x in numbers(text) if not any(math.isclose(abs(x), a, rel_tol=1e-12) for a in allowed)]
    assert stray == [], (f"{sid} {claim.id}: {stray} in {claim.says!r} / {claim.reason!r} are neither the "
                         "check's numbers nor the scenario's settings; a measured number goes in QUOTES")


def half_unit(written: str) -> float:
    """Half a unit of the last digit written: '0.06' -> 0.005, '20' -> 0.5."""
    exponent = Decimal(written).as_tuple().exponent
    return 0.5 * 10.0 ** int(exponent)


@pytest.mark.parametrize("quote", QUOTES, ids=[q.id for q in QUOTES])
def test_quoted_number_is_measured(quote):
    scenario = oa.load_scenario(quote.scenario)
    claim = next(c for c in scenario.claims if c.id == quote.claim)
    check = dataclasses.replace(claim, **quote.overrides)
    value = measure(check, runs(quote.scenario)[check.run], scenario.variant(check.run))
    x = float(quote.number)
    ok = {"about": abs(value - x) <= half_unit(quote.number) * (1 + 1e-9),
          "above": value > x, "below": value < x}[quote.relation]
    assert ok, f"{quote.id}: {quote.words!r}, but {check.measure} of {check.run} measures {value:.6g}"


# -- the README's times, speeds and sizes ----------------------------------------------------------
#: A time, a speed-up or a size: "128 s", "0.33 ms", "557 MiB", "5.3x", "10 to 12 minutes".
QUANTITY = re.compile(r"(?<![\w.])(\d+(?:\.\d+)?)(?: to (\d+(?:\.\d+)?))?"
                      r"(?:\s?(ms|us|µs|s|minutes|min|MiB|GiB|KiB)\b|(x)(?=[\s,.;:)|<*]))")
BENCHMARK_FILE = re.compile(r"benchmarks/[\w.-]+\.md")

#: Numbers with units that the README states as settings of the code, not as measurements:
#: the words around each, and the setting it must equal.
SETTINGS: dict[str, Callable[[], bool]] = {
    "one row every `output_dt` (0.01 s)": lambda: oa.load_scenario("input-relay").schedule().output_dt == 0.01,
    "`solver.max_memory_mb`, 4096 MiB": lambda: SolverOptions().max_memory_mb == 4096,
    "with noise 0.1 for 400 s": lambda: oa.load_scenario("drift").t_end == 400,
    "with a worker within 5 s": lambda: _scheduler_timeout() == 5,
    "(5 s to answer as a Dask scheduler, 5 s more for a worker)": lambda: _scheduler_timeout() == 5,
}


def _scheduler_timeout() -> float:
    from oscadapt.sweeps import execute

    return execute.SCHEDULER_TIMEOUT


def sections(text: str) -> list[tuple[str, str]]:
    """(heading, body) of each section of a Markdown text; headings inside code fences ignored."""
    found, heading, body, fenced = [], "(top)", [], False
    for line in text.splitlines():
        if line.startswith("```"):
            fenced = not fenced
        if not fenced and re.match(r"#{1,6} ", line):
            found.append((heading, "\n".join(body)))
            heading, body = line.lstrip("# ").strip(), []
        else:
            body.append(line)
    found.append((heading, "\n".join(body)))
    return found


def quantities(text: str) -> list[tuple[str, list[str], str]]:
    """(as written, its numbers, unit) of each time, speed-up or size in ``text``."""
    return [(m.group(0), [g for g in m.group(1, 2) if g], m.group(3) or "x") for m in QUANTITY.finditer(text)]


def in_file(number: str, unit: str, text: str) -> bool:
    """True when ``text`` has a number with ``unit`` that rounds to ``number`` at its digits."""
    x, tol = float(number), half_unit(number) * (1 + 1e-9)
    return any(abs(float(m.group(1)) - x) <= tol and (m.group(3) or "x") == unit
               for m in QUANTITY.finditer(text.replace("\u202f", " ")))


def test_quantity_pattern():
    got = quantities("took 128 s (0.30 ms a run), 557 MiB, 1.04x the time, 10 to 12 minutes; u = -2 x1, "
                     "1000 x 1000, x1 = 3, t = 40")
    assert got == [("128 s", ["128"], "s"), ("0.30 ms", ["0.30"], "ms"), ("557 MiB", ["557"], "MiB"),
                   ("1.04x", ["1.04"], "x"), ("10 to 12 minutes", ["10", "12"], "minutes")]
    assert in_file("0.30", "ms", "| 0.301 ms |") and not in_file("0.30", "ms", "| 0.31 ms |")
    assert not in_file("128", "s", "128 ms")


def test_readme_quantities_come_from_the_benchmark_files_it_names():
    text = README.read_text(encoding="utf-8")
    for words, setting_holds in SETTINGS.items():
        assert words in text, f"README no longer says {words!r}: update SETTINGS"
        assert setting_holds(), f"README says {words!r}, which the code no longer has"
        text = text.replace(words, "")
    checked, missing = 0, []
    for heading, body in sections(text):
        found = quantities(body)
        names = sorted(set(BENCHMARK_FILE.findall(body)))
        if found and not names:
            missing.append(f"section {heading!r} states {[w for w, _, _ in found]} and names no benchmark file")
            continue
        sources = {n: (ROOT / n).read_text(encoding="utf-8") for n in names}
        for written, nums, unit in found:
            for number in nums:
                checked += 1
                if not any(in_file(number, unit, src) for src in sources.values()):
                    missing.append(f"section {heading!r}: {written!r} ({number} {unit}) is in none of {names}")
    assert not missing, "\n".join(missing)
    assert checked >= 10


def test_readme_timings_file_describes_its_conditions():
    """The README's timings file names the machine, the load, the threads, the date and commit."""
    text = (ROOT / "benchmarks" / "README_TIMINGS.md").read_text(encoding="utf-8")
    for words in ("Machine:", "cores", "Load average", "Threads:", "commit", "Generated by",
                  "oscadapt reproduce --out TMP", "oscadapt reproduce --engine fast --out TMP",
                  "empty caches", "A new loop structure"):
        assert words in text, words
    assert re.search(r"on \d{4}-\d\d-\d\d \d\d:\d\d UTC", text)


# -- docs/assumptions.md's measured numbers -----------------------------------------------------
def _first_time(traj, values: np.ndarray) -> float:
    return float(traj.t[np.flatnonzero(values)[0]])


def _held(sid: str, traj) -> np.ndarray:
    t_on = oa.load_scenario(sid).adapt_from
    return (traj.t >= 0.6 * t_on) & (traj.t <= t_on)


#: (the words of docs/assumptions.md, the number as written, scenario, what it measures on its runs).
ASSUMPTIONS: list[tuple[str, str, str, Callable[[dict], float]]] = [
    ("peak |r| = 1.9999 and 2.0068", "1.9999", "vanderpol-regulation",
     lambda r: np.abs(r["main"]["r"][_held("vanderpol-regulation", r["main"])]).max()),
    ("peak |r| = 1.9999 and 2.0068", "2.0068", "vanderpol-tracking",
     lambda r: np.abs(r["main"]["r"][_held("vanderpol-tracking", r["main"])]).max()),
    ("|z| first exceeds 1 at t = 1.49", "1.49", "input-relay",
     lambda r: _first_time(r["relay-M1"], np.abs(r["relay-M1"]["r"] + (1 + 2 ** 0.5) * r["relay-M1"]["rdot"]) > 1)),
    ("the run stops at t = 4.12", "4.12", "input-relay", lambda r: r["relay-M1"].t_stop),
    ("(r = 24 then)", "24", "input-relay", lambda r: r["relay-M1"]["r"][-1]),
    ("peak drift 0.03%", "0.03", "backlash-stiffness",
     lambda r: 100 * _claim(r, "backlash-stiffness", "held-limit-cycle")),
    ("(1.7927 on the 0.01 s grid)", "1.7927", "stick-slip", lambda r: r["main"]["r"].max()),
    ("near t = 0.11", "0.11", "stick-slip", lambda r: r["main"].t[np.argmax(r["main"]["r"])]),
    ("K1 -> -1262.24", "-1262.24", "stick-slip", lambda r: r["main"]["K1"][-1]),
    ("phi -> 2.500", "2.500", "stick-slip", lambda r: r["main"]["phi"][-1]),
    ("Figs. 14 and 15 have 7 239 and 2 635 switches", "7239", "input-relay",
     lambda r: r["main"].diagnostics["events"]),
    ("Figs. 14 and 15 have 7 239 and 2 635 switches", "2635", "input-backlash",
     lambda r: r["main"].diagnostics["events"]),
    ("is 0.060 (at the first sample", "0.060", "input-quadratic",
     lambda r: r["linear-input"]["u"][r["linear-input"].t > 0].min()),
    ("t = 0.01, while u rises from 0", "0.01", "input-quadratic",
     lambda r: r["linear-input"].t[1:][np.argmin(r["linear-input"]["u"][1:])]),
    ("and 1.22 over [1, 60]", "1.22", "input-quadratic",
     lambda r: r["linear-input"]["u"][r["linear-input"].t >= 1].min()),
    ("max |x1| over the final 10% is 1.6e-4", "1.6e-4", "input-relay",
     lambda r: np.abs(r["linear"]["x1"][r["linear"].t >= 27]).max()),
    ("(0.021 for the relay", "0.021", "input-relay", lambda r: _claim(r, "input-relay", "linear-with-relay-fails")),
    ("0.025 for the backlash", "0.025", "input-backlash",
     lambda r: _claim(r, "input-backlash", "linear-with-backlash-fails")),
    ("err over the final 10% is 0.0082", "0.0082", "vanderpol-tracking",
     lambda r: _claim(r, "vanderpol-tracking", "adaptive-converges")),
    ("(0 sliding entries)", "0", "stick-slip", lambda r: r["main"].diagnostics["sliding_entries"]),
    ("`stick`, entered 4 times", "4", "stick-slip",
     lambda r: sum(name == "stick" and new == 0 for _, name, _, new in r["main"].events)),
    ("among its 12 switches", "12", "stick-slip", lambda r: r["main"].diagnostics["events"]),
    ("with a bound of 1e8 the stop is at t = 5.08", "5.08", "input-relay",
     lambda r: _variant_run("input-relay", "relay-M1", {"solver.divergence_bound": 1e8}).t_stop),
    ("with 1e12 at t = 6.99", "6.99", "input-relay",
     lambda r: _variant_run("input-relay", "relay-M1", {"solver.divergence_bound": 1e12}).t_stop),
    ("far from -0.50", "-0.50", "input-deadzone", lambda r: r["main"]["phi"][-1]),
    ("with atol 1e-14, or max_step 0.05, the 37 switches", "37", "input-deadzone",
     lambda r: _variant_run("input-deadzone", "main", {**UNBOUNDED_STEP, "solver.atol": 1e-14}).diagnostics["events"]),
    ("with atol 1e-14, or max_step 0.05, the 37 switches", "37", "input-deadzone",
     lambda r: _variant_run("input-deadzone", "main", {"solver.rtol": 1e-6}).diagnostics["events"]),
]

#: The README's measured numbers of the scenarios beyond the paper (the same form as ASSUMPTIONS).
README_MEASURED: list[tuple[str, str, str, Callable[[dict], float]]] = [
    ("K1 drifts linearly (-1.2e-3 per s", "-1.2e-3", "drift", lambda r: _claim(r, "drift", "plain-K1-drifts")),
    ("R^2 0.9997)", "0.9997", "drift", lambda r: _claim(r, "drift", "plain-K1-drift-linear")),
    ("|K2| at 4.9 instead of 28.6", "4.9", "saturation", lambda r: _claim(r, "saturation", "hold-smaller-gains")),
    ("|K2| at 4.9 instead of 28.6", "28.6", "saturation", lambda r: _claim(r, "saturation", "plain-large-gains")),
]


@pytest.mark.parametrize("words, number, sid, how", README_MEASURED, ids=[f"{a[2]}:{a[1]}" for a in README_MEASURED])
def test_readme_numbers_of_runs_are_measured(words, number, sid, how):
    text = " ".join(README.read_text(encoding="utf-8").split())
    assert words in text, f"README.md no longer says {words!r}: update README_MEASURED"
    _assert_written(number, float(how(runs(sid))), words)


def _assert_written(number: str, value: float, words: str) -> None:
    """``value`` rounds to ``number`` as written (its decimals, or its digits in e-notation)."""
    written = float(number)
    if "e" in number.lower():  # 1.6e-4: the digits of the mantissa
        mantissa = number.lower().split("e")[0]
        tol = half_unit(mantissa) * abs(written / float(mantissa))
    else:
        tol = half_unit(number)
    assert abs(value - written) <= tol * (1 + 1e-9), f"{words!r}: measured {value:.6g}"


#: input-deadzone at rtol 1e-6 without its scenario's max_step (docs/assumptions.md, "No maximum step").
UNBOUNDED_STEP = {"solver.rtol": 1e-6, "solver.max_step": 1e9}


def _variant_run(sid: str, variant: str, overrides: dict, engine: str = "reference"):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", oa.DivergenceWarning)
        return oa.simulate(oa.load_scenario(sid).variant(variant).with_overrides(overrides), engine=engine)


def _claim(r: dict, sid: str, claim_id: str) -> float:
    scenario = oa.load_scenario(sid)
    claim = next(c for c in scenario.claims if c.id == claim_id)
    return measure(claim, r[claim.run], scenario.variant(claim.run))


@pytest.mark.parametrize("words, number, sid, how", ASSUMPTIONS, ids=[f"{a[2]}:{a[1]}" for a in ASSUMPTIONS])
def test_assumptions_numbers_are_measured(words, number, sid, how):
    text = " ".join((ROOT / "docs" / "assumptions.md").read_text(encoding="utf-8").split())
    assert words in text, f"docs/assumptions.md no longer says {words!r}: update ASSUMPTIONS"
    _assert_written(number, float(how(runs(sid))), words)


@pytest.mark.parametrize("engine", ["reference", "fast"])
def test_input_deadzone_with_long_steps_ends_far_from_the_truth(engine):
    """docs/assumptions.md: at rtol 1e-6 without its max_step, input-deadzone's long steps carry
    u across the deadzone's edge again and again, in both engines: phi ends far from the
    truth's -0.50 after more than its 37 switches (where, and after how many, depends on the
    machine's rounding: only that is checked)."""
    text = " ".join((ROOT / "docs" / "assumptions.md").read_text(encoding="utf-8").split())
    assert "at rtol 1e-6 phi ends far from -0.50, after more switches than the 37 of the truth, in both engines" in text
    run = _variant_run("input-deadzone", "main", UNBOUNDED_STEP, engine)
    assert abs(run["phi"][-1] + 0.5) > 0.1 and run.diagnostics["events"] > 37, \
        (run["phi"][-1], run.diagnostics["events"])


def test_readme_marked_numbers_are_the_timings_files():
    """The README's spans that benchmarks/readme_timings.py rewrites (``<!--rt:KEY-->``) hold the
    values of the file's table of the numbers the README quotes ("n/a" where the file has none,
    such as the test suite's time of a run without ``--suite``)."""
    table = dict(re.findall(r"^\| `(\w+)` \| ([^|]+?) \|", (ROOT / "benchmarks" / "README_TIMINGS.md")
                            .read_text(encoding="utf-8"), flags=re.M))
    marked = re.findall(r"<!--rt:(\w+)-->(.*?)<!--/rt-->", README.read_text(encoding="utf-8"))
    assert len(marked) >= 5
    assert [(k, v) for k, v in marked if table.get(k, "n/a") != v] == []
