"""Benchmarks of the fast engine against its peers (issue 7) and the earlier baselines (issue 4).

Run ``/work/bench-venv/bin/python benchmarks/run.py`` (an environment with the ``bench`` extra:
numbalsoda, jax, diffrax, python-control; gcc on PATH). It writes ``benchmarks/RESULTS.md``;
every number in that file is written by this script.

All ratios compare timings taken side by side in this one process, on one thread
(``numba.set_num_threads(1)``, XLA single-threaded) unless a row says otherwise, at rtol 1e-8,
atol 1e-10. Times are medians of repeats after a warm-up call; the peer workloads are timed in
alternating rounds (peer, oscadapt, peer, oscadapt, ...) so a change of machine load hits both.
Cold/warm compilation and the N = 100 000 memory batch run in child processes.

Workloads:

- W1: ``oa.simulate(sc, engine="fast")`` on hardening-spring with its 0.01 s samples vs
  ``peers.numbalsoda_w1`` (Hairer's DOP853, the same samples); errors against scipy DOP853 at
  rtol 1e-12 (``peers.reference_solution``); variants max_step 100 and RK45; where the time goes.
  Beside it the issue-4 baselines: reference engine, solve_ivp, python-control, C RK4.
- W2: 1000 runs, lambda3 = logspace(0, 2, 1000), ``oa.simulate_many(..., summary=True)`` vs
  ``peers.numbalsoda_w2`` (DOP853 in a prange loop), 1 and 2 threads; the final states compared.
  At equal work: the summary with ``output_dt = t_end`` vs those final states, and the summary
  vs ``peers.numbalsoda_w2_samples`` (every sample, reduced to the same metrics).
  Beside it the issue-4 batch baselines (solve_ivp loop, reference loop, C RK4 scalar/vectorised).
- W3: input-relay (about 7 239 switches) fast vs ``peers.diffrax_w3`` and the reference engine.
- W4: examples/mimo-theorem1.toml and examples/third-order-canonical.toml, fast vs reference,
  and 1000-run ``simulate_many(summary=True)`` sweeps of ``controller.lambda``.
- stick-slip (stiff): reference Radau vs fast Rodas4 and fast DOP853.
- Compilation (children, fresh ``NUMBA_CACHE_DIR`` and ``OSCADAPT_CACHE_DIR``): cold run of every
  paper scenario and variant (what ``oscadapt reproduce --engine fast`` simulates); warm start;
  a new loop structure (tanh stiffness) with the integrator cached.
- N = 100 000 summary batch: wall time and peak memory (child process).
"""

from __future__ import annotations

import os

# one thread for XLA as for numba (must be set before jax is imported, by peers.diffrax_w3)
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")

import ctypes  # noqa: E402
import datetime  # noqa: E402
import importlib.metadata  # noqa: E402
import json  # noqa: E402
import pickle  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any, Callable  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(HERE))

# timed first, so the children report the import of oscadapt in a new process (numpy, scipy included)
_t0 = time.perf_counter()
import oscadapt as oa  # noqa: E402
IMPORT_OSCADAPT_S = time.perf_counter() - _t0

import numba  # noqa: E402
import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import peers  # noqa: E402
from conditions import load, machine  # noqa: E402 - benchmarks/conditions.py

SCENARIO = "hardening-spring"
RELAY = "input-relay"
EXAMPLES = ("examples/mimo-theorem1.toml", "examples/third-order-canonical.toml")
W4_KEY = "controller.lambda"
N_BATCH = 1000
N_BIG = 100_000
DT_C = 1e-3
RTOL, ATOL = 1e-8, 1e-10
#: The scenario used for "a new loop structure": hardening-spring without its t = 20 event
#: (it sets k3, a cubic-stiffness key), with a stiffness kind no paper scenario uses.
NEW_STRUCTURE = {"events": None, "plant.stiffness": {"kind": "tanh", "k": 1.0, "w": 0.5}}
#: Issue-4 accuracy for the "loosest tolerance" row: |r(40) - r_true(40)| <= this.
ERROR_TARGET_ISSUE4 = 1e-7
#: Issue-7 W1 accuracy target.
ERROR_TARGET_W1 = 1e-9
#: Runs of the slow loops actually timed for the N = 1000 batch (the rest extrapolated).
N_SLOW_SAMPLE = {"solve_ivp": 20, "reference": 4}
#: Alternating (peer, oscadapt) timing rounds.
ROUNDS = {"W1": 3, "W2": 2, "W3": 2}

SEGMENT_FIELDS = peers.SEGMENT_FIELDS


class CSegment(ctypes.Structure):
    _fields_ = [(name, ctypes.c_double) for name in SEGMENT_FIELDS]


# -- helpers -------------------------------------------------------------------------------------
@dataclass
class Timing:
    """Median wall and CPU seconds of repeated calls (after one warm-up call), and the result."""

    wall: float
    cpu: float
    result: Any = None
    rounds: list[float] = field(default_factory=list)


def timed(fn: Callable[[], Any], repeats: int, warmup: bool = True) -> Timing:
    """Median wall/CPU time of ``repeats`` calls of ``fn`` after an untimed warm-up call."""
    if warmup:
        fn()
    wall, cpu, result = peers.median_times(fn, repeats)
    return Timing(wall, cpu, result)


def fmt_t(s: float) -> str:
    """Seconds as ms below 1 s."""
    if s != s:
        return "n/a"
    return f"{s * 1e3:.3g} ms" if s < 1 else f"{s:.3g} s"


def fmt_e(x: float) -> str:
    return "n/a" if x is None or x != x else f"{x:.2g}"


def verdict(ok: bool) -> str:
    return "**met**" if ok else "**NOT met**"


def quiet_simulate(sc, engine: str):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", oa.DivergenceWarning)
        return oa.simulate(sc, engine=engine)


# -- plain baselines (issue 4) -------------------------------------------------------------------
def solve_plain(segs: list[dict], y0, method: str, rtol: float, atol: float,
                lam: float | None = None) -> tuple[np.ndarray, int]:
    """solve_ivp on each segment with the plain right-hand side: (y(t_end), steps)."""
    y, steps = np.array(y0, dtype=float), 0
    for p in segs:
        p = dict(p, lam=p["lam"] if lam is None else lam)
        sol = solve_ivp(peers.plain_rhs, (p["t0"], p["t1"]), y, method=method, rtol=rtol, atol=atol,
                        args=(p,))
        y, steps = sol.y[:, -1], steps + sol.t.size - 1
    return y, steps


def control_run(segs: list[dict], y0) -> tuple[np.ndarray, int]:
    """python-control input_output_response of one nlsys per segment: (y(t_end), samples)."""
    import control as ct

    def update(t, x, u, params):
        return np.array(peers.plain_rhs(t, x, params))

    sys_ = ct.nlsys(update, None, states=5, inputs=0, outputs=5, name="fig1")
    y, n = np.array(y0, dtype=float), 0
    for p in segs:
        t = np.linspace(p["t0"], p["t1"], int(round((p["t1"] - p["t0"]) / 0.01)) + 1)
        resp = ct.input_output_response(sys_, t, 0, y, params=p, solve_ivp_method="RK45",
                                        solve_ivp_kwargs={"rtol": RTOL, "atol": ATOL})
        y, n = resp.states[:, -1], n + t.size
    return y, n


def build_c(workdir: Path):
    """Compile rk4.c; (the library, the gcc command line)."""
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


def c_segments(segs: list[dict]):
    arr = (CSegment * len(segs))()
    for k, p in enumerate(segs):
        for name in SEGMENT_FIELDS:
            setattr(arr[k], name, p[name])
    return arr


def as_ptr(a: np.ndarray):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


# -- child processes -----------------------------------------------------------------------------
def child(args: list[str], env: dict | None = None, timeout: float = 900) -> dict:
    """Run this file with ``args`` in a new process; its last stdout line is JSON."""
    out = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True,
                         env={**os.environ, **(env or {})}, timeout=timeout)
    if out.returncode != 0:
        return {"error": " / ".join((out.stderr or out.stdout).strip().splitlines()[-4:]) or "no output",
                "returncode": out.returncode}
    return json.loads(out.stdout.strip().splitlines()[-1])


