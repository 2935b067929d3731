"""Run every experiment of the paper, write its figures, CSVs and the claims table."""

from __future__ import annotations

import gc
import json
import multiprocessing
import os
import signal
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

from .claims import ClaimResult, check_claims
from .errors import DivergenceWarning, check_integer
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


@dataclass
class _Experiment:
    """One experiment, simulated and checked (in worker processes or here)."""

    scenario: Scenario
    runs: dict[str, Trajectory]
    results: list[ClaimResult]
    seconds: float
    png: bytes | None


def _run(sid: str, variant: str, engine: str) -> tuple[Trajectory, float]:
    """One run of one experiment and its time (a worker's task)."""
    from . import simulate

    scenario = load_scenario(sid)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DivergenceWarning)
        traj = simulate(scenario.variant(variant), engine=engine)
    return traj, time.perf_counter() - t0


def _figure(sid: str, runs: dict[str, Trajectory]) -> bytes:
    """One experiment's figure (a worker's task)."""
    from .plot import figure_png

    return figure_png(load_scenario(sid), runs)


def _finish(scenario: Scenario, runs: dict[str, Trajectory], seconds: float, png) -> _Experiment:
    """The experiment with its claims checked and its figure (when asked) drawn."""
    return _Experiment(scenario, runs, check_claims(scenario, runs), seconds,
                       png.get() if png is not None else None)


def _ignore_interrupts() -> None:
    """Workers leave Ctrl-C to the process that started them, which stops them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def available_cores() -> int:
    """The processor cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


class _Here:
    """Runs a task at once, in this process (``jobs`` = 1), with a pool's ``apply_async``."""

    class _Done:
        def __init__(self, value):
            self._value = value

        def get(self):
            return self._value

    def apply_async(self, fn, args=()):
        return self._Done(fn(*args))


def _compile_ahead(tasks: list[tuple[str, str]], first: tuple[str, str]) -> None:
    """Compile the loop structures of ``tasks``, each once, but not that of ``first`` nor those
    in the cache already: the work of a process forked while this one's first run compiles the
    integrator, so that the workers later load the structures from the cache. A task whose
    loop cannot be compiled is left to its run, which says why. It stops when the process that
    forked it is gone."""
    _ignore_interrupts()
    warnings.simplefilter("ignore")
    parent = os.getppid()
    from .sim.fast import codegen

    def structure(task: tuple[str, str]):
        return codegen.compiled(load_scenario(task[0]).variant(task[1]).schedule().segments[0].loop)

    done = set()
    for k, task in enumerate([first, *tasks]):
        if os.getppid() != parent:
            return
        try:
            code = structure(task)
            name = codegen.key(code)
            if name not in done:
                done.add(name)
                if k > 0 and not codegen.in_cache(code):
                    codegen.module(code)
        except Exception:  # noqa: BLE001 -- its run raises it again, with its message
            continue


