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

import functools
import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.integrate import BDF, DOP853, LSODA, RK23, RK45, Radau
from scipy.integrate._ivp.rk import Dop853DenseOutput  # its coefficients F: dop853_at
from scipy.linalg.lapack import get_lapack_funcs
from scipy.optimize import brentq

from ..errors import DivergenceWarning
from ..hybrid import (
    before_surface, crossed, edge_above, edge_below, is_zeno, retry_step, root_at_start,
    switches_at_instant, too_short, diverged_message, failed_message, max_events_message,
    max_steps_message, min_step_message, state_text, zeno_message,
)
from .closedloop import magnitude
from .sampling import SAMPLE
from . import guard_model, transitions
from .schedule import Schedule
from .trajectory import Trajectory


class _Stop(Exception):
    """The run ends before t_end at ``t``: ``status`` "diverged" or "failed", and why."""

    def __init__(self, t: float, message: str, status: str = "diverged"):
        self.t = t
        self.message = message
        self.status = status


class _Slots:
    """The reference engine's model of a loop's slots for the hybrid transitions of
    :mod:`oscadapt.sim.transitions` (their primitives below): the slots' elements, and each
    mode's guards by index (made once per loop and mode). The memories are a list, one entry a
    slot (a float, or a tuple for several values), and a switch is logged into ``(event_log,
    diag)``."""

    def __init__(self, loop):
        self.loop = loop
        self.elements = [s.element for s in loop.slots]
        self.slides = [el.slides for el in self.elements]
        self.memory = [el.has_memory for el in self.elements]
        self.rate = [el.uses_rate for el in self.elements]
        self.n_guards = [el.guard_count() for el in self.elements]
        self._guards: dict[tuple[int, int], list] = {}
        self._surfaces: list = [None] * len(self.elements)
        self._memories: list[tuple] = [(None, None)] * len(self.elements)

    def guards(self, i: int, mode: int) -> list:
        """Slot ``i``'s guards of ``mode`` by index ``j`` (None where the mode has none)."""
        key = (i, int(mode))
        table = self._guards.get(key)
        if table is None:
            table = [None] * self.n_guards[i]
            for guard in self.elements[i].guards(mode):
                table[guard.index] = guard
            self._guards[key] = table
        return table

    def surface(self, i: int) -> tuple:
        """(slot ``i``'s declared ``surface`` bound to its parameters, where its internal states
        are in y), made at its first guard's value (an element without guards may not declare
        a surface)."""
        call = self._surfaces[i]
        if call is None:
            call = self._surfaces[i] = (self.elements[i].bind("surface", 6), *self.loop.element_range(i))
        return call

    def memory_array(self, i: int, memory) -> np.ndarray:
        """Slot ``i``'s memory ``memory`` as its declared methods take it (made again only when
        the memory is another object: at switches)."""
        kept, array = self._memories[i]
        if memory is not kept:
            array = self.elements[i].memory_array(memory)
            self._memories[i] = (memory, array)
        return array


def _switch_of(m: _Slots, i, j, mode):
    guard = m.guards(i, mode)[j]
    return (0, mode, False) if guard is None else (guard.direction, guard.target, guard.on_rate)


def _surface(m: _Slots, i, j, mode, mems, y, v, vd):
    fn, lo, hi = m.surface(i)
    return float(fn(mode, j, m.memory_array(i, mems[i]), y[lo:hi] if hi > lo else _NO_STATES, v, vd))


def _start(m: _Slots, i, v, vd, mems):
    mode, mems[i] = m.elements[i].initial_state(v, vd)
    return mode


def _latch(m: _Slots, i, j, mode, t, y, modes, mems):
    guard = m.guards(i, mode)[j]
    if guard.latch is not None:
        v, vd = m.loop.slot_inputs(t, y, modes, mems)
        mems[i] = guard.latch(v[i], vd[i], mems[i], m.loop.element_states(y)[i])


def _clear_memories(m: _Slots, mems):
    for i, el in enumerate(m.elements):
        mems[i] = el.memory_value(el.memory_array(0.0))


def _restore_memory(m: _Slots, i, mems, saved):
    mems[i] = saved


def _add_event(m: _Slots, rows, ne, i, j, kind, direction, target, on_rate):
    rows.append((i, j, kind, direction, target, on_rate))
    return ne + 1