def _import_times() -> tuple[float, float]:
    """(``import oscadapt`` at the top of this file, then ``import oscadapt.sim.fast``: it loads or
    compiles the integrator)."""
    t1 = time.perf_counter()
    import oscadapt.sim.fast  # noqa: F401
    return IMPORT_OSCADAPT_S, time.perf_counter() - t1


def child_cold() -> None:
    """Every paper scenario and variant with engine="fast", caches empty (set by the parent)."""
    t_start = time.perf_counter() - IMPORT_OSCADAPT_S
    imp, imp_fast = _import_times()
    from oscadapt.reproduce import run_scenario

    per, t_all = {}, time.perf_counter()
    for sid in oa.paper_ids():
        t0 = time.perf_counter()
        runs = run_scenario(oa.load_scenario(sid), engine="fast")
        per[sid] = [time.perf_counter() - t0, len(runs)]
    t_end = time.perf_counter()
    print(json.dumps({"import_s": imp, "import_fast_s": imp_fast, "runs_s": t_end - t_all,
                      "total_s": t_end - t_start, "per": per}))


def child_warm() -> None:
    """A new process with the caches filled: import, first and second simulate, then every paper run."""
    imp, imp_fast = _import_times()
    from oscadapt.reproduce import run_scenario

    sc = oa.load_scenario(SCENARIO)
    t0 = time.perf_counter()
    oa.simulate(sc, engine="fast")
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    oa.simulate(sc, engine="fast")
    second = time.perf_counter() - t0
    t0 = time.perf_counter()
    n = sum(len(run_scenario(oa.load_scenario(sid), engine="fast")) for sid in oa.paper_ids())
    print(json.dumps({"import_s": imp, "import_fast_s": imp_fast, "first_s": first, "second_s": second,
                      "all_paper_s": time.perf_counter() - t0, "all_paper_runs": n}))


def child_new_structure() -> None:
    """The integrator and the paper loops cached; the first run of a loop structure never built."""
    imp, imp_fast = _import_times()
    oa.simulate(oa.load_scenario(SCENARIO), engine="fast")  # loads the integrator from the cache
    sc = oa.load_scenario(SCENARIO).with_overrides(NEW_STRUCTURE)
    t0 = time.perf_counter()
    tr = oa.simulate(sc, engine="fast")
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    oa.simulate(sc, engine="fast")
    second = time.perf_counter() - t0
    from oscadapt.sim.fast.codegen import cache_dir

    files = sorted(p.name for p in cache_dir().glob("loop_*.py"))
    print(json.dumps({"import_s": imp, "import_fast_s": imp_fast, "first_s": first, "second_s": second, "status": tr.status,
                      "loop_modules": len(files)}))


def child_big() -> None:
    """N = 100 000 summary batch: wall time and peak memory of the process."""
    sc = oa.load_scenario(SCENARIO)
    lam = np.logspace(0, 2, N_BIG)
    oa.simulate_many(sc, {"controller.lambda3": lam[:2]}, summary=True)  # load the integrator
    t0 = time.perf_counter()
    s = oa.simulate_many(sc, {"controller.lambda3": lam}, summary=True)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    print(json.dumps({"wall_s": wall, "peak_gib": peak, "threads": numba.get_num_threads(),
                      "converged": int(np.sum(s.err_final < 0.01)), "diverged": int(s.diverged.sum())}))


def compilation(attempts: int = 3, wait_s: float = 60.0) -> dict:
    """Cold, warm and new-structure children sharing fresh cache folders.

    The package may be mid-edit by others: a cold child that fails is retried (fresh caches)
    after ``wait_s``, and the failures are reported.
    """
    failures = []
    for attempt in range(attempts):
        with tempfile.TemporaryDirectory() as nb, tempfile.TemporaryDirectory() as oc:
            env = {"NUMBA_CACHE_DIR": nb, "OSCADAPT_CACHE_DIR": oc}
            t0 = time.perf_counter()
            cold = child(["--cold"], env)
            cold["process_s"] = time.perf_counter() - t0
            if "error" in cold:
                failures.append(cold["error"])
                if attempt + 1 < attempts:
                    time.sleep(wait_s)
                continue
            warm = child(["--warm"], env)
            new = child(["--new-structure"], env)
            return {"cold": cold, "warm": warm, "new": new, "failures": failures}
    skipped = {"error": "not run: the cold child failed"}
    return {"cold": cold, "warm": skipped, "new": skipped, "failures": failures}


