"""The peer baselines of issue 7's speed workloads: numbalsoda (W1, W2) and diffrax (W3).

Run ``python benchmarks/peers.py`` in an environment with the ``bench`` packages (numbalsoda,
jax, diffrax, equinox, optimistix); it prints a table. ``benchmarks/run.py`` can import the
functions instead and time them beside the fast engine in one process.

- W1 ``numbalsoda_w1``: one run of hardening-spring (Fig. 1) with its 0.01 s samples: Hairer's
  DOP853 (numbalsoda) with a numba ``cfunc`` right-hand side whose parameters come through the
  ``data`` array, one call per segment of the scenario's schedule (restarted at t = 20 from the
  end state with the new k3 and r_des), the samples assembled into one array.
- W2 ``numbalsoda_w2``: 1000 runs of it, lambda3 = logspace(0, 2, 1000), numbalsoda DOP853 in a
  numba ``prange`` loop, final states only, on one and on two threads; ``numbalsoda_w2_samples``:
  the same sweep doing the work of oscadapt's summary (every 0.01 s sample, reduced per run to
  the BatchSummary metrics in the compiled loop).
- W3 ``diffrax_w3``: input-relay (Fig. 14) with diffrax ``Dopri5``, a ``PIDController``, an
  ``Event`` on the relay's active guard located by ``optimistix.Newton`` and a restart loop in
  ``jax.lax.while_loop`` (each pass integrates to the next switch or t_end, flips the mode).

Every peer reads its parameters from the scenario's schedule (``oscadapt.load_scenario``) when
oscadapt imports, else from the scenario's TOML file. Wall times are medians of repeats after a
warm-up call, with the process CPU time beside them (on a shared machine a long call's wall time
includes waiting for a core); ``compile_s`` is the first call's excess over that median (for
numbalsoda it includes building the ``cfunc``), i.e. what a fresh process pays once. Nothing
here is cached on disk: numbalsoda's drivers and a jax jit compile again in every process.
``main`` exits non-zero when a correctness check fails (W1: |r(40) - r_ref(40)| <= 1e-8; W3:
the switch count within 1% of 7239 and |r| < 0.01 over the last 3 s).
"""

from __future__ import annotations

import functools
import importlib.metadata
import statistics
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from scipy.integrate import solve_ivp

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "src"))

SCENARIO = "hardening-spring"
RELAY = "input-relay"
N_BATCH = 1000
RTOL, ATOL = 1e-8, 1e-10
#: The reference of W1 and W2: scipy DOP853 at these tolerances.
REF_RTOL, REF_ATOL = 1e-12, 1e-14
#: numbalsoda's cap on the steps of one call (its default is 10 000).
MXSTEP = 1_000_000
#: The window of W3's convergence check: |r| < RELAY_TAIL_BOUND over [t_end - RELAY_TAIL, t_end].
RELAY_TAIL, RELAY_TAIL_BOUND = 3.0, 0.01
#: Switches of input-relay at rtol 1e-8 (oscadapt's reference engine, exact event location).
RELAY_SWITCHES_EXPECTED = 7239

# The segment dictionaries have run.py's keys (benchmarks/run.py: SEGMENT_FIELDS).
SEGMENT_FIELDS = ("t0", "t1", "mass", "b", "c", "k1", "k3", "rdes", "m0", "m1", "g00", "g01",
                  "g10", "g11", "lam")
# The layout of numbalsoda's ``data`` array for hardening-spring (one row per segment).
DATA_FIELDS = ("mass", "b", "c", "k1", "k3", "rdes", "m0", "m1", "g00", "g01", "g10", "g11", "lam")
D_MASS, D_B, D_C, D_K1, D_K3, D_RDES, D_M0, D_M1, D_G00, D_G01, D_G10, D_G11, D_LAM = range(len(DATA_FIELDS))
#: The metrics of ``numbalsoda_w2_samples``, in the order of its columns (oscadapt's BatchSummary
#: fields; settle_time is the raw last time above the tolerance, -inf if never).
W2_METRICS = ("final_abs_x1", "final_abs_x2", "err_final", "max_abs_u", "last_above", "max_abs_gain")
W2_N_METRICS = len(W2_METRICS)
#: BatchSummary's settle tolerance and the start of its final window (a fraction of t_end).
W2_SETTLE_TOL, W2_FINAL_FRACTION = 0.01, 0.9


# -- the scenarios' parameters ----------------------------------------------------------------
def _toml(scenario_id: str) -> dict:
    path = ROOT / "src" / "oscadapt" / "scenarios" / "paper" / f"{scenario_id}.toml"
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def _controller_fields(ctrl: dict) -> dict:
    lam12 = float(ctrl.get("lambda12", 0.0))
    return dict(m0=float(ctrl["p"]), m1=1.0, g00=float(ctrl["lambda1"]), g01=lam12, g10=lam12,
                g11=float(ctrl["lambda2"]), lam=float(ctrl["lambda3"]))


