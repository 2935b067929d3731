"""Benchmarks of the fast engine against scipy, python-control, the reference engine and C.

Run ``python benchmarks/run.py`` (with ``src`` on PYTHONPATH or oscadapt installed); it writes
``benchmarks/RESULTS.md``. Every ratio compares timings taken in this one process (the compile
and N = 100 000 measurements run in child processes, to measure a cold cache and peak memory).

Workloads (issue 4): (a) one run of hardening-spring (Fig. 1); (b) N = 1000 runs of it sweeping
lambda3 over logspace(0, 2); (c) the event-heavy input-relay scenario; (d) a summary batch of
N = 100 000; (e) the stiff stick-slip loop, implicit (Rodas4) and explicit (DP5) paths. Errors are |r(40) - r_true(40)| against DOP853 at rtol 1e-12 on a plain right-hand
side. The plain baselines (solve_ivp, python-control, C) read their parameters from the
scenario's schedule, split at its segment boundaries.
"""

from __future__ import annotations

import ctypes
import datetime
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy
from scipy.integrate import solve_ivp

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "src"))

import numba  # noqa: E402

import oscadapt as oa  # noqa: E402
from oscadapt.sim.fast import simulate_fast, simulate_many  # noqa: E402

SCENARIO = "hardening-spring"
N_BATCH = 1000
N_BIG = 100_000
DT_C = 1e-3
#: Runs of the slow loops actually timed for the N = 1000 batch (the rest extrapolated).
N_SLOW_SAMPLE = {"solve_ivp RK45": 40, "oscadapt reference": 20}


# -- the closed loop as plain code ----------------------------------------------------------
SEGMENT_FIELDS = ("t0", "t1", "mass", "b", "c", "k1", "k3", "rdes", "m0", "m1", "g00", "g01",
                  "g10", "g11", "lam")


class CSegment(ctypes.Structure):
    _fields_ = [(name, ctypes.c_double) for name in SEGMENT_FIELDS]


#: The accuracy the issue's speed targets are stated at: |r(40) - r_true(40)|.
ERROR_TARGET = 1e-7


def segments(scenario) -> list[dict]:
    """The parameters of each segment of the hardening-spring schedule."""
    out = []
    for seg in scenario.schedule().segments:
        plant, ctrl = seg.loop.plant, seg.loop.controller
        (g00, g01), (g10, g11) = ctrl.gain
        out.append(dict(t0=seg.t_start, t1=seg.t_end, mass=plant.mass, b=plant.b,
                        c=plant.damping.c, k1=plant.stiffness.k1, k3=plant.stiffness.k3,
                        rdes=seg.loop.command.value, m0=ctrl.m[0], m1=ctrl.m[1], g00=g00, g01=g01,
                        g10=g10, g11=g11, lam=ctrl.lam))
    return out


def plain_rhs(t, y, p):
    x1 = y[0] - p["rdes"]
    x2 = y[1]
    u = y[4] + y[2] * x1 + y[3] * x2
    s = p["m0"] * x1 + p["m1"] * x2
    return [y[1], (p["b"] * u - p["c"] * y[1] - p["k1"] * y[0] - p["k3"] * y[0] ** 3) / p["mass"],
            -s * (p["g00"] * x1 + p["g01"] * x2), -s * (p["g10"] * x1 + p["g11"] * x2), -p["lam"] * s]


def solve_plain(segs, y0, method, rtol, atol, lam=None):
    """solve_ivp on each segment with the plain right-hand side: (y(t_end), steps)."""
    y, steps = np.array(y0, dtype=float), 0
    for p in segs:
        p = dict(p, lam=p["lam"] if lam is None else lam)
        sol = solve_ivp(plain_rhs, (p["t0"], p["t1"]), y, method=method, rtol=rtol, atol=atol, args=(p,))
        y, steps = sol.y[:, -1], steps + sol.t.size - 1
    return y, steps


