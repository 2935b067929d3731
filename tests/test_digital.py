"""oscadapt.digital: the discrete form of every controller kind.

The exact advance is checked against scipy's solve_ivp (DOP853, rtol = atol = 1e-13) of the
controller's continuous ODE with the measurement held, built from the parts' own continuous
methods (``derivative``, the robust law's ``modify``): they agree to 1e-10 (relative to
max(1, |c|)). Euler and Tustin are checked against their defining relations.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import oscadapt as oa
from oscadapt import OscadaptError, ParameterError, ScenarioError
from oscadapt.control import (AdaptiveStateFeedback, LinearStateFeedback, NussbaumStateFeedback,
                              corollary1, corollary2, nussbaum_corollary2, theorem1)
from oscadapt.control.robust import robust_law
from oscadapt.digital import discretize
from oscadapt.parts import params_of

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
#: The tolerance of the exact advance against the tight solve_ivp.
EXACT_TOL = 1e-10


def _n2():
    return AdaptiveStateFeedback.second_order(1.0, 1.0, 2.0, 50.0, lambda12=0.3)


def _mimo():
    return theorem1([[1.0, 0.0], [0.0, 1.0]], [[5.0, 0.0], [0.0, 5.0]], [[2.0, 0.5], [0.5, 2.0]], 5.0)


def _cor2():
    return corollary2(1, np.diag([20.0, 20.0, 20.0]), 20.0, poles=[-1.0, -1.5, -2.0])


def _cor1():
    return corollary1([[0.0], [1.0]], [[2.0, 0.5], [0.5, 1.0]], [[3.0]], np.eye(2), 4.0)


#: (name, controller, robust law kind and values or None), every kind with a discrete form.
CASES = [
    ("n2", _n2, None),
    ("theorem1", _mimo, None),
    ("corollary1", _cor1, None),
    ("corollary2", _cor2, None),
    ("sigma", _n2, ("sigma", {"sigma": 0.7, "K0": [0.2, -0.1], "phi0": 0.3})),
    ("e", _n2, ("e", {"sigma": 0.9})),
    ("sigma-mimo", _mimo, ("sigma", {"sigma": 0.4})),
    ("e-mimo", _mimo, ("e", {"sigma": 0.6})),
    ("deadzone", _n2, ("deadzone", {"width": 0.1})),
    ("nussbaum", lambda: NussbaumStateFeedback.second_order(1.0, 1.0, 1.0, 10.0, nussbaum_gain=2.0), None),
    ("nussbaum-output", lambda: nussbaum_corollary2(np.diag([5.0, 5.0, 5.0]), 5.0,
                                                    poles=[-1.0, -2.0, -3.0], nussbaum_gain=1.5), None),
]


def _make(case, Ts=0.05, method="exact", **kw):
    name, make, law = case
    ctrl = make()
    robust = None
    if law is not None:
        names = ctrl.state_names
        n_phi = sum(n.startswith("phi") for n in names)
        robust = robust_law(law[0], len(names) - n_phi, n_phi, **law[1])
    return ctrl, robust, discretize(ctrl, Ts, method, robust=robust, compiled=False, **kw)


def _continuous_rate(ctrl, robust, meas, family_output, nm_split):
    """c' of the continuous law at held measurement ``meas``, from the parts' own methods."""
    def rate(c):
        if family_output:
            y, z = meas[:nm_split], meas[nm_split:] if len(meas) > nm_split else meas[:nm_split]
            dc = np.asarray(ctrl.derivative(y, z, c), dtype=float)
            e = z
        else:
            dc = np.asarray(ctrl.derivative(meas, c), dtype=float)
            e = meas
        if robust is not None:
            gates = robust.gates(tuple(ctrl.state_names))
            v = np.zeros(len(gates))
            if gates:
                robust.call("values", e, c, v)
            w = np.array([float(el.call("map", el.call("start", float(v[i]), 0.0, np.zeros(1)),
                                        np.zeros(1), np.zeros(0), float(v[i])))
                          for i, (_, el) in enumerate(gates)])
            robust.call("modify", e, np.asarray(c, dtype=float), dc, w)
        return dc
    return rate


def _sample(d, rng):
    meas = rng.uniform(-1.0, 1.0, d.form.nm)
    c = rng.uniform(-2.0, 2.0, d.form.nc)
    return meas, c


def _one_step(d, c, meas, t=0.0):
    work, u = np.zeros(max(d.form.n_work, 1)), np.zeros(d.form.nu)
    c = np.array(c, dtype=float)
    d.form.python(c, np.asarray(meas, dtype=float), t, d.vector, work, u)
    return c, u


def _rate_of(d, ctrl, robust):
    output = d.form.family == "output"
    split = ctrl.ny if output else 0
    return lambda meas: _continuous_rate(ctrl, robust, meas, output, split)


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_exact_matches_solve_ivp(case):
    ctrl, robust, d = _make(case)
    rng = np.random.default_rng(3)
    for _ in range(3):
        meas, c0 = _sample(d, rng)
        rate = _rate_of(d, ctrl, robust)(meas)
        sol = solve_ivp(lambda t, c: rate(c), (0.0, d.Ts), c0, method="DOP853", rtol=1e-13, atol=1e-13)
        assert sol.success
        c1, _ = _one_step(d, c0, meas)
        scale = np.maximum(1.0, np.abs(sol.y[:, -1]))
        assert np.all(np.abs(c1 - sol.y[:, -1]) <= EXACT_TOL * scale), (c1, sol.y[:, -1])


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_euler_is_one_step_and_u_from_the_state_at_tk(case):
    ctrl, robust, d = _make(case, method="euler")
    rng = np.random.default_rng(5)
    meas, c0 = _sample(d, rng)
    rate = _rate_of(d, ctrl, robust)(meas)
    c1, u = _one_step(d, c0, meas)
    np.testing.assert_allclose(c1, c0 + d.Ts * rate(c0), rtol=1e-14, atol=1e-14)
    if d.form.family == "output":
        u_cont = ctrl.control(meas[:ctrl.ny], c0)
    else:
        u_cont = [ctrl.control(meas, c0)]
    np.testing.assert_allclose(u, u_cont, rtol=1e-15, atol=1e-15)


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_tustin_is_the_trapezoidal_rule(case):
    ctrl, robust, d = _make(case, method="tustin")
    rng = np.random.default_rng(7)
    meas, c0 = _sample(d, rng)
    rate = _rate_of(d, ctrl, robust)(meas)
    c1, _ = _one_step(d, c0, meas)
    np.testing.assert_allclose(c1 - c0, 0.5 * d.Ts * (rate(c0) + rate(c1)), rtol=1e-12, atol=1e-13)


def test_methods_agree_where_the_rates_are_constant_and_differ_where_not():
    for case, same in ((CASES[0], True), (CASES[1], True), (CASES[8], True), (CASES[4], False),
                       (CASES[5], False), (CASES[9], False)):
        outs = {}
        for method in ("exact", "euler", "tustin"):
            _, _, d = _make(case, Ts=0.2, method=method)
            meas, c0 = _sample(d, np.random.default_rng(13))
            outs[method] = _one_step(d, c0, meas)[0]
        gap = np.max(np.abs(outs["exact"] - outs["euler"]))
        assert (gap < 1e-14) if same else (gap > 1e-6), (case[0], gap)


def test_projection_exact_stops_at_the_bound_and_euler_overshoots():
    law = robust_law("projection", 2, 1, K_max=0.5, phi_max=1.0)
    ctrl = _n2()
    meas = np.array([2.0, 1.0])
    c0 = np.array([0.45, -0.3, 0.9])
    dc = np.asarray(ctrl.derivative(meas, c0))
    Ts = 0.05
    # the projected ODE, integrated gain by gain with the bound as a terminal event
    bounds = np.array([0.5, 0.5, 1.0])
    expect = c0.copy()
    for i in range(3):
        def hit(t, c, i=i):
            return abs(c[0]) - bounds[i]
        hit.terminal = True
        sol = solve_ivp(lambda t, c, i=i: [dc[i]], (0.0, Ts), [c0[i]], method="DOP853", rtol=1e-13,
                        atol=1e-13, events=hit)
        expect[i] = sol.y[0, -1] if sol.status == 0 else math.copysign(bounds[i], sol.y[0, -1])
    exact = _one_step(discretize(ctrl, Ts, robust=law, compiled=False), c0, meas)[0]
    np.testing.assert_allclose(exact, expect, atol=EXACT_TOL)
    assert np.all(np.abs(exact) <= bounds + 1e-15)
    tustin = _one_step(discretize(ctrl, Ts, "tustin", robust=law, compiled=False), c0, meas)[0]
    assert np.array_equal(tustin, exact)
    euler = _one_step(discretize(ctrl, Ts, "euler", robust=law, compiled=False), c0, meas)[0]
    np.testing.assert_allclose(euler, c0 + Ts * dc, rtol=1e-15)
    assert np.any(np.abs(euler) > bounds)
    # a gain at its bound with its update pointing outwards is held
    held = _one_step(discretize(ctrl, Ts, robust=law, compiled=False), exact, meas)[0]
    for i in range(3):
        if abs(exact[i]) == bounds[i] and dc[i] * exact[i] > 0:
            assert held[i] == exact[i]


def test_adaptation_starts_within_an_interval_and_holds_beyond_the_saturation():
    ctrl = _n2()
    d = discretize(ctrl, 0.1, adapt_from=0.25, compiled=False)
    meas = np.array([0.3, 0.2])
    dc = np.asarray(ctrl.derivative(meas, np.zeros(3)))
    for t, h in ((0.0, 0.0), (0.1, 0.0), (0.2, 0.05), (0.3, 0.1)):
        c1, _ = _one_step(d, np.zeros(3), meas, t)
        np.testing.assert_allclose(c1, h * dc, rtol=1e-12, atol=1e-15)
    sc = oa.load_scenario("saturation").variant("hold")
    d = discretize(sc, 0.01, compiled=False)
    assert d.params["hold_limit"] == 2.0
    c_big = np.array([-10.0, -10.0, 0.0])  # u = K x way beyond 2: held
    c1, u = _one_step(d, c_big, np.array([0.5, 0.5]))
    assert abs(u[0]) > 2 and np.array_equal(c1, c_big)
    c1, u = _one_step(d, np.zeros(3), np.array([0.5, 0.5]))
    assert abs(u[0]) < 2 and not np.array_equal(c1, np.zeros(3))


@pytest.mark.parametrize("case", CASES + [("projection", _n2, ("projection", {"K_max": 0.4, "phi_max": 2.0}))],
                         ids=[c[0] for c in CASES] + ["projection"])
def test_compiled_step_is_the_python_step(case):
    ctrl, robust, d = _make(case, Ts=0.02, quantization={"bits": 12, "range": 2.0})
    dc = discretize(ctrl, 0.02, robust=robust, quantization={"bits": 12, "range": 2.0})
    rng = np.random.default_rng(17)
    for _ in range(300):
        meas = rng.normal(0.0, 0.5, d.form.nm)
        a, b = d.step(meas), dc.step(meas)
        assert np.array_equal(np.atleast_1d(a), np.atleast_1d(b))
    assert np.array_equal(d.state, dc.state)


def test_quantization_is_an_adc_of_bits_over_the_range():
    ctrl = LinearStateFeedback((1.0, 0.0))
    d = discretize(ctrl, 0.01, quantization={"bits": 4, "range": [1.0, 2.0]}, compiled=False)
    lsb = 2.0 / 16
    for x, q in ((0.0, 0.0), (0.06, 0.0), (0.0626, lsb), (-0.07, -lsb), (0.99, 7 * lsb), (5.0, 7 * lsb),
                 (-5.0, -8 * lsb)):
        assert d.step(np.array([x, 0.0])) == pytest.approx(q, abs=1e-15)
    np.testing.assert_array_equal(d.params["lsb"], [2.0 / 16, 4.0 / 16])


def test_state_reset_params_and_scenario_initial_values():
    sc = oa.load_scenario("unknown-sign")
    d = discretize(sc, 0.01)
    loop = sc.schedule().segments[0].loop
    assert d.state_names == tuple(loop.controller.state_names)
    y0 = loop.initial_vector(sc.schedule().initial)
    np.testing.assert_array_equal(d.initial, y0[loop.n_plant:loop.n_plant + len(d.state_names)])
    first = [d.step(np.array([0.1 * k, -0.05])) for k in range(5)]
    assert not np.array_equal(d.state, d.initial)
    d.reset()
    assert np.array_equal(d.state, d.initial) and d.t == 0.0
    assert [d.step(np.array([0.1 * k, -0.05])) for k in range(5)] == first
    with pytest.raises(TypeError):
        d.params["Ts"] = 1.0
    with pytest.raises(ValueError):
        d.vector[0] = 1.0
    s = d.state
    s[0] = 99.0
    assert d.state[0] != 99.0


def _part_names(part):
    return [f.name for f in params_of(type(part))]


@pytest.mark.parametrize("scenario", ["hardening-spring", "drift:sigma", "drift:e", "drift:projection",
                                      "drift:deadzone", "unknown-sign", "unknown-sign-third-order",
                                      "saturation:hold", str(EXAMPLES / "mimo-theorem1.toml")])
def test_layout_and_names_come_from_the_parts(scenario):
    sid, _, variant = scenario.partition(":") if not scenario.endswith(".toml") else (scenario, "", "")
    sc = oa.load_scenario(sid).variant(variant or "main")
    d = discretize(sc, 0.01, compiled=False)
    loop = sc.schedule().segments[0].loop
    params = d.params
    ctrl_keys = [k.split(".", 1)[1] for k in params if k.startswith("controller.")]
    assert ctrl_keys == _part_names(loop.controller)
    for name, value in zip(ctrl_keys, loop.controller.args()):
        np.testing.assert_array_equal(params[f"controller.{name}"], value)
    robust_keys = [k.split(".", 1)[1] for k in params if k.startswith("robust.")]
    assert robust_keys == (_part_names(loop.robust) if loop.robust is not None else [])
    if loop.robust is not None:
        for name, value in zip(robust_keys, loop.robust.args()):
            np.testing.assert_array_equal(params[f"robust.{name}"], value)
    assert d.state_names == tuple(loop.controller.state_names)
    # every entry is where the layout says, and the vector has nothing else
    assert sum(e.size for e in d.form.layout) == d.vector.size


class MyLaw(AdaptiveStateFeedback):
    """A user's law: its exact advance is not known."""


