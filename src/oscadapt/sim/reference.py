"""The reference engine: scipy's integrators driven through a hybrid (mode-switching) loop.

Within a segment and a discrete state the vector field is smooth, and ``scipy.integrate.solve_ivp``
integrates it with its own error control and dense output. Every guard of every slot is a
terminal event, so a switching instant is located inside the step by scipy's root finder on the
dense output, the mode changes there and integration restarts from that point. A sign switch
reached from both sides enters a sliding motion with Filippov's equivalent value and leaves it
when that value reaches -1 or +1. Stiff loops use an implicit method (Radau/BDF). This engine
favours being right and independent over speed; it is the yardstick of the fast engine.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from ..errors import DivergenceWarning
from ..nonlinear import SLIDE
from .closedloop import ClosedLoop
from .guard_model import EXCURSION_ITERATIONS, bump
from .schedule import Schedule
from .trajectory import Trajectory


class _Stop(Exception):
    """The run ends before t_end at ``t``: ``status`` "diverged" or "failed", and why."""

    def __init__(self, t: float, message: str, status: str = "diverged"):
        self.t = t
        self.message = message
        self.status = status


#: Steps in a row shorter than ``solver.min_step`` that stop a run.
SHORT_STEPS = 10


class _StepBudget:
    """The step budget of a run (``solver.max_steps``, ``solver.min_step``).

    :meth:`event` gives each integration piece a terminal event function that counts the
    accepted steps (scipy calls it once per step end, and only at earlier times while it
    locates a root) and turns negative once the budget is spent, so the piece stops there
    with its dense output, and the trajectory up to that point is kept.
    """

    def __init__(self, max_steps: int, min_step: float):
        self.max_steps, self.min_step = max_steps, min_step
        self.steps, self.reason, self.t_stop = 0, "", math.inf

    def event(self, t0: float):
        last, short = [t0], [0]

        def budget(t, y):
            if t > last[0] and not self.reason:
                short[0] = short[0] + 1 if t - last[0] < self.min_step else 0
                last[0] = t
                self.steps += 1
                if self.steps > self.max_steps:
                    self.reason = (f"stopped at t = {t:.6g} after solver.max_steps = {self.max_steps} "
                                   "steps; raise solver.max_steps if this is expected")
                elif short[0] >= SHORT_STEPS:
                    self.reason = (f"stopped at t = {t:.6g}: {SHORT_STEPS} steps in a row shorter than "
                                   f"solver.min_step = {self.min_step:g}")
                if self.reason:
                    self.t_stop = t
            return 1.0 if t < self.t_stop else -1.0

        budget.terminal = True
        budget.direction = -1
        return budget


def _initial_discrete(loop: ClosedLoop, t, y):
    """Modes and memories at the start, from the elements' inputs and rates."""
    slots = loop.slots
    modes = [s.element.provisional_mode() for s in slots]
    mems = [s.element.memory_value(s.element.memory_array(0.0)) for s in slots]
    v, vdot = loop.slot_inputs(t, y, modes, mems)
    for i, s in enumerate(slots):
        modes[i], mems[i] = s.element.initial_state(v[i], 0.0)
    v, vdot = loop.slot_inputs(t, y, modes, mems)
    for i, s in enumerate(slots):
        modes[i], mems[i] = s.element.initial_state(v[i], vdot[i])
    return modes, mems


def _reconcile(loop: ClosedLoop, t, y, modes, mems):
    """Discrete state after a scheduled change of the closed loop's parameters."""
    v, vdot = loop.slot_inputs(t, y, modes, mems)
    out_m, out_mem = list(modes), list(mems)
    for i, s in enumerate(loop.slots):
        out_m[i], out_mem[i] = s.element.reconcile(modes[i], mems[i], v[i], vdot[i])
    return out_m, out_mem


#: Half-width of the band around a surface within which a non-sliding guard does not fire,
#: relative to the state's size: a trajectory creeping along a kink at rounding level would
#: otherwise switch back and forth without time advancing. The maps are continuous or have
#: hysteresis there, so firing this late costs an error of the same (rounding) order.
_GUARD_BAND = 1e-12
#: The same for a sign switch that can slide, much narrower (it enters its slide at the
#: crossing): at a restart just after a crossing its new guard sits on the surface at rounding
#: level, and without a band that rounding could put it on the far side already, so that its
#: next crossing within the first step would not be a sign change and be missed.
SLIDE_BAND = 1e-13


