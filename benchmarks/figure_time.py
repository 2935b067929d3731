"""CPU time of drawing the figures of ``oscadapt reproduce --all``: this tree's plot.py against
the plot.py of a git revision (default: main), in one process on the same runs; then the CPU
time of building the HTML report of the same runs (``--report``) and the page's size.

    PYTHONPATH=src python benchmarks/figure_time.py [--base REV] [--repeat N]

The runs are simulated once (fast engine); each figure is then drawn ``--repeat`` times by
each version, alternating, and the process CPU time (``time.process_time``) of the best
repetition per figure is summed. Prints one line per figure and the totals.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import time
import types
from pathlib import Path

from conditions import load, machine

import oscadapt
from oscadapt.claims import check_claims
from oscadapt.report import Section, _plotly_js, render
from oscadapt.reproduce import run_scenario
from oscadapt.scenarios import all_ids, load_scenario


def _baseline(rev: str) -> types.ModuleType:
    """plot.py of ``rev``, imported as a submodule of this oscadapt (its relative imports)."""
    root = Path(__file__).resolve().parent.parent
    source = subprocess.run(["git", "show", f"{rev}:src/oscadapt/plot.py"], cwd=root, check=True,
                            capture_output=True, text=True).stdout
    spec = importlib.util.spec_from_loader("oscadapt._plot_baseline", loader=None)
    module = importlib.util.module_from_spec(spec)
    module.__package__ = "oscadapt"
    sys.modules[spec.name] = module
    exec(compile(source, f"{rev}:plot.py", "exec"), module.__dict__)
    return module


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", default="main", help="git revision of the baseline plot.py")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    from oscadapt import plot as current

    base = _baseline(args.base)
    print(f"# machine: {machine()}; load {load()}; oscadapt {oscadapt.__version__}")
    totals = {"base": 0.0, "this": 0.0}
    sections, section_cpu = [], 0.0
    for sid in all_ids():
        scenario = load_scenario(sid)
        runs = run_scenario(scenario, "fast")
        best = {"base": float("inf"), "this": float("inf")}
        for _ in range(args.repeat):
            for name, module in (("base", base), ("this", current)):
                t0 = time.process_time()
                module.figure_png(scenario, runs)
                best[name] = min(best[name], time.process_time() - t0)
        for name in totals:
            totals[name] += best[name]
        t0 = time.process_time()
        sections.append(Section.of(scenario, runs, check_claims(scenario, runs), 0.0))
        section_cpu += time.process_time() - t0
        print(f"{sid:<26s} {args.base}: {best['base']:.3f} s CPU   this tree: {best['this']:.3f} s CPU")
    print(f"total ({len(all_ids())} figures, best of {args.repeat}): {args.base}: {totals['base']:.2f} s CPU; "
          f"this tree: {totals['this']:.2f} s CPU")
    t0 = time.process_time()
    page = render(sections, command="benchmarks/figure_time.py")
    render_cpu = time.process_time() - t0
    print(f"report of the {len(sections)} experiments: sections {section_cpu:.2f} s CPU, page {render_cpu:.2f} s "
          f"CPU; {len(page.encode()) / 1e6:.1f} MB, of which plotly.js {len(_plotly_js().encode()) / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