def _log_switch(m: _Slots, log, nev, t, i, old, new, entered, grazed):
    event_log, diag = log
    event_log.append((t, m.loop.slots[i].name, old, new))
    diag["events"] += 1
    diag["sliding_entries"] += entered
    diag["grazings"] += grazed
    return nev + 1


_transitions = transitions.bind({
    "n_slots": lambda m: len(m.elements),
    "slides": lambda m, i: m.slides[i],
    "has_memory": lambda m, i: m.memory[i],
    "uses_rate": lambda m, i: m.rate[i],
    "n_guards": lambda m, i: m.n_guards[i],
    "provisional": lambda m, i: m.elements[i].provisional_mode(),
    "clear_memories": _clear_memories,
    "slot_inputs": lambda m, t, y, modes, mems: m.loop.slot_inputs(t, y, modes, mems),
    "slot_values": lambda m, t, y, modes, mems: m.loop._slot_values(t, y),
    "field": lambda m, t, y, modes, mems: m.loop.derivative(t, y, modes, mems),
    "displaced": lambda m, y, f, h: y + h * f,
    "switch_of": _switch_of,
    "surface": _surface,
    "event_of": lambda m, events, e: events[e],
    "max_abs": magnitude,
    "start": _start,
    "latch": _latch,
    "copy_memories": lambda m, mems, out: out.__setitem__(slice(None), mems),
    "save_memory": lambda m, i, mems: mems[i],
    "restore_memory": _restore_memory,
    "set_slide_value": _restore_memory,
    "scale": lambda y: max(1.0, magnitude(y)),
    "add_event": _add_event,
    "log_switch": _log_switch,
})


class _Events:
    """The terminal events of one discrete state (:func:`oscadapt.sim.transitions.events_of`),
    valued at a point by :func:`oscadapt.sim.transitions.event_value`: each guard of each slot
    (its surface, less a band in its direction, at the scale ``scale``), the ends of each slide,
    and the divergence bound. ``actions[j]`` says what event ``j`` does: ``(slot, target mode,
    guard)``, ``(slot, target, None)`` for the end of a slide, ``None`` for divergence;
    ``guards[j]``: whether it is a guard."""

    def __init__(self, slots: _Slots, modes, mems, bound, scale):
        self.slots, self.modes, self.mems, self.bound, self.scale = slots, modes, mems, bound, scale
        self.rows: list[tuple] = []
        _transitions.events_of(slots, modes, self.rows)
        self.directions = [row[3] for row in self.rows]
        self.guards = [row[2] == transitions.EVENT_GUARD for row in self.rows]
        self.actions = [None if kind == transitions.EVENT_DIVERGENCE
                        else (i, target, slots.guards(i, modes[i])[j] if kind == transitions.EVENT_GUARD else None)
                        for i, j, kind, _, target, _ in self.rows]

    def value(self, j: int, t, y) -> float:
        """Event ``j``'s value at (t, y)."""
        return _transitions.event_value(self.slots, self.rows, j, t, y, self.modes, self.mems,
                                        self.bound, self.scale)

    def values(self, t, y) -> np.ndarray:
        """Every event's value at (t, y)."""
        return np.array([self.value(j, t, y) for j in range(len(self.rows))])

    def start_values(self, t, y, after_event: bool) -> np.ndarray:
        """Every event's value where a piece starts at (t, y), after an event or not
        (:func:`oscadapt.sim.transitions.start_value`)."""
        return np.array([_transitions.start_value(self.slots, self.rows, j, t, y, self.modes, self.mems,
                                                  self.bound, self.scale, after_event)
                         for j in range(len(self.rows))])

    def rate(self, j: int, t, y, f) -> float:
        """d/dt of guard event ``j``'s value along the field ``f`` at (t, y)."""
        i, index = self.rows[j][:2]
        return _transitions.rate_along_field(self.slots, i, index, t, y, f, self.modes, self.mems)


#: The internal states of an element without any.
_NO_STATES = np.zeros(0)
_NO_STATES.flags.writeable = False
#: scipy's integrators by the names ``solver.method`` takes.
_METHODS = {"DOP853": DOP853, "RK45": RK45, "RK23": RK23, "Radau": Radau, "BDF": BDF, "LSODA": LSODA}
#: Those whose ``f`` after a step is the field at the step's end (first same as last).
_FSAL = (DOP853, RK45, RK23)
#: Brent's tolerance on the dense output (as scipy's ``solve_ivp`` locates its events).
_ROOT_TOL = 4 * np.finfo(float).eps


