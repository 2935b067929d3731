"""The reference engine's cost per right-hand-side evaluation, against a plain numpy one.

For input-relay (Fig. 14: 7239 switches located exactly in 30 s), each child process measures,
in the same process and alternating rounds:

* the reference engine's run time divided by its number of field evaluations (``nfev``): what
  each evaluation costs once every overhead of the engine (event location, excursion checks,
  sampling, restarts) is spread over them;
* a plain numpy right-hand side of the same closed loop, written out by hand below (linear
  spring and damping, relay with hysteresis on the input, the adaptive law (22)-(24)), timed
  with ``timeit``;
* scipy's own floor: what a new DOP853, one step, its dense output and Brent's evaluations of
  it cost on the plain right-hand side, once per restart of the run (the engine restarts at
  every switch): no engine that drives scipy's integrator through these switches can cost less
  per evaluation.

Both are CPU times of the process (``time.process_time``): on a shared machine they are less
disturbed by other processes than wall time.

Their ratio does not depend on how fast the machine is at that hour. With ``--baseline DIR``
the same child runs on another checkout's ``src`` too (alternating with this one), so that
main and a branch are measured side by side. The results go to
``benchmarks/REFERENCE_RESULTS.md``.

    python benchmarks/reference_engine.py [--baseline ../base] [--rounds 3]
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
import json, sys, time, timeit, warnings
import numpy as np
from scipy.integrate import DOP853
import oscadapt as oa
from oscadapt.sim.reference import simulate_reference

warnings.simplefilter("ignore")
sc = oa.load_scenario("input-relay")
schedule = sc.schedule()
plant = sc.data["plant"]
ctrl = sc.data["controller"]
c, k, b = plant["damping"]["c"], plant["stiffness"]["k"], plant["b"]
M, delta = plant["input"]["M"], plant["input"]["delta"]
p, l1, l2, l3 = ctrl["p"], ctrl["lambda1"], ctrl["lambda2"], ctrl["lambda3"]
relay = [M]  # the relay's memory: its output, +M or -M


def plain(t, y):
    """The same loop as a plain numpy right-hand side (x = [r, r'], r_des = 0)."""
    x1, x2, k1, k2, phi = y
    u = k1 * x1 + k2 * x2 + phi
    s = p * x1 + x2
    return np.array([x2, (b * relay[0] - c * x2 - k * x1),
                     -s * l1 * x1, -s * l2 * x2, -l3 * s])


y0 = schedule.y0()


def scipy_piece():
    """What scipy alone does for one switch of this run, on the plain right-hand side: a new
    DOP853 from the switch, its one step, its dense output and the 6 dense-output evaluations of
    Brent's method (the engine's average per switch)."""
    solver = DOP853(plain, 0.0, y0, 30.0, rtol=1e-8, atol=1e-10, first_step=4e-3)
    solver.step()
    dense = solver.dense_output()
    for k in range(6):
        dense(solver.t * (k + 1) / 8)


rounds = int(sys.argv[1])
runs, plains, pieces = [], [], []
for _ in range(rounds):
    t0 = time.process_time()
    traj = simulate_reference(schedule)
    runs.append(time.process_time() - t0)
    n = 20000
    plains.append(min(timeit.repeat(lambda: plain(0.3, y0), number=n, repeat=5,
                                    timer=time.process_time)) / n)
    pieces.append(min(timeit.repeat(scipy_piece, number=500, repeat=3, timer=time.process_time)) / 500)
d = traj.diagnostics
print(json.dumps({"run_s": min(runs), "nfev": d["nfev"], "steps": d["steps"],
                  "events": d["events"], "plain_s": min(plains), "status": traj.status,
                  "piece_s": min(pieces), "restarts": d.get("restarts", 0),
                  "r_end": float(traj["r"][-1]), "K1_end": float(traj["K1"][-1])}))
'''


def child(src: Path, rounds: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src)}
    out = subprocess.run([sys.executable, "-c", CHILD, str(rounds)], env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def _commit(tree: Path) -> str:
    try:
        return subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, help="another checkout to measure side by side")
    ap.add_argument("--rounds", type=int, default=3, help="runs per child (the fastest is kept)")
    ap.add_argument("--repeats", type=int, default=2, help="children per tree, alternating")
    ap.add_argument("--out", type=Path, default=HERE / "REFERENCE_RESULTS.md")
    args = ap.parse_args(argv)
    trees = [("this checkout", ROOT)]
    if args.baseline is not None:
        trees.append(("baseline", args.baseline.resolve()))
    load_before = load()
    results: dict[str, list[dict]] = {name: [] for name, _ in trees}
    for _ in range(args.repeats):
        for name, tree in trees:
            results[name].append(child(tree / "src", args.rounds))
    lines = ["# The reference engine's cost per field evaluation (benchmarks/reference_engine.py)", "",
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; {machine()}; "
             f"load average before {load_before}, after {load()}; "
             f"{args.repeats} children per tree, alternating, {args.rounds} runs each (fastest kept).", "",
             "input-relay (Fig. 14), reference engine: run time / nfev against a plain numpy right-hand "
             "side of the same loop, both measured in the same process.", "",
             "| tree | commit | run | nfev | steps | events | per evaluation | plain numpy RHS | ratio |",
             "|---|---|---|---|---|---|---|---|---|"]
    summary = {}
    for name, tree in trees:
        best = min(results[name], key=lambda r: r["run_s"] / r["plain_s"])
        per = best["run_s"] / best["nfev"]
        ratio = per / best["plain_s"]
        summary[name] = best | {"ratio": ratio}
        lines.append(f"| {name} | {_commit(tree)} | {best['run_s']:.2f} s | {best['nfev']} | {best['steps']} | "
                     f"{best['events']} | {per * 1e6:.1f} us | {best['plain_s'] * 1e6:.2f} us | {ratio:.1f}x |")
    here = summary["this checkout"]
    floor = here["piece_s"] * here["restarts"] / here["nfev"]
    lines += ["", f"scipy's own floor on this run: a new DOP853 at each of its {here['restarts']} restarts, "
                  f"one step, its dense output and 6 evaluations of it for Brent's method, on the plain "
                  f"right-hand side, cost {here['piece_s'] * 1e6:.0f} us each: {floor * 1e6:.1f} us per "
                  f"evaluation, {floor / here['plain_s']:.1f}x the plain right-hand side, before any "
                  "guard, switch, sample or model of the engine's own."]
    if args.baseline is not None:
        a, b = summary["this checkout"], summary["baseline"]
        lines += ["", f"Run time, this checkout / baseline: {a['run_s'] / b['run_s']:.2f} "
                      f"(ratio per evaluation {a['ratio']:.1f}x against {b['ratio']:.1f}x). "
                      f"r(30): {a['r_end']:.12g} and {b['r_end']:.12g}; K1(30): {a['K1_end']:.12g} and "
                      f"{b['K1_end']:.12g}."]
    args.out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
