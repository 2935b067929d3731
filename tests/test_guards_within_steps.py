"""Guards found within a step, whatever its length (issue 7, item 4).

Both engines look for sign changes of each guard on the dense output inside every step (a cubic
model of the guard from its values and rates at the step ends, checked and refined on the dense
output), so ``solver.max_step`` is a user option, not what keeps switching right. The truth is
the reference engine with max_step = 1e-3, whose steps are shorter than half of any excursion
here, so that each excursion holds a step end.

"Max_step unset" is ``solver.max_step = 1e3``: longer than every run (the option's default is
unlimited; input-deadzone's TOML sets 0.05 for its rest on the deadzone's edge, which is what
these tests take away).
"""

from __future__ import annotations

import functools
import math
import warnings

import numpy as np
import pytest

import oscadapt as oa

UNSET = {"solver.max_step": 1e3}
TRUTH = {"solver.max_step": 1e-3}
ENGINES = ("fast", "reference")
#: Event times (s) of a run and of the truth agree to this.
T_TOL = 1e-6
PROJECTION = {"controller.robust": {"kind": "projection", "K_max": 0.5, "phi_max": 1.0},
              "solver.rtol": 1e-10, "solver.atol": 1e-12}


def _simulate(scenario, engine):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", oa.DivergenceWarning)
        return oa.simulate(scenario, engine=engine)


def _same_events(got, truth, t_max=math.inf):
    """The events before ``t_max`` agree: slot, modes and (within T_TOL) time, one by one."""
    a = [e for e in got.events if e[0] < t_max]
    b = [e for e in truth.events if e[0] < t_max]
    assert [e[1:] for e in a] == [e[1:] for e in b], (a, b)
    dt = max((abs(x[0] - y[0]) for x, y in zip(a, b)), default=0.0)
    assert dt < T_TOL, dt


# --- the projection box (tests/test_robust.py: hardening-projection-default) ------------------
@functools.lru_cache(maxsize=None)
def _projection(engine, max_step=None):
    ov = dict(PROJECTION)
    if max_step is not None:
        ov["solver.max_step"] = max_step
    return _simulate(oa.load_scenario("hardening-spring").with_overrides(ov), engine)


@functools.lru_cache(maxsize=None)
def _projection_truth():
    """max_step = 1e-3 (the fast engine: the reference engine takes 90 s at rtol 1e-10), and the
    reference engine sampling every guard 8 times inside each step agrees with it."""
    truth = _projection("fast", 1e-3)
    sampled = _simulate(oa.load_scenario("hardening-spring").with_overrides(
        {**PROJECTION, "solver.guard_samples": 8}), "reference")
    _same_events(sampled, truth)
    return truth


@pytest.mark.parametrize("max_step", [None, 1e3], ids=["default", "unset"])
@pytest.mark.parametrize("engine", ENGINES)
def test_projection_keeps_the_box_with_default_guard_options(engine, max_step):
    """phi's ~7 ms excursion across phi_max = 1 near t = 6.08 lies inside one step; it is found,
    so phi stays in the box and the events are the truth's."""
    traj = _projection(engine, max_step)
    assert traj.status == "ok"
    assert np.abs(traj["phi"]).max() <= 1.0 + 1e-9
    truth = _projection_truth()
    assert np.abs(truth["phi"]).max() <= 1.0 + 1e-9
    assert any(abs(e[0] - 6.08) < 0.01 and e[1] == "projection_phi" for e in truth.events)
    _same_events(traj, truth)


# --- input-deadzone: the excursion max_step 0.05 was guarding ---------------------------------
@functools.lru_cache(maxsize=None)
def _deadzone(engine, **overrides):
    return _simulate(oa.load_scenario("input-deadzone").with_overrides(overrides), engine)


@functools.lru_cache(maxsize=None)
def _deadzone_truth():
    return _simulate(oa.load_scenario("input-deadzone").with_overrides(TRUTH), "reference")


#: Until here u - e1, which tends to 0 from below as the loop comes to rest on the deadzone's
#: edge, stays well above |K2| atol (~1e-9, K2 ~ -11): later at the default atol = 1e-10 the
#: rest's side of the edge is below the integration error, and so are switches there.
DEADZONE_RESOLVED = 15.0