BAD = [
    (dict(Ts=0.0), "Ts"), (dict(Ts=-1.0), "Ts"), (dict(Ts=math.nan), "Ts"), (dict(Ts=math.inf), "Ts"),
    (dict(Ts=True), "Ts"), (dict(Ts="0.1"), "Ts"),
    (dict(delay=-0.001), "delay"), (dict(delay=0.0101), "delay"), (dict(delay=math.nan), "delay"),
    (dict(method="rk4"), "method"), (dict(method=None), "method"),
    (dict(quantization={"bits": 0, "range": 1.0}), "quantization.bits"),
    (dict(quantization={"bits": 32, "range": 1.0}), "quantization.bits"),
    (dict(quantization={"bits": 1.5, "range": 1.0}), "quantization.bits"),
    (dict(quantization={"bits": "8", "range": 1.0}), "quantization.bits"),
    (dict(quantization={"bits": True, "range": 1.0}), "quantization.bits"),
    (dict(quantization={"bits": 8, "range": -1.0}), "quantization.range"),
    (dict(quantization={"bits": 8, "range": math.inf}), "quantization.range"),
    (dict(quantization={"bits": 8, "range": [1.0, 2.0, 3.0]}), "quantization.range"),
    (dict(quantization={"bits": 8, "range": [1.0, math.nan]}), "quantization.range"),
    (dict(quantization={"bits": 8}), "quantization.range"),
    (dict(quantization={"bits": 8, "range": 1.0, "offset": 0.0}), "quantization.offset"),
    (dict(quantization=8), "quantization"),
]


