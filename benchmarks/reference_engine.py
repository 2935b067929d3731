"""The reference engine's cost per right-hand-side evaluation, against a plain numpy one.

For input-relay (Fig. 14: 7239 switches located exactly in 30 s), each child process measures,
in the same process and alternating rounds:

* the reference engine's run time divided by its number of field evaluations (``nfev``): what
  each evaluation costs once every overhead of the engine (event location, excursion checks,
  sampling, restarts) is spread over them;
* a plain numpy right-hand side of the same closed loop, written out by hand below (linear
  spring and damping, relay with hysteresis on the input, the adaptive law (22)-(24)), timed
  with ``timeit``;
* what a user writes with scipy alone: ``solve_ivp`` on that plain right-hand side with the
  relay's band edge as a terminal event, restarted in the other mode at each switch (the same
  method, tolerances and samples): its run time, its evaluations and its cost per evaluation,
  the peer the engine's end-to-end time is compared with.

And for W1 (hardening-spring, one run with its 4001 samples, as benchmarks/run.py defines
it), the reference engine's end-to-end run against ``solve_ivp`` on the plain right-hand side of
``peers.py`` (per segment, the same method and tolerances): once with the same samples
(``t_eval``), the same work, and once without them (the final state only), each with its error
against ``peers.reference_solution`` (DOP853 at rtol 1e-12).

All are CPU times of the process (``time.process_time``): on a shared machine they are less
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
from scipy.integrate import solve_ivp
import oscadapt as oa
from oscadapt.sim.reference import simulate_reference

warnings.simplefilter("ignore")
sc = oa.load_scenario("input-relay")
schedule = sc.schedule()
opts = schedule.options
plant = sc.data["plant"]
ctrl = sc.data["controller"]
c, k, b = plant["damping"]["c"], plant["stiffness"]["k"], plant["b"]
M, delta = plant["input"]["M"], plant["input"]["delta"]
p, l1, l2, l3 = ctrl["p"], ctrl["lambda1"], ctrl["lambda2"], ctrl["lambda3"]
y0 = schedule.y0()
t_end = schedule.t_end
t_samples = schedule.sample_times()


def plain(t, y, mode=1):
    # the same loop as a plain numpy right-hand side (x = [r, r'], r_des = 0; the relay's
    # output M mode)
    x1, x2, k1, k2, phi = y
    s = p * x1 + x2
    return np.array([x2, b * M * mode - c * x2 - k * x1, -s * l1 * x1, -s * l2 * x2, -l3 * s])


def by_hand():
    # what a user writes with scipy alone: solve_ivp with the relay's band edge as a terminal
    # event, restarted in the other mode at each switch, samples by t_eval
    t, y = 0.0, y0.copy()
    u = y[2] * y[0] + y[3] * y[1] + y[4]
    mode = 1 if u > delta else (-1 if u < -delta else (1 if u >= 0 else -1))
    nfev, switches, r_end, k1_end = 0, 0, float("nan"), float("nan")
    while True:
        def field(t, y, mode=mode):
            return plain(t, y, mode)

        def edge(t, y, mode=mode):
            u = y[2] * y[0] + y[3] * y[1] + y[4]
            return u + delta if mode > 0 else u - delta
        edge.terminal, edge.direction = True, -mode
        sol = solve_ivp(field, (t, t_end), y, method=opts.method, rtol=opts.rtol, atol=opts.atol,
                        max_step=opts.max_step, events=edge,
                        t_eval=t_samples[(t_samples >= t) & (t_samples <= t_end)])
        nfev += sol.nfev
        if np.size(sol.y):
            r_end, k1_end = float(sol.y[0][-1]), float(sol.y[2][-1])
        if sol.status != 1:
            return nfev, switches, r_end, k1_end
        t, y, mode, switches = float(sol.t_events[0][0]), sol.y_events[0][0], -mode, switches + 1


sys.path.insert(0, sys.argv[2])  # benchmarks/: peers.py
import peers

w1 = oa.load_scenario("hardening-spring").schedule()
w1_segs, w1_y0, w1_t = peers.hardening_segments()
w1_exact = peers.reference_solution(w1_segs, w1_y0, w1_t)


def w1_by_hand(samples):
    # solve_ivp per segment on the plain right-hand side: the samples by t_eval, or none
    y, rows, nfev = w1_y0.copy(), [], 0
    for seg in w1_segs:
        inside = w1_t[(w1_t >= seg["t0"]) & (w1_t <= seg["t1"])] if samples else None
        sol = solve_ivp(peers.plain_rhs, (seg["t0"], seg["t1"]), y, method=w1.options.method,
                        rtol=w1.options.rtol, atol=w1.options.atol, max_step=w1.options.max_step,
                        t_eval=inside, args=(seg,))
        nfev += sol.nfev
        y = sol.y[:, -1]
        rows.append(sol.y.T[:-1] if samples and seg is not w1_segs[-1] else sol.y.T)
    return nfev, (np.concatenate(rows) if samples else y)


rounds = int(sys.argv[1])
runs, plains, hands, w1_runs, w1_hands, w1_finals = [], [], [], [], [], []
for _ in range(rounds):
    t0 = time.process_time()
    traj = simulate_reference(schedule)
    runs.append(time.process_time() - t0)
    t0 = time.process_time()
    hand = by_hand()
    hands.append(time.process_time() - t0)
    n = 20000
    plains.append(min(timeit.repeat(lambda: plain(0.3, y0), number=n, repeat=5,
                                    timer=time.process_time)) / n)
    t0 = time.process_time()
    w1_traj = simulate_reference(w1)
    w1_runs.append(time.process_time() - t0)
    t0 = time.process_time()
    w1_hand = w1_by_hand(True)
    w1_hands.append(time.process_time() - t0)
    t0 = time.process_time()
    w1_final = w1_by_hand(False)
    w1_finals.append(time.process_time() - t0)
d = traj.diagnostics
w1_states = np.column_stack([w1_traj[name] for name in ("r", "rdot", "K1", "K2", "phi")])
print(json.dumps({"run_s": min(runs), "nfev": d["nfev"], "steps": d["steps"],
                  "events": d["events"], "plain_s": min(plains), "status": traj.status,
                  "hand_s": min(hands), "hand_nfev": hand[0], "hand_switches": hand[1],
                  "hand_r_end": hand[2], "hand_K1_end": hand[3],
                  "r_end": float(traj["r"][-1]), "K1_end": float(traj["K1"][-1]),
                  "w1_s": min(w1_runs), "w1_nfev": w1_traj.diagnostics["nfev"],
                  "w1_samples": int(w1_traj.t.size),
                  "w1_err": float(abs(w1_states[-1, 0] - w1_exact[-1, 0])),
                  "w1_err_max": float(np.max(np.abs(w1_states - w1_exact))),
                  "w1_hand_s": min(w1_hands), "w1_hand_nfev": w1_hand[0],
                  "w1_hand_samples": int(len(w1_hand[1])),
                  "w1_hand_err": float(abs(w1_hand[1][-1, 0] - w1_exact[-1, 0])),
                  "w1_hand_err_max": float(np.max(np.abs(w1_hand[1] - w1_exact))),
                  "w1_final_s": min(w1_finals), "w1_final_nfev": w1_final[0],
                  "w1_final_err": float(abs(w1_final[1][0] - w1_exact[-1, 0]))}))
'''


def child(src: Path, rounds: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src)}
    out = subprocess.run([sys.executable, "-c", CHILD, str(rounds), str(HERE)], env=env, check=True,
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
    hand_per = here["hand_s"] / here["hand_nfev"]
    lines += ["", "What a user writes with scipy alone, in the same child: `solve_ivp` (same method and "
                  "tolerances, the samples by `t_eval`) on the plain right-hand side, the relay's band edge "
                  "a terminal event, restarted in the other mode at each switch:", "",
                  "| | run | nfev | switches | per evaluation | ratio | r(30) | K1(30) |",
                  "|---|---|---|---|---|---|---|---|",
                  f"| solve_ivp by hand | {here['hand_s']:.2f} s | {here['hand_nfev']} | {here['hand_switches']} | "
                  f"{hand_per * 1e6:.1f} us | {hand_per / here['plain_s']:.1f}x | {here['hand_r_end']:.6g} | "
                  f"{here['hand_K1_end']:.9g} |",
                  f"| reference engine | {here['run_s']:.2f} s | {here['nfev']} | {here['events']} | "
                  f"{here['run_s'] / here['nfev'] * 1e6:.1f} us | {here['ratio']:.1f}x | {here['r_end']:.6g} | "
                  f"{here['K1_end']:.9g} |", "",
              f"Reference engine / solve_ivp by hand, end to end: {here['run_s'] / here['hand_s']:.2f}. "
              "The engine runs the declared parts as Python, checks every step for a crossing and return "
              "of the band edge inside it and takes its samples from the dense output; solve_ivp by hand "
              "does none of that and starts each restart with a new solver and an initial-step search "
              f"({here['hand_nfev'] / here['nfev']:.2f} times the evaluations)."]
    lines += ["", "W1 (hardening-spring, one run with its 4001 samples), in the same child: the reference "
                  "engine against `solve_ivp` on the plain right-hand side of `peers.py`, per segment, "
                  f"{here['w1_hand_samples']} samples by `t_eval` (the same work) or none; errors in r "
                  "against DOP853 at rtol 1e-12:", "",
              "| | run | nfev | samples | error at t = 40 | max error over the samples | reference engine / this |",
              "|---|---|---|---|---|---|---|",
              f"| reference engine | {here['w1_s'] * 1e3:.1f} ms | {here['w1_nfev']} | {here['w1_samples']} | "
              f"{here['w1_err']:.1e} | {here['w1_err_max']:.1e} | |",
              f"| solve_ivp, the samples by t_eval | {here['w1_hand_s'] * 1e3:.1f} ms | {here['w1_hand_nfev']} | "
              f"{here['w1_hand_samples']} | {here['w1_hand_err']:.1e} | {here['w1_hand_err_max']:.1e} | "
              f"{here['w1_s'] / here['w1_hand_s']:.2f}x |",
              f"| solve_ivp, the final state only | {here['w1_final_s'] * 1e3:.1f} ms | {here['w1_final_nfev']} | "
              f"1 | {here['w1_final_err']:.1e} | | {here['w1_s'] / here['w1_final_s']:.2f}x |"]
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