@dataclass
class _Piece:
    """How one piece of integration in one discrete state ended: where (``t``, ``y``), the
    event that ended it (an index into the piece's :class:`_Events`; None at the segment's
    end), the output samples it passed (times, states), the step size to start the next piece
    with, and a failure or a spent budget."""

    t: float
    y: np.ndarray
    fired: int | None
    sample_t: np.ndarray
    sample_y: np.ndarray
    first_step: float | None
    steps: int
    failed: str = ""
    budget: str = ""
    root_at_start: bool = False


class _Dense:
    """A step's dense output, made by the solver when first needed (DOP853's costs three
    field evaluations, so steps without an event or an output sample skip it).

    At one time (a float: Brent's method, a root) DOP853's interpolant is summed as one product
    of its coefficients with the powers of x = (t - t_old) / h and 1 - x (:func:`dop853_at`),
    five times cheaper than scipy's 14 array operations and equal to them to rounding."""

    def __init__(self, solver):
        self.solver, self.interp, self._dop853 = solver, None, False

    def __call__(self, t):
        if self.interp is None:
            self.interp = self.solver.dense_output()
            self._dop853 = type(self.interp) is Dop853DenseOutput
        if self._dop853 and type(t) is float:
            return dop853_at(self.interp, t)
        return self.interp(t)


def dop853_at(interp, t: float) -> np.ndarray:
    """scipy's DOP853 interpolant ``interp`` at time ``t``: y_old + sum_k w_k F_k, with the
    weights x, x(1-x), x^2(1-x), ... , x^4(1-x)^3 of its nested form (scipy's
    ``Dop853DenseOutput._call_impl``) multiplied out."""
    x = (t - interp.t_old) / interp.h
    a = 1.0 - x
    w1 = x * a
    w2 = w1 * x
    w3 = w2 * a
    w4 = w3 * x
    w5 = w4 * a
    return interp.y_old + np.dot((x, w1, w2, w3, w4, w5, w5 * x), interp.F)


class _Budget:
    """The step budget of a run (``solver.max_steps``, ``solver.min_step``)."""

    def __init__(self, max_steps: int, min_step: float):
        self.max_steps, self.min_step = max_steps, min_step
        self.steps, self.short = 0, 0

    def step(self, t_old: float, t: float) -> str:
        """Count the step [t_old, t]; the reason the run stops there, or ""."""
        self.steps += 1
        self.short = self.short + 1 if t - t_old < self.min_step else 0
        if self.steps > self.max_steps:
            return max_steps_message(t, self.max_steps)
        if too_short(self.short):
            return min_step_message(t, self.min_step)
        return ""


def _root(g, a: float, b: float, ga: float, gb: float) -> float:
    """The root of ``g`` in [a, b] by Brent's method (as ``solve_ivp`` locates its events), its
    values ``ga`` and ``gb`` at the ends known (of opposite signs, or one of them 0): they are
    not evaluated again."""
    if ga == 0.0:
        return a
    if gb == 0.0:
        return b

    def known(t):
        return ga if t == a else (gb if t == b else g(t))
    return brentq(known, a, b, xtol=_ROOT_TOL, rtol=_ROOT_TOL)


def _active(g, g_new, directions) -> list[int]:
    """The events whose values changed sign in their direction over a step
    (:func:`oscadapt.hybrid.crossed`)."""
    return [j for j, (a, b, d) in enumerate(zip(g.tolist(), g_new.tolist(), directions))
            if crossed(a, b, d)]