def _experiments(ids: list[str], engine: str, figures: bool, jobs: int) -> Iterator[_Experiment]:
    """The experiments in the order of ``ids``, each run of each a task of its own: with
    ``jobs`` > 1 they are spread over that many worker processes (one long experiment's
    variants run side by side), and each figure is drawn by a worker as soon as its runs are
    in. With the fast engine the first run is made in this process before the workers start (it
    compiles or loads the integrator, which the forked workers then share); a Ctrl-C here stops
    the workers. Meanwhile a process of its own compiles the other runs' loop structures on
    another core (:func:`_compile_ahead`)."""
    scenarios = [load_scenario(sid) for sid in ids]
    tasks = [(sc.id, v) for sc in scenarios for v in ["main", *sc.variant_names]]
    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("fork" if "fork" in methods else None)
    ahead = None
    if engine == "fast" and jobs > 1 and len(tasks) > 2 and "fork" in methods:
        ahead = context.Process(target=_compile_ahead, args=(tasks[1:], tasks[0]), daemon=True)
        ahead.start()
    pool = None
    try:
        pending = {tasks[0]: _Here._Done(_run(*tasks[0], engine))} if engine == "fast" else {}
        if jobs > 1 and len(tasks) - len(pending) > 1:
            # the workers' garbage collector leaves alone what they inherit (the imported
            # libraries: a full collection walks them all, about 0.1 s each time); this
            # process's collector takes its objects back at once
            gc.freeze()
            try:
                pool = context.Pool(min(jobs, len(tasks) - len(pending)), initializer=_ignore_interrupts)
            finally:
                gc.unfreeze()
        runner = pool if pool is not None else _Here()
        pending.update({task: runner.apply_async(_run, (*task, engine))
                        for task in tasks if task not in pending})
        ready = None  # the previous experiment, waiting for its figure
        for sc in scenarios:  # each experiment's runs in; its figure goes to the workers
            got = {v: pending.pop((sc.id, v)).get() for v in ["main", *sc.variant_names]}
            runs = {v: traj for v, (traj, _) in got.items()}
            png = runner.apply_async(_figure, (sc.id, runs)) if figures else None
            if ready is not None:
                yield _finish(*ready)
            ready = (sc, runs, sum(s for _, s in got.values()), png)
        yield _finish(*ready)
        if pool is not None:
            pool.close()
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()
        if ahead is not None:
            ahead.terminate()
            ahead.join()


def reproduce(out: str | Path, engine: str = "reference", ids: list[str] | None = None,
              progress: Callable[[str], None] | None = None, figures: bool = True,
              jobs: int | None = None, report: bool = False, command: str = "") -> Reproduction:
    """Simulate every paper experiment (or ``ids``), write CSVs, PNGs and claims.{md,json}, and
    with ``report`` the HTML report ``index.html`` (:mod:`oscadapt.report`; ``command`` is
    the command line it shows).

    The experiments run in ``jobs`` worker processes (default: one per available core); only
    this process writes into ``out``, each file whole or not at all.
    """
    from .plot import write_png
    from .report import Section, check_page, write_report

    if report:
        check_page(out)  # a page oscadapt did not write is refused before anything runs
    out_dir = prepare_output_dir(out)
    sections = []
    ids = ids or paper_ids()
    jobs = available_cores() if jobs is None else check_integer("jobs", jobs, minimum=1)
    rep = Reproduction()
    for k, done in enumerate(_experiments(ids, engine, figures, jobs), start=1):
        scenario, runs, results = done.scenario, done.runs, done.results
        rep.seconds[scenario.id] = done.seconds
        rep.results.extend(results)
        for name, traj in runs.items():
            rep.files.append(traj.to_csv(out_dir.file(csv_name(scenario, name))))
        if done.png is not None:
            rep.files.append(write_png(done.png, out_dir.file(figure_name(scenario))))
        if report:
            sections.append(Section.of(scenario, runs, results, done.seconds,
                                       figure_name(scenario) if done.png is not None else None))
        if progress:
            bad = sum(not r.as_expected for r in results)
            verdict = "all claims as expected" if not bad else f"{bad} claim(s) NOT as expected"
            progress(f"[{k:2d}/{len(ids)}] {scenario.id:<22s} {len(runs)} run(s) in {done.seconds:6.2f} s; "
                     f"{verdict}")
    rep.files.append(write_text_atomic(out_dir.file("claims.md"), claims_markdown(rep.results)))
    rep.files.append(write_text_atomic(out_dir.file("claims.json"),
                                       json.dumps([r.to_dict() for r in rep.results], indent=2) + "\n"))
    if report:
        rep.files.append(write_report(out_dir, sections, command=command))
    return rep


def _fmt(x: float) -> str:
    return f"{x:.4g}" if abs(x) != float("inf") else ("inf" if x > 0 else "-inf")


def claims_markdown(results: list[ClaimResult]) -> str:
    """The claims table: the paper's words, the number measured, the check and the verdict."""
    paper = set(paper_ids())
    beyond = any(r.scenario not in paper for r in results)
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