# -- W1 --------------------------------------------------------------------------------------------
def w1() -> dict:
    """hardening-spring, one sampled run: oscadapt variants vs numbalsoda, breakdown, baselines."""
    from oscadapt.sim.fast.encode import encode_schedule
    from oscadapt.sim.fast.engine import build_trajectory, run_encoded

    sc = oa.load_scenario(SCENARIO)
    segs, y0, t_samples = peers.hardening_segments()
    y_ref = peers.reference_solution()
    r_ref40 = y_ref[-1, 0]
    variants = {
        "DOP853 (the scenario's default), max_step 0.05 (the scenario's)": sc,
        "DOP853, max_step 100": sc.with_overrides({"solver.max_step": 100.0}),
        "RK45 (Dormand-Prince 5(4)), max_step 0.05": sc.with_overrides({"solver.method": "RK45"}),
        "RK45 (Dormand-Prince 5(4)), max_step 100": sc.with_overrides({"solver.method": "RK45",
                                                                       "solver.max_step": 100.0}),
    }
    reps = 51
    nb_rounds, osc_rounds = [], {k: [] for k in variants}
    osc_cpu = {k: [] for k in variants}
    trs, nb = {}, None
    for _ in range(ROUNDS["W1"]):
        nb = peers.numbalsoda_w1(repeats=reps)
        nb_rounds.append(nb)
        for name, s in variants.items():
            tm = timed(lambda s=s: oa.simulate(s, engine="fast"), reps)
            osc_rounds[name].append(tm.wall)
            osc_cpu[name].append(tm.cpu)
            trs[name] = tm.result
    nb_wall = statistics.median(r.wall_s for r in nb_rounds)
    nb_cpu = statistics.median(r.cpu_s for r in nb_rounds)
    nb_py = statistics.median(r.wall_python_s for r in nb_rounds)
    nb_err_max, nb_err40 = peers.w1_error(nb.y, y_ref)
    rows = [dict(name="numbalsoda 0.3.4 DOP853, njit driver over the 2 segments (peer)", wall=nb_wall,
                 cpu=nb_cpu, steps="not reported", nfev="", err40=nb_err40, errmax=nb_err_max,
                 rounds=[r.wall_s for r in nb_rounds]),
            dict(name="numbalsoda DOP853, Python loop over the segments + np.concatenate", wall=nb_py,
                 cpu=float("nan"), steps="not reported", nfev="", err40=nb_err40, errmax=nb_err_max,
                 rounds=[r.wall_python_s for r in nb_rounds])]
    same_grid = True
    for name in variants:
        tr = trs[name]
        same_grid &= tr.t.size == t_samples.size and bool(np.allclose(tr.t, t_samples, atol=1e-12))
        y = np.column_stack([tr[c] for c in ("r", "rdot", "K1", "K2", "phi")])
        emax, e40 = peers.w1_error(y, y_ref)
        rows.append(dict(name=f"oscadapt fast, {name}", wall=statistics.median(osc_rounds[name]),
                         cpu=statistics.median(osc_cpu[name]), steps=tr.diagnostics["steps"],
                         nfev=tr.diagnostics["nfev"], err40=e40, errmax=emax, rounds=osc_rounds[name]))
    default = rows[2]
    ratio_rounds = [o / n.wall_s for o, n in zip(default["rounds"], nb_rounds)]

    # where the end-to-end time goes (the default scenario)
    sched = sc.schedule()
    enc = encode_schedule(sched)
    t_sched = timed(sc.schedule, reps).wall
    t_enc = timed(lambda: encode_schedule(sched), reps).wall
    run = lambda: run_encoded(enc, enc.fp[None], enc.y0[None], enc.opt[None], True)  # noqa: E731
    tm_run = timed(run, reps)
    out, res, evlog, diag = tm_run.result
    t_build = timed(lambda: build_trajectory(enc, out[0], res[0], evlog[0], diag[0], enc.opt, sc.name), reps).wall
    t_e2e = timed(lambda: oa.simulate(sc, engine="fast"), reps).wall
    nfev = int(trs[next(iter(variants))].diagnostics["nfev"])
    breakdown = dict(schedule=t_sched, encode=t_enc, integrate=tm_run.wall, build=t_build, e2e=t_e2e,
                     nfev=nfev, steps=int(trs[next(iter(variants))].diagnostics["steps"]))

    # issue-4 baselines of the same run (errors at t = 40 against the same reference)
    base = []
    tm = timed(lambda: oa.simulate(sc, engine="reference"), 2)
    base.append(("oscadapt reference engine (scipy DOP853, max_step 0.05)", tm.wall, tm.result.diagnostics["steps"],
                 abs(tm.result["r"][-1] - r_ref40)))
    t_ref = tm.wall
    tm = timed(lambda: solve_plain(segs, y0, "RK45", RTOL, ATOL), 5)
    base.append(("solve_ivp RK45, plain Python RHS", tm.wall, tm.result[1], abs(tm.result[0][0] - r_ref40)))
    t_ivp = tm.wall
    tm = timed(lambda: solve_plain(segs, y0, "DOP853", RTOL, ATOL), 5)
    base.append(("solve_ivp DOP853, plain Python RHS (no max_step)", tm.wall, tm.result[1],
                 abs(tm.result[0][0] - r_ref40)))
    notes = []
    try:
        tm = timed(lambda: control_run(segs, y0), 2)
        base.append(("python-control input_output_response (nlsys per segment, RK45)", tm.wall,
                     f"{tm.result[1]} samples", abs(tm.result[0][0] - r_ref40)))
    except ImportError:
        notes.append("python-control is not installed: its row is missing.")
    with tempfile.TemporaryDirectory() as work:
        so, gcc = build_c(Path(work))
        cseg = c_segments(segs)

        def c_scalar():
            y = y0.copy()
            return so.rk4_scalar(cseg, len(segs), DT_C, segs[0]["lam"], as_ptr(y)), y
        tm = timed(c_scalar, 21)
        base.append((f"C RK4 scalar, dt = {DT_C:g} ({gcc})", tm.wall, tm.result[0], abs(tm.result[1][0] - r_ref40)))
        t_c = tm.wall
    # issue 4: the loosest tolerance with error <= 1e-7 (DP5, no max_step) vs solve_ivp RK45
    for rt in (1e-4, 1e-5, 1e-6, 1e-7, 1e-8):
        s_t = sc.with_overrides({"solver.method": "RK45", "solver.max_step": 100.0, "solver.rtol": rt,
                                 "solver.atol": rt * 1e-2})
        if abs(oa.simulate(s_t, engine="fast")["r"][-1] - r_ref40) <= ERROR_TARGET_ISSUE4:
            break
    tm = timed(lambda: oa.simulate(s_t, engine="fast"), reps)
    loose = (rt, tm.wall, tm.result.diagnostics["steps"], abs(tm.result["r"][-1] - r_ref40))
    return dict(rows=rows, ratio_rounds=ratio_rounds, same_grid=same_grid, breakdown=breakdown, base=base,
                ref_profile=reference_profile(),
                t_ref=t_ref, t_ivp=t_ivp, t_c=t_c, loose=loose, notes=notes, gcc=gcc,
                n_samples=int(t_samples.size))


def reference_profile() -> dict:
    """cProfile of one reference-engine run of hardening-spring: the share in ``parts.declared_arity``."""
    import cProfile
    import pstats

    sc = oa.load_scenario(SCENARIO)
    prof = cProfile.Profile()
    prof.enable()
    oa.simulate(sc, engine="reference")
    prof.disable()
    st = pstats.Stats(prof)
    total = st.total_tt
    hits = [(v[1], v[3]) for (f, _, name), v in st.stats.items() if name == "declared_arity" and f.endswith("parts.py")]
    sig = sum(v[2] for (f, _, name), v in st.stats.items() if f.endswith("inspect.py"))
    return dict(total=total, calls=sum(h[0] for h in hits), cum=sum(h[1] for h in hits), inspect_tottime=sig)


# -- W2 --------------------------------------------------------------------------------------------
def w2() -> dict:
    """The 1000-run lambda3 sweep: simulate_many(summary=True) vs numbalsoda prange, 1 and 2 threads."""
    sc = oa.load_scenario(SCENARIO)
    segs, y0, _ = peers.hardening_segments()
    lam = np.logspace(0, 2, N_BATCH)
    threads = [nt for nt in (1, 2) if nt <= numba.config.NUMBA_NUM_THREADS]
    nb_w = {nt: [] for nt in threads}
    nb_c = {nt: [] for nt in threads}
    os_w = {nt: [] for nt in threads}
    os_c = {nt: [] for nt in threads}
    nb = s = nbs = fin = None
    run = lambda: oa.simulate_many(sc, {"controller.lambda3": lam}, summary=True)  # noqa: E731
    # equal work, final states: the summary over the samples at 0 and t_end only
    finals = sc.with_overrides({"output_dt": sc.t_end})
    run_final = lambda: oa.simulate_many(finals, {"controller.lambda3": lam}, summary=True)  # noqa: E731
    eq = {"nbs": [], "fin": []}
    for _ in range(ROUNDS["W2"]):
        nb = peers.numbalsoda_w2(lam, threads=tuple(threads), repeats=3)
        for nt in threads:
            nb_w[nt].append(nb.wall_s[nt])
            nb_c[nt].append(nb.cpu_s[nt])
            numba.set_num_threads(nt)
            tm = timed(run, 3)
            os_w[nt].append(tm.wall)
            os_c[nt].append(tm.cpu)
            s = tm.result
        numba.set_num_threads(1)
        tm = timed(run_final, 3)
        fin = tm.result
        eq["fin"].append(tm.wall)
        nbs = peers.numbalsoda_w2_samples(lam, threads=(1,), repeats=3)
        eq["nbs"].append(nbs.wall_s[1])
    free = sc.with_overrides({"solver.max_step": 100.0})
    tm = timed(lambda: oa.simulate_many(free, {"controller.lambda3": lam}, summary=True), 3)
    free_row = dict(wall=tm.wall, cpu=tm.cpu, steps=int(tm.result.steps.sum()),
                    diff_max=float(np.max(np.abs(tm.result.final_abs_x1 - np.abs(nb.y_end[:, 0] - segs[-1]["rdes"])))))
    # agreement of the final states: oscadapt reports |x1(40)| = |r(40) - r_des(40)|
    rdes_end = segs[-1]["rdes"]
    nb_x1 = np.abs(nb.y_end[:, 0] - rdes_end)
    diff = np.abs(s.final_abs_x1 - nb_x1)
    check = np.linspace(0, N_BATCH - 1, 5).astype(int)
    t_ends = np.array([p["t0"] for p in segs] + [segs[-1]["t1"]])
    refs = {int(i): peers.reference_solution(segs, y0, t_ends, lam=float(lam[i]))[-1, 0] for i in check}
    err_nb = max(abs(nb.y_end[i, 0] - refs[i]) for i in refs)
    err_os = max(abs(s.final_abs_x1[i] - abs(refs[i] - rdes_end)) for i in refs)
    out = dict(threads=threads, nb_w={k: statistics.median(v) for k, v in nb_w.items()},
               nb_c={k: statistics.median(v) for k, v in nb_c.items()},
               os_w={k: statistics.median(v) for k, v in os_w.items()},
               os_c={k: statistics.median(v) for k, v in os_c.items()},
               ratio_rounds={nt: [o / n for o, n in zip(os_w[nt], nb_w[nt])] for nt in threads},
               steps=int(s.steps.sum()), status=dict(zip(*np.unique(s.status, return_counts=True))),
               diff_max=float(diff.max()), diff_rel=float(np.max(diff / np.maximum(nb_x1, 1e-300))),
               x1_range=(float(nb_x1.min()), float(nb_x1.max())), err_nb=err_nb, err_os=err_os,
               nb_ok=nb.ok, free=free_row)
    out["status"] = {str(k): int(v) for k, v in out["status"].items()}
    # the equal-work rows, and how closely their results agree
    agree = {name: float(np.max(np.abs(getattr(s, name) - nbs.column(name))))
             for name in ("final_abs_x1", "final_abs_x2", "err_final", "max_abs_u", "max_abs_gain")}
    settled = np.maximum(nbs.column("final_abs_x1"), nbs.column("final_abs_x2")) <= peers.W2_SETTLE_TOL
    nb_settle = np.where(settled, np.maximum(nbs.column("last_above"), 0.0), np.nan)
    out["nb_w_rounds"], out["os_w_rounds"] = nb_w[1], os_w[1]
    out["equal"] = dict(
        final_w=statistics.median(eq["fin"]), final_rounds=eq["fin"],
        final_steps=int(fin.steps.sum()),
        final_diff=float(np.max(np.abs(fin.final_abs_x1 - nb_x1))),
        samples_nb_w=statistics.median(eq["nbs"]), samples_nb_rounds=eq["nbs"], samples_ok=nbs.ok,
        agree=agree, settle_same_nan=bool(np.array_equal(np.isnan(nb_settle), np.isnan(s.settle_time))),
        settle_diff=float(np.nanmax(np.abs(nb_settle - s.settle_time))) if np.any(settled) else 0.0)
    return out