@pytest.mark.parametrize("kwargs, key", BAD, ids=[f"{k}-{i}" for i, (_, k) in enumerate(BAD)])
def test_bad_input_names_the_key(kwargs, key):
    args = {"Ts": 0.01, **kwargs}
    with pytest.raises(ParameterError) as info:
        discretize(_n2(), args.pop("Ts"), **args)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{key} = ")


def test_kinds_without_a_discrete_form_and_other_refusals():
    with pytest.raises(ParameterError, match=r"^controller = 'MyLaw' is not allowed"):
        discretize(MyLaw(m=(1.0, 1.0), gain=((1.0, 0.0), (0.0, 1.0)), lam=1.0), 0.01)
    with pytest.raises(ParameterError, match=r"^controller = 'dict'"):
        discretize({"kind": "adaptive"}, 0.01)
    with pytest.raises(ParameterError, match=r"^Ts = 50.0 is not allowed: expected a period in \(0, t_end = 40\]"):
        discretize("hardening-spring", 50.0)
    with pytest.raises(ParameterError, match=r"^controller.robust"):
        discretize(NussbaumStateFeedback.second_order(1.0, 1.0, 1.0, 1.0), 0.01,
                   robust=robust_law("sigma", 2, 1, sigma=0.1))
    sc = oa.load_scenario("hardening-spring")
    sc = sc.with_overrides({"events": [{"t": 20.0, "set": {"controller.lambda3": 10.0}}]})
    with pytest.raises(ScenarioError, match="an event changes the controller at t = 20"):
        discretize(sc, 0.01)
    d = discretize(_n2(), 0.01)
    with pytest.raises(ParameterError, match=r"^meas = .* expected 2 numbers: x1, x2"):
        d.step(np.zeros(3))
    with pytest.raises(ParameterError, match=r"^adapt_from = 1.0 is not allowed: expected none for a scenario"):
        discretize("hardening-spring", 0.01, adapt_from=1.0)
    with pytest.raises(ParameterError, match=r"^adapt_from = -1"):
        discretize(_n2(), 0.01, adapt_from=-1.0)
    with pytest.raises(ParameterError, match=r"^initial.K9"):
        discretize(_n2(), 0.01, initial={"K9": 1.0})
    assert issubclass(ParameterError, OscadaptError)


