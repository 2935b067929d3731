"""The compiled engine on the workloads W1-W4 of benchmarks/run.py, two checkouts side by side.

benchmarks/run.py compares the fast engine with its peers (numbalsoda, diffrax) in one process;
it cannot run two versions of oscadapt at once. This script answers the other question a change
of the engine raises: is it slower than before? Each child process imports one tree's ``src``
(``PYTHONPATH``), loads or compiles its integrator and loop modules in an untimed warm-up, then
times on one numba thread:

* W1: ``oa.simulate`` of hardening-spring on the fast engine (its 4001 samples);
* W2: ``oa.simulate_many(summary=True)`` of hardening-spring over 1000 values of
  ``controller.lambda3`` (logspace(0, 2));
* W3: ``oa.simulate`` of input-relay (about 7 239 switches);
* W4: ``oa.simulate`` of examples/mimo-theorem1.toml and examples/third-order-canonical.toml,
  and each one's 1000-run ``simulate_many(summary=True)`` over ``controller.lambda``.

Times are the median of ``--repeats`` calls in a child; the trees' children alternate
(``--rounds`` each) and a tree's time is the fastest of its children's medians, so a change of
the machine's load during the run hits both. On this machine a child's times are bimodal (the
same workload runs at either of two speeds, about 1.5x apart, for the whole child: where its
compiled code and data landed), so a tree needs several children for its fastest to be the fast
mode: six by default. The results go to ``benchmarks/FAST_REGRESSION.md``.

    python benchmarks/fast_regression.py --baseline ../base [--rounds 6] [--repeats 15]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from conditions import load, machine  # benchmarks/conditions.py

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

CHILD = r'''
import json, statistics, sys, time, warnings
import numba
import numpy as np
import oscadapt as oa

warnings.simplefilter("ignore")
numba.set_num_threads(1)
root, repeats = sys.argv[1], int(sys.argv[2])
lam = np.logspace(0, 2, 1000)
hardening = oa.load_scenario("hardening-spring")
relay = oa.load_scenario("input-relay")
mimo = oa.load_scenario(root + "/examples/mimo-theorem1.toml")
third = oa.load_scenario(root + "/examples/third-order-canonical.toml")
work = {
    "W1 hardening-spring, one run": lambda: oa.simulate(hardening, engine="fast"),
    "W2 hardening-spring, 1000 runs, summary": lambda: oa.simulate_many(
        hardening, {"controller.lambda3": lam}, summary=True),
    "W3 input-relay, one run": lambda: oa.simulate(relay, engine="fast"),
    "W4 mimo-theorem1, one run": lambda: oa.simulate(mimo, engine="fast"),
    "W4 mimo-theorem1, 1000 runs, summary": lambda: oa.simulate_many(
        mimo, {"controller.lambda": lam}, summary=True),
    "W4 third-order-canonical, one run": lambda: oa.simulate(third, engine="fast"),
    "W4 third-order-canonical, 1000 runs, summary": lambda: oa.simulate_many(
        third, {"controller.lambda": lam}, summary=True),
}
out = {}
for name, fn in work.items():
    result = fn()  # warm-up: loads or compiles the integrator and the loop's module
    n = repeats if "1000" not in name else max(3, repeats // 5)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    check = (float(result["r"][-1]) if hasattr(result, "data") and "r" in result.data
             else float(np.nanmean(result.err_final)) if hasattr(result, "err_final") else float("nan"))
    out[name] = {"s": statistics.median(times), "check": check}
print(json.dumps(out))
'''


def child(tree: Path, repeats: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree / "src")}
    out = subprocess.run([sys.executable, "-c", CHILD, str(tree), str(repeats)], env=env, check=True,
                         capture_output=True, text=True, cwd=tree).stdout
    return json.loads(out.strip().splitlines()[-1])


def _commit(tree: Path) -> str:
    """The tree's commit, and whether its src/ differs from it."""
    try:
        head = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(tree), "status", "--porcelain", "src"],
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"
    return f"{head} (src/ modified)" if dirty else f"{head} (src/ clean)"


def _fmt(s: float) -> str:
    return f"{s * 1e3:.3g} ms" if s < 1 else f"{s:.3g} s"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, required=True, help="the checkout to compare with")
    ap.add_argument("--rounds", type=int, default=6, help="children per tree, alternating")
    ap.add_argument("--repeats", type=int, default=15, help="timed calls per workload in a child")
    ap.add_argument("--out", type=Path, default=HERE / "FAST_REGRESSION.md")
    args = ap.parse_args(argv)
    trees = [("this checkout", ROOT), ("baseline", args.baseline.resolve())]
    load_before, started = load(), time.perf_counter()
    runs: dict[str, list[dict]] = {name: [] for name, _ in trees}
    for k in range(args.rounds):
        for name, tree in (trees if k % 2 == 0 else trees[::-1]):
            runs[name].append(child(tree, args.repeats))
    best = {name: {w: min(r[w]["s"] for r in rs) for w in rs[0]} for name, rs in runs.items()}
    lines = ["# The compiled engine, this checkout against a baseline (benchmarks/fast_regression.py)", "",
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {time.perf_counter() - started:.0f} s; "
             f"{machine()}; load average before {load_before}, after {load()}; "
             f"{args.rounds} children per tree, alternating; in each, the median of {args.repeats} calls "
             f"({max(3, args.repeats // 5)} for the 1000-run batches) after a warm-up call, one numba "
             "thread; a tree's time is its fastest child's.", "",
             f"- this checkout: `{ROOT}` at {_commit(ROOT)}",
             f"- baseline: `{args.baseline}` at {_commit(args.baseline)}", "",
             "| workload | this checkout | baseline | this / baseline | check (r(t_end) or mean err_final), this / baseline |",
             "|---|---|---|---|---|"]
    for w in best["this checkout"]:
        a, b = best["this checkout"][w], best["baseline"][w]
        ca, cb = runs["this checkout"][0][w]["check"], runs["baseline"][0][w]["check"]
        lines.append(f"| {w} | {_fmt(a)} | {_fmt(b)} | {a / b:.3f} | {ca:.10g} / {cb:.10g} |")
    args.out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