@pytest.mark.parametrize("engine", ENGINES)
def test_deadzone_excursion_found_with_max_step_unset(engine):
    """u's 0.067 s excursion above e2 at t = 1.27 (which the reference engine stepped over
    without max_step, ending in a different state) is found, and every event up to the rest
    is the truth's."""
    truth = _deadzone_truth()
    assert len(truth.events) == 37 and truth.events[-1][0] < 3.2
    assert [e[1:] for e in truth.events[22:24]] == [("input", 0, 1), ("input", 1, 0)]
    traj = _deadzone(engine, **UNSET)
    assert traj.status == "ok"
    _same_events(traj, truth, DEADZONE_RESOLVED)
    k = np.searchsorted(truth.t, DEADZONE_RESOLVED)
    assert abs(traj["phi"][k] - truth["phi"][k]) < 1e-6  # not the state after a missed excursion


@pytest.mark.parametrize("engine", ENGINES)
def test_deadzone_events_with_max_step_unset_and_the_rest_resolved(engine):
    """With an atol that resolves the rest on the edge, the whole event sequence is the truth's."""
    traj = _deadzone(engine, **UNSET, **{"solver.atol": 1e-14})
    truth = _deadzone_truth()
    _same_events(traj, truth)
    assert abs(traj["phi"][-1] - truth["phi"][-1]) < 1e-6


# --- a synthetic excursion inside one step --------------------------------------------------
def _grazing_loop(delta, **overrides):
    """The deadzone loop with the linear controller u = -2 r - 4 r' on an undamped plant
    r'' + r = f(u): inside the zone r = A cos t and u = sqrt(20) A sin(t - atan(1/2)), whose
    peaks pass the edges e2 = 0.5 (and e1 = -0.5) by a fraction ``delta``, for
    2 sqrt(2 delta) s (0.028 s at delta = 1e-4): far shorter than the steps of this smooth
    motion (about 0.4 s)."""
    a = 0.5 * (1.0 + delta) / math.sqrt(20.0)
    return oa.load_scenario("input-deadzone").with_overrides({
        "variants": None, "claims": None, "controller": {"kind": "linear", "gains": [-2.0, -4.0]},
        "plant.damping": {"kind": "linear", "c": 0.0}, "plant.stiffness": {"kind": "linear", "k": 1.0},
        "initial.r": a, "initial.rdot": 0.0, "t_end": 10.0, **overrides})


#: (delta, tolerances): the shallower excursion's crossing times are as sensitive as
#: error / rate at the crossing (~1e-9 / 7e-4 at the default rtol), so it runs tighter.
EXCURSIONS = [(1e-4, {}), (1e-6, {"solver.rtol": 1e-10, "solver.atol": 1e-12})]


@pytest.mark.parametrize("delta,tolerances", EXCURSIONS, ids=["1e-4", "1e-6-tight"])
@pytest.mark.parametrize("engine", ENGINES)
def test_excursion_within_one_step_is_found(engine, delta, tolerances):
    truth = _simulate(_grazing_loop(delta, **TRUTH, **tolerances), "reference")
    kinds = [e[2:] for e in truth.events]
    assert kinds == [(0, 1), (1, 0), (0, -1), (-1, 0), (0, 1), (1, 0)]
    widths = [b[0] - a[0] for a, b in zip(truth.events[::2], truth.events[1::2])]
    assert max(widths) < 2.5 * math.sqrt(2.0 * delta)
    traj = _simulate(_grazing_loop(delta, **UNSET, **tolerances), engine)
    mean_step = 10.0 / traj.diagnostics["steps"]
    assert max(widths) < 0.2 * mean_step  # each excursion lies inside one step
    _same_events(traj, truth)


def test_the_guard_model_finds_a_bump_and_both_engines_compile_the_same_one():
    """The cubic model (oscadapt.sim.guard_model, written once): a guard at -1 at both ends with
    slopes +4 and -4 reaches 0 at x = 1/2; one with no slope has no bump; and the integrator's
    compiled copy returns what the Python function (the reference engine's) returns."""
    from oscadapt.sim import guard_model
    from oscadapt.sim.fast import events

    assert guard_model.bump(-1.0, -1.0, 4.0, -4.0) == pytest.approx(0.5, abs=1e-15)
    assert guard_model.hermite(0.5, -1.0, -1.0, 4.0, -4.0) == pytest.approx(0.0, abs=1e-15)
    assert guard_model.bump(-1.0, -1.0, 0.0, 0.0) == -1.0
    assert guard_model.bump(-1.0, -2.0, -1.0, -1.0) == -1.0  # falling all the way: no top inside
    rng = np.random.default_rng(7)
    for G0, G1, D0, D1 in zip(-rng.exponential(size=500), -rng.exponential(size=500),
                              rng.normal(scale=4.0, size=500), rng.normal(scale=4.0, size=500)):
        assert events._bump(G0, G1, D0, D1) == guard_model.bump(G0, G1, D0, D1)