class _Events:
    """The terminal event functions of one discrete state, and what each one does."""

    def __init__(self, loop: ClosedLoop, modes, mems, bound, scale):
        self.actions = []
        funcs = []
        band = _GUARD_BAND * scale
        slide_band = SLIDE_BAND * scale
        for i, slot in enumerate(loop.slots):
            el = slot.element
            if el.slides and modes[i] == SLIDE:
                for target in (1, -1):
                    funcs.append(self._exit_event(loop, i, modes, mems, target))
                    self.actions.append((i, target, None))
                continue
            for guard in el.guards(modes[i]):
                offset = guard.direction * (slide_band if el.slides else band)
                funcs.append(self._guard_event(loop, i, guard, modes, mems, offset))
                self.actions.append((i, guard.target, guard))
        def diverge(t, y):
            return bound - float(np.max(np.abs(y)))
        diverge.terminal = True
        diverge.direction = -1
        funcs.append(diverge)
        self.actions.append(None)
        self.funcs = funcs

    @staticmethod
    def _guard_event(loop, i, guard, modes, mems, offset):
        def g(t, y):
            return loop.guard_value(i, guard, t, y, modes, mems) - offset
        g.terminal = True
        g.direction = guard.direction
        return g

    @staticmethod
    def _exit_event(loop, i, modes, mems, target):
        """The end of slot ``i``'s slide towards ``target``: the rate of its switching value in
        mode ``target`` crossing 0 (+1: rising, alpha reaching +1; -1: falling, alpha reaching
        -1). Unlike alpha = -1 + 2a/(a - b) these rates have no pole."""
        side = list(modes)
        side[i] = target

        def g(t, y):
            return loop.switching_rate(i, t, y, side, mems)
        g.terminal = True
        g.direction = target
        return g