class _Integrator:
    """scipy's integrator of one run (``solver.method``), started at each piece.

    An explicit Runge-Kutta solver (DOP853, RK45, RK23) given a first step is restarted in
    place (:func:`_restart_in_place`) instead of made anew: the constructor's checks and
    allocations cost about 45 us, three times a DOP853 step's own work, at each of the
    thousands of restarts of a run that switches at almost every step. Other methods
    (implicit, with Jacobians and factorizations) are made anew, and so are these where the
    installed scipy's solver does not step, restarted so, as a new one does
    (:func:`_restarts_exactly`). The field it integrates is ``self.fun``, set per piece (the
    solver holds one function that calls it)."""

    def __init__(self, opts):
        self.opts, self.solver = opts, None
        self.fun = None

    def _field(self, t, y):
        return self.fun(t, y)

    def start(self, fun, t: float, y: np.ndarray, t_bound: float, first_step: float | None):
        """The solver at (t, y) integrating ``fun`` towards ``t_bound`` (its counters from 0)."""
        self.fun = fun
        solver, cls = self.solver, _METHODS[self.opts.method]
        if (solver is None or first_step is None or cls not in _FSAL or y.size != solver.n
                or not _restarts_exactly(cls)):
            opts = self.opts
            kwargs = {} if first_step is None else {"first_step": first_step}
            self.solver = cls(self._field, t, y, t_bound, rtol=opts.rtol, atol=opts.atol,
                              max_step=opts.max_step, **kwargs)
            if cls not in _FSAL and _factors_exactly(cls):
                _factor_directly(self.solver)
            return self.solver
        _restart_in_place(solver, t, y, t_bound, first_step)
        return solver


def _restart_in_place(solver, t: float, y: np.ndarray, t_bound: float, first_step: float) -> None:
    """Set an explicit Runge-Kutta ``solver`` of scipy's at (t, y), integrating towards
    ``t_bound`` with a first step ``first_step`` (0 < first_step <= t_bound - t), as its
    constructor sets a new one: its counters from 0 and its field evaluated there."""
    solver.nfev = solver.njev = solver.nlu = 0
    solver.t, solver.y, solver.t_bound = t, y, t_bound
    solver.t_old = solver.y_old = solver.h_previous = None
    solver.direction = np.sign(t_bound - t) if t_bound != t else 1
    solver.status = "running"
    solver.f = solver.fun(t, y)
    solver.h_abs = first_step


def _step_alike(a, b, steps: int) -> bool:
    """Whether scipy solvers ``a`` and ``b`` take the same ``steps`` steps, bit for bit: the
    same times, states and dense output."""
    for _ in range(steps):
        a.step()
        b.step()
        ts = np.linspace(b.t_old, b.t, 5)
        if not (a.t == b.t and np.array_equal(a.y, b.y)
                and np.array_equal(a.dense_output()(ts), b.dense_output()(ts))):
            return False
    return True


@functools.lru_cache(maxsize=None)
def _restarts_exactly(cls) -> bool:
    """Whether scipy's solver class ``cls``, restarted in place after steps elsewhere, takes
    the steps, dense output and evaluations of a new one bit for bit (checked once per process
    on a small non-linear field: the restart sets scipy's attributes, which a later scipy may
    rename or add to)."""
    def field(t, y):
        return np.array([y[1], -y[0] - 0.3 * y[1] ** 3 + np.sin(2.0 * t)])

    try:
        solver = cls(field, 0.0, np.array([2.0, -1.0]), 5.0, rtol=1e-8, atol=1e-10, max_step=0.5)
        solver.step()
        solver.dense_output()
        y0 = np.array([1.0, 0.5])
        _restart_in_place(solver, 1.0, y0.copy(), 3.0, 0.01)
        new = cls(field, 1.0, y0.copy(), 3.0, rtol=1e-8, atol=1e-10, max_step=0.5, first_step=0.01)
        return _step_alike(solver, new, 3) and solver.nfev == new.nfev
    except Exception:  # noqa: BLE001 - any failure of the restart: make new solvers instead
        return False


@functools.lru_cache(maxsize=None)
def _lapack_lu(lu_type, b_type):
    """LAPACK's (getrf, getrs) for a matrix of type ``lu_type`` and right-hand sides of
    ``b_type`` (as scipy.linalg's lu_factor and lu_solve choose them)."""
    return get_lapack_funcs(("getrf", "getrs"), (np.zeros(1, lu_type), np.zeros(1, b_type)))


