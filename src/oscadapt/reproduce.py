"""Run every experiment of the paper, write its figures, CSVs and the claims table."""

from __future__ import annotations

import json
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .claims import ClaimResult, check_claims
from .errors import DivergenceWarning
from .output import prepare_output_dir, write_text_atomic
from .scenarios import Scenario, load_scenario, paper_ids
from .sim import Trajectory


@dataclass
class Reproduction:
    """What :func:`reproduce` produced."""

    results: list[ClaimResult] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def all_as_expected(self) -> bool:
        return all(r.as_expected for r in self.results)


def run_scenario(scenario: Scenario, engine: str = "reference") -> dict[str, Trajectory]:
    """The main run and every variant of ``scenario``, by variant name."""
    from . import simulate

    runs = {}
    for name in ["main", *scenario.variant_names]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DivergenceWarning)
            runs[name] = simulate(scenario.variant(name), engine=engine)
    return runs


def csv_name(scenario: Scenario, variant: str) -> str:
    return f"{scenario.id}.csv" if variant == "main" else f"{scenario.id}--{variant}.csv"


def figure_name(scenario: Scenario) -> str:
    return f"fig{int(scenario.data.get('figure', 0)):02d}-{scenario.id}.png"


def reproduce(out: str | Path, engine: str = "reference", ids: list[str] | None = None,
              progress: Callable[[str], None] | None = None, figures: bool = True) -> Reproduction:
    """Simulate every paper experiment (or ``ids``), write CSVs, PNGs and claims.{md,json}."""
    from .plot import plot_figure

    out_dir = prepare_output_dir(out)
    ids = ids or paper_ids()
    rep = Reproduction()
    for k, sid in enumerate(ids, start=1):
        scenario = load_scenario(sid)
        t0 = time.perf_counter()
        runs = run_scenario(scenario, engine)
        rep.seconds[sid] = time.perf_counter() - t0
        results = check_claims(scenario, runs)
        rep.results.extend(results)
        for name, traj in runs.items():
            rep.files.append(traj.to_csv(out_dir.file(csv_name(scenario, name))))
        if figures:
            rep.files.append(plot_figure(scenario, runs, out_dir.file(figure_name(scenario))))
        if progress:
            bad = sum(not r.as_expected for r in results)
            verdict = "all claims as expected" if not bad else f"{bad} claim(s) NOT as expected"
            progress(f"[{k:2d}/{len(ids)}] {sid:<22s} {len(runs)} run(s) in {rep.seconds[sid]:6.2f} s; "
                     f"{verdict}")
    rep.files.append(write_text_atomic(out_dir.file("claims.md"), claims_markdown(rep.results)))
    rep.files.append(write_text_atomic(out_dir.file("claims.json"),
                                       json.dumps([r.to_dict() for r in rep.results], indent=2) + "\n"))
    return rep


def _fmt(x: float) -> str:
    return f"{x:.4g}" if abs(x) != float("inf") else ("inf" if x > 0 else "-inf")


def claims_markdown(results: list[ClaimResult]) -> str:
    """The claims table: the paper's words, the number measured, the check and the verdict."""
    beyond = any(r.scenario not in paper_ids() for r in results)
    title = ("Claims of Hong & Bernstein (2001) and of the scenarios beyond the paper" if beyond
             else "Claims of Hong & Bernstein (2001)")
    lines = [f"# {title}, checked by simulation", "",
             "| scenario | run | the paper says | measured | check | holds | expected | verdict |",
             "|---|---|---|---|---|---|---|---|"]
    for r in results:
        c = r.claim
        verdict = "as expected" if r.as_expected else "**NOT as expected**"
        says = c.says.replace("|", "\\|")
        lines.append(f"| {r.scenario} | {c.run} | {says} | {_fmt(r.measured)} | {c.measure} {c.op} "
                     f"{c.threshold:g} | {'yes' if r.holds else 'no'} | {'yes' if c.expect else 'no'} | {verdict} |")
    notes = [r for r in results if not r.claim.expect]
    if notes:
        lines += ["", "## Claims expected not to reproduce", ""]
        lines += [f"- **{r.scenario}, {r.claim.id}**: {r.claim.reason}" for r in notes]
    n_ok = sum(r.as_expected for r in results)
    lines += ["", f"{n_ok} of {len(results)} claims have the expected verdict.", ""]
    return "\n".join(lines)