def batch_baselines() -> list[tuple]:
    """Issue-4 batch rows: trajectories batch, solve_ivp loop, reference loop, C RK4 scalar/vectorised."""
    sc = oa.load_scenario(SCENARIO)
    segs, y0, _ = peers.hardening_segments()
    lam = np.logspace(0, 2, N_BATCH)
    check = np.linspace(0, N_BATCH - 1, 5).astype(int)
    truths = {int(i): solve_plain(segs, y0, "DOP853", 1e-12, 1e-14, lam=lam[i])[0][0] for i in check}
    rows = []
    nt = numba.config.NUMBA_NUM_THREADS
    numba.set_num_threads(nt)
    tm = timed(lambda: oa.simulate_many(sc, {"controller.lambda3": lam}), 1, warmup=False)
    err = max(abs(tm.result[i]["r"][-1] - truths[i]) for i in truths)
    rows.append((f"oscadapt simulate_many, trajectories (4001 samples each), {nt} threads", tm.wall,
                 sum(t.diagnostics["steps"] for t in tm.result), err))
    del tm
    numba.set_num_threads(1)
    k = N_SLOW_SAMPLE["solve_ivp"]
    sub = lam[:: N_BATCH // k]
    tm = timed(lambda: [solve_plain(segs, y0, "RK45", RTOL, ATOL, lam=l) for l in sub], 1, warmup=False)
    err = max(abs(solve_plain(segs, y0, "RK45", RTOL, ATOL, lam=lam[i])[0][0] - truths[i]) for i in truths)
    rows.append((f"solve_ivp RK45 loop (timed on {k} runs, x{N_BATCH // k})", tm.wall * N_BATCH / k,
                 sum(r[1] for r in tm.result) * N_BATCH // k, err))
    k = N_SLOW_SAMPLE["reference"]
    sub = lam[:: N_BATCH // k]
    tm = timed(lambda: [oa.simulate(sc.with_overrides({"controller.lambda3": float(l)}), engine="reference")
                        for l in sub], 1, warmup=False)
    rows.append((f"oscadapt reference loop (timed on {k} runs, x{N_BATCH // k})", tm.wall * N_BATCH / k,
                 sum(t.diagnostics["steps"] for t in tm.result) * N_BATCH // k, float("nan")))
    with tempfile.TemporaryDirectory() as work:
        so, _ = build_c(Path(work))
        cseg = c_segments(segs)

        def c_loop():
            ys = np.tile(y0, (N_BATCH, 1))
            for i in range(N_BATCH):
                so.rk4_scalar(cseg, len(segs), DT_C, lam[i], as_ptr(ys[i]))
            return ys
        tm = timed(c_loop, 3)
        rows.append(("C RK4 scalar loop, 1 core", tm.wall, N_BATCH * 40000,
                     max(abs(tm.result[i, 0] - truths[i]) for i in truths)))

        def c_block():
            ys = np.ascontiguousarray(np.tile(y0, (N_BATCH + (-N_BATCH) % 16, 1)))
            lam_pad = np.resize(lam, ys.shape[0]).copy()
            so.rk4_block16(cseg, len(segs), DT_C, as_ptr(lam_pad), as_ptr(ys), ys.shape[0])
            return ys
        tm = timed(c_block, 5)
        rows.append(("C RK4, 16 runs to a block (vectorised), 1 core", tm.wall, N_BATCH * 40000,
                     max(abs(tm.result[i, 0] - truths[i]) for i in truths)))
    return rows


# -- W3 --------------------------------------------------------------------------------------------
def w3() -> dict:
    """input-relay: fast vs diffrax's Event restart loop, and vs the reference engine."""
    sc = oa.load_scenario(RELAY)
    same_method = sc.with_overrides({"solver.method": "RK45"})  # Dormand-Prince 5(4), diffrax's Dopri5
    t_end = sc.t_end
    dx_rounds, os_rounds, rk_rounds, dx = [], [], [], None
    first = None
    for k in range(ROUNDS["W3"]):
        d = peers.diffrax_w3(repeats=7, check=(k == 0))
        if k == 0:
            dx = d
        dx_rounds.append(d)
        tm = timed(lambda: oa.simulate(sc, engine="fast"), 11)
        os_rounds.append(tm)
        first = tm.result
        rk_rounds.append(timed(lambda: oa.simulate(same_method, engine="fast"), 11))
    rk = rk_rounds[0].result
    tr = first
    tail = tr.t >= t_end - peers.RELAY_TAIL - 1e-9
    # where the time goes: passes of the integrator (a run with more events than the first
    # pass keeps is run again), the event log and samples into a Trajectory
    from oscadapt.sim.fast import engine as E
    from oscadapt.sim.fast.encode import encode_schedule

    enc = encode_schedule(sc.schedule())
    cap = int(min(E.SINGLE_RUN_EVENTS, enc.opt[E.C.OPT_MAX_EVENTS] + 1))  # as run_encoded's

    def one_pass():
        arrays = E.allocate(1, enc, True, cap)
        E.call_entry(enc, enc.fp[None], enc.y0[None], enc.opt[None], *arrays, parallel=False)
        return arrays
    t_pass = timed(one_pass, 11).wall
    tm = timed(lambda: E.run_encoded(enc, enc.fp[None], enc.y0[None], enc.opt[None], True), 11)
    out_, res_, evlog_, diag_ = tm.result
    t_build = timed(lambda: E.build_trajectory(enc, out_[0], res_[0], evlog_[0], diag_[0], enc.opt, sc.name), 11).wall
    breakdown = dict(one_pass=t_pass, run_encoded=tm.wall, build=t_build, first_pass_events=cap,
                     passes=1 + int(tr.diagnostics["events"] > cap))
    ref = timed(lambda: oa.simulate(sc, engine="reference"), 1, warmup=False)  # seconds a run
    d_samples = dx.samples[1] if dx.samples is not None else None
    return dict(
        os_wall=statistics.median(t.wall for t in os_rounds), os_cpu=statistics.median(t.cpu for t in os_rounds),
        dx_wall=statistics.median(d.wall_s for d in dx_rounds), dx_cpu=statistics.median(d.cpu_s for d in dx_rounds),
        dx_compile=dx.compile_s, ratio_rounds=[d.wall_s / o.wall for d, o in zip(dx_rounds, os_rounds)],
        rk_wall=statistics.median(t.wall for t in rk_rounds), rk_cpu=statistics.median(t.cpu for t in rk_rounds),
        rk_ratio_rounds=[d.wall_s / o.wall for d, o in zip(dx_rounds, rk_rounds)],
        rk_events=rk.diagnostics["events"], rk_steps=rk.diagnostics["steps"],
        rk_rejected=rk.diagnostics.get("rejected_steps", 0), rk_r_end=float(rk["r"][-1]),
        rk_tail=float(np.max(np.abs(rk["r"][tail]))),
        os_events=tr.diagnostics["events"], os_steps=tr.diagnostics["steps"],
        os_rejected=tr.diagnostics.get("rejected_steps", 0), os_r_end=float(tr["r"][-1]),
        os_tail=float(np.max(np.abs(tr["r"][tail]))),
        dx_switches=dx.switches, dx_check_switches=dx.check_switches, dx_steps=dx.steps, dx_rejected=dx.rejected,
        dx_r_end=dx.r_end, dx_tail=dx.tail_max_abs_r(t_end),
        ref_wall=ref.wall, ref_events=ref.result.diagnostics["events"], ref_steps=ref.result.diagnostics["steps"],
        dr_ref=float(np.max(np.abs(tr["r"] - ref.result["r"]))),
        dr_dx=float(np.max(np.abs(tr["r"] - d_samples))) if d_samples is not None and d_samples.size == tr.t.size
        else float("nan"),
        expected=peers.RELAY_SWITCHES_EXPECTED, breakdown=breakdown)


# -- W4 --------------------------------------------------------------------------------------------
def w4() -> list[dict]:
    """The state-space examples: fast vs reference, and a 1000-run simulate_many sweep."""
    out = []
    lam = np.logspace(0, 2, N_BATCH)
    for path in EXAMPLES:
        sc = oa.load_scenario(str(ROOT / path))
        fast = timed(lambda: oa.simulate(sc, engine="fast"), 21)
        ref = timed(lambda: oa.simulate(sc, engine="reference"), 1)
        cols = [c for c in ref.result.data if c in fast.result.data]
        dmax = max(float(np.max(np.abs(fast.result[c] - ref.result[c]))) for c in cols)
        run = lambda: oa.simulate_many(sc, {W4_KEY: lam}, summary=True)  # noqa: E731
        batch = {}
        for nt in (1, 2):
            if nt > numba.config.NUMBA_NUM_THREADS:
                continue
            numba.set_num_threads(nt)
            batch[nt] = timed(run, 2)
        numba.set_num_threads(1)
        s = batch[1].result
        # the summary's runs equal single runs (same steps)
        probe = [0, N_BATCH // 2, N_BATCH - 1]
        single_steps = [oa.simulate(sc.with_overrides({W4_KEY: float(lam[i])}), engine="fast").diagnostics["steps"]
                        for i in probe]
        status = {str(k): int(v) for k, v in zip(*np.unique(s.status, return_counts=True))}
        out.append(dict(path=path, fast=fast.wall, fast_cpu=fast.cpu, ref=ref.wall,
                        steps_fast=fast.result.diagnostics["steps"], steps_ref=ref.result.diagnostics["steps"],
                        dmax=dmax, ncols=len(cols), batch={nt: t.wall for nt, t in batch.items()},
                        batch_steps=int(s.steps.sum()), status=status,
                        settled=int(np.sum(np.isfinite(s.settle_time))),
                        probe_equal=all(int(s.steps[i]) == st for i, st in zip(probe, single_steps)),
                        t_end=sc.t_end))
    return out


def stick_slip_rows() -> list[tuple]:
    """(engine, time, steps, Jacobians, max |r - r_ref|, K1 at the end) of the stick-slip run."""
    sc = oa.load_scenario("stick-slip")
    tm = timed(lambda: oa.simulate(sc, engine="reference"), 1)
    ref = tm.result
    rows = [("oscadapt reference (scipy Radau, the scenario's method)", tm.wall, ref.diagnostics["steps"],
             ref.diagnostics["njev"], 0.0, ref["K1"][-1])]
    for label, method in (("oscadapt fast, Rodas4 (solver.method = Radau)", "Radau"),
                          ("oscadapt fast, DOP853 (solver.method = DOP853)", "DOP853"),
                          ("oscadapt fast, DP5 (solver.method = RK45)", "RK45")):
        s = sc.with_overrides({"solver.method": method})
        tm = timed(lambda: quiet_simulate(s, "fast"), 21)
        tr = tm.result
        rows.append((label, tm.wall, tr.diagnostics["steps"], tr.diagnostics["njev"],
                     float(np.max(np.abs(tr["r"] - ref["r"]))), tr["K1"][-1]))
    return rows


# -- the report ------------------------------------------------------------------------------------
def versions() -> dict[str, str]:
    v = {"python": platform.python_version()}
    for name in ("numpy", "scipy", "numba", "numbalsoda", "jax", "jaxlib", "diffrax", "equinox",
                 "optimistix", "control", "oscadapt"):
        try:
            v[name if name != "control" else "python-control"] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            v[name] = "not installed"
    try:
        v["gcc"] = subprocess.run(["gcc", "-dumpfullversion"], capture_output=True, text=True).stdout.strip()
    except OSError:
        v["gcc"] = "not found"
    return v


def git_state() -> str:
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "src"], capture_output=True,
                               text=True).stdout.splitlines()
        diff = subprocess.run(["git", "-C", str(ROOT), "diff", "HEAD", "--", "src"], capture_output=True).stdout
        import hashlib

        tag = hashlib.sha256(diff).hexdigest()[:10]
        return f"{head}" + (f" with {len(dirty)} uncommitted change(s) under src/ (diff hash {tag})" if dirty
                            else " (src/ clean)")
    except OSError:
        return "unknown"


def write_results(r: dict) -> str:
    W1, W2, W3, W4, comp = r["w1"], r["w2"], r["w3"], r["w4"], r["comp"]
    v = r["versions"]
    L: list[str] = []
    add = L.append
    add("# Benchmarks of the fast engine")
    add("")
    add(f"Generated by `python benchmarks/run.py` on {r['date']} in {r['elapsed']:.0f} s "
        f"(oscadapt at commit {r['git']}"
        + (f"; at the end: {r['git_end']}: src/ was edited during the run" if r.get("git_end", r["git"]) != r["git"]
           else "; unchanged at the end") + ").")
    add("")
    add(f"- Machine: {r['machine']}")
    add("- Versions: " + ", ".join(f"{k} {val}" for k, val in v.items()))
    add(f"- Load average (1, 5, 15 min; the machine is shared): {r['load_start']} at the start, "
        f"{r['load_end']} at the end; per section: " + "; ".join(f"{k} {val}" for k, val in r["loads"].items()))
    add("")
    add("Times are medians of repeats after a warm-up call, wall clock, in one process, one thread "
        "(`numba.set_num_threads(1)`, XLA single-threaded) unless a row says otherwise; rtol 1e-8, "
        "atol 1e-10. Peer and oscadapt are timed in alternating rounds; a ratio is "
        "*peer time / oscadapt time* (above 1: oscadapt faster) unless stated. Errors are against "
        "scipy `solve_ivp(method=\"DOP853\", rtol=1e-12, atol=1e-14)` on a plain right-hand side "
        "(`peers.reference_solution`).")
    add("")

    # targets first
    b = W1["rows"]
    nb_w1, os_w1 = b[0], b[2]
    w1_ok = os_w1["wall"] <= nb_w1["wall"] and os_w1["err40"] <= ERROR_TARGET_W1
    w2_ok = W2["os_w"][1] <= W2["nb_w"][1]
    EQ = W2["equal"]
    w2_final_ok = EQ["final_w"] <= W2["nb_w"][1]
    w2_samples_ok = W2["os_w"][1] <= EQ["samples_nb_w"]
    w3_ratio = W3["dx_wall"] / W3["os_wall"]
    cold, warm, new = comp["cold"], comp["warm"], comp["new"]
    add("## Targets (issue 7)")
    add("")
    add("| target | measured | verdict |")
    add("|---|---|---|")
    add(f"| W1: hardening-spring with samples, fast no slower than numbalsoda DOP853, error at t = 40 <= 1e-9 "
        f"| {fmt_t(os_w1['wall'])} vs {fmt_t(nb_w1['wall'])} ({os_w1['wall'] / nb_w1['wall']:.2f}x numbalsoda's time), "
        f"error {fmt_e(os_w1['err40'])} | {verdict(w1_ok)} |")
    add(f"| W2 at equal work, final states: 1000-run sweep, `summary=True` with `output_dt = t_end` (samples at 0 "
        f"and 40 only), 1 thread, no slower than numbalsoda prange on 1 thread (final states) "
        f"| {fmt_t(EQ['final_w'])} vs {fmt_t(W2['nb_w'][1])} ({EQ['final_w'] / W2['nb_w'][1]:.2f}x numbalsoda's time) "
        f"| {verdict(w2_final_ok)} |")
    add(f"| W2 at equal work, the summary's metrics over the 4001 samples of each run: `summary=True`, 1 thread, "
        f"no slower than numbalsoda prange producing the samples and the same metrics "
        f"| {fmt_t(W2['os_w'][1])} vs {fmt_t(EQ['samples_nb_w'])} ({W2['os_w'][1] / EQ['samples_nb_w']:.2f}x numbalsoda's time) "
        f"| {verdict(w2_samples_ok)} |")
    add(f"| W2 as issue 7 words it: `summary=True` (4001 samples a run and their metrics) vs numbalsoda's final "
        f"states only (unequal work) | {fmt_t(W2['os_w'][1])} vs {fmt_t(W2['nb_w'][1])} "
        f"({W2['os_w'][1] / W2['nb_w'][1]:.2f}x numbalsoda's time) | {verdict(w2_ok)} |")
    w3_same = W3["dx_wall"] / W3["rk_wall"]
    add(f"| W3: input-relay >= 4x faster than diffrax's Event restart loop (Dopri5), with the same method "
        f"(`solver.method = \"RK45\"`, Dormand-Prince 5(4)) | {w3_same:.2f}x ({fmt_t(W3['rk_wall'])} vs "
        f"{fmt_t(W3['dx_wall'])}) | {verdict(w3_same >= 4)} |")
    add(f"| W3 with the scenario's default method (DOP853: 15 evaluations a step where switches bound the steps) "
        f"| {w3_ratio:.2f}x ({fmt_t(W3['os_wall'])} vs {fmt_t(W3['dx_wall'])}) | {verdict(w3_ratio >= 4)} |")
    for e in W4:
        ratio = e["ref"] / e["fast"]
        add(f"| W4: {Path(e['path']).name} fast >= 200x the reference engine | {ratio:.0f}x "
            f"({fmt_t(e['fast'])} vs {fmt_t(e['ref'])}) | {verdict(ratio >= 200)} |")
        ok_runs = e["status"].get("ok", 0)
        add(f"| W4: {Path(e['path']).name} 1000-run `simulate_many(summary=True)` | {fmt_t(e['batch'][1])} on 1 thread, "
            f"{ok_runs}/{N_BATCH} runs ok | {verdict(ok_runs == N_BATCH)} |")
    if "error" in cold:
        add(f"| cold compilation of every paper run <= 60 s | child failed: {cold['error']} | **NOT met** |")
    else:
        add(f"| cold: a new process with empty caches running every paper scenario and variant (engine=\"fast\") <= 60 s "
            f"| {cold['total_s']:.1f} s (import {cold['import_s']:.2f} s, fast-engine import compiling the integrator "
            f"{cold['import_fast_s']:.1f} s, the runs {cold['runs_s']:.1f} s) | {verdict(cold['total_s'] <= 60)} |")
    if "error" in warm:
        add(f"| warm start <= 1 s | child failed: {warm['error']} | **NOT met** |")
    else:
        add(f"| warm start: first `oa.simulate(sc, engine=\"fast\")` in a new process <= 1 s "
            f"| {warm['first_s']:.2f} s (imports separately: oscadapt {warm['import_s']:.2f} s, the fast engine "
            f"{warm['import_fast_s']:.2f} s) | {verdict(warm['first_s'] <= 1)} |")
    if "error" in new:
        add(f"| new loop structure <= 10 s | child failed: {new['error']} | **NOT met** |")
    else:
        add(f"| a new loop structure (tanh stiffness), integrator cached, <= 10 s | {new['first_s']:.2f} s "
            f"(its second run {fmt_t(new['second_s'])}) | {verdict(new['first_s'] <= 10)} |")
    add("")

    # W1
    add(f"## W1: hardening-spring, one run with its {W1['n_samples']} samples (0.01 s), end to end")
    add("")
    add("| engine | wall | CPU | steps | RHS evaluations | error at t = 40 | max error over the samples | per-round walls |")
    add("|---|---|---|---|---|---|---|---|")
    for row in b:
        add(f"| {row['name']} | {fmt_t(row['wall'])} | {fmt_t(row['cpu'])} | {row['steps']} | {row['nfev']} | "
            f"{fmt_e(row['err40'])} | {fmt_e(row['errmax'])} | {', '.join(fmt_t(x) for x in row['rounds'])} |")
    add("")
    add(f"- oscadapt (default) / numbalsoda time per round: {', '.join(f'{x:.2f}' for x in W1['ratio_rounds'])}; "
        f"oscadapt's samples on the same grid as numbalsoda's: {'yes' if W1['same_grid'] else 'NO'}.")
    bd = W1["breakdown"]
    parts = bd["schedule"] + bd["encode"] + bd["integrate"] + bd["build"]
    add("- Where the end-to-end time goes (the default scenario, each part timed alone):")
    add("")
    add("| part | wall | share of the end-to-end time |")
    add("|---|---|---|")
    for key, label in (("schedule", "`sc.schedule()`"), ("encode", "`encode_schedule(schedule)`"),
                       ("integrate", "integrator call (`engine.run_encoded`: output arrays + compiled run)"),
                       ("build", "`build_trajectory` (Trajectory from the arrays)")):
        add(f"| {label} | {fmt_t(bd[key])} | {bd[key] / bd['e2e']:.0%} |")
    add(f"| sum of the parts | {fmt_t(parts)} | {parts / bd['e2e']:.0%} |")
    add(f"| `oa.simulate(sc, engine=\"fast\")` end to end | {fmt_t(bd['e2e'])} | 100% |")
    add("")
    free = b[3]
    dop_steps = next((st for n, _, st, _ in W1["base"] if "DOP853, plain" in n), None)
    add(f"- The integrator call costs {bd['integrate'] / bd['steps'] * 1e9:.0f} ns per accepted step and "
        f"{bd['integrate'] / bd['nfev'] * 1e9:.0f} ns per right-hand-side evaluation "
        f"({bd['steps']} steps, {bd['nfev']} evaluations including the dense output's).")
    if dop_steps:
        add(f"- Per step at equal step counts: oscadapt DOP853 with max_step 100 takes {free['steps']} steps, "
            f"{free['wall'] / free['steps'] * 1e9:.0f} ns a step end to end; numbalsoda does not report its steps: with "
            f"scipy DOP853's count at the same tolerances ({dop_steps} steps, no max_step, as Hairer's default), "
            f"numbalsoda's call is about {nb_w1['wall'] / dop_steps * 1e9:.0f} ns a step.")
    add("")
    add("Issue-4 baselines of the same run (errors at t = 40 against the same reference):")
    add("")
    add("| engine | wall | steps | error at t = 40 |")
    add("|---|---|---|---|")
    for name, t, steps, err in W1["base"]:
        add(f"| {name} | {fmt_t(t)} | {steps} | {fmt_e(err)} |")
    rt, tl, st, el = W1["loose"]
    add(f"| oscadapt fast, RK45, no max_step, rtol {rt:g} (the loosest with error <= {ERROR_TARGET_ISSUE4:g}) | "
        f"{fmt_t(tl)} | {st} | {fmt_e(el)} |")
    add("")
    add(f"- fast (default) vs solve_ivp RK45: **{W1['t_ivp'] / os_w1['wall']:.0f}x**; at the loosest tolerance "
        f"within {ERROR_TARGET_ISSUE4:g}: **{W1['t_ivp'] / tl:.0f}x** (issue 4: >= 200x at error <= "
        f"{ERROR_TARGET_ISSUE4:g}: {verdict(W1['t_ivp'] / tl >= 200)})")
    add(f"- fast (default) vs scalar C RK4 (dt = 1e-3): {W1['t_c'] / os_w1['wall']:.2f}x (issue 4: >= 1: "
        f"{verdict(W1['t_c'] / os_w1['wall'] >= 1)})")
    add(f"- fast (default) vs the reference engine: {W1['t_ref'] / os_w1['wall']:.0f}x")
    rp = W1["ref_profile"]
    add(f"- The reference engine's time is mostly call overhead: under cProfile one run takes {rp['total']:.1f} s, of "
        f"which {rp['cum']:.1f} s ({rp['cum'] / rp['total']:.0%}) is in `oscadapt.parts.declared_arity` "
        f"({rp['calls']} calls, `inspect.signature` on every call of a part's method; {rp['inspect_tottime']:.1f} s "
        "own time inside `inspect`). Every reference-engine time in this file (and so the W4 and "
        "fast-vs-reference ratios) carries it.")
    for n in W1["notes"]:
        add(f"- {n}")
    add("")

    # W2
    W2_nb_rounds, W2_os_rounds = W2["nb_w_rounds"], W2["os_w_rounds"]
    add(f"## W2: {N_BATCH} runs of hardening-spring, lambda3 = logspace(0, 2, {N_BATCH}), final states")
    add("")
    add("| engine | threads | wall | CPU (all threads) | oscadapt / numbalsoda time (per round) |")
    add("|---|---|---|---|---|")
    for nt in W2["threads"]:
        add(f"| numbalsoda DOP853 in a numba prange loop (peer) | {nt} | {fmt_t(W2['nb_w'][nt])} | {fmt_t(W2['nb_c'][nt])} | |")
        add(f"| oscadapt `simulate_many(summary=True)` | {nt} | {fmt_t(W2['os_w'][nt])} | {fmt_t(W2['os_c'][nt])} | "
            f"{', '.join(f'{x:.2f}' for x in W2['ratio_rounds'][nt])} |")
    fr = W2["free"]
    add(f"| oscadapt `simulate_many(summary=True)`, `solver.max_step = 100` | 1 | {fmt_t(fr['wall'])} | {fmt_t(fr['cpu'])} | "
        f"{fr['wall'] / W2['nb_w'][1]:.2f} (this round only) |")
    add(f"| oscadapt `simulate_many(summary=True)`, `output_dt = t_end` (equal work: final states) | 1 | "
        f"{fmt_t(EQ['final_w'])} | | {', '.join(f'{x / y:.2f}' for x, y in zip(EQ['final_rounds'], W2_nb_rounds))} |")
    add(f"| numbalsoda DOP853 prange, the 4001 samples of each run reduced to the summary's metrics in the loop "
        f"(equal work: `peers.numbalsoda_w2_samples`) | 1 | {fmt_t(EQ['samples_nb_w'])} | | "
        f"{', '.join(f'{x / y:.2f}' for x, y in zip(W2_os_rounds, EQ['samples_nb_rounds']))} (oscadapt summary / this) |")
    add("")
    add(f"- Equal work, final states: {EQ['final_steps']} steps in all; max | final_abs_x1 - abs(r_numbalsoda(40) - r_des) | "
        f"= {fmt_e(EQ['final_diff'])}.")
    add("- Equal work, the summary's metrics: max differences oscadapt vs numbalsoda over the 1000 runs: "
        + ", ".join(f"{k} {fmt_e(val)}" for k, val in EQ["agree"].items())
        + f"; settle_time defined for the same runs: {EQ['settle_same_nan']}, max difference {EQ['settle_diff']:.3g} s "
        f"(a sample either side of 0.01 moves it by 0.01 s); every numbalsoda call successful: {EQ['samples_ok']}.")
    add("- Why two equal-work rows: the summary's metrics (max |u|, the final-10% error, settle time, max |K|) are "
        "taken over the output samples, so `summary=True` on hardening-spring interpolates 4001 samples a run "
        "(about half of its time); numbalsoda's final-states loop computes none of them.")
    add(f"- With `solver.max_step = 100`: {fr['steps']} steps ({fr['steps'] / N_BATCH:.0f} a run); final states vs "
        f"numbalsoda's: max difference {fmt_e(fr['diff_max'])}.")
    add(f"- oscadapt: {W2['steps']} accepted steps over the {N_BATCH} runs ({W2['steps'] / N_BATCH:.0f} a run); "
        f"statuses {W2['status']}. numbalsoda: every call successful: {W2['nb_ok']}.")
    add(f"- Final states agree: max over the {N_BATCH} runs of | oscadapt final_abs_x1 - abs(r_numbalsoda(40) - r_des) | "
        f"= {fmt_e(W2['diff_max'])} (relative {fmt_e(W2['diff_rel'])}; |x1(40)| ranges over "
        f"{W2['x1_range'][0]:.2g} .. {W2['x1_range'][1]:.2g}).")
    add(f"- Against the reference on 5 evenly spread runs: numbalsoda max |r(40) - r_ref(40)| = {fmt_e(W2['err_nb'])}; "
        f"oscadapt max | final_abs_x1 - abs(r_ref(40) - r_des) | = {fmt_e(W2['err_os'])} (a lower bound of its "
        "|r(40) - r_ref(40)|; the summary holds |x1| only).")
    add("- The 2-thread rows share 2 cores with the other users of the machine (see the load average).")
    add("")
    add("Issue-4 batch baselines (same sweep; errors max over 5 runs of |r(40) - r_ref(40)|):")
    add("")
    add("| engine | wall | steps (all runs) | error |")
    add("|---|---|---|---|")
    for name, t, steps, err in r["batch_base"]:
        add(f"| {name} | {fmt_t(t)} | {steps} | {fmt_e(err)} |")
    ivp = next(t for n, t, *_ in r["batch_base"] if n.startswith("solve_ivp"))
    cvec = next(t for n, t, *_ in r["batch_base"] if "vectorised" in n)
    best = min(W2["os_w"].values())
    add("")
    add(f"- fast summary (best thread count) vs the solve_ivp loop: **{ivp / best:.0f}x** (issue 4: >= 100x: "
        f"{verdict(ivp / best >= 100)})")
    add(f"- fast summary on 1 thread vs vectorised C RK4 on 1 core: {W2['os_w'][1] / cvec:.2f}x the C time "
        f"(issue 4: <= 3x: {verdict(W2['os_w'][1] / cvec <= 3)})")
    add("")

    # W3
    add("## W3: input-relay (Fig. 14), switches located inside the steps")
    add("")
    add("| engine | wall | CPU | switches | steps (+ rejected) | r(30) | max abs(r) over the last 3 s |")
    add("|---|---|---|---|---|---|---|")
    add(f"| oscadapt fast, DOP853 (the scenario's) | {fmt_t(W3['os_wall'])} | {fmt_t(W3['os_cpu'])} | {W3['os_events']} | "
        f"{W3['os_steps']} (+ {W3['os_rejected']}) | {W3['os_r_end']:.3g} | {W3['os_tail']:.2g} |")
    add(f"| oscadapt fast, RK45 (Dormand-Prince 5(4), diffrax's method) | {fmt_t(W3['rk_wall'])} | {fmt_t(W3['rk_cpu'])} "
        f"| {W3['rk_events']} | {W3['rk_steps']} (+ {W3['rk_rejected']}) | {W3['rk_r_end']:.3g} | {W3['rk_tail']:.2g} |")
    add(f"| diffrax 0.7.2 Dopri5 + Event (optimistix Newton) restart loop in `jax.lax.while_loop` (peer) | "
        f"{fmt_t(W3['dx_wall'])} | {fmt_t(W3['dx_cpu'])} | {W3['dx_switches']} (sampled check run: "
        f"{W3['dx_check_switches']}) | {W3['dx_steps']} (+ {W3['dx_rejected']}) | {W3['dx_r_end']:.3g} | {W3['dx_tail']:.2g} |")
    add(f"| oscadapt reference engine | {fmt_t(W3['ref_wall'])} | | {W3['ref_events']} | {W3['ref_steps']} | | |")
    add("")
    w3b = W3["breakdown"]
    add(f"- Where oscadapt's time goes: one pass of the compiled integrator {fmt_t(w3b['one_pass'])} (a single run "
        f"has room for {w3b['first_pass_events']} events, `engine.SINGLE_RUN_EVENTS` or max_events + 1, so its "
        f"{W3['os_events']} take {w3b['passes']} pass(es)); `run_encoded` (output arrays and the pass) "
        f"{fmt_t(w3b['run_encoded'])}; `build_trajectory` (the event log and samples) {fmt_t(w3b['build'])}; "
        f"end to end {fmt_t(W3['os_wall'])}.")
    add(f"- diffrax / oscadapt time per round: {', '.join(f'{x:.2f}' for x in W3['ratio_rounds'])}; "
        f"diffrax's trace and compile in this process: {W3['dx_compile']:.2f} s (paid in every process).")
    add(f"- fast vs the reference engine: **{W3['ref_wall'] / W3['os_wall']:.0f}x** (issue 4: >= 50x: "
        f"{verdict(W3['ref_wall'] / W3['os_wall'] >= 50)}); max |r_fast - r_reference| over the samples "
        f"{fmt_e(W3['dr_ref'])}; max |r_fast - r_diffrax| {fmt_e(W3['dr_dx'])}; expected switches about {W3['expected']}.")
    add("")

    # W4
    add("## W4: state-space loops (Theorem 1 / Corollary 2)")
    add("")
    add(f"| scenario | fast | reference | reference / fast | steps fast / reference | max abs difference, "
        f"all columns | {N_BATCH} runs summary, 1 thread | 2 threads | steps (all runs) | statuses | settled |")
    add("|---|---|---|---|---|---|---|---|---|---|---|")
    for e in W4:
        add(f"| {e['path']} ({e['t_end']:g} s) | {fmt_t(e['fast'])} | {fmt_t(e['ref'])} | {e['ref'] / e['fast']:.0f}x | "
            f"{e['steps_fast']} / {e['steps_ref']} | {fmt_e(e['dmax'])} ({e['ncols']} columns) | "
            f"{fmt_t(e['batch'][1])} | {fmt_t(e['batch'].get(2, float('nan')))} | {e['batch_steps']} | "
            f"{e['status']} | {e['settled']} |")
    add("")
    add(f"- The sweeps vary `{W4_KEY}` over logspace(0, 2, {N_BATCH}). Runs 0, {N_BATCH // 2} and {N_BATCH - 1} "
        "of each summary batch take the same steps as single `oa.simulate(..., engine=\"fast\")` runs: "
        + ", ".join(f"{Path(e['path']).name} {'yes' if e['probe_equal'] else 'NO'}" for e in W4) + ".")
    add("- The reference-engine times carry the `oscadapt.parts.declared_arity` overhead measured under W1, "
        "which inflates the reference / fast ratios.")
    add("- A 1000-run sweep with the reference engine would take about "
        + ", ".join(f"{e['ref'] * N_BATCH:.0f} s ({Path(e['path']).name})" for e in W4)
        + " (1000 x one run).")
    add("")

    # stick-slip
    add("## stick-slip (Fig. 12, stiff; rtol 1e-8)")
    add("")
    add("| engine | wall | steps | Jacobians | max abs(r - r_reference) | K1 at the end |")
    add("|---|---|---|---|---|---|")
    for n, t, s, j, d, k in r["stick"]:
        add(f"| {n} | {fmt_t(t)} | {s} | {j} | {fmt_e(d)} | {k:.6f} |")
    add("")

    # compilation
    add("## Compilation (child processes, fresh `NUMBA_CACHE_DIR` and `OSCADAPT_CACHE_DIR`)")
    add("")
    if "error" not in cold:
        add(f"- Cold: a new process, empty caches, every paper scenario and variant with engine=\"fast\" (the "
            f"simulations of `oscadapt reproduce --engine fast`, without its figures and files): **{cold['total_s']:.1f} s** "
            f"= `import oscadapt` {cold['import_s']:.2f} s + `import oscadapt.sim.fast` {cold['import_fast_s']:.1f} s (the "
            f"integrator compiles at import: its entry points have explicit signatures) + the runs {cold['runs_s']:.1f} s; "
            f"the child process {cold['process_s']:.1f} s wall in all. Per scenario (its loop functions' compile + its "
            "runs): " + ", ".join(f"{sid} {t:.1f} s ({n} runs)" for sid, (t, n) in cold["per"].items()) + ".")
    else:
        add(f"- Cold: the child failed: {cold}")
    for k, err in enumerate(comp.get("failures", []), start=1):
        add(f"- A cold child failed and was retried with fresh caches (attempt {k}): {err}")
    if "error" not in warm:
        add(f"- Warm start (a new process, caches filled): `import oscadapt` {warm['import_s']:.2f} s, "
            f"`import oscadapt.sim.fast` {warm['import_fast_s']:.2f} s, first "
            f"`oa.simulate(sc, engine=\"fast\")` **{warm['first_s']:.2f} s**, second {fmt_t(warm['second_s'])}; "
            f"then every paper run ({warm['all_paper_runs']}) in {warm['all_paper_s']:.2f} s.")
    else:
        add(f"- Warm: the child failed: {warm}")
    if "error" not in new:
        add(f"- New loop structure (hardening-spring with `plant.stiffness = {{kind = \"tanh\", k = 1.0, w = 0.5}}`, "
            f"no event), in a new process after a cached run: first run **{new['first_s']:.2f} s**, second "
            f"{fmt_t(new['second_s'])} (status {new['status']}; {new['loop_modules']} loop modules in the cache).")
    else:
        add(f"- New structure: the child failed: {new}")
    add("")

    big = r["big"]
    add(f"## Summary batch, N = {N_BIG} (child process)")
    add("")
    if "error" in big:
        add(f"- the child failed: {big}")
    else:
        add(f"- wall time {big['wall_s']:.1f} s on {big['threads']} thread(s) (issue 4: < 60 s: "
            f"{verdict(big['wall_s'] < 60)}), peak memory of the process {big['peak_gib']:.2f} GiB (issue 4: < 2 GiB: "
            f"{verdict(big['peak_gib'] < 2)}); {big['converged']} runs converged, {big['diverged']} diverged.")
    add("")
    text = "\n".join(L) + "\n"
    (HERE / "RESULTS.md").write_text(text, encoding="utf-8")
    return text


def main() -> None:
    t_start = time.perf_counter()
    r: dict[str, Any] = {"date": datetime.datetime.now().isoformat(timespec="seconds"), "load_start": load(),
                         "machine": machine(), "versions": versions(), "git": git_state(), "loads": {}}
    numba.set_num_threads(1)
    steps: list[tuple[str, Callable[[], Any]]] = [
        ("w1", w1), ("w2", w2), ("batch_base", batch_baselines), ("w3", w3), ("w4", w4),
        ("stick", stick_slip_rows), ("comp", compilation), ("big", lambda: child(["--big"]))]
    for key, fn in steps:
        r["loads"][key] = load()
        print(f"{key} ... (load {r['loads'][key]})", flush=True)
        t0 = time.perf_counter()
        r[key] = fn()
        numba.set_num_threads(1)
        print(f"  {time.perf_counter() - t0:.1f} s", flush=True)
    r["load_end"] = load()
    r["elapsed"] = time.perf_counter() - t_start
    r["git_end"] = git_state()
    with open(Path(tempfile.gettempdir()) / "oscadapt-bench-results.pkl", "wb") as fh:  # to re-render on a bug
        pickle.dump(r, fh)
    print(write_results(r))


if __name__ == "__main__":
    if "--cold" in sys.argv:
        child_cold()
    elif "--warm" in sys.argv:
        child_warm()
    elif "--new-structure" in sys.argv:
        child_new_structure()
    elif "--big" in sys.argv:
        child_big()
    else:
        main()