def simulate_reference(schedule: Schedule, name: str = "") -> Trajectory:
    """Integrate ``schedule`` with scipy's ``solve_ivp`` and exact event handling."""
    opts = schedule.options
    names = schedule.state_names
    t_samples = schedule.sample_times()
    y = schedule.y0()
    t = schedule.segments[0].t_start
    loop = schedule.segments[0].loop
    modes, mems = _initial_discrete(loop, t, y)

    sample_t, sample_y, sample_rows = [], [], []
    diag = {"nfev": 0, "njev": 0, "nlu": 0, "steps": 0, "events": 0, "restarts": 0, "sliding_entries": 0, "grazings": 0}
    event_log: list[tuple[float, str, int, int]] = []
    status, message, t_stop = "ok", "", schedule.t_end
    budget = _StepBudget(opts.max_steps, opts.min_step)
    start = (t, y.copy(), loop, list(modes), list(mems))
    first_step = None
    retry_small = False
    last_event_t, same_time_events = -math.inf, 0

    def record(sol_fun, ta, tb, include_end, loop, modes, mems):
        lo = np.searchsorted(t_samples, ta - 1e-12, side="left")
        hi = np.searchsorted(t_samples, tb + (1e-12 if include_end else -1e-12), side="right" if include_end else "left")
        if hi <= lo:
            return
        ts = t_samples[lo:hi]
        ys = np.atleast_2d(sol_fun(ts)).T
        for tk, yk in zip(ts, ys):
            m = loop.with_sliding(tk, yk, modes, mems)
            sample_rows.append(loop.outputs(tk, yk, modes, m))
        sample_t.extend(ts)
        sample_y.extend(ys)

    try:
        if not np.all(np.isfinite(y)) or np.max(np.abs(y)) > opts.divergence_bound:
            raise _Stop(t, f"diverged at t = {t:.6g}: the initial state {_worst_state(names, y)} "
                           f"exceeds the divergence bound {opts.divergence_bound:g}")
        for k, seg in enumerate(schedule.segments):
            if seg.loop is not loop:
                loop = seg.loop
                modes, mems = _reconcile(loop, t, y, modes, mems)
            last_segment = k == len(schedule.segments) - 1
            while t < seg.t_end:
                events = _Events(loop, modes, mems, opts.divergence_bound, max(1.0, float(np.max(np.abs(y)))))
                cur_modes, cur_mems = list(modes), list(mems)
                sliding = any(m == SLIDE and s.element.slides for m, s in zip(cur_modes, loop.slots))
                if sliding:
                    def fun(tt, yy, loop=loop, mo=cur_modes, me=cur_mems):
                        return loop.derivative(tt, yy, mo, loop.with_sliding(tt, yy, mo, me))
                else:
                    def fun(tt, yy, loop=loop, mo=cur_modes, me=cur_mems):
                        return loop.derivative(tt, yy, mo, me)
                kwargs = {}
                if first_step is not None:
                    kwargs["first_step"] = min(first_step, seg.t_end - t)
                if retry_small:
                    kwargs["first_step"] = min(1e-9 * max(1.0, abs(t)), seg.t_end - t)
                with np.errstate(over="ignore", invalid="ignore"):
                    sol = solve_ivp(fun, (t, seg.t_end), y, method=opts.method, rtol=opts.rtol,
                                    atol=opts.atol, max_step=opts.max_step,
                                    events=[*events.funcs, budget.event(t)], dense_output=True, **kwargs)
                diag["nfev"] += sol.nfev
                diag["njev"] += sol.njev
                diag["nlu"] += sol.nlu
                diag["steps"] += len(sol.t) - 1
                diag["restarts"] += 1
                if len(sol.t) > 2:
                    first_step = sol.t[-1] - sol.t[-2]
                t_new = float(sol.t[-1])
                inside = _inside_crossing(events, sol, opts.guard_samples, fun) if sol.status >= 0 else None
                if inside is not None:  # an excursion within a step that scipy stepped over
                    t_new, fired_inside = inside
                t_piece = t
                end_of_run = last_segment and sol.status == 0 and inside is None
                record(sol.sol, t, t_new, end_of_run, loop, cur_modes, cur_mems)
                y_new = sol.y[:, -1] if inside is None else sol.sol(t_new)
                if sol.status == -1 or not np.all(np.isfinite(y_new)):
                    bad = _worst_state(names, y_new)
                    raise _Stop(t_new, f"integration failed at t = {t_new:.6g} ({sol.message.strip()}); "
                                       f"largest state {bad}")
                t, y = t_new, y_new
                if budget.reason:
                    raise _Stop(t, budget.reason, "failed")
                if sol.status == 1 and inside is None and t_new <= t_piece + 1e-13 * max(1.0, abs(t)) \
                        and not retry_small:
                    # a root at the restart point itself: a guard sits on its surface there and a
                    # large first step crossed it again later; retry with a tiny first step
                    retry_small = True
                    continue
                retry_small = False
                if sol.status == 1 or inside is not None:
                    j = fired_inside if inside is not None else \
                        [j for j, te in enumerate(sol.t_events) if len(te)][0]
                    action = events.actions[j]
                    if action is None:
                        raise _Stop(t, f"diverged at t = {t:.6g}: {_worst_state(names, y)} exceeds "
                                       f"the divergence bound {opts.divergence_bound:g}")
                    i, target, guard = action
                    modes, mems = _switch(loop, t, y, cur_modes, cur_mems, i, target, guard, diag)
                    event_log.append((t, loop.slots[i].name, cur_modes[i], modes[i]))
                    diag["events"] += 1
                    for _ in range(2 * len(loop.slots)):  # guards crossed at the same instant
                        found = _coincident(loop, t, y, modes, mems)
                        if found is None:
                            break
                        k, guard_k = found
                        before = list(modes)
                        modes, mems = _switch(loop, t, y, modes, mems, k, guard_k.target, guard_k, diag)
                        event_log.append((t, loop.slots[k].name, before[k], modes[k]))
                        diag["events"] += 1
                    if t - last_event_t < 1e-12 * max(1.0, abs(t)):
                        same_time_events += 1
                        if same_time_events > 50:
                            raise _Stop(t, f"Zeno switching at t = {t:.9g}: slot {loop.slots[i].name!r} "
                                           "switches without time advancing", "failed")
                    else:
                        same_time_events = 0
                    last_event_t = t
                    if diag["events"] > opts.max_events:
                        raise _Stop(t, f"more than solver.max_events = {opts.max_events} switching events "
                                       f"by t = {t:.6g}; raise solver.max_events if this is expected", "failed")
    except _Stop as exc:
        status, message, t_stop = exc.status, exc.message, exc.t
        if not sample_t:  # stopped before the first step: keep the initial sample
            t0, y0, loop0, modes0, mems0 = start
            record(lambda ts: np.tile(y0[:, None], len(ts)), t0, t0, True, loop0, modes0, mems0)
        warnings.warn(f"{name + ': ' if name else ''}{message}", DivergenceWarning, stacklevel=2)

    t_arr = np.asarray(sample_t, dtype=float)
    data = {}
    y_arr = np.asarray(sample_y, dtype=float).reshape(len(sample_t), len(names))
    for j, n in enumerate(names):
        data[n] = y_arr[:, j]
    for key in (sample_rows[0] if sample_rows else {}):
        data[key] = np.array([row[key] for row in sample_rows])
    return Trajectory(t=t_arr, data=data, status=status, message=message, t_stop=t_stop,
                      diagnostics=diag, events=event_log, name=name)