def _factor_directly(solver) -> None:
    """Let an implicit solver of scipy's with a dense Jacobian (Radau, BDF) factor and solve
    its Newton systems with LAPACK's getrf and getrs themselves, the routines under
    scipy.linalg's ``lu_factor`` and ``lu_solve``: those wrappers (their checks and batching)
    cost about 10 us a call, against 1 to 2 us of the routines on a state of a few components,
    and stick-slip makes 19 000 solves a run. The results are the routines', so the same
    (:func:`_factors_exactly`). A matrix that is not finite is not refused with a ValueError
    here: the Newton iteration does not converge, and the solver shortens its step as for any
    other failure (down to its own "step size too small" stop)."""
    if not callable(getattr(solver, "solve_lu", None)) or not isinstance(getattr(solver, "J", None), np.ndarray):
        return

    def lu(A):
        solver.nlu += 1
        factors, pivots, _ = _lapack_lu(A.dtype.char, A.dtype.char)[0](A, overwrite_a=True)
        return factors, pivots

    def solve_lu(LU, b):
        return _lapack_lu(LU[0].dtype.char, b.dtype.char)[1](LU[0], LU[1], b, overwrite_b=True)[0]

    solver.lu, solver.solve_lu = lu, solve_lu


@functools.lru_cache(maxsize=None)
def _factors_exactly(cls) -> bool:
    """Whether scipy's implicit solver class ``cls`` with :func:`_factor_directly` takes the
    steps, dense output and counts of the solver as made, bit for bit (checked once per
    process on a small stiff non-linear field: the solver's ``lu`` and ``solve_lu`` are
    scipy's attributes, which a later scipy may rename or use otherwise)."""
    def field(t, y):
        return np.array([y[1], -1e3 * (y[0] ** 3 + y[0]) - 40.0 * y[1] + np.sin(t)])

    try:
        plain = cls(field, 0.0, np.array([1.0, 0.0]), 2.0, rtol=1e-8, atol=1e-10)
        direct = cls(field, 0.0, np.array([1.0, 0.0]), 2.0, rtol=1e-8, atol=1e-10)
        _factor_directly(direct)
        if direct.solve_lu is plain.solve_lu:
            return False
        return (_step_alike(plain, direct, 8)
                and (plain.nfev, plain.njev, plain.nlu) == (direct.nfev, direct.njev, direct.nlu))
    except Exception:  # noqa: BLE001 - any failure: keep scipy's own factorizations
        return False


def _integrate_piece(integrator: _Integrator, fun, t, y, t_bound, opts, events: _Events,
                     budget: _Budget, first_step: float | None, t_samples: np.ndarray,
                     run_ends_at_bound: bool, after_event: bool) -> tuple[_Piece, object]:
    """Integrate ``fun`` from (t, y) towards ``t_bound`` with scipy's integrator, step by step,
    up to the first event: a sign change of an event's value over a step (located by Brent's
    method on the step's dense output, as ``solve_ivp`` does), or a guard's excursion across
    its surface and back inside a step (:func:`_inside_crossing`), whichever comes first.

    Each output sample in [t, end of the piece) (and at ``t_bound`` itself when the run ends
    there, ``run_ends_at_bound``) is taken from the dense output of the step it falls in. At a
    restart after an event (``after_event``) the events' values at t are
    :meth:`_Events.start_values`. Returns the piece and the solver (for its counters)."""
    y = np.asarray(y, dtype=float)
    solver = integrator.start(fun, t, y, t_bound, first_step)
    fsal = isinstance(solver, _FSAL)
    ts = [t]  # the step ends
    start = _StepEnd(t, y, events.start_values(t, y, after_event), solver.f if fsal else None)
    cursor = int(np.searchsorted(t_samples, edge_below(t), side="left"))
    got_t, got_y = [], []

    def take(dense, hi: int) -> None:
        nonlocal cursor
        if hi > cursor:
            got_t.append(t_samples[cursor:hi])
            got_y.append(np.atleast_2d(dense(t_samples[cursor:hi])).T)
            cursor = hi

    def piece(t_end, y_end, fired, **why) -> _Piece:
        sample_t = np.concatenate(got_t) if got_t else np.zeros(0)
        sample_y = np.concatenate(got_y) if got_y else np.zeros((0, y.size))
        return _Piece(float(t_end), np.asarray(y_end, dtype=float), fired, sample_t, sample_y,
                      ts[-1] - ts[-2] if len(ts) > 2 else None, len(ts) - 1, **why)

    while True:
        message = solver.step()
        if solver.status == "failed":
            return piece(ts[-1], start.y, None, failed=(message or "step failed").strip()), solver
        t_old, t_new, y_new = solver.t_old, solver.t, solver.y
        dense = _Dense(solver)
        reason = budget.step(t_old, t_new)
        end = _StepEnd(t_new, y_new, events.values(t_new, y_new), solver.f if fsal else None)
        fired, stop = None, end
        active = _active(start.g, end.g, events.directions)
        if active:
            roots = [_root(lambda tt, j=j: events.value(j, tt, dense(tt)), t_old, t_new,
                           start.g[j], end.g[j]) for j in active]
            k = int(np.argmin(roots))
            fired, t_root = int(active[k]), float(roots[k])
            y_root = dense(t_root)
            stop = _StepEnd(t_root, y_root, events.values(t_root, y_root))
        inside = _inside_crossing(events, dense, fun, opts.guard_samples, start, stop, ts[0])
        t_end, y_end = stop.t, stop.y
        if inside is not None:
            t_end, fired = inside
            y_end = dense(t_end)
        if fired is None and not reason and solver.status != "finished":
            take(dense, int(np.searchsorted(t_samples, t_new, side="right")))
            ts.append(t_new)
            start = end
            continue
        if fired is None and not reason and run_ends_at_bound:
            take(dense, int(np.searchsorted(t_samples, edge_above(t_end), side="right")))
        else:
            take(dense, int(np.searchsorted(t_samples, edge_below(t_end), side="left")))
        if not (len(ts) > 1 and t_end == ts[-1]):  # (a root at the previous step's end)
            ts.append(t_end)
        at_start = fired is not None and inside is None and root_at_start(t_end, ts[0])
        return piece(t_end, y_end, fired, budget=reason, root_at_start=at_start), solver


