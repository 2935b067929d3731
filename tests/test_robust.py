"""The robust adaptive laws (oscadapt.control.robust): sigma- and e-modification, box
projection, the adaptation dead-zone and the hold of adaptation while the input saturates.

1. each law's update against a hand computation (numpy) at random (e, c, g);
2. the two engines agree on closed loops with each law (tight tolerances);
3. behaviour: the box holds, the dead-zone freezes the gains, sigma's gains settle at the
   leakage equilibrium, the hold freezes the gains while |u| > limit;
4. bad input names the dotted key.

Tests marked xfail(strict=True) expose bugs of the source (see their reasons and
docs/robust.md).
"""

from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.control.robust import (AdaptationDeadzone, EModification, HoldGate, Projection,
                                     ProjectionGate, SigmaModification, robust_law)
from oscadapt.errors import OscadaptError, ParameterError, ScenarioError

TIGHT = {"solver.rtol": 1e-10, "solver.atol": 1e-12}
#: A law per kind, with non-zero leakage centres.
LAWS = {
    "sigma": {"kind": "sigma", "sigma": 0.1, "K0": [0.5, -0.5], "phi0": 0.2},
    "e": {"kind": "e", "sigma": 0.5, "K0": [0.1, 0.2], "phi0": 0.3},
    "projection": {"kind": "projection", "K_max": 0.5, "phi_max": 1.0},
    "deadzone": {"kind": "deadzone", "width": 0.05},
}
#: Projection gates switch on short excursions: sample every guard 8 times inside each step.
GUARDED = {"solver.guard_samples": 8}
RNG_SEED = 20010101


def hardening(**overrides):
    return oa.load_scenario("hardening-spring").with_overrides(overrides)


def relay_saturated(limit=2.0, hold=False, **overrides):
    """input-relay with plant.input a saturation (its variants and claims dropped: they set
    the relay's M)."""
    return oa.load_scenario("input-relay").with_overrides({
        "variants": None, "claims": None, "plant.input": {"kind": "saturation", "limit": limit},
        "controller.hold_when_saturated": hold, **overrides})


@functools.lru_cache(maxsize=None)
def _pair(key: str):
    """(fast, reference) of a named closed loop, each simulated once per session."""
    sc = SCENARIOS[key]()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", oa.DivergenceWarning)
        return oa.simulate(sc, engine="fast"), oa.simulate(sc, engine="reference")


SCENARIOS = {
    "hardening-sigma": lambda: hardening(**{"controller.robust": LAWS["sigma"]}, **TIGHT),
    "hardening-e": lambda: hardening(**{"controller.robust": LAWS["e"]}, **TIGHT),
    "hardening-projection": lambda: hardening(**{"controller.robust": LAWS["projection"]},
                                              **TIGHT, **GUARDED),
    "hardening-projection-default": lambda: hardening(
        **{"controller.robust": LAWS["projection"]}, **TIGHT),
    "hardening-deadzone": lambda: hardening(**{"controller.robust": LAWS["deadzone"]}, **TIGHT),
    "relay-sat2": lambda: relay_saturated(2.0, False, **TIGHT),
    "relay-sat2-hold": lambda: relay_saturated(2.0, True, **TIGHT),
    # the hold's slide entered and left once (towards the held side); after the step at t = 20
    # the command stays beyond the limit
    "hardening-sat0.3-hold": lambda: hardening(**{
        "plant.input": {"kind": "saturation", "limit": 0.3}, "controller.hold_when_saturated": True,
        "claims": None}, **TIGHT),
    "hardening-sat0.3": lambda: hardening(**{
        "plant.input": {"kind": "saturation", "limit": 0.3}, "claims": None}, **TIGHT),
}


# -- 1. the updates against a hand computation ---------------------------------------------------
def _random_point(rng):
    e = rng.normal(size=2)
    c = rng.normal(size=3) * 2.0
    g = rng.normal(size=3)
    return e, c, g