#: Relative step of the central differences of a guard along the flow (closedloop._FD_STEP).
_FD_STEP = 1e-7


def _guard_rate(fn, t, y, f):
    """d/dt of ``fn(t, y)`` along the field ``f`` at (t, y), by central differences (the step
    ends' fields are known: this costs two guard evaluations)."""
    scale = max(1.0, abs(t), float(np.max(np.abs(y))))
    eps = _FD_STEP * scale / max(float(np.max(np.abs(f))), 1.0)
    return (fn(t + eps, y + eps * f) - fn(t - eps, y - eps * f)) / (2.0 * eps)


def _excursion(g, fn, d, ta, tb, ga, gb, ra, rb, sol, fun):
    """An excursion of a guard (``g(t)`` on the dense output, ``fn(t, y)``, direction ``d``)
    across its surface and back within the step [ta, tb], on the same side at both ends (values
    ``ga``, ``gb``, rates ``ra``, ``rb``): the cubic Hermite model of the guard says whether and
    where it bumps towards the surface; the guard is evaluated at the top of that bump, and
    while it has not crossed there, the model is rebuilt (with the true value and rate there)
    on the part of the step that holds the true top, and checked again. Returns a bracket
    ``(xa, xb, g(xa), g(xb))`` of a crossing for Brent's method, or None (as the compiled
    engine's ``_excursion``)."""
    xa, xb = ta, tb
    ga, gb, ra, rb = d * ga, d * gb, d * ra, d * rb
    for _ in range(EXCURSION_ITERATIONS):
        w = xb - xa
        if w <= 4.0 * np.finfo(float).eps * max(1.0, abs(xa)):
            return None
        x = bump(ga, gb, w * ra, w * rb)
        if x < 0.0:
            return None
        xq = xa + w * x
        yq = np.asarray(sol.sol(xq), dtype=float)
        gq = d * fn(xq, yq)
        if gq >= 0.0:
            return xa, xq, d * ga, d * gq
        rq = d * _guard_rate(fn, xq, yq, np.asarray(fun(xq, yq), dtype=float))
        if rq > 0.0:  # still rising: the top is after xq
            xa, ga, ra = xq, gq, rq
        else:
            xb, gb, rb = xq, gq, rq
    return None


def _inside_crossing(events: _Events, sol, n_inside: int, fun):
    """The earliest crossing of a guard's surface in its direction inside a step of ``sol``
    (between the step ends scipy checks), located by Brent's method on the dense output:
    ``(t, event index)``, or None.

    scipy (like most solvers) looks for sign changes at step ends only, so an excursion across a
    surface and back within one step would be missed whatever the tolerance. For each guard on
    the same side of its surface at both ends of a step, a cubic Hermite model of it over the
    step (its values and its rates along the flow ``fun`` at the ends) says whether and where it
    bumps towards the surface; the guard is evaluated on the dense output at the top of that
    bump, the model refined around the true top while it has not crossed (:func:`_excursion`),
    and a crossing found is located on the rising side of the bump. With
    ``n_inside`` > 0 every guard is also evaluated at that many evenly spaced points inside each
    step. The compiled engine does the same.
    """
    if len(sol.t) < 2:
        return None
    guards = [j for j, a in enumerate(events.actions) if a is not None and a[2] is not None]
    if not guards:
        return None
    ts = sol.t
    ys = [np.asarray(sol.y[:, k], dtype=float) for k in range(len(ts))]
    fs = [None] * len(ts)
    best = None
    for j in guards:
        fn, d = events.funcs[j], events.funcs[j].direction

        def g(tt, fn=fn):
            return fn(tt, sol.sol(tt))

        def rate(k, fn=fn):
            if fs[k] is None:
                fs[k] = np.asarray(fun(ts[k], ys[k]), dtype=float)
            return _guard_rate(fn, ts[k], ys[k], fs[k])

        g_prev, r_prev = fn(ts[0], ys[0]), None
        for k in range(1, len(ts)):
            ta, tb = ts[k - 1], ts[k]
            if best is not None and ta >= best[0]:
                break
            g_end, r_end = fn(tb, ys[k]), None
            found = None
            if d * g_prev < 0.0 and d * g_end < 0.0:
                r_prev = rate(k - 1) if r_prev is None else r_prev
                r_end = rate(k)
                found = _excursion(g, fn, d, ta, tb, g_prev, g_end, r_prev, r_end, sol, fun)
            if found is None and n_inside > 0:
                xs = ta + (tb - ta) * np.arange(n_inside + 1) / (n_inside + 1)
                gs = [g_prev] + [g(x) for x in xs[1:]]
                for q in range(1, len(xs)):
                    if (d > 0 and gs[q - 1] <= 0.0 <= gs[q]) or (d < 0 and gs[q - 1] >= 0.0 >= gs[q]):
                        found = (xs[q - 1], xs[q], gs[q - 1], gs[q])
                        break
            g_prev, r_prev = g_end, r_end
            if found is None:
                continue
            xa, xb, ga, gb = found
            tc = xb if gb == 0.0 else (xa if ga == 0.0 else brentq(g, xa, xb, xtol=4 * np.finfo(float).eps))
            if tc > ts[0] and (best is None or tc < best[0]):
                best = (float(tc), j)
            break
    if best is not None and best[0] >= ts[-1]:
        return None
    return best