def simulate_reference(schedule: Schedule, name: str = "") -> Trajectory:
    """Integrate ``schedule`` with scipy's integrators (``solver.method``) and exact event
    handling."""
    opts = schedule.options
    names = schedule.state_names
    t_samples = schedule.sample_times()
    y = schedule.y0()
    t = schedule.segments[0].t_start
    loop = schedule.segments[0].loop
    samples = 0
    first_events = schedule.segments[0].events
    if first_events and np.all(np.isfinite(y)) and magnitude(y) <= opts.divergence_bound:
        y = loop.at_event(t, y, first_events)  # a sampled controller's first instant, before any mode
        samples += first_events.count(SAMPLE)
    slots = _Slots(loop)
    modes, mems = [0] * len(loop.slots), [0.0] * len(loop.slots)
    _transitions.initial_discrete(slots, t, y, modes, mems)

    sample_t, sample_y, sample_rows = [], [], []
    diag = {"nfev": 0, "njev": 0, "nlu": 0, "steps": 0, "events": 0, "restarts": 0, "sliding_entries": 0, "grazings": 0}
    event_log: list[tuple[float, str, int, int]] = []
    log = (event_log, diag)
    status, message, t_stop = "ok", "", schedule.t_end
    budget = _Budget(opts.max_steps, opts.min_step)
    integrator = _Integrator(opts)
    start = (t, y.copy(), slots, list(modes), list(mems))
    first_step = None
    retry_small = False
    last_event_t, same_time_events = -math.inf, 0

    def record(ts, ys, slots, modes, mems):
        for tk, yk in zip(ts, ys):
            m = list(mems)
            _transitions.with_sliding(slots, tk, yk, modes, mems, m)
            sample_rows.append(slots.loop.outputs(tk, yk, modes, m))
        sample_t.extend(ts)
        sample_y.extend(ys)

    try:
        if not np.all(np.isfinite(y)) or magnitude(y) > opts.divergence_bound:
            raise _Stop(t, diverged_message(t, _worst_state(names, y), opts.divergence_bound, initial=True))
        for k, seg in enumerate(schedule.segments):
            changed = seg.loop is not loop
            if changed:
                loop = seg.loop
                slots = _Slots(loop)
                _transitions.reconcile(slots, t, y, modes, mems)
            if seg.events and k > 0:  # a sample instant: u and the controller's states jump
                y = loop.at_event(t, y, seg.events)
                samples += seg.events.count(SAMPLE)
                if not np.all(np.isfinite(y)) or magnitude(y) > opts.divergence_bound:
                    raise _Stop(t, diverged_message(t, _worst_state(names, y), opts.divergence_bound))
                _transitions.reconcile(slots, t, y, modes, mems)
            if changed or (seg.events and k > 0):
                _transitions.fire_pending(True, slots, t, y, modes, mems, log, 0)
            last_segment = k == len(schedule.segments) - 1
            after_event = False  # the segment's first piece
            while t < seg.t_end:
                events = _Events(slots, modes, mems, opts.divergence_bound, max(1.0, magnitude(y)))
                cur_modes, cur_mems = list(modes), list(mems)
                if _transitions.is_sliding(slots, cur_modes):
                    def fun(tt, yy, loop=loop, slots=slots, mo=cur_modes, me=cur_mems):
                        ms = list(me)
                        _transitions.with_sliding(slots, tt, yy, mo, me, ms)
                        return loop.derivative(tt, yy, mo, ms)
                else:
                    def fun(tt, yy, loop=loop, mo=cur_modes, me=cur_mems):
                        return loop.derivative(tt, yy, mo, me)
                step = None if first_step is None else min(first_step, seg.t_end - t)
                if retry_small:
                    step = min(retry_step(t), seg.t_end - t)
                with np.errstate(over="ignore", invalid="ignore"):
                    piece, solver = _integrate_piece(integrator, fun, t, y, seg.t_end, opts, events,
                                                     budget, step, t_samples, last_segment, after_event)
                after_event = piece.fired is not None
                for key in ("nfev", "njev", "nlu"):
                    diag[key] += getattr(solver, key)
                diag["steps"] += piece.steps
                diag["restarts"] += 1
                if piece.first_step is not None:
                    first_step = piece.first_step
                record(piece.sample_t, piece.sample_y, slots, cur_modes, cur_mems)
                if piece.failed or not np.all(np.isfinite(piece.y)):
                    raise _Stop(piece.t, failed_message(piece.t, piece.failed, _worst_state(names, piece.y)))
                t, y = piece.t, piece.y
                if piece.budget:
                    raise _Stop(t, piece.budget, "failed")
                if piece.root_at_start and not retry_small:
                    # a root at the restart point itself: a guard sits on its surface there and a
                    # large first step crossed it again later; retry with a tiny first step
                    retry_small = True
                    continue
                retry_small = False
                if piece.fired is not None:
                    action = events.actions[piece.fired]
                    if action is None:
                        raise _Stop(t, diverged_message(t, _worst_state(names, y), opts.divergence_bound))
                    i, target, guard = action
                    _transitions.fire(slots, i, 0 if guard is None else guard.index, target,
                                      guard is not None, t, y, modes, mems, log, 0)
                    # guards crossed at the same instant
                    _transitions.fire_pending(False, slots, t, y, modes, mems, log, 0)
                    same_time_events = switches_at_instant(t, last_event_t, same_time_events)
                    if is_zeno(same_time_events):
                        raise _Stop(t, zeno_message(t, loop.slots[i].name), "failed")
                    last_event_t = t
                    if diag["events"] > opts.max_events:
                        raise _Stop(t, max_events_message(t, opts.max_events), "failed")
    except _Stop as exc:
        status, message, t_stop = exc.status, exc.message, exc.t
        if not sample_t:  # stopped before the first step: keep the initial sample
            t0, y0, slots0, modes0, mems0 = start
            record([t0], [y0], slots0, modes0, mems0)
        warnings.warn(f"{name + ': ' if name else ''}{message}", DivergenceWarning, stacklevel=2)

    if any(seg.events for seg in schedule.segments):
        diag["samples"] = samples  # the sampled controller's instants
    t_arr = np.asarray(sample_t, dtype=float)
    data = {}
    y_arr = np.asarray(sample_y, dtype=float).reshape(len(sample_t), len(names))
    for j, n in enumerate(names):
        data[n] = y_arr[:, j]
    for key in (sample_rows[0] if sample_rows else {}):
        data[key] = np.array([row[key] for row in sample_rows])
    return Trajectory(t=t_arr, data=data, status=status, message=message, t_stop=t_stop,
                      diagnostics=diag, events=event_log, name=name)


