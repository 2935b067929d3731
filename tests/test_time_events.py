"""Commands that declare their jumps: the square wave and the staircase of steps.

A command with jumps declares when (``jumps``) and what it is between them (``between``); the
schedule cuts its segments there, so both engines stop at each jump exactly. The same run
written with ``[[events]]`` that set a constant command at each edge is the reference: the
square-wave run must take the same steps and agree with it to 1e-12.
"""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.control.command import MAX_JUMPS, Constant, Square, Steps
from oscadapt.sim import Schedule, Segment, simulate_reference

SQUARE = {"kind": "square", "amplitude": 0.5, "period": 4.0, "duty": 0.25, "offset": 1.0}


def _edges(period=4.0, duty=0.25, t_end=40.0):
    n = np.arange(0, int(t_end / period) + 1)
    edges = np.unique(np.concatenate([n * period, (n + duty) * period]))
    return edges[(edges > 0) & (edges < t_end)]


def _as_events(levels_at):
    """The same command as [[events]]: a constant command set at each edge."""
    return [{"t": float(t), "set": {"command.value": float(levels_at(t))}} for t in _edges()]


def _square_level(t):
    phase = t / 4.0 - np.floor(t / 4.0)
    return np.where(phase < 0.25, 1.5, 0.5)


def _pair():
    base = oa.load_scenario("hardening-spring")
    square = base.with_overrides({"command": dict(SQUARE), "events": []})
    events = base.with_overrides({"command": {"kind": "constant", "value": 1.5},
                                  "events": _as_events(lambda t: _square_level(t + 1e-9))})
    return square, events


def test_square_level_and_jumps_follow_scipy_signal_square_convention():
    sq = Square(amplitude=2.0, period=1.0, duty=0.3, offset=0.5)
    assert sq.derivatives(0.0) == (2.5, 0.0, 0.0)
    assert sq.derivatives(0.29)[0] == 2.5 and sq.derivatives(0.31)[0] == -1.5
    assert sq.derivatives(1.0)[0] == 2.5  # a new period starts high
    np.testing.assert_allclose(sq.jumps(0.0, 2.5), [0.3, 1.0, 1.3, 2.0, 2.3])
    assert sq.jumps(0.3, 1.0).size == 0  # open interval: the ends are not inside
    assert sq.between(0.3, 1.0) == Constant(-1.5)
    assert Constant(1.0).between(0.0, 1.0) == Constant(1.0) and Constant(1.0).jumps(0, 9).size == 0


def test_steps_level_and_jumps():
    st = Steps(times=[1.0, 2.5, 4.0], values=[0.0, 2.0, -1.0])
    assert [st.derivatives(t)[0] for t in (0.0, 0.99, 1.0, 2.6, 5.0)] == [0.0, 0.0, 0.0, 2.0, -1.0]
    np.testing.assert_array_equal(st.jumps(0.0, 10.0), [1.0, 2.5, 4.0])
    np.testing.assert_array_equal(st.jumps(1.0, 4.0), [2.5])
    assert st.between(2.5, 4.0) == Constant(2.0)


@pytest.mark.parametrize("kwargs, key", [
    ({"duty": 0.0}, "duty"), ({"duty": 1.0}, "duty"), ({"duty": float("nan")}, "duty"),
    ({"duty": "half"}, "duty"), ({"period": 0.0}, "period"), ({"period": -1.0}, "period"),
    ({"amplitude": float("inf")}, "amplitude"),
])
def test_square_refuses_bad_parameters_naming_them(kwargs, key):
    with pytest.raises(oa.OscadaptError, match=key):
        Square(**kwargs)


@pytest.mark.parametrize("times, values, key", [
    ([1.0, 1.0], [0.0, 1.0], "times"), ([2.0, 1.0], [0.0, 1.0], "times"), ([], [], "times"),
    ([1.0, float("nan")], [0.0, 1.0], "times"), ([1.0, 2.0], [0.0], "values"),
    ([1.0], [float("inf")], "values"), ([1.0], ["a"], "values"), ([[1.0, 2.0]], [0.0, 1.0], "times"),
    ([1.0, 2.0], {"a": 1}, "values"), (list(range(1, MAX_JUMPS + 2)), list(range(MAX_JUMPS + 1)), "times"),
])
def test_steps_refuses_bad_parameters_naming_them(times, values, key):
    with pytest.raises(oa.OscadaptError, match=key):
        Steps(times=times, values=values)


def test_a_square_with_too_many_jumps_is_refused_before_it_runs():
    sc = oa.load_scenario("hardening-spring")
    with pytest.raises(oa.BudgetError, match="command.period"):
        sc.with_overrides({"command": dict(SQUARE, period=40.0 / MAX_JUMPS), "events": []}).schedule()
    with pytest.raises(oa.BudgetError, match=r"command.period = 1e-300 gives about 8e\+301 jumps"):
        sc.with_overrides({"command": dict(SQUARE, period=1e-300), "events": []}).schedule()


def test_the_schedule_is_cut_at_every_jump_with_the_constant_in_force():
    square, _ = _pair()
    segs = square.schedule().segments
    starts = np.array([s.t_start for s in segs])
    np.testing.assert_array_equal(starts[1:], _edges())
    for s in segs:
        assert isinstance(s.loop.command, Constant)
        assert s.loop.command.value == _square_level(0.5 * (s.t_start + s.t_end))


@pytest.mark.parametrize("engine", ["reference", "fast"])
def test_the_square_run_is_the_run_written_with_events(engine):
    square, events = _pair()
    a, b = oa.simulate(square, engine=engine), oa.simulate(events, engine=engine)
    assert a.status == b.status == "ok"
    assert a.diagnostics["steps"] == b.diagnostics["steps"]
    for name in ("r", "rdot", "K1", "K2", "phi", "u", "r_des"):
        assert np.max(np.abs(a[name] - b[name])) <= 1e-12, name
    # the command the run followed is the square wave (samples at the edges excluded, and the
    # last one: t_end = 40 is the start of a period, held by the segment that ends there)
    edges = np.append(_edges(), 40.0)
    away = np.abs(a.t[:, None] - edges[None, :]).min(axis=1) > 1e-9
    np.testing.assert_array_equal(a["r_des"][away], _square_level(a.t[away]))


def test_the_engines_agree_on_a_staircase():
    sc = oa.load_scenario("hardening-spring").with_overrides(
        {"command": {"kind": "steps", "times": [0.0, 7.5, 15.0, 30.0], "values": [0.5, 1.0, 2.0, 0.0]},
         "events": []})
    ref, fast = oa.simulate(sc), oa.simulate(sc, engine="fast")
    assert ref.status == fast.status == "ok"
    assert [s.t_start for s in sc.schedule().segments] == [0.0, 7.5, 15.0, 30.0]
    assert np.max(np.abs(ref["r"] - fast["r"])) < 1e-6
    assert abs(ref["r"][-1]) < 1e-2  # settles on the last step's value, 0


def test_a_schedule_made_by_hand_is_cut_too_and_pickles():
    loop = oa.load_scenario("hardening-spring").schedule().segments[0].loop.with_command(
        Square(amplitude=0.5, period=4.0, duty=0.25, offset=1.0))
    sched = Schedule((Segment(0.0, 10.0, loop),), initial={"r": -1.0, "rdot": 0.0})
    assert [s.t_start for s in sched.segments] == [0.0, 1.0, 4.0, 5.0, 8.0, 9.0]
    again = pickle.loads(pickle.dumps(sched))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a, b = simulate_reference(sched), simulate_reference(again)
    np.testing.assert_array_equal(a["r"], b["r"])
