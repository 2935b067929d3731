"""The Nussbaum-gain version of Corollary 2 (``sign_b = "unknown"``, docs/unknown-sign.md).

- the declared laws against a hand computation at a random point, compiled and plain Python;
- the same settings converge for b = +3 and b = -3, and recover when b flips at t = 20;
- the paper's known-sign law with the wrong sign diverges;
- the fast engine agrees with the reference engine on the beyond scenarios;
- bad parameters are refused with errors that name the key.
"""

from __future__ import annotations

import math
import warnings

import numba
import numpy as np
import pytest

import oscadapt as oa
from oscadapt.control import NussbaumOutputFeedback, NussbaumStateFeedback, nussbaum_corollary2
from oscadapt.control.theorem1 import corollary2
from oscadapt.errors import ParameterError, ScenarioError

RNG = np.random.default_rng(20261215)
SCENARIO = "unknown-sign"
THIRD_ORDER = "unknown-sign-third-order"
_RUNS: dict[tuple[str, str, str], oa.Trajectory] = {}


def run(scenario_id: str, variant: str = "main", engine: str = "reference") -> oa.Trajectory:
    """One run of a beyond scenario, simulated once per test session."""
    key = (scenario_id, variant, engine)
    if key not in _RUNS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", oa.DivergenceWarning)
            _RUNS[key] = oa.simulate(oa.load_scenario(scenario_id).variant(variant), engine=engine)
    return _RUNS[key]


def err(traj: oa.Trajectory, a: float, b: float) -> float:
    mask = (traj.t >= a) & (traj.t <= b)
    return float(np.max(np.maximum(np.abs(traj["x1"][mask]), np.abs(traj["x2"][mask]))))


# -- the declared laws ----------------------------------------------------------------------
def test_oscillator_law_against_a_hand_computation():
    ctrl = NussbaumStateFeedback.second_order(p=1.7, lambda1=2.0, lambda2=3.0, lambda3=5.0,
                                              lambda12=0.4, nussbaum_gain=0.7)
    assert ctrl.state_names == ("K1", "K2", "phi", "k")
    x = RNG.normal(size=2)
    K1, K2, phi, k = c = RNG.normal(size=4) * [1.0, 1.0, 1.0, 3.0]
    s = 1.7 * x[0] + x[1]
    v = K1 * x[0] + K2 * x[1] + phi
    N = k * k * math.cos(k)
    want_dc = [-s * (2.0 * x[0] + 0.4 * x[1]), -s * (0.4 * x[0] + 3.0 * x[1]), -5.0 * s, -0.7 * s * v]
    assert ctrl.control(x, c) == pytest.approx(N * v, rel=1e-13)
    np.testing.assert_allclose(ctrl.derivative(x, c), want_dc, rtol=1e-13)
    cls = NussbaumStateFeedback
    assert numba.njit(cls.feedback)(x, c, *ctrl.args()) == pytest.approx(N * v, rel=1e-13)
    dc = np.zeros(4)
    numba.njit(cls.adapt)(x, c, dc, *ctrl.args())
    np.testing.assert_allclose(dc, want_dc, rtol=1e-13)


def test_oscillator_feedback_rate_is_the_derivative_of_u_along_the_flow():
    ctrl = NussbaumStateFeedback.second_order(1.0, 2.0, 3.0, 4.0, nussbaum_gain=1.5)
    x, xd = RNG.normal(size=2), RNG.normal(size=2)
    c = RNG.normal(size=4) * [1.0, 1.0, 1.0, 3.0]
    dc = np.asarray(ctrl.derivative(x, c))
    h = 1e-6
    fd = (ctrl.control(x + h * xd, c + h * dc) - ctrl.control(x - h * xd, c - h * dc)) / (2 * h)
    assert ctrl.control_rate(x, xd, c, dc) == pytest.approx(fd, rel=1e-6, abs=1e-8)
    assert numba.njit(NussbaumStateFeedback.feedback_rate)(x, xd, c, dc) \
        == pytest.approx(ctrl.control_rate(x, xd, c, dc), rel=1e-13)