class _OnDense:
    """A step's dense output ``dense`` as the excursion search evaluates the events on it
    (:mod:`oscadapt.sim.guard_model`'s ``q``), with the piece's field ``fun``; ``y`` is the
    state where an event was last evaluated."""

    def __init__(self, events: "_Events", dense, fun):
        self.events, self.dense, self.fun, self.y = events, dense, fun, None


def _on_dense_value(m, q: _OnDense, e, x):
    q.y = np.asarray(q.dense(x), dtype=float)
    return q.events.value(e, x, q.y)


def _on_dense_rate(m, q: _OnDense, e, x):
    return q.events.rate(e, x, q.y, np.asarray(q.fun(x, q.y), dtype=float))


_search = guard_model.bind({"event_on_dense": _on_dense_value, "rate_on_dense": _on_dense_rate})


class _StepEnd:
    """One end of a step, as the excursion search needs it: time, state, every event's value,
    the field there (computed when first needed) and each guard's rate along it (likewise)."""

    def __init__(self, t, y, g, f=None):
        self.t, self.y, self.g, self.f = t, np.asarray(y, dtype=float), g, f
        self.rates: list[float] | None = None

    def rate(self, j: int, events: "_Events", fun) -> float:
        """Guard event ``j``'s rate along the piece's field ``fun`` here (every guard's, made
        when the first is asked for: :func:`oscadapt.sim.transitions.guard_rates`)."""
        if self.rates is None:
            if self.f is None:
                self.f = np.asarray(fun(self.t, self.y), dtype=float)
            self.rates = [0.0] * len(events.rows)
            _transitions.guard_rates(events.slots, events.rows, len(events.rows), self.t, self.y,
                                     self.f, events.modes, events.mems, self.rates)
        return self.rates[j]