def hardening_segments() -> tuple[list[dict], np.ndarray, np.ndarray]:
    """The segments, initial state and sample times of hardening-spring.

    Returns
    -------
    segs
        One dict per segment of the schedule, with the keys ``SEGMENT_FIELDS``.
    y0
        The initial state [r, rdot, K1, K2, phi].
    t
        The sample times (0, 0.01, ..., 40).
    """
    try:
        import oscadapt as oa

        sched = oa.load_scenario(SCENARIO).schedule()
        segs = []
        for seg in sched.segments:
            plant, ctrl = seg.loop.plant, seg.loop.controller
            (g00, g01), (g10, g11) = ctrl.gain
            segs.append(dict(t0=seg.t_start, t1=seg.t_end, mass=plant.mass, b=plant.b,
                             c=plant.damping.c, k1=plant.stiffness.k1, k3=plant.stiffness.k3,
                             rdes=seg.loop.command.value, m0=ctrl.m[0], m1=ctrl.m[1], g00=g00,
                             g01=g01, g10=g10, g11=g11, lam=ctrl.lam))
        return segs, np.asarray(sched.y0(), dtype=float), np.asarray(sched.sample_times(), dtype=float)
    except Exception:  # noqa: BLE001 - the engine may be mid-rewrite: read the TOML file instead
        pass
    d = _toml(SCENARIO)
    plant = d["plant"]
    p = dict(mass=float(plant.get("mass", 1.0)), b=float(plant["b"]), c=float(plant["damping"]["c"]),
             k1=float(plant["stiffness"]["k1"]), k3=float(plant["stiffness"]["k3"]),
             rdes=float(d["command"]["value"]), **_controller_fields(d["controller"]))
    keys = {"plant.stiffness.k3": "k3", "plant.stiffness.k1": "k1", "plant.damping.c": "c",
            "plant.b": "b", "command.value": "rdes", "controller.lambda3": "lam"}
    t_end = float(d["t_end"])
    segs, t0 = [], 0.0
    for ev in sorted(d.get("events", []), key=lambda e: e["t"]):
        segs.append(dict(p, t0=t0, t1=float(ev["t"])))
        p = dict(p, **{keys[k]: float(v) for k, v in ev["set"].items()})
        t0 = float(ev["t"])
    segs.append(dict(p, t0=t0, t1=t_end))
    y0 = np.array([d["initial"]["r"], d["initial"].get("rdot", 0.0), 0.0, 0.0, 0.0], dtype=float)
    n = int(np.floor(t_end / 0.01 + 1e-9))
    t = np.arange(n + 1) * 0.01
    t[-1] = t_end
    return segs, y0, t


def relay_params() -> dict:
    """The parameters of input-relay (Fig. 14): one segment, the relay in the input path.

    Returns
    -------
    dict
        ``mass, b, c, k, M, delta, rdes, m0, m1, g00, g01, g10, g11, lam, t_end, y0``.
    """
    try:
        import oscadapt as oa

        sched = oa.load_scenario(RELAY).schedule()
        (seg,) = sched.segments
        plant, ctrl = seg.loop.plant, seg.loop.controller
        (g00, g01), (g10, g11) = ctrl.gain
        return dict(mass=plant.mass, b=plant.b, c=plant.damping.c, k=plant.stiffness.k,
                    M=plant.input_map.M, delta=plant.input_map.delta, rdes=seg.loop.command.value,
                    m0=ctrl.m[0], m1=ctrl.m[1], g00=g00, g01=g01, g10=g10, g11=g11, lam=ctrl.lam,
                    t_end=sched.t_end, y0=np.asarray(sched.y0(), dtype=float))
    except Exception:  # noqa: BLE001 - see hardening_segments
        pass
    d = _toml(RELAY)
    plant = d["plant"]
    return dict(mass=float(plant.get("mass", 1.0)), b=float(plant["b"]), c=float(plant["damping"]["c"]),
                k=float(plant["stiffness"]["k"]), M=float(plant["input"]["M"]),
                delta=float(plant["input"]["delta"]), rdes=float(d["command"]["value"]),
                **_controller_fields(d["controller"]), t_end=float(d["t_end"]),
                y0=np.array([d["initial"]["r"], d["initial"].get("rdot", 0.0), 0.0, 0.0, 0.0]))


def _segment_data(segs: list[dict]) -> np.ndarray:
    return np.array([[float(p[name]) for name in DATA_FIELDS] for p in segs], dtype=np.float64)


def _segment_sample_bounds(segs: list[dict], t: np.ndarray) -> np.ndarray:
    """idx[k] = the sample index of segment k's start; idx[-1] = the last sample (t_end)."""
    idx = []
    for p in segs:
        i = int(np.argmin(np.abs(t - p["t0"])))
        if abs(t[i] - p["t0"]) > 1e-9:
            raise ValueError(f"segment boundary t = {p['t0']} is not a sample time")
        idx.append(i)
    if abs(t[-1] - segs[-1]["t1"]) > 1e-9:
        raise ValueError("the last sample is not the end of the last segment")
    return np.array([*idx, t.size - 1], dtype=np.int64)