def test_any_order_law_against_a_hand_computation():
    Lambda = np.diag([2.0, 3.0, 4.0]) + 0.2
    ctrl = nussbaum_corollary2(Lambda, 6.0, poles=[-1.0, -2.0, -3.0], Gamma=1.5, nussbaum_gain=0.3)
    assert isinstance(ctrl, NussbaumOutputFeedback)
    assert ctrl.state_names == ("K1", "K2", "K3", "phi", "k")
    # P and M are those of the known-sign design for b > 0: the last row of P, no sign
    np.testing.assert_allclose(ctrl.M, corollary2(1, Lambda, 6.0, poles=[-1.0, -2.0, -3.0]).M)
    y = RNG.normal(size=3)
    c = RNG.normal(size=5) * [1, 1, 1, 1, 3]
    s = float(ctrl.M[0] @ y)
    v = c[:3] @ y + c[3]
    N = c[4] ** 2 * math.cos(c[4])
    want = np.concatenate([-1.5 * s * (Lambda @ y), [-6.0 * s, -0.3 * s * v]])
    np.testing.assert_allclose(ctrl.control(y, c), [N * v], rtol=1e-13)
    np.testing.assert_allclose(ctrl.derivative(y, y, c), want, rtol=1e-13)
    u, dc = np.zeros(1), np.zeros(5)
    numba.njit(NussbaumOutputFeedback.feedback)(y, c, u, *ctrl.args())
    numba.njit(NussbaumOutputFeedback.adapt)(y, y, c, dc, *ctrl.args())
    np.testing.assert_allclose(u, [N * v], rtol=1e-13)
    np.testing.assert_allclose(dc, want, rtol=1e-13)


def test_the_closed_form_is_the_any_order_law_for_n_2():
    ctrl = NussbaumStateFeedback.second_order(1.3, 2.0, 3.0, 4.0, lambda12=0.5, nussbaum_gain=2.0)
    general = ctrl.to_theorem1()
    assert isinstance(general, NussbaumOutputFeedback)
    x, c = RNG.normal(size=2), RNG.normal(size=4)
    np.testing.assert_allclose(general.control(x, c), [ctrl.control(x, c)], rtol=1e-13)
    np.testing.assert_allclose(general.derivative(x, x, c), ctrl.derivative(x, c), rtol=1e-13)


# -- the scenarios (reference engine) ---------------------------------------------------------
@pytest.mark.parametrize("variant, b", [("main", 3.0), ("b-negative", -3.0)])
def test_the_same_settings_converge_for_both_signs(variant, b):
    traj = run(SCENARIO, variant)
    assert traj.status == "ok"
    assert err(traj, 36.0, 40.0) < 0.01
    k = traj["k"][-1]
    assert b * k * k * math.cos(k) > 0  # k has settled where N(k) has the sign of b


def test_the_flip_of_b_is_recovered_from():
    traj = run(SCENARIO, "b-flip")
    assert traj.status == "ok"
    assert err(traj, 18.0, 19.99) < 0.01            # converged before the flip
    assert err(traj, 20.0, 30.0) > 0.05             # the flip throws it off (the event applies)
    assert err(traj, 36.0, 40.0) < 0.01             # and it recovers
    k20, k40 = np.interp(20.0, traj.t, traj["k"]), traj["k"][-1]
    assert k20 * k20 * math.cos(k20) > 0 > k40 * k40 * math.cos(k40)  # N(k) changed sign with b


def test_the_known_sign_law_with_the_wrong_sign_diverges():
    traj = run(SCENARIO, "known-sign-wrong")
    assert traj.diverged and traj.t_stop < 1.0


@pytest.mark.parametrize("variant", ["main", "b-negative"])
def test_any_order_law_converges_for_both_signs(variant):
    traj = run(THIRD_ORDER, variant)
    assert traj.status == "ok"
    assert err(traj, 54.0, 60.0) < 0.01


def test_the_claims_of_the_beyond_scenarios_hold():
    from oscadapt.claims import check_claims

    for sid, names in ((SCENARIO, ["main", "b-negative", "b-flip", "known-sign-wrong", "linear"]),
                       (THIRD_ORDER, ["main", "b-negative"])):
        sc = oa.load_scenario(sid)
        runs = {n: run(sid, n) for n in names}
        results = check_claims(sc, runs)
        assert results and all(r.holds for r in results), [(r.claim.id, r.measured) for r in results]


# -- fast engine == reference engine ----------------------------------------------------------
@pytest.mark.parametrize("scenario_id, variant", [(SCENARIO, "main"), (SCENARIO, "b-negative"),
                                                  (SCENARIO, "b-flip"), (THIRD_ORDER, "main"),
                                                  (THIRD_ORDER, "b-negative")])