def _inside_crossing(events: _Events, interp, fun, n_inside: int, a: _StepEnd, b: _StepEnd,
                     t_piece: float):
    """The earliest crossing of a guard's surface in its direction strictly inside the step
    from ``a`` to ``b`` (between the ends where sign changes are checked), located by Brent's
    method on the step's dense output ``interp``: ``(t, event index)``, or None.

    scipy (like most solvers) looks for sign changes at step ends only, so an excursion across a
    surface and back within one step would be missed whatever the tolerance. For each guard on
    the same side of its surface at both ends of a step, a cubic Hermite model of it over the
    step (its values and its rates along the flow ``fun`` at the ends) says whether and where it
    bumps towards the surface; the guard is evaluated on the dense output at the top of that
    bump, the model refined around the true top while it has not crossed
    (:func:`oscadapt.sim.guard_model.excursion`), and a crossing found is located on the rising
    side of the bump. With
    ``n_inside`` > 0 every guard is also evaluated at that many evenly spaced points inside each
    step. The compiled engine does the same.
    """
    best = None
    ta, tb = a.t, b.t
    on_dense = _OnDense(events, interp, fun)
    for j, is_guard in enumerate(events.guards):
        if not is_guard:
            continue
        d = events.directions[j]

        def g(tt, j=j):
            return events.value(j, tt, interp(tt))

        found = None
        if before_surface(a.g[j], b.g[j], d):
            ok, xa, xb, ga, gb = _search.excursion(events.slots, on_dense, j, d, ta, tb, a.g[j], b.g[j],
                                                   a.rate(j, events, fun), b.rate(j, events, fun))
            found = (xa, xb, ga, gb) if ok else None
        if found is None and n_inside > 0:
            xs = ta + (tb - ta) * np.arange(n_inside + 1) / (n_inside + 1)
            gs = [a.g[j]] + [g(x) for x in xs[1:]]
            for q in range(1, len(xs)):
                if crossed(gs[q - 1], gs[q], d):
                    found = (xs[q - 1], xs[q], gs[q - 1], gs[q])
                    break
        if found is None:
            continue
        xa, xb, ga, gb = found
        tc = _root(g, xa, xb, ga, gb)
        if t_piece < tc < tb and (best is None or tc < best[0]):
            best = (float(tc), j)
    return best


def _worst_state(names, y) -> str:
    y = np.asarray(y, dtype=float)
    bad = np.where(~np.isfinite(y))[0]
    j = int(bad[0]) if bad.size else int(np.argmax(np.abs(y)))
    return state_text(names[j], y[j])