def control_run(segs, y0):
    """python-control input_output_response of one nlsys per segment: (y(t_end), samples)."""
    import control as ct

    def update(t, x, u, params):
        return np.array(plain_rhs(t, x, params))

    sys_ = ct.nlsys(update, None, states=5, inputs=0, outputs=5, name="fig1")
    y, n = np.array(y0, dtype=float), 0
    for p in segs:
        t = np.linspace(p["t0"], p["t1"], int(round((p["t1"] - p["t0"]) / 0.01)) + 1)
        resp = ct.input_output_response(sys_, t, 0, y, params=p, solve_ivp_method="RK45",
                                        solve_ivp_kwargs={"rtol": 1e-8, "atol": 1e-10})
        y, n = resp.states[:, -1], n + t.size
    return y, n


def build_c(workdir: Path):
    lib = workdir / "librk4.so"
    cmd = ["gcc", "-O3", "-march=native", "-shared", "-fPIC", str(HERE / "rk4.c"), "-o", str(lib), "-lm"]
    subprocess.run(cmd, check=True)
    so = ctypes.CDLL(str(lib))
    dbl_p = ctypes.POINTER(ctypes.c_double)
    so.rk4_scalar.restype = ctypes.c_long
    so.rk4_scalar.argtypes = [ctypes.POINTER(CSegment), ctypes.c_int, ctypes.c_double, ctypes.c_double, dbl_p]
    so.rk4_block16.restype = None
    so.rk4_block16.argtypes = [ctypes.POINTER(CSegment), ctypes.c_int, ctypes.c_double, dbl_p, dbl_p, ctypes.c_long]
    return so, " ".join(cmd[:4])


def c_segments(segs):
    arr = (CSegment * len(segs))()
    for k, p in enumerate(segs):
        for name in SEGMENT_FIELDS:
            setattr(arr[k], name, p[name])
    return arr


def as_ptr(a: np.ndarray):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


# -- timing ----------------------------------------------------------------------------------
def median_time(fn, repeats: int) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), result


def child(args: list[str], env: dict | None = None) -> dict:
    out = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True,
                         env={**os.environ, **(env or {})}, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def child_first_call() -> None:
    t0 = time.perf_counter()
    sched = oa.load_scenario(SCENARIO).schedule()
    t1 = time.perf_counter()
    simulate_fast(sched)
    print(json.dumps({"first_call_s": time.perf_counter() - t1, "load_s": t1 - t0}))


def child_big() -> None:
    sc = oa.load_scenario(SCENARIO)
    lam = np.logspace(0, 2, N_BIG)
    simulate_many(sc, {"controller.lambda3": lam[:2]}, summary=True)  # load the kernel
    t0 = time.perf_counter()
    s = simulate_many(sc, {"controller.lambda3": lam}, summary=True)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    print(json.dumps({"wall_s": wall, "peak_gib": peak, "threads": numba.get_num_threads(),
                      "converged": int(np.sum(s.err_final < 0.01)), "diverged": int(s.diverged.sum())}))