def test_fast_engine_agrees_with_the_reference_engine(scenario_id, variant):
    ref, fast = run(scenario_id, variant), run(scenario_id, variant, "fast")
    assert fast.status == ref.status == "ok"
    assert "k" in fast.columns
    names = [c for c in ref.columns if c in ("r", "phi", "k") or c.startswith("K")]
    for name in names:
        assert fast[name][-1] == pytest.approx(ref[name][-1], rel=1e-6, abs=1e-9), name
    # the whole run, not only its end
    for name in ("r", "k"):
        np.testing.assert_allclose(fast[name], ref[name], rtol=1e-5, atol=1e-6, err_msg=name)


def test_max_abs_gain_of_the_fast_engine_is_over_the_K_gains_only():
    # slow K updates: |phi| and |k| grow beyond |K|, so a range that took them in would show
    sc = oa.load_scenario(SCENARIO).variant("b-negative")
    slow = {"controller.lambda1": 0.1, "controller.lambda2": 0.1}
    summary = oa.simulate_many(sc, {key: [value] for key, value in slow.items()}, summary=True)
    traj = oa.simulate(sc.with_overrides(slow), engine="fast")
    want = max(np.max(np.abs(traj["K1"])), np.max(np.abs(traj["K2"])))
    assert want < min(np.max(np.abs(traj["phi"])), np.max(np.abs(traj["k"])))
    assert summary.max_abs_gain[0] == pytest.approx(want, rel=1e-9)


# -- bad input --------------------------------------------------------------------------------
@pytest.mark.parametrize("scenario_id", [SCENARIO, THIRD_ORDER])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), "fast"])
def test_bad_nussbaum_gain_names_the_key(scenario_id, value):
    with pytest.raises(ParameterError, match=r"controller\.nussbaum_gain"):
        oa.load_scenario(scenario_id).with_overrides({"controller.nussbaum_gain": value})


@pytest.mark.parametrize("scenario_id", [SCENARIO, THIRD_ORDER])
def test_bad_sign_b_names_the_key_and_the_choices(scenario_id):
    with pytest.raises(ParameterError, match=r'controller\.sign_b.*\+1, -1 or "unknown"'):
        oa.load_scenario(scenario_id).with_overrides({"controller.sign_b": "unkown"})


@pytest.mark.parametrize("scenario_id", [SCENARIO, THIRD_ORDER])
def test_unknown_keys_are_still_refused(scenario_id):
    with pytest.raises(ScenarioError, match=r"controller\.nussbaum_gian is not a known key"):
        oa.load_scenario(scenario_id).with_overrides({"controller.nussbaum_gian": 2.0})


def test_nussbaum_keys_need_the_unknown_sign():
    with pytest.raises(ScenarioError, match=r"controller\.nussbaum_gain is not a known key"):
        oa.load_scenario(SCENARIO).with_overrides({"controller.sign_b": 1})


def test_the_closed_form_checks_still_apply():
    with pytest.raises(ParameterError, match=r"controller\.lambda12"):
        oa.load_scenario(SCENARIO).with_overrides({"controller.lambda12": 100.0})
    with pytest.raises(ParameterError, match=r"controller\.poles.*negative real parts"):
        oa.load_scenario(THIRD_ORDER).with_overrides({"controller.poles": [1.0, -1.5, -2.0]})


def test_initial_k_is_a_state_in_both_families():
    for sid in (SCENARIO, THIRD_ORDER):
        alone = {"variants": None, "claims": None}  # the linear variants have no k
        sc = oa.load_scenario(sid).with_overrides({"initial.k": 2.5, **alone})
        loop = sc.schedule().segments[0].loop
        assert sc.schedule().y0()[loop.state_names.index("k")] == 2.5
        with pytest.raises(ParameterError, match=r"initial\.k"):
            oa.load_scenario(sid).with_overrides({"initial.k": "two", **alone})


def test_the_nussbaum_law_is_for_a_single_input():
    with pytest.raises(ParameterError, match=r"^M = .*single row"):
        NussbaumOutputFeedback(M=np.eye(2), Gamma=np.eye(2), Lambda=np.eye(2), lam=1.0)


def test_python_control_interop_keeps_the_nussbaum_law():
    pytest.importorskip("control")
    from oscadapt.control.interop import to_control

    ctrl = NussbaumStateFeedback.second_order(1.0, 2.0, 3.0, 4.0, nussbaum_gain=0.5)
    system = to_control(ctrl)
    assert list(system.state_labels) == ["K1", "K2", "phi", "k"]
    c, x = RNG.normal(size=4), RNG.normal(size=2)
    np.testing.assert_allclose(system.updfcn(0.0, c, np.concatenate([x, x]), {}),
                               ctrl.derivative(x, c), rtol=1e-13)