def test_a_sampled_loop_of_the_linear_plant_converges_for_each_method():
    """The MIMO Theorem 1 example, sampled at 0.01 s: the plant x' = A x + B u + d integrated
    exactly between samples (matrix exponential of the augmented system, u held)."""
    from scipy.linalg import expm

    sc = oa.load_scenario(EXAMPLES / "mimo-theorem1.toml")
    plant = sc.schedule().segments[0].loop.plant
    A, B, d_ = np.asarray(plant.A), np.asarray(plant.B), np.asarray(plant.d)
    Ts = 0.01
    n, nu = A.shape[0], B.shape[1]
    big = np.zeros((n + nu + 1, n + nu + 1))
    big[:n, :n], big[:n, n:n + nu], big[:n, -1] = A, B, d_
    Phi = expm(big * Ts)
    for method in ("exact", "euler", "tustin"):
        ctrl = discretize(sc, Ts, method)
        assert ctrl.form.shared and ctrl.measured_names == ("y1", "y2")  # C = E: y = z
        x = np.array([1.0, -1.0, 0.5])
        for _ in range(int(30.0 / Ts)):
            y = plant.C @ x
            u = ctrl.step(y)
            x = (Phi @ np.concatenate([x, u, [1.0]]))[:n]
        assert np.max(np.abs(plant.C @ x)) < 0.01, method