def _exact_grid(segs: list[dict], t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sample times with the segment boundaries exactly as the schedule states them, and
    the segments' sample bounds (``_segment_sample_bounds``)."""
    idx = _segment_sample_bounds(segs, t)
    t = t.copy()
    for k, p in enumerate(segs):
        t[idx[k]] = p["t0"]
    t[-1] = segs[-1]["t1"]
    return t, idx


# -- timing ------------------------------------------------------------------------------------
def median_time(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    """The median wall time of ``repeats`` calls of ``fn`` and the last result."""
    wall, _, result = median_times(fn, repeats)
    return wall, result


def median_times(fn: Callable[[], Any], repeats: int) -> tuple[float, float, Any]:
    """The medians of the wall time and of the process CPU time of ``repeats`` calls, and the last result.

    On a machine shared with other work the wall time of a long call includes the time it waited
    for a core; the CPU time of a one-thread call does not (it sums the threads of a parallel one).
    """
    walls, cpus, result = [], [], None
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        result = fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), result


def _by_threads(run: Callable[[], Any], threads: tuple[int, ...], repeats: int):
    """``run`` timed on each thread count numba allows (numba.set_num_threads, restored after):
    (wall medians, CPU medians, results, the first call's wall time), each by thread count."""
    import numba

    saved = numba.get_num_threads()
    walls, cpus, results, firsts = {}, {}, {}, {}
    try:
        for nt in threads:
            if nt > numba.config.NUMBA_NUM_THREADS:
                continue
            numba.set_num_threads(nt)
            t1 = time.perf_counter()
            run()
            firsts[nt] = time.perf_counter() - t1
            walls[nt], cpus[nt], results[nt] = median_times(run, repeats)
    finally:
        numba.set_num_threads(saved)
    return walls, cpus, results, firsts


def _first_then_median(fn: Callable[[], Any], repeats: int) -> tuple[float, float, float, Any]:
    """(first call, median wall and CPU time of the next ``repeats`` calls, result)."""
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    wall, cpu, result = median_times(fn, repeats)
    return first, wall, cpu, result


def versions() -> dict[str, str]:
    """The versions of the peers' packages that are installed."""
    out = {}
    for name in ("numpy", "scipy", "numba", "numbalsoda", "jax", "jaxlib", "diffrax", "equinox",
                 "optimistix"):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


# -- the reference solution (W1, W2) ------------------------------------------------------------
def plain_rhs(t: float, y: np.ndarray, p: dict) -> list[float]:
    """The hardening-spring closed loop, (22)-(24) with the gain matrix G: y = [r, rdot, K1, K2, phi]."""
    x1 = y[0] - p["rdes"]
    x2 = y[1]
    u = y[4] + y[2] * x1 + y[3] * x2
    s = p["m0"] * x1 + p["m1"] * x2
    return [y[1], (p["b"] * u - p["c"] * y[1] - p["k1"] * y[0] - p["k3"] * y[0] ** 3) / p["mass"],
            -s * (p["g00"] * x1 + p["g01"] * x2), -s * (p["g10"] * x1 + p["g11"] * x2), -p["lam"] * s]


def reference_solution(segs: list[dict] | None = None, y0: np.ndarray | None = None,
                       t: np.ndarray | None = None, lam: float | None = None) -> np.ndarray:
    """scipy ``solve_ivp(method="DOP853", rtol=1e-12, atol=1e-14)`` on each segment.

    Parameters
    ----------
    segs, y0, t
        The schedule, initial state and sample times (default: hardening-spring's).
    lam
        Overrides lambda3 in every segment (the W2 sweep).

    Returns
    -------
    numpy.ndarray
        The states at the sample times, shape (len(t), 5).
    """
    if segs is None:
        segs, y0_s, t_s = hardening_segments()
        y0 = y0_s if y0 is None else y0
        t = t_s if t is None else t
    idx = _segment_sample_bounds(segs, t)
    out = np.empty((t.size, 5))
    y = np.array(y0, dtype=float)
    for k, p in enumerate(segs):
        p = dict(p, lam=p["lam"] if lam is None else lam)
        te = t[idx[k]: idx[k + 1] + 1].copy()
        te[0], te[-1] = p["t0"], p["t1"]
        sol = solve_ivp(plain_rhs, (p["t0"], p["t1"]), y, method="DOP853", rtol=REF_RTOL,
                        atol=REF_ATOL, t_eval=te, args=(p,))
        if not sol.success:
            raise RuntimeError(f"the reference solution failed: {sol.message}")
        out[idx[k]: idx[k + 1] + 1] = sol.y.T
        y = sol.y[:, -1]
    return out


def w1_error(y: np.ndarray, y_ref: np.ndarray) -> tuple[float, float]:
    """(max over the samples of |r - r_ref|, |r(40) - r_ref(40)|) of a W1 result."""
    return float(np.max(np.abs(y[:, 0] - y_ref[:, 0]))), float(abs(y[-1, 0] - y_ref[-1, 0]))


# -- numbalsoda (W1, W2) ------------------------------------------------------------------------
@functools.cache
def _numbalsoda_build() -> tuple[int, Callable, Callable, Callable, float, Callable]:
    """Compile the cfunc right-hand side and the drivers: (address, w1, w2, dop853, build
    seconds, w2_samples)."""
    import numba as nb
    from numbalsoda import dop853, lsoda_sig

    t0 = time.perf_counter()

    @nb.cfunc(lsoda_sig)
    def rhs(t, y, dy, p):
        x1 = y[0] - p[D_RDES]
        x2 = y[1]
        u = y[4] + y[2] * x1 + y[3] * x2
        s = p[D_M0] * x1 + p[D_M1] * x2
        dy[0] = y[1]
        dy[1] = (p[D_B] * u - p[D_C] * y[1] - p[D_K1] * y[0] - p[D_K3] * y[0] * y[0] * y[0]) / p[D_MASS]
        dy[2] = -s * (p[D_G00] * x1 + p[D_G01] * x2)
        dy[3] = -s * (p[D_G10] * x1 + p[D_G11] * x2)
        dy[4] = -p[D_LAM] * s

    build_s = time.perf_counter() - t0

    @nb.njit
    def w1(funcptr, y0, t, idx, data, rtol, atol, mxstep):
        out = np.empty((t.size, y0.size))
        y = y0.copy()
        ok = True
        for k in range(data.shape[0]):
            a, b = idx[k], idx[k + 1]
            usol, success = dop853(funcptr, y, t[a: b + 1], data[k], rtol, atol, mxstep)
            out[a: b + 1] = usol
            y = usol[-1].copy()
            ok = ok and success
        return out, ok

    @nb.njit(parallel=True)
    def w2(funcptr, y0, tb, data, lam, rtol, atol, mxstep):
        n = lam.size
        out = np.empty((n, y0.size))
        ok = np.empty(n, dtype=np.bool_)
        for i in nb.prange(n):
            y = y0.copy()
            d = np.empty(data.shape[1])
            te = np.empty(2)
            good = True
            for k in range(data.shape[0]):
                d[:] = data[k]
                d[D_LAM] = lam[i]
                te[0] = tb[k]
                te[1] = tb[k + 1]
                usol, success = dop853(funcptr, y, te, d, rtol, atol, mxstep)
                y = usol[1].copy()
                good = good and success
            out[i] = y
            ok[i] = good
        return out, ok

    @nb.njit(parallel=True)
    def w2_samples(funcptr, y0, t, idx, data, lam, rtol, atol, mxstep, settle_tol, final_from):
        """The sweep with every sample, reduced per run to the metrics of oscadapt's BatchSummary."""
        n = lam.size
        metrics = np.empty((n, W2_N_METRICS))
        ok = np.empty(n, dtype=np.bool_)
        for i in nb.prange(n):
            y = y0.copy()
            d = np.empty(data.shape[1])
            good = True
            err_final = 0.0
            max_u = 0.0
            max_gain = 0.0
            last_above = -np.inf
            a1 = a2 = 0.0
            for k in range(data.shape[0]):
                d[:] = data[k]
                d[D_LAM] = lam[i]
                a, b = idx[k], idx[k + 1]
                usol, success = dop853(funcptr, y, t[a: b + 1], d, rtol, atol, mxstep)
                good = good and success
                y = usol[-1].copy()
                # a boundary sample belongs to the segment it starts (as oscadapt's schedule)
                stop = b + 1 if k == data.shape[0] - 1 else b
                for j in range(a, stop):
                    row = usol[j - a]
                    a1 = abs(row[0] - d[D_RDES])
                    a2 = abs(row[1])
                    err = max(a1, a2)
                    u = row[4] + row[2] * (row[0] - d[D_RDES]) + row[3] * row[1]
                    max_u = max(max_u, abs(u))
                    max_gain = max(max_gain, abs(row[2]), abs(row[3]))
                    if err > settle_tol:
                        last_above = t[j]
                    if t[j] >= final_from:
                        err_final = max(err_final, err)
            metrics[i, 0] = a1
            metrics[i, 1] = a2
            metrics[i, 2] = err_final
            metrics[i, 3] = max_u
            metrics[i, 4] = last_above
            metrics[i, 5] = max_gain
            ok[i] = good
        return metrics, ok

    return rhs.address, w1, w2, dop853, build_s, w2_samples


@dataclass
class W1Result:
    """One sampled run of hardening-spring (numbalsoda DOP853).

    Attributes
    ----------
    t, y
        The sample times and the states [r, rdot, K1, K2, phi] there, shape (4001, 5).
    r_end
        r(40).
    wall_s
        Median wall time of the user-visible call: the per-segment dop853 calls and the assembly
        of the samples into one array, in one numba-compiled driver.
    cpu_s
        Median process CPU time of that call.
    wall_python_s
        The same written as a plain Python loop over the segments (dop853 called from Python,
        np.concatenate of the parts): the other way a user would write it.
    compile_s
        What a fresh process pays once: the cfunc build and the first call's excess.
    ok
        Every dop853 call reported success.
    """

    t: np.ndarray
    y: np.ndarray
    r_end: float
    wall_s: float
    cpu_s: float
    wall_python_s: float
    compile_s: float
    ok: bool

    @property
    def r(self) -> np.ndarray:
        return self.y[:, 0]


def numbalsoda_w1(rtol: float = RTOL, atol: float = ATOL, repeats: int = 51,
                  segs: list[dict] | None = None, y0: np.ndarray | None = None,
                  t: np.ndarray | None = None) -> W1Result:
    """W1: hardening-spring with its 0.01 s samples, numbalsoda DOP853 restarted at each segment.

    Parameters
    ----------
    rtol, atol
        The tolerances of dop853.
    repeats
        Timed calls after the warm-up call.
    segs, y0, t
        The schedule, initial state and sample times (default: hardening-spring's).

    Returns
    -------
    W1Result
    """
    if segs is None:
        segs, y0_s, t_s = hardening_segments()
        y0 = y0_s if y0 is None else y0
        t = t_s if t is None else t
    built_here = _numbalsoda_build.cache_info().currsize == 0  # this call compiles the cfunc
    funcptr, w1, _, dop853, build_s, _ = _numbalsoda_build()
    y0 = np.ascontiguousarray(y0, dtype=np.float64)
    data = _segment_data(segs)
    t, idx = _exact_grid(segs, t)
    run = lambda: w1(funcptr, y0, t, idx, data, rtol, atol, MXSTEP)  # noqa: E731
    first, wall, cpu, (y, ok) = _first_then_median(run, repeats)
    parts_t = [t[idx[k]: idx[k + 1] + 1].copy() for k in range(len(segs))]

    def run_python():
        y_, parts, good = y0, [], True
        for k in range(len(segs)):
            usol, success = dop853(funcptr, y_, parts_t[k], data[k], rtol, atol, MXSTEP)
            parts.append(usol if k == 0 else usol[1:])
            y_, good = usol[-1].copy(), good and success
        return np.concatenate(parts), good

    run_python()
    wall_py, (y_py, ok_py) = median_time(run_python, repeats)
    if not np.array_equal(y_py, y):
        raise RuntimeError("numbalsoda: the two drivers disagree")
    compile_s = (build_s if built_here else 0.0) + first - wall
    return W1Result(t=t, y=y, r_end=float(y[-1, 0]), wall_s=wall, cpu_s=cpu, wall_python_s=wall_py,
                    compile_s=compile_s, ok=bool(ok and ok_py))


@dataclass
class W2Result:
    """1000 runs of hardening-spring, final states only (numbalsoda DOP853 in a prange loop).

    Attributes
    ----------
    lam3
        The lambda3 of each run.
    y_end
        The final states, shape (N, 5).
    wall_s
        Median wall time by thread count (numba.set_num_threads).
    cpu_s
        Median process CPU time by thread count (all threads together).
    compile_s
        The first call's excess over the one-thread median (plus the cfunc build if this call
        compiled it).
    ok
        Every dop853 call of every run reported success.
    """

    lam3: np.ndarray
    y_end: np.ndarray
    wall_s: dict[int, float]
    cpu_s: dict[int, float]
    compile_s: float
    ok: bool


def numbalsoda_w2(lambda3_values: np.ndarray | None = None, rtol: float = RTOL, atol: float = ATOL,
                  threads: tuple[int, ...] = (1, 2), repeats: int = 3,
                  segs: list[dict] | None = None, y0: np.ndarray | None = None) -> W2Result:
    """W2: the lambda3 sweep of hardening-spring, numbalsoda DOP853 in a numba ``prange`` loop.

    Each run calls dop853 once per segment with t_eval = [t0, t1] (the smallest sample set
    numbalsoda accepts: its first entry is the initial time).

    Parameters
    ----------
    lambda3_values
        The lambda3 of each run (default logspace(0, 2, 1000)).
    rtol, atol
        The tolerances of dop853.
    threads
        The thread counts to time (those above numba's maximum are skipped).
    repeats
        Timed calls per thread count after the warm-up call.
    segs, y0
        The schedule and initial state (default: hardening-spring's).

    Returns
    -------
    W2Result
    """
    if lambda3_values is None:
        lambda3_values = np.logspace(0, 2, N_BATCH)
    if segs is None:
        segs, y0_s, _ = hardening_segments()
        y0 = y0_s if y0 is None else y0
    lam = np.ascontiguousarray(lambda3_values, dtype=np.float64)
    built_here = _numbalsoda_build.cache_info().currsize == 0
    funcptr, _, w2, _, build_s, _ = _numbalsoda_build()
    y0 = np.ascontiguousarray(y0, dtype=np.float64)
    data = _segment_data(segs)
    tb = np.array([p["t0"] for p in segs] + [segs[-1]["t1"]], dtype=np.float64)
    run = lambda: w2(funcptr, y0, tb, data, lam, rtol, atol, MXSTEP)  # noqa: E731
    walls, cpus, results, firsts = _by_threads(run, threads, repeats)
    y_end = results[min(results)][0]
    if any(not np.array_equal(y, y_end) for y, _ in results.values()):
        raise RuntimeError("numbalsoda: the thread counts disagree")
    ok = all(bool(np.all(good)) for _, good in results.values())
    compile_s = (build_s if built_here else 0.0) + firsts[min(firsts)] - walls[min(walls)]
    return W2Result(lam3=lam, y_end=y_end, wall_s=walls, cpu_s=cpus, compile_s=compile_s, ok=ok)


@dataclass
class W2SamplesResult:
    """The W2 sweep doing the summary's work: every 0.01 s sample, reduced to the metrics.

    Attributes
    ----------
    lam3
        The lambda3 of each run.
    metrics
        Shape (N, len(W2_METRICS)): the columns ``W2_METRICS``.
    wall_s, cpu_s
        Median wall and process CPU time by thread count.
    ok
        Every dop853 call of every run reported success.
    """

    lam3: np.ndarray
    metrics: np.ndarray
    wall_s: dict[int, float]
    cpu_s: dict[int, float]
    ok: bool

    def column(self, name: str) -> np.ndarray:
        return self.metrics[:, W2_METRICS.index(name)]


def numbalsoda_w2_samples(lambda3_values: np.ndarray | None = None, rtol: float = RTOL,
                          atol: float = ATOL, threads: tuple[int, ...] = (1,), repeats: int = 3,
                          ) -> W2SamplesResult:
    """W2 at the summary's work: numbalsoda DOP853 in a ``prange`` loop producing each run's 4001
    samples (W1's driver) and reducing them to oscadapt's ``BatchSummary`` metrics (|x1|, |x2|
    at the end, the final-10% error, max |u|, the last time above 0.01, max |K|) in the same
    compiled loop, so no run's samples outlive it.

    Parameters
    ----------
    lambda3_values
        The lambda3 of each run (default logspace(0, 2, 1000)).
    rtol, atol
        The tolerances of dop853.
    threads
        The thread counts to time.
    repeats
        Timed calls per thread count after the warm-up call.

    Returns
    -------
    W2SamplesResult
    """
    if lambda3_values is None:
        lambda3_values = np.logspace(0, 2, N_BATCH)
    segs, y0, t = hardening_segments()
    lam = np.ascontiguousarray(lambda3_values, dtype=np.float64)
    funcptr, _, _, _, _, w2_samples = _numbalsoda_build()
    y0 = np.ascontiguousarray(y0, dtype=np.float64)
    data = _segment_data(segs)
    t, idx = _exact_grid(segs, t)
    final_from = W2_FINAL_FRACTION * segs[-1]["t1"]
    run = lambda: w2_samples(funcptr, y0, t, idx, data, lam, rtol, atol, MXSTEP,  # noqa: E731
                             W2_SETTLE_TOL, final_from)
    walls, cpus, results, _ = _by_threads(run, threads, repeats)
    metrics = results[min(results)][0]
    ok = all(bool(np.all(good)) for _, good in results.values())
    return W2SamplesResult(lam3=lam, metrics=metrics, wall_s=walls, cpu_s=cpus, ok=ok)


def w2_error(result: W2Result, n_check: int = 5) -> float:
    """The max over ``n_check`` evenly spread runs of |r(40) - r_ref(40)| (scipy DOP853, rtol 1e-12)."""
    segs, y0, _ = hardening_segments()
    t_ends = np.array([p["t0"] for p in segs] + [segs[-1]["t1"]])
    err = 0.0
    for i in np.linspace(0, result.lam3.size - 1, n_check).astype(int):
        ref = reference_solution(segs, y0, t_ends, lam=float(result.lam3[i]))
        err = max(err, abs(result.y_end[i, 0] - ref[-1, 0]))
    return float(err)


# -- diffrax (W3) ---------------------------------------------------------------------------------
@dataclass
class W3Result:
    """input-relay with diffrax Dopri5 and an Event restart loop in jax.lax.while_loop.

    Attributes
    ----------
    y_end
        The state [r, rdot, K1, K2, phi] at t_end.
    r_end
        r(t_end).
    switches
        Relay switches located.
    steps, rejected
        Accepted and rejected Dopri5 steps over all passes.
    wall_s
        Median wall time of the jitted call (the whole restart loop).
    cpu_s
        Median process CPU time of that call.
    compile_s
        Trace and XLA compilation: the first call's excess over the median.
    failures
        Passes that ended neither at an event nor at t_end (0 for a good run).
    samples
        With ``check=True``: r at the 0.01 s grid from a second, untimed run whose passes also
        stop at every sample time (the grid is the passes' extra end points; the switches it
        finds are ``check_switches``); else None.
    """

    y_end: np.ndarray
    r_end: float
    switches: int
    steps: int
    rejected: int
    wall_s: float
    cpu_s: float
    compile_s: float
    failures: int
    samples: np.ndarray | None = None
    check_switches: int | None = None
    options: dict = field(default_factory=dict)

    def tail_max_abs_r(self, t_end: float, tail: float = RELAY_TAIL) -> float:
        """max |r| over the samples in [t_end - tail, t_end] (needs ``check=True``)."""
        if self.samples is None:
            raise ValueError("run diffrax_w3(check=True) for the samples")
        t, r = self.samples
        return float(np.max(np.abs(r[t >= t_end - tail - 1e-9])))


@functools.cache
def _diffrax_loop(rtol: float, atol: float, newton_rtol: float, newton_atol: float,
                  warm_dt0: bool, max_steps: int) -> Callable:
    """The jitted restart loop: f(y0, mode0, prm, t_stops) -> carry (compiled per t_stops shape)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import diffrax as dfx
    import jax.numpy as jnp
    import optimistix as optx

    # prm = [mass, b, c, k, M, delta, rdes, m0, m1, g00, g01, g10, g11, lam]
    def vector_field(t, y, args):
        mode, prm = args
        x1 = y[0] - prm[6]
        x2 = y[1]
        s = prm[7] * x1 + prm[8] * x2
        # the relay's output M mode depends on the mode only; u enters through the guard
        return jnp.stack([y[1], (prm[1] * prm[4] * mode - prm[2] * y[1] - prm[3] * y[0]) / prm[0],
                          -s * (prm[9] * x1 + prm[10] * x2), -s * (prm[11] * x1 + prm[12] * x2),
                          -prm[13] * s])

    def guard(t, y, args, **kwargs):
        # mode +1: u + delta crossing downward; mode -1: u - delta crossing upward. Both are a
        # downward crossing of delta + mode u, which is 2 delta > 0 right after a switch.
        mode, prm = args
        u = y[4] + y[2] * (y[0] - prm[6]) + y[3] * y[1]
        return prm[5] + mode * u

    term = dfx.ODETerm(vector_field)
    solver = dfx.Dopri5()
    controller = dfx.PIDController(rtol=rtol, atol=atol)
    event = dfx.Event(guard, root_finder=optx.Newton(rtol=newton_rtol, atol=newton_atol),
                      direction=False)
    saveat = dfx.SaveAt(t1=True)

    @jax.jit
    def run(y0, mode0, prm, t_stops):
        n_stops = t_stops.shape[0]

        def body(carry):
            t, y, mode, j, out, switches, steps, rejected, failures, dt = carry
            sol = dfx.diffeqsolve(term, solver, t, t_stops[j], dt if warm_dt0 else None, y,
                                  args=(mode, prm), stepsize_controller=controller, event=event,
                                  saveat=saveat, max_steps=max_steps, throw=False)
            hit = sol.result == dfx.RESULTS.event_occurred
            reached = sol.result == dfx.RESULTS.successful
            t1, y1 = sol.ts[-1], sol.ys[-1]
            out = out.at[j].set(jnp.where(reached, y1, out[j]))
            return (t1, y1, jnp.where(hit, -mode, mode), j + reached.astype(j.dtype), out,
                    switches + hit, steps + sol.stats["num_accepted_steps"],
                    rejected + sol.stats["num_rejected_steps"], failures + (~hit & ~reached),
                    jnp.clip(t1 - t, 1e-8, 0.1))

        def cond(carry):
            return (carry[3] < n_stops) & (carry[8] == 0)

        zero = jnp.zeros((), dtype=jnp.int64)
        init = (jnp.zeros((), dtype=y0.dtype), y0, mode0, zero, jnp.zeros((n_stops, y0.shape[0]), y0.dtype),
                zero, zero, zero, zero, jnp.asarray(1e-3, dtype=y0.dtype))
        return jax.lax.while_loop(cond, body, init)

    return run


def diffrax_w3(rtol: float = RTOL, atol: float = ATOL, newton_tol: tuple[float, float] | None = None,
               warm_dt0: bool = True, repeats: int = 7, check: bool = True,
               max_steps: int = 100_000, params: dict | None = None) -> W3Result:
    """W3: input-relay with diffrax, the relay's switches located by an Event and restarted.

    Parameters
    ----------
    rtol, atol
        The tolerances of the PIDController.
    newton_tol
        (rtol, atol) of optimistix.Newton locating the switch (default: the solver's).
    warm_dt0
        True (the faster): dt0 = the previous pass's length (clipped to [1e-8, 0.1]; 1e-3 for
        the first pass); False: dt0 = None, diffrax's initial-step heuristic at every pass,
        whose first step is rejected at about 6 passes in 7 here.
    repeats
        Timed calls after the warm-up call.
    check
        Also run the loop with the 0.01 s sample times as extra pass ends (untimed), for the
        convergence check over the last 3 s.
    max_steps
        diffrax's cap on the steps of one pass.
    params
        The loop's parameters (default: ``relay_params()``).

    Returns
    -------
    W3Result
    """
    import jax
    import jax.numpy as jnp

    prm_d = relay_params() if params is None else params
    if newton_tol is None:
        newton_tol = (rtol, atol)
    loop = _diffrax_loop(rtol, atol, float(newton_tol[0]), float(newton_tol[1]), bool(warm_dt0), max_steps)
    y0_np = np.asarray(prm_d["y0"], dtype=np.float64)
    u0 = y0_np[4] + y0_np[2] * (y0_np[0] - prm_d["rdes"]) + y0_np[3] * y0_np[1]
    mode0 = -1.0 if u0 < 0 else 1.0  # M sign(u(0)) inside the band (+M at 0), else the side it is on
    names = ("mass", "b", "c", "k", "M", "delta", "rdes", "m0", "m1", "g00", "g01", "g10", "g11", "lam")
    prm = jnp.asarray([float(prm_d[n]) for n in names], dtype=jnp.float64)
    y0, m0 = jnp.asarray(y0_np), jnp.asarray(mode0, dtype=jnp.float64)
    t_end = float(prm_d["t_end"])
    stops = jnp.asarray([t_end], dtype=jnp.float64)
    run = lambda: jax.block_until_ready(loop(y0, m0, prm, stops))  # noqa: E731
    first, wall, cpu, carry = _first_then_median(run, repeats)
    t1, y1, _, _, _, switches, steps, rejected, failures, _ = (np.asarray(c) for c in carry)
    res = W3Result(y_end=y1.copy(), r_end=float(y1[0]), switches=int(switches), steps=int(steps),
                   rejected=int(rejected), wall_s=wall, cpu_s=cpu, compile_s=first - wall, failures=int(failures),
                   options=dict(rtol=rtol, atol=atol, newton_tol=tuple(newton_tol), warm_dt0=warm_dt0))
    if int(failures) or abs(float(t1) - t_end) > 1e-9:
        raise RuntimeError(f"diffrax: the loop stopped at t = {float(t1)} with {int(failures)} failed pass(es)")
    if check:
        n = int(np.floor(t_end / 0.01 + 1e-9))
        grid = np.arange(1, n + 1) * 0.01
        grid[-1] = t_end
        carry = loop(y0, m0, prm, jnp.asarray(grid))
        if int(carry[8]) or int(carry[3]) != grid.size:
            raise RuntimeError(f"diffrax: the sampled check run stopped at t = {float(carry[0])}")
        out = np.asarray(carry[4])
        res.samples = np.vstack([np.concatenate([[0.0], grid]), np.concatenate([[y0_np[0]], out[:, 0]])])
        res.check_switches = int(carry[5])
    return res


# -- the table --------------------------------------------------------------------------------
def _fmt(s: float) -> str:
    return f"{s * 1e3:.3g} ms" if s < 1 else f"{s:.3g} s"


def main(argv: list[str] | None = None) -> None:
    """Run W1-W3 and print a table (``--oscadapt`` also checks W3 against the reference engine)."""
    argv = sys.argv[1:] if argv is None else argv
    import numba

    vers = versions()
    rows: list[tuple[str, ...]] = []
    print("W1 numbalsoda ...", flush=True)
    w1 = numbalsoda_w1()
    y_ref = reference_solution()
    err_max, err_end = w1_error(w1.y, y_ref)
    rows.append(("W1 hardening-spring, 4001 samples", "numbalsoda DOP853, njit driver over the segments",
                 _fmt(w1.wall_s), _fmt(w1.cpu_s), _fmt(w1.compile_s),
                 f"max |r - r_ref| {err_max:.2g}, |r(40) - r_ref(40)| {err_end:.2g}"))
    rows.append(("W1 hardening-spring, 4001 samples", "numbalsoda DOP853, Python loop + np.concatenate",
                 _fmt(w1.wall_python_s), "", "(same)", "(the same samples)"))
    print(f"  r(40) = {w1.r_end:.12f}, r_ref(40) = {y_ref[-1, 0]:.12f}, ok = {w1.ok}", flush=True)

    print("W2 numbalsoda prange ...", flush=True)
    w2 = numbalsoda_w2()
    err2 = w2_error(w2)
    for nt, wall in w2.wall_s.items():
        rows.append((f"W2 {w2.lam3.size} runs, lambda3 sweep, final states",
                     f"numbalsoda DOP853 in prange, {nt} thread(s)", _fmt(wall), _fmt(w2.cpu_s[nt]),
                     _fmt(w2.compile_s) if nt == min(w2.wall_s) else "(same)",
                     f"max |r(40) - r_ref(40)| (5 runs) {err2:.2g}"))
    print(f"  ok = {w2.ok}, numba threads available {numba.config.NUMBA_NUM_THREADS}, "
          f"threading layer {numba.threading_layer()}", flush=True)

    print("W3 diffrax ...", flush=True)
    t_end = float(relay_params()["t_end"])
    w3s = [diffrax_w3(warm_dt0=True), diffrax_w3(warm_dt0=False)]
    for w3 in w3s:
        dt0 = "previous pass length" if w3.options["warm_dt0"] else "None"
        tail = f", max |r| over the last 3 s {w3.tail_max_abs_r(t_end):.2g}" if w3.samples is not None else ""
        rows.append(("W3 input-relay, switches located", f"diffrax Dopri5 + Event(Newton) restart loop, dt0 = {dt0}",
                     _fmt(w3.wall_s), _fmt(w3.cpu_s), _fmt(w3.compile_s),
                     f"{w3.switches} switches, r(30) {w3.r_end:.3g}{tail}, steps {w3.steps} + {w3.rejected} rejected"))
        print(f"  dt0 = {dt0}: y(30) = {np.array2string(w3.y_end, precision=6)}, {w3.switches} switches "
              f"(expected about {RELAY_SWITCHES_EXPECTED}); the sampled check run: {w3.check_switches}", flush=True)
    if "--oscadapt" in argv:
        import oscadapt as oa

        tr = oa.simulate_reference(oa.load_scenario(RELAY).schedule())
        print(f"  oscadapt reference engine: {tr.diagnostics['events']} switches, r(30) = {tr['r'][-1]:.3g}, "
              "max |r_diffrax - r_reference| on the samples "
              + ", ".join(f"{np.max(np.abs(w3.samples[1] - tr['r'])):.2g}" for w3 in w3s))

    head = ("workload", "peer", "wall", "CPU", "compile", "error / switches")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    print()
    for r in [head, tuple("-" * w for w in widths), *rows]:
        print("| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |")
    print()
    print("versions: " + ", ".join(f"{k} {v}" for k, v in vers.items()))
    bad = []
    if not (w1.ok and err_end <= 1e-8):
        bad.append(f"W1: ok = {w1.ok}, |r(40) - r_ref(40)| = {err_end:.2g} > 1e-8")
    if not w2.ok:
        bad.append("W2: a dop853 call failed")
    for w3 in w3s:
        for n in (w3.switches, w3.check_switches):
            if abs(n - RELAY_SWITCHES_EXPECTED) > 0.01 * RELAY_SWITCHES_EXPECTED:
                bad.append(f"W3 {w3.options}: {n} switches, expected about {RELAY_SWITCHES_EXPECTED}")
        if w3.tail_max_abs_r(t_end) >= RELAY_TAIL_BOUND:
            bad.append(f"W3 {w3.options}: max |r| over the last {RELAY_TAIL:g} s = {w3.tail_max_abs_r(t_end):.2g}")
    for line in bad:
        print("CHECK FAILED: " + line)
    if bad:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