@pytest.mark.parametrize("seed", range(5))
def test_sigma_modification_is_g_minus_sigma_c_minus_c0(seed):
    rng = np.random.default_rng(RNG_SEED + seed)
    e, c, g = _random_point(rng)
    sigma, K0, phi0 = 0.37, np.array([0.5, -1.25]), np.array([0.8])
    law = robust_law("sigma", 2, 1, sigma=sigma, K0=list(K0), phi0=float(phi0[0]))
    assert isinstance(law, SigmaModification) and law.gates(("K1", "K2", "phi")) == ()
    dc = g.copy()
    law.call("modify", e, c, dc, np.zeros(0))
    np.testing.assert_allclose(dc, g - sigma * (c - np.r_[K0, phi0]), rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("seed", range(5))
def test_e_modification_is_g_minus_sigma_norm_e_c_minus_c0(seed):
    rng = np.random.default_rng(RNG_SEED + 10 + seed)
    e, c, g = _random_point(rng)
    sigma, c0 = 0.6, np.array([-0.3, 0.9, 1.7])
    law = robust_law("e", 2, 1, sigma=sigma, K0=list(c0[:2]), phi0=[c0[2]])
    assert isinstance(law, EModification)
    dc = g.copy()
    law.call("modify", e, c, dc, np.zeros(0))
    np.testing.assert_allclose(dc, g - sigma * np.linalg.norm(e) * (c - c0), rtol=1e-14, atol=1e-14)


def test_leakage_centre_of_one_number_is_used_for_every_gain():
    law = robust_law("sigma", 2, 1, sigma=1.0, K0=0.25)
    assert law.K0 == (0.25, 0.25) and law.phi0 == (0.0,)


@pytest.mark.parametrize("seed", range(5))
def test_projection_multiplies_each_update_by_its_gate(seed):
    rng = np.random.default_rng(RNG_SEED + 20 + seed)
    e, c, g = _random_point(rng)
    law = robust_law("projection", 2, 1, K_max=0.5, phi_max=2.0)
    assert isinstance(law, Projection)
    gates = law.gates(("K1", "K2", "phi"))
    assert [name for name, _ in gates] == ["projection_K1", "projection_K2", "projection_phi"]
    assert [el.bound for _, el in gates] == [0.5, 0.5, 2.0]
    for w in ([1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 0.0]):
        dc = g.copy()
        law.call("modify", e, c, dc, np.array(w))
        np.testing.assert_array_equal(dc, g * np.array(w))
    v, vd = np.zeros(3), np.zeros(3)
    law.call("values", e, c, v)
    law.call("rates", e, c, g, vd)
    np.testing.assert_array_equal(v, c)     # each gate's input is its gain,
    np.testing.assert_array_equal(vd, g)    # its rate the update before projection


def test_projection_gate_holds_at_a_bound_while_the_update_points_outwards():
    gate = ProjectionGate(1.5)
    start = lambda v, vd: gate.call("start", v, vd, np.zeros(1))  # noqa: E731
    assert start(0.0, 3.0) == 0 and start(1.5, 0.1) == 1 and start(-1.5, -0.1) == -1
    assert start(1.5, -0.1) == 0 and start(-1.5, 0.1) == 0
    out = lambda mode: gate.call("map", mode, np.zeros(0), np.zeros(0), 0.0)  # noqa: E731
    assert (out(-1), out(0), out(1)) == (0.0, 1.0, 0.0)
    surf = lambda mode, j, v, vd: gate.call("surface", mode, j, np.zeros(1), np.zeros(0), v, vd)  # noqa: E731
    # a gain held a rounding error beyond the bound leaves it exactly on its (latched) surface
    held = 1.5 + 1e-12
    assert gate.call("surface", 0, 0, np.array([held]), np.zeros(0), held, 0.0) == 0.0
    assert gate.call("surface", 0, 1, np.array([-held]), np.zeros(0), -held, 0.0) == 0.0
    assert surf(0, 0, 1.2, 0.0) == pytest.approx(-0.3) and surf(0, 1, -1.2, 0.0) == pytest.approx(0.3)
    assert surf(1, 0, 1.5, 0.7) == 0.7 and surf(-1, 0, -1.5, -0.7) == -0.7


@pytest.mark.parametrize("seed", range(5))
def test_deadzone_gates_the_whole_update_on_the_norm_of_e(seed):
    rng = np.random.default_rng(RNG_SEED + 30 + seed)
    e, c, g = _random_point(rng)
    law = robust_law("deadzone", 2, 1, width=0.3)
    assert isinstance(law, AdaptationDeadzone)
    assert [name for name, _ in law.gates(("K1", "K2", "phi"))] == ["adaptation_deadzone"]
    v = np.zeros(1)
    law.call("values", e, c, v)
    assert v[0] == pytest.approx(np.hypot(*e), rel=1e-15)
    for w in (0.0, 1.0):
        dc = g.copy()
        law.call("modify", e, c, dc, np.array([w]))
        np.testing.assert_array_equal(dc, w * g)
    gate = law.gates(("K1",))[0][1]
    assert gate.call("start", 0.29, 0.0, np.zeros(0)) == 0 and gate.call("start", 0.31, 0.0, np.zeros(0)) == 1


# the closed loop's adaptation: eqs (22)-(24) then the law (hand formulas)
P, L1, L2, L3 = 0.7, 2.0, 3.0, 5.0
GAINS = {"controller.p": P, "controller.lambda1": L1, "controller.lambda2": L2, "controller.lambda3": L3}


def _eq22_24(x):
    """(22)-(24) with sign b = +1 (hardening-spring has b = 3)."""
    x1, x2 = x
    return np.array([-L1 * (P * x1 ** 2 + x1 * x2), -L2 * (x2 ** 2 + P * x1 * x2), -L3 * (P * x1 + x2)])


def _loop(robust=None, **more):
    over = dict(GAINS, **more)
    if robust is not None:
        over["controller.robust"] = robust
    return hardening(**over).schedule().segments[0].loop


def _update(loop, x, c, gate_modes=(), gate_memories=None):
    """(c', the gates' outputs, their input rates) of ``loop``'s field at t = 0 where the error
    is ``x`` and the gains ``c``, its gates in ``gate_modes`` (with ``gate_memories``)."""
    r_des = loop.command.derivatives(0.0, 1)
    npl, nc = loop.n_plant, len(loop.controller.state_names)
    y = np.concatenate([np.asarray(x) + np.asarray(r_des[:2]), np.zeros(npl - 2), c,
                        np.zeros(len(loop.state_names) - npl - nc)])
    nps = len(loop.slots) - len(loop.gate_slots)
    modes = [0] * nps + list(gate_modes)
    mems = [s.element.memory_value(s.element.memory_array(0.0)) for s in loop.slots]
    if gate_memories is not None:
        mems[nps:] = gate_memories
    dy, _, _, w, vd = loop.evaluate(0.0, y, modes, mems)
    return dy[npl:npl + nc], w[nps:], vd[nps:]


@pytest.mark.parametrize("seed", range(4))
def test_closed_loop_adaptation_matches_hand_formulas(seed):
    rng = np.random.default_rng(RNG_SEED + 40 + seed)
    x, c = rng.normal(size=2), rng.normal(size=3)
    g = _eq22_24(x)
    dc, _, vd = _update(_loop(), x, c)
    np.testing.assert_allclose(dc, g, rtol=1e-13, atol=1e-13)
    assert vd.size == 0
    # sigma, with the centres of LAWS
    c0 = np.array([0.5, -0.5, 0.2])
    dc, _, _ = _update(_loop(LAWS["sigma"]), x, c)
    np.testing.assert_allclose(dc, g - 0.1 * (c - c0), rtol=1e-13, atol=1e-13)
    # e-modification
    c0 = np.array([0.1, 0.2, 0.3])
    dc, _, _ = _update(_loop(LAWS["e"]), x, c)
    np.testing.assert_allclose(dc, g - 0.5 * np.hypot(*x) * (c - c0), rtol=1e-13, atol=1e-13)
    # projection: gates' outputs 1 adapt (mode 0, inside the bound), 0 hold; the gates' rates are
    # the unprojected update
    loop = _loop(LAWS["projection"])
    assert [s.name for s in loop.robust_slots] == ["projection_K1", "projection_K2", "projection_phi"]
    for want in ([1.0, 1.0, 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]):
        dc, w, vd = _update(loop, x, c, [0 if a else 1 for a in want])
        np.testing.assert_array_equal(w, want)
        np.testing.assert_allclose(dc, g * np.array(want), rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(vd, g, rtol=1e-13, atol=1e-13)
    # dead-zone: mode 1 adapts
    loop = _loop(LAWS["deadzone"])
    for mode in (0, 1):
        dc, w, _ = _update(loop, x, c, [mode])
        assert w.tolist() == [float(mode)]
        np.testing.assert_allclose(dc, mode * g, rtol=1e-13, atol=1e-13)


def test_closed_loop_hold_scales_the_update_after_the_robust_law():
    rng = np.random.default_rng(RNG_SEED + 50)
    x, c = rng.normal(size=2), rng.normal(size=3)
    g = _eq22_24(x)
    loop = _loop(LAWS["sigma"], **{"plant.input": {"kind": "saturation", "limit": 2.0},
                                   "controller.hold_when_saturated": True})
    assert [s.name for s in loop.gate_slots] == ["hold"]
    assert type(loop.plant.input_map).__name__ == "GatedSaturation"
    c0 = np.array([0.5, -0.5, 0.2])
    # held (mode -1), adapting (+1), and sliding on the limit with alpha = -0.5: (1 + alpha) / 2
    for mode, alpha, want in ((-1, 0.0, 0.0), (0, -0.5, 0.25), (1, 0.0, 1.0)):
        dc, w, _ = _update(loop, x, c, [mode], [alpha])
        assert w.tolist() == [want]
        np.testing.assert_allclose(dc, want * (g - 0.1 * (c - c0)), rtol=1e-13, atol=1e-13)
    hold = HoldGate(2.0)
    assert hold.call("signal", -2.5) == pytest.approx(-0.5) and hold.call("signal", 1.0) == 1.0
    out = lambda mode, alpha: hold.call("map", mode, np.array([alpha]), np.zeros(0), 0.0)  # noqa: E731
    assert (out(1, 0.0), out(-1, 0.0), out(0, -0.5)) == (1.0, 0.0, 0.25)


def test_no_adaptation_means_no_update_whatever_the_law():
    sc = hardening(**{"controller.adapt_from": 5.0, "controller.robust": LAWS["sigma"]})
    loop = sc.schedule().segments[0].loop
    assert not loop.adapting
    dc, _, _ = _update(loop, np.array([1.0, 2.0]), np.array([3.0, 4.0, 5.0]))
    np.testing.assert_array_equal(dc, 0.0)


# -- 2. both engines agree -------------------------------------------------------------------------
AGREE = ["hardening-sigma", "hardening-e", "hardening-projection", "hardening-deadzone",
         "relay-sat2", "hardening-sat0.3-hold", "hardening-sat0.3"]
#: fast == reference at every sample within ATOL_REL * max(1, max |reference|).
ATOL_REL = 1e-6


def _assert_agree(fast, ref):
    assert fast.columns == ref.columns
    assert fast.status == ref.status == "ok"
    np.testing.assert_array_equal(fast.t, ref.t)
    for col in ("r", "K1", "K2", "phi"):
        np.testing.assert_allclose(fast[col], ref[col], rtol=0,
                                   atol=ATOL_REL * max(1.0, np.abs(ref[col]).max()), err_msg=col)
    assert [e[1:] for e in fast.events] == [e[1:] for e in ref.events]
    for a, b in zip(fast.events, ref.events):
        assert a[0] == pytest.approx(b[0], abs=1e-7)
    assert fast.diagnostics["events"] == ref.diagnostics["events"] == len(ref.events)


@pytest.mark.parametrize("key", AGREE)
def test_engines_agree(key):
    _assert_agree(*_pair(key))


def test_the_agreement_runs_switch():
    """The comparisons above are not vacuous: the switching laws switch."""
    counts = {key: len(_pair(key)[1].events) for key in AGREE}
    assert counts["hardening-projection"] == 26
    assert counts["hardening-deadzone"] == 12
    assert counts["relay-sat2"] == 20
    assert counts["hardening-sat0.3-hold"] == 78
    assert _pair("hardening-sat0.3-hold")[1].diagnostics["sliding_entries"] == 39


def test_engines_agree_on_the_relay_plant_saturated_at_2_with_hold():
    _assert_agree(*_pair("relay-sat2-hold"))


# -- 3. behaviour --------------------------------------------------------------------------------
@pytest.mark.parametrize("engine", [0, 1], ids=["fast", "reference"])
def test_projection_keeps_the_gains_in_the_box(engine):
    traj = _pair("hardening-projection")[engine]
    for col in ("K1", "K2"):
        assert np.abs(traj[col]).max() <= 0.5 + 1e-9, col
    assert np.abs(traj["phi"]).max() <= 1.0 + 1e-9
    # the box binds: the loop cannot reach r_des = 3 (phi_s = 37 is outside it)
    assert np.abs(traj["phi"]).max() > 1.0 - 1e-9 and abs(traj["r"][-1] - 3.0) > 1.0


def test_projection_keeps_the_box_with_default_solver_options_in_the_fast_engine():
    traj = _pair("hardening-projection-default")[0]
    assert np.abs(traj["phi"]).max() <= 1.0 + 1e-9


@pytest.mark.parametrize("engine", [0, 1], ids=["fast", "reference"])
def test_deadzone_freezes_the_gains_inside_the_zone(engine):
    traj = _pair("hardening-deadzone")[engine]
    width = LAWS["deadzone"]["width"]
    ex = np.hypot(traj["x1"], traj["x2"])
    inside = ex < 0.8 * width
    pairs = np.flatnonzero(inside[:-1] & inside[1:])
    assert pairs.size > 100
    for col in ("K1", "K2", "phi"):
        assert np.max(np.abs(traj[col][pairs + 1] - traj[col][pairs])) < 1e-12, col
    # and outside it they move
    out = np.flatnonzero((ex[:-1] > 2 * width) & (ex[1:] > 2 * width))
    assert np.max(np.abs(np.diff(traj["phi"])[out])) > 1e-3


@pytest.mark.parametrize("sigma", [0.5, 2.0])
def test_sigma_gains_settle_at_the_leakage_equilibrium(sigma):
    """Constant command, no events: c' = g(x) - sigma (c - c0) = 0 and the plant at rest give
    K1 = K10 - lambda1 p x1^2 / sigma, K2 = K20, phi = phi0 - lambda3 p x1 / sigma and the
    force balance k1 r + k3 r^3 = b (K1 x1 + phi)."""
    K0, phi0 = (0.5, -0.5), 0.2
    sc = hardening(**{"controller.robust": {"kind": "sigma", "sigma": sigma, "K0": list(K0), "phi0": phi0},
                      "events": None, "claims": None, "t_end": 80.0}, **TIGHT)
    traj = oa.simulate(sc)
    late = traj.t >= 70.0
    for col in ("K1", "K2", "phi", "r"):
        assert np.ptp(traj[col][late]) < 1e-6, col                       # settled
    x1, K1, K2, phi, r = (traj[c][-1] for c in ("x1", "K1", "K2", "phi", "r"))
    assert abs(traj["x2"][-1]) < 1e-7
    assert abs(x1) > 1e-5      # leakage costs an offset: x1 = -sigma (phi_s - phi0) / lambda3
    assert K1 == pytest.approx(K0[0] - 1.0 * 1.0 * x1 ** 2 / sigma, abs=1e-6)
    assert K2 == pytest.approx(K0[1], abs=1e-6)
    assert phi == pytest.approx(phi0 - 50.0 * 1.0 * x1 / sigma, abs=1e-6)
    assert 1.0 * r + 1.0 * r ** 3 == pytest.approx(3.0 * (K1 * x1 + phi), abs=1e-6)


@pytest.mark.parametrize("engine", [0, 1], ids=["fast", "reference"])
def test_hold_freezes_the_gains_while_the_command_is_beyond_the_limit(engine):
    limit = 0.3
    traj = _pair("hardening-sat0.3-hold")[engine]
    ev = traj.events
    # the last slide ends on the held side: the command stays beyond the limit, the gains frozen
    t_last, _, m_from, m_to = ev[-1]
    assert (m_from, m_to) == (0, -1)
    after = traj.t > t_last + 1e-9
    assert after.sum() > 100
    assert np.all(np.abs(traj["u"][after]) > limit)
    for col in ("K1", "K2", "phi"):
        assert np.max(np.abs(np.diff(traj[col][after]))) < 1e-12, col
    # while sliding (between each entry 1 -> 0 and its exit) the command is held at the limit
    # (a slide still on at t = 20 ends there: the step of r_des moves u off the surface)
    slides = [(a[0], min(b[0], 20.0) if a[0] < 20.0 else b[0])
              for a, b in zip(ev[:-1], ev[1:]) if a[3] == 0]
    assert len(slides) >= 10
    sliding = np.zeros(traj.t.size, dtype=bool)
    for t_in, t_out in slides:
        sliding |= (traj.t > t_in + 1e-9) & (traj.t < t_out - 1e-9)
    assert sliding.sum() > 10
    np.testing.assert_allclose(np.abs(traj["u"][sliding]), limit, atol=1e-7)
    # without the hold the same loop keeps adapting beyond the limit
    free = _pair("hardening-sat0.3")[engine]
    beyond = np.abs(free["u"]) > limit + 1e-6
    pairs = np.flatnonzero(beyond[:-1] & beyond[1:])
    assert np.max(np.abs(np.diff(free["phi"])[pairs])) > 1e-3


@pytest.mark.parametrize("engine", [0, 1], ids=["fast", "reference"])
def test_hold_slide_leaves_towards_adapting(engine):
    """input-relay, saturation limit 2 with hold: the command enters the slide at |u| = 2 and
    adaptation later pulls it back inside (the reference engine with max_step 1e-3 leaves the
    slide at t = 0.105592 to +1). No slide may be left to -1 only to leave -1 at once."""
    traj = _pair("relay-sat2-hold")[engine]
    ev = traj.events
    bounces = [(a[0], b[0]) for a, b in zip(ev[:-1], ev[1:])
               if a[1] == b[1] == "hold" and (a[2], a[3], b[3]) == (0, -1, 1) and b[0] - a[0] < 1e-6]
    assert bounces == []
    assert traj.status == "ok"


# -- 4. bad input --------------------------------------------------------------------------------
@pytest.mark.parametrize("overrides, error, text", [
    ({"controller.robust": {"kind": "leaky", "sigma": 0.1}}, ScenarioError,
     r"controller\.robust\.kind = 'leaky' is not allowed: expected one of deadzone, e, projection, sigma"),
    ({"controller.robust": {"sigma": 0.1}}, ScenarioError, r"controller\.robust\.kind is missing"),
    ({"controller.robust": {"kind": "sigma"}}, ScenarioError, r"controller\.robust\.sigma is missing"),
    ({"controller.robust": {"kind": "e", "K0": 1.0}}, ScenarioError, r"controller\.robust\.sigma is missing"),
    ({"controller.robust": {"kind": "sigma", "sigma": 0.0}}, ParameterError,
     r"controller\.robust\.sigma = 0\.0 is not allowed: expected a number > 0"),
    ({"controller.robust": {"kind": "e", "sigma": True}}, ParameterError, r"controller\.robust\.sigma = True"),
    ({"controller.robust": {"kind": "deadzone", "width": -0.1}}, ParameterError,
     r"controller\.robust\.width = -0\.1 is not allowed: expected a number > 0"),
    ({"controller.robust": {"kind": "sigma", "sigma": 0.1, "K0": [1.0, 2.0, 3.0]}}, ParameterError,
     r"controller\.robust\.K0 = \[1\.0, 2\.0, 3\.0\] is not allowed: expected a finite number or 2 finite numbers"),
    ({"controller.robust": {"kind": "sigma", "sigma": 0.1, "phi0": [1.0, 2.0]}}, ParameterError,
     r"controller\.robust\.phi0 = \[1\.0, 2\.0\] is not allowed"),
    ({"controller.robust": {"kind": "projection", "K_max": 1.0, "phi_max": 1.0, "width": 2.0}}, ScenarioError,
     r"controller\.robust\.width is not a known key: expected one of K_max, kind, phi_max"),
    ({"controller.robust": {"kind": "sigma", "sigma": 0.1, "K_max": 2.0}}, ScenarioError,
     r"controller\.robust\.K_max is not a known key"),
    ({"controller.robust": {"kind": "projection", "K_max": 1.0}}, ScenarioError,
     r"controller\.robust\.phi_max is missing"),
    ({"controller.robust": {"kind": "projection", "K_max": -1.0, "phi_max": 1.0}}, ParameterError,
     r"controller\.robust\.K_max = -1\.0 is not allowed"),
    ({"controller.robust": 3}, ScenarioError, r"controller\.robust: expected a table"),
    ({"controller.hold_when_saturated": "yes"}, ParameterError,
     r"controller\.hold_when_saturated = 'yes' is not allowed: expected true or false"),
    ({"controller.hold_when_saturated": 1}, ParameterError, r"controller\.hold_when_saturated = 1 is not allowed"),
    ({"controller.hold_when_saturated": True}, ParameterError,
     r"controller\.hold_when_saturated = True is not allowed: expected a plant whose input map is a saturation"),
    ({"controller.hold_when_saturated": True, "plant.input": {"kind": "deadzone", "e1": -0.5, "e2": 0.5}},
     ParameterError, r"controller\.hold_when_saturated .* a saturation"),
], ids=lambda v: None)
def test_bad_robust_input_names_the_key(overrides, error, text):
    with pytest.raises(error, match=text):
        hardening(**overrides)


@pytest.mark.parametrize("value", ["a", {"a": 1.0}, [1.0, "b"]], ids=["string", "table", "mixed"])
def test_non_numeric_leakage_centre_names_the_key(value):
    with pytest.raises(ParameterError, match=r"controller\.robust\.K0"):
        hardening(**{"controller.robust": {"kind": "sigma", "sigma": 0.1, "K0": value}})


def test_a_linear_controller_takes_no_robust_law():
    with pytest.raises(OscadaptError, match=r"controller\.robust is not a known key"):
        hardening(**{"controller": {"kind": "linear", "gains": [-1.0, -1.0], "robust": LAWS["sigma"]}})


def test_robust_law_from_python_names_its_parameters():
    with pytest.raises(ParameterError, match=r"^K0 = "):
        robust_law("e", 2, 1, sigma=1.0, K0=[1.0, 2.0, 3.0])
    with pytest.raises(ParameterError, match=r"^width = "):
        robust_law("deadzone", 2, 1, width=0.0)


def test_a_step_of_the_command_leaves_the_holds_slide():
    """At t = 20 r_des steps from 0.5 to 3 while the hold slides on |u| = 0.3: u jumps off
    the surface, so both engines leave the slide at the change (not at a later guard)."""
    for traj in _pair("hardening-sat0.3-hold"):
        before = [e for e in traj.events if e[0] < 20.0]
        after = [e for e in traj.events if 20.0 <= e[0] < 20.1]
        assert before[-1][3] == 0           # sliding when the command steps
        assert after and after[0][2] != 0   # the next switch starts from a non-sliding mode