def test_dataclass_parts_are_not_copied():
    """The form keeps the parts themselves (their parameters are read from them, not copied)."""
    ctrl = _n2()
    d = discretize(ctrl, 0.01)
    assert d.form.controller is ctrl
    changed = dataclasses.replace(ctrl, lam=7.0)
    assert discretize(changed, 0.01).params["controller.lam"] == 7.0


def test_a_loop_before_adapt_from_with_the_scenario_s_adapt_from():
    sc = oa.load_scenario("hardening-spring").with_overrides({"controller.adapt_from": 0.25})
    first = sc.schedule().segments[0].loop
    assert not first.adapting
    assert discretize(first, 0.1).params["adapt_from"] == math.inf
    via_loop = discretize(first, 0.1, adapt_from=sc.adapt_from, compiled=False)
    via_scenario = discretize(sc, 0.1, compiled=False)
    x = np.array([0.3, 0.2])
    for _ in range(5):
        assert via_loop.step(x) == via_scenario.step(x)
    assert np.array_equal(via_loop.state, via_scenario.state) and via_loop.state[2] != 0.0


def test_measure_is_what_the_continuous_loop_measures():
    sc = oa.load_scenario("drift")
    loop = sc.schedule().segments[0].loop
    d = discretize(loop, 0.01)
    y = np.array([0.2, -0.3, 0.0, 0.0, 0.0])
    x = d.form.measure(loop, 1.5, y)
    noise = loop.noise.value(1.5)
    np.testing.assert_allclose(x, [0.2 - 0.5 + noise[0], -0.3 + noise[1]], rtol=1e-15)
    mimo = oa.load_scenario(EXAMPLES / "mimo-theorem1.toml").schedule().segments[0].loop
    dm = discretize(mimo, 0.01)
    xs = np.array([1.0, -1.0, 0.5, 0, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(dm.form.measure(mimo, 0.0, xs), [1.0, -1.0])


def test_a_step_allocates_nothing():
    import tracemalloc

    d = discretize("hardening-spring", 0.01)
    x = np.array([0.3, -0.2])
    d.step(x)
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for _ in range(10_000):
        d.step(x)
    after, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert after - before < 1024 and peak - before < 4096, (before, after, peak)