# -- the benchmarks --------------------------------------------------------------------------
def main() -> None:
    rows_a, rows_b, notes = [], [], []
    sc = oa.load_scenario(SCENARIO)
    sched = sc.schedule()
    segs = segments(sc)
    y0 = sched.y0()
    truth, _ = solve_plain(segs, y0, "DOP853", 1e-12, 1e-14)

    print("compile / cache ...", flush=True)
    with tempfile.TemporaryDirectory() as cache:
        cold = child(["--first-call"], {"NUMBA_CACHE_DIR": cache})
        warm = child(["--first-call"], {"NUMBA_CACHE_DIR": cache})
    simulate_fast(sched)

    print("(a) one run ...", flush=True)
    t_fast, tr = median_time(lambda: simulate_fast(sched), 200)
    rows_a.append(("oscadapt fast (DP5, rtol 1e-8, the scenario's max_step 0.05)", t_fast,
                   tr.diagnostics["steps"], abs(tr["r"][-1] - truth[0])))
    free = sc.with_overrides({"solver.max_step": 1e9}).schedule()
    t_free, tr = median_time(lambda: simulate_fast(free), 200)
    rows_a.append(("oscadapt fast (DP5, rtol 1e-8, no max_step: solve_ivp's settings)", t_free,
                   tr.diagnostics["steps"], abs(tr["r"][-1] - truth[0])))
    # the targets are stated at error <= 1e-7 at t = 40: the loosest tolerance that meets it
    for rtol_target in (1e-4, 1e-5, 1e-6, 1e-7):
        target_sched = sc.with_overrides({"solver.max_step": 1e9, "solver.rtol": rtol_target,
                                          "solver.atol": rtol_target * 1e-2}).schedule()
        if abs(simulate_fast(target_sched)["r"][-1] - truth[0]) <= ERROR_TARGET:
            break
    t_target, tr = median_time(lambda: simulate_fast(target_sched), 200)
    rows_a.append((f"oscadapt fast (DP5, rtol {rtol_target:g}: the loosest with error <= {ERROR_TARGET:g})",
                   t_target, tr.diagnostics["steps"], abs(tr["r"][-1] - truth[0])))
    t_ref, tr = median_time(lambda: oa.simulate_reference(sched), 5)
    rows_a.append(("oscadapt reference (DOP853, rtol 1e-8)", t_ref, tr.diagnostics["steps"], abs(tr["r"][-1] - truth[0])))
    t_ivp, (y, steps) = median_time(lambda: solve_plain(segs, y0, "RK45", 1e-8, 1e-10), 7)
    rows_a.append(("solve_ivp RK45, plain RHS (rtol 1e-8)", t_ivp, steps, abs(y[0] - truth[0])))
    try:
        t_ct, (y, n) = median_time(lambda: control_run(segs, y0), 3)
        rows_a.append(("python-control input_output_response (nlsys, RK45)", t_ct, f"{n} samples", abs(y[0] - truth[0])))
    except ImportError:
        notes.append("python-control is not installed: its row is missing.")
    with tempfile.TemporaryDirectory() as work:
        so, gcc = build_c(Path(work))
        cseg = c_segments(segs)

        def c_scalar():
            y = y0.copy()
            return so.rk4_scalar(cseg, len(segs), DT_C, segs[0]["lam"], as_ptr(y)), y
        t_c, (steps, y) = median_time(c_scalar, 21)
        rows_a.append((f"C RK4 scalar, dt = {DT_C:g} ({gcc})", t_c, steps, abs(y[0] - truth[0])))

        print("(b) batch N = 1000 ...", flush=True)
        lam = np.logspace(0, 2, N_BATCH)
        check = np.linspace(0, N_BATCH - 1, 5).astype(int)
        truths = {i: solve_plain(segs, y0, "DOP853", 1e-12, 1e-14, lam=lam[i])[0][0] for i in check}
        fast_err = max(abs(simulate_fast(sc.with_overrides({"controller.lambda3": float(lam[i])}).schedule())["r"][-1]
                           - truths[i]) for i in check)
        threads = numba.get_num_threads()
        for nt in sorted({1, threads}):
            numba.set_num_threads(nt)
            t_b, s = median_time(lambda: simulate_many(sc, {"controller.lambda3": lam}, summary=True), 3)
            rows_b.append((f"oscadapt fast simulate_many, summary, {nt} thread(s)", t_b, int(s.steps.sum()), fast_err))
        numba.set_num_threads(threads)
        t_b, trajs = median_time(lambda: simulate_many(sc, {"controller.lambda3": lam}), 1)
        rows_b.append((f"oscadapt fast simulate_many, trajectories, {threads} thread(s)", t_b,
                       sum(t.diagnostics["steps"] for t in trajs), fast_err))
        del trajs
        k = N_SLOW_SAMPLE["solve_ivp RK45"]
        t_s, res = median_time(lambda: [solve_plain(segs, y0, "RK45", 1e-8, 1e-10, lam=l) for l in lam[:: N_BATCH // k]], 1)
        err = max(abs(solve_plain(segs, y0, "RK45", 1e-8, 1e-10, lam=lam[i])[0][0] - truths[i]) for i in check)
        rows_b.append((f"solve_ivp RK45 loop (timed on {k} runs, x{N_BATCH // k})", t_s * N_BATCH / k,
                       sum(r[1] for r in res) * N_BATCH // k, err))
        k = N_SLOW_SAMPLE["oscadapt reference"]
        t_r, _ = median_time(lambda: [oa.simulate_reference(sc.with_overrides({"controller.lambda3": float(l)}).schedule())
                                      for l in lam[:: N_BATCH // k]], 1)
        rows_b.append((f"oscadapt reference loop (timed on {k} runs, x{N_BATCH // k})", t_r * N_BATCH / k, "", float("nan")))

        def c_loop():
            ys = np.tile(y0, (N_BATCH, 1))
            for i in range(N_BATCH):
                so.rk4_scalar(cseg, len(segs), DT_C, lam[i], as_ptr(ys[i]))
            return ys
        t_cs, ys = median_time(c_loop, 3)
        err_c = max(abs(ys[i, 0] - truths[i]) for i in check)
        rows_b.append(("C RK4 scalar loop, 1 core", t_cs, N_BATCH * 40000, err_c))

        def c_block():
            ys = np.ascontiguousarray(np.tile(y0, (N_BATCH + (-N_BATCH) % 16, 1)))
            lam_pad = np.resize(lam, ys.shape[0]).copy()
            so.rk4_block16(cseg, len(segs), DT_C, as_ptr(lam_pad), as_ptr(ys), ys.shape[0])
            return ys
        t_cv, ys = median_time(c_block, 5)
        rows_b.append(("C RK4, 16 runs to a block (vectorised), 1 core", t_cv, N_BATCH * 40000,
                       max(abs(ys[i, 0] - truths[i]) for i in check)))

    print("(c) input-relay ...", flush=True)
    relay = oa.load_scenario("input-relay").schedule()
    simulate_fast(relay)
    t_rf, trf = median_time(lambda: simulate_fast(relay), 11)
    t_rr, trr = median_time(lambda: oa.simulate_reference(relay), 3)
    relay_dr = float(np.max(np.abs(trf["r"] - trr["r"])))

    print("(e) stick-slip ...", flush=True)
    rows_e = stick_slip_rows()

    print("(d) summary batch N = 100 000 ...", flush=True)
    big = child(["--big"])

    write_results(cold, warm, rows_a, rows_b, (t_rf, trf, t_rr, trr, relay_dr), big, rows_e, notes,
                  dict(t_fast=t_fast, t_free=t_free, t_target=t_target, t_ivp=t_ivp, t_c=t_c, t_ref=t_ref, t_cv=t_cv,
                       t_s=next(t for name, t, *_ in rows_b if name.startswith("solve_ivp"))))


def stick_slip_rows() -> list[tuple]:
    """(engine, time, steps, Jacobians, max |r - r_ref|, K1 at the end) of the stick-slip run."""
    sc = oa.load_scenario("stick-slip")
    ref_sched = sc.schedule()
    t_ref, ref = median_time(lambda: oa.simulate_reference(ref_sched), 3)
    rows = [("oscadapt reference (scipy Radau)", t_ref, ref.diagnostics["steps"], ref.diagnostics["njev"],
             0.0, ref["K1"][-1])]
    for label, method in (("oscadapt fast, Rodas4 (solver.method = Radau)", "Radau"),
                          ("oscadapt fast, DP5 (solver.method = DOP853)", "DOP853")):
        sched = sc.with_overrides({"solver.method": method}).schedule()
        simulate_fast(sched)
        t, tr = median_time(lambda: simulate_fast(sched), 21)
        rows.append((label, t, tr.diagnostics["steps"], tr.diagnostics["njev"],
                     float(np.max(np.abs(tr["r"] - ref["r"]))), tr["K1"][-1]))
    return rows


def _fmt_time(s: float) -> str:
    return f"{s * 1e3:.3g} ms" if s < 1 else f"{s:.3g} s"


def write_results(cold, warm, rows_a, rows_b, relay, big, rows_e, notes, r) -> None:
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name"))
        machine = f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"
    except (OSError, StopIteration):
        pass
    gcc = subprocess.run(["gcc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    try:
        import control
        ct_version = control.__version__
    except ImportError:
        ct_version = "not installed"
    t_rf, trf, t_rr, trr, relay_dr = relay
    fast1 = next(t for name, t, *_ in rows_b if "summary, 1 thread" in name)
    fast_all = min(t for name, t, *_ in rows_b if "summary" in name)
    lines = [
        "# Benchmarks of the fast engine", "",
        f"Generated by `python benchmarks/run.py` on {datetime.datetime.now().isoformat(timespec='seconds')}.", "",
        f"- Machine: {machine}",
        f"- Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"numba {numba.__version__}, python-control {ct_version}, {gcc}", "",
        "Times are medians of repeats in one process; errors are |r(40) - r_true(40)| against DOP853 "
        "at rtol 1e-12. The machine may be shared with other work; ratios are measured in the same run.", "",
        "## Compilation", "",
        f"- First call in a fresh process with an empty numba cache (compiles the single-run kernel): {cold['first_call_s']:.1f} s",
        f"- First call in a second process (loads the kernel from the on-disk cache): {warm['first_call_s']:.2f} s", "",
        f"## (a) One run of {SCENARIO}", "",
        "| engine | wall time | steps | error at t = 40 |", "|---|---|---|---|",
        *[f"| {n} | {_fmt_time(t)} | {s} | {e:.2g} |" for n, t, s, e in rows_a], "",
        f"- fast vs solve_ivp RK45: **{r['t_ivp'] / r['t_fast']:.0f}x** faster with the scenario's max_step, "
        f"**{r['t_ivp'] / r['t_free']:.0f}x** at solve_ivp's own settings, "
        f"**{r['t_ivp'] / r['t_target']:.0f}x** at the loosest tolerance whose error is within the "
        f"target's {ERROR_TARGET:g} (target >= 200x at error <= {ERROR_TARGET:g})",
        f"- fast vs scalar C RK4: {r['t_c'] / r['t_fast']:.2f}x (target >= 1, i.e. no slower)",
        f"- fast vs the reference engine: {r['t_ref'] / r['t_fast']:.0f}x", "",
        f"## (b) N = {N_BATCH} runs, lambda3 over logspace(0, 2)", "",
        "| engine | wall time | steps (all runs) | max error at t = 40 (5 runs) |", "|---|---|---|---|",
        *[f"| {n} | {_fmt_time(t)} | {s} | {e:.2g} |" for n, t, s, e in rows_b], "",
        f"- fast (best thread count) vs solve_ivp loop: **{r['t_s'] / fast_all:.0f}x** (target >= 100x)",
        f"- fast on 1 thread vs vectorised C on 1 core: {fast1 / r['t_cv']:.2f}x the C time (target <= 3x)", "",
        "## (c) input-relay (Fig. 14, ~7 000 switching events)", "",
        "| engine | wall time | steps | events |", "|---|---|---|---|",
        f"| oscadapt fast | {_fmt_time(t_rf)} | {trf.diagnostics['steps']} | {trf.diagnostics['events']} |",
        f"| oscadapt reference | {_fmt_time(t_rr)} | {trr.diagnostics['steps']} | {trr.diagnostics['events']} |", "",
        f"- fast vs reference: **{t_rr / t_rf:.0f}x** (target >= 50x); max |r_fast - r_ref| = {relay_dr:.2g}", "",
        f"## (d) Summary batch, N = {N_BIG}", "",
        f"- wall time {big['wall_s']:.1f} s on {big['threads']} thread(s) (target < 60 s), peak memory "
        f"of the process {big['peak_gib']:.2f} GiB (target < 2 GiB); {big['converged']} runs converged, "
        f"{big['diverged']} diverged.", "",
        "## (e) stick-slip (Fig. 12, stiff; rtol 1e-8, 10 s)", "",
        "| engine | wall time | steps | Jacobians | max abs(r - r_ref) | K1(10) |", "|---|---|---|---|---|---|",
        *[f"| {n} | {_fmt_time(t)} | {s} | {j} | {d:.2g} | {k:.6f} |" for n, t, s, j, d, k in rows_e], "",
        *([f"- {n}" for n in notes]),
    ]
    (HERE / "RESULTS.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))


if __name__ == "__main__":
    if "--first-call" in sys.argv:
        child_first_call()
    elif "--big" in sys.argv:
        child_big()
    else:
        main()