def _switch(loop, t, y, modes, mems, i, target, guard, diag):
    """The discrete state after slot ``i``'s guard fires at (t, y).

    If the entered mode's guard back to the old mode would fire at once (the entered mode's
    field points back across the same surface), the surface was reached from both sides: a sign switch slides on
    it; for any other element (continuous across the surface) the trajectory only grazed it,
    and the old mode stays.
    """
    el = loop.slots[i].element
    new_modes, new_mems = list(modes), list(mems)
    if guard is not None and guard.latch is not None:
        v, vdot = loop.slot_inputs(t, y, modes, mems)
        new_mems[i] = guard.latch(v[i], vdot[i], mems[i], loop.element_states(y)[i])
    new_modes[i] = target
    if modes[i] == SLIDE or not _fires_at_once(loop, i, t, y, new_modes, new_mems, modes[i]):
        return new_modes, new_mems
    if el.slides:
        new_modes[i] = SLIDE
        new_mems[i] = min(1.0, max(-1.0, loop.equivalent_unit(i, t, y, new_modes, new_mems)))
        diag["sliding_entries"] += 1
        return new_modes, new_mems
    diag["grazings"] = diag.get("grazings", 0) + 1
    return list(modes), list(mems)


#: A guard is on its surface within this distance (relative to max(1, |y|)) ...
ON_SURFACE = 1e-9
#: ... and crosses it at once when moving across at least this fast (relative to max(1, |y|)):
#: a guard entered where its surface's rate is itself zero (a projection released as its
#: update changes sign) is not crossed at once, whatever the rounding of that rate.
CROSSING_RATE = 1e-8


def _coincident(loop, t, y, modes, mems):
    """(slot, guard) of a guard that another switch at (t, y) put on its surface and that
    crosses it at once (two gains whose updates change sign together), or None. The solver
    would find it only as a root at the restart point, on whichever side rounding put it."""
    big = max(1.0, float(np.max(np.abs(y))))
    for k, slot in enumerate(loop.slots):
        if slot.element.slides and modes[k] == SLIDE:
            continue
        for guard in slot.element.guards(modes[k]):
            def g(tt, yy, k=k, guard=guard):
                return loop.guard_value(k, guard, tt, yy, modes, mems)
            if abs(g(t, y)) > ON_SURFACE * big:
                continue
            if loop.rate_along_flow(g, t, y, modes, mems) * guard.direction > CROSSING_RATE * big:
                return k, guard
    return None


def _fires_at_once(loop, i, t, y, modes, mems, back_to) -> bool:
    """True when slot ``i``'s guard back to mode ``back_to`` is on its surface at (t, y) and
    moving across it (guards to other modes, e.g. of another play of a Prandtl-Ishlinskii
    operator that turns at the same instant, fire on their own)."""
    for guard in loop.slots[i].element.guards(modes[i]):
        if guard.target != back_to:
            continue
        def g(tt, yy, guard=guard):
            return loop.guard_value(i, guard, tt, yy, modes, mems)
        value = g(t, y)
        big = max(1.0, float(np.max(np.abs(y))))
        if abs(value) > ON_SURFACE * big:
            continue
        if loop.rate_along_flow(g, t, y, modes, mems) * guard.direction > CROSSING_RATE * big:
            return True
    return False


def _worst_state(names, y) -> str:
    y = np.asarray(y, dtype=float)
    bad = np.where(~np.isfinite(y))[0]
    j = int(bad[0]) if bad.size else int(np.argmax(np.abs(y)))
    return f"{names[j]} = {y[j]:.4g}"
