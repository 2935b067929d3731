"""Robust laws on the state-space loops, measurement noise and disturbances.

- Theorem 1's MIMO example and the third-order canonical plant with each robust law: the
  engines agree (every column within 1e-5 of max(1, |value|)), projection keeps the box.
- Sigma-modification under bounded noise: each gain obeys the bound its own Lyapunov function
  V_i = (c_i - c0_i)^2 / 2 gives (V_i' = -sigma (c_i - c0_i)^2 - g_i (c_i - c0_i), so
  |c_i - c0_i| <= max(|c_i(0) - c0_i|, sup |g_i| / sigma) for the plain update g_i).
- Noise is seeded and bounded; disturbances enter the input or a state; bad tables name the key.
"""

from __future__ import annotations

import functools
import warnings
from pathlib import Path

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.control.signals import band_limited_noise
from oscadapt.errors import ParameterError, ScenarioError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
LAWS = {"sigma": {"kind": "sigma", "sigma": 0.1, "K0": 0.1, "phi0": -0.1},
        "e": {"kind": "e", "sigma": 0.5},
        "projection": {"kind": "projection", "K_max": 0.5, "phi_max": 1.0},
        "deadzone": {"kind": "deadzone", "width": 0.05}}


@functools.lru_cache(maxsize=None)
def _pair(example: str, law: str):
    sc = oa.load_scenario(str(EXAMPLES / example)).with_overrides({"controller.robust": LAWS[law]})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", oa.DivergenceWarning)
        return oa.simulate(sc, engine="fast"), oa.simulate(sc, engine="reference")


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("example", ["mimo-theorem1.toml", "third-order-canonical.toml"])
def test_engines_agree_on_state_space_loops(example, law):
    fast, ref = _pair(example, law)
    assert fast.status == ref.status == "ok"
    for col in ref.columns[1:]:
        np.testing.assert_allclose(fast[col], ref[col], rtol=0,
                                   atol=1e-5 * max(1.0, np.abs(ref[col]).max()), err_msg=col)


@pytest.mark.parametrize("example", ["mimo-theorem1.toml", "third-order-canonical.toml"])
def test_projection_keeps_the_box_on_state_space_loops(example):
    for traj in _pair(example, "projection"):
        gains = [c for c in traj.columns if c.startswith("K")]
        phis = [c for c in traj.columns if c.startswith("phi")]
        assert max(np.abs(traj[c]).max() for c in gains) <= 0.5 + 1e-9
        assert max(np.abs(traj[c]).max() for c in phis) <= 1.0 + 1e-9
        assert traj.diagnostics["events"] > 10  # the box is reached and left


def test_the_laws_change_the_state_space_runs():
    plain = oa.simulate(oa.load_scenario(str(EXAMPLES / "mimo-theorem1.toml")), engine="fast")
    for law in LAWS:
        fast, _ = _pair("mimo-theorem1.toml", law)
        assert np.abs(fast["K1_1"] - plain["K1_1"]).max() > 1e-3, law


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_sigma_modification_keeps_the_gains_within_their_lyapunov_bound(seed, engine):
    sigma, lam = 0.05, (1.0, 1.0, 50.0)
    sc = oa.load_scenario("drift").with_overrides({
        "t_end": 150.0, "controller.robust": {"kind": "sigma", "sigma": sigma},
        "noise.measured.seed": seed})
    traj = oa.simulate(sc, engine=engine)
    assert traj.status == "ok"
    noise = band_limited_noise(0.1, 20.0, seed, channels=2, components=4)
    n = np.array([noise.value(t) for t in traj.t])
    x1, x2 = traj["x1"] + n[:, 0], traj["x2"] + n[:, 1]  # what the controller measures
    s = 1.0 * x1 + x2                                     # s = [p, 1] x, p = 1
    g = {"K1": lam[0] * s * x1, "K2": lam[1] * s * x2, "phi": lam[2] * s}
    for col, update in g.items():
        bound = max(abs(traj[col][0]), np.abs(update).max() / sigma)
        assert np.abs(traj[col]).max() <= bound * (1 + 1e-6), col
        assert np.abs(traj[col]).max() < 0.5 * bound  # the bound is not vacuous... nor tight


def test_noise_is_seeded_bounded_and_smooth():
    a = band_limited_noise(0.1, 20.0, 7, channels=2, components=4)
    b = band_limited_noise(0.1, 20.0, 7, channels=2, components=4)
    c = band_limited_noise(0.1, 20.0, 8, channels=2, components=4)
    t = np.linspace(0.0, 50.0, 20001)
    va = np.array([a.value(x) for x in t])
    assert np.array_equal(va, np.array([b.value(x) for x in t]))
    assert not np.array_equal(va, np.array([c.value(x) for x in t]))
    assert np.abs(va).max() <= 0.1 + 1e-15 and np.abs(va).max() > 0.05
    assert np.max(np.asarray(a.frequencies)) <= 20.0
    h = 1e-6  # the derivative is the analytic one: against central differences
    for x in np.linspace(0.0, 5.0, 11):
        fd = (a.value(x + h) - a.value(x - h)) / (2 * h)
        np.testing.assert_allclose(a.value(x, 1), fd, atol=1e-7)


@pytest.mark.parametrize("enters", ["input", "rdot", "r"])
def test_disturbances_enter_where_named_and_the_engines_agree(enters):
    base = oa.load_scenario("hardening-spring")
    sc = base.with_overrides({"disturbance": {"kind": "sines", "amplitudes": [0.3, 0.1],
                                              "frequencies": [1.0, 3.0], "phases": [0.0, 1.0],
                                              "enters": enters}})
    fast, ref = oa.simulate(sc, engine="fast"), oa.simulate(sc, engine="reference")
    plain = oa.simulate(base, engine="fast")
    for col in ("r", "K1", "phi", "d"):
        np.testing.assert_allclose(fast[col], ref[col], rtol=0, atol=1e-6 * max(1.0, np.abs(ref[col]).max()))
    d = 0.3 * np.sin(fast.t) + 0.1 * np.sin(3 * fast.t + 1.0)
    np.testing.assert_allclose(fast["d"], d, atol=1e-12)
    assert np.abs(fast["r"] - plain["r"]).max() > 1e-3


def test_a_constant_disturbance_is_absorbed_by_phi():
    """A matched constant d shifts the phi the loop needs by -d (u + d is what the plant sees)."""
    base = oa.load_scenario("hardening-spring")
    plain = oa.simulate(base, engine="fast")
    dist = oa.simulate(base.with_overrides({"disturbance": {"kind": "constant", "value": 0.4}}), engine="fast")
    assert dist["phi"][-1] == pytest.approx(plain["phi"][-1] - 0.4, abs=1e-3)


@pytest.mark.parametrize("overrides, error, text", [
    ({"noise": {"measured": {"kind": "white", "amplitude": 0.1, "bandwidth": 1.0, "seed": 1}}},
     ScenarioError, r"noise\.measured\.kind = 'white' is not allowed"),
    ({"noise": {"measured": {"kind": "band_limited", "amplitude": 0.1, "seed": 1}}},
     ScenarioError, r"noise\.measured\.bandwidth is missing"),
    ({"noise": {"measured": {"kind": "band_limited", "amplitude": -0.1, "bandwidth": 1.0, "seed": 1}}},
     ParameterError, r"noise\.measured\.amplitude = -0\.1"),
    ({"noise": {"measured": {"kind": "band_limited", "amplitude": 0.1, "bandwidth": 1.0, "seed": -1}}},
     ParameterError, r"noise\.measured\.seed = -1"),
    ({"noise": {"measured": {"kind": "band_limited", "amplitude": 0.1, "bandwidth": 1.0, "seed": 1,
                             "components": 0}}}, ParameterError, r"noise\.measured\.components = 0"),
    ({"noise": {"other": 1}}, ScenarioError, r"noise\.other is not a known key"),
    ({"disturbance": {"kind": "sines", "amplitudes": [1.0]}}, ScenarioError,
     r"disturbance\.frequencies is missing"),
    ({"disturbance": {"kind": "sines", "amplitudes": [1.0, 2.0], "frequencies": [1.0]}}, ParameterError,
     r"disturbance\.frequencies = \[1\.0\] is not allowed: expected 2 numbers"),
    ({"disturbance": {"kind": "sines", "amplitudes": ["a"], "frequencies": [1.0]}}, ParameterError,
     r"disturbance\.amplitudes"),
    ({"disturbance": {"kind": "sines", "amplitudes": [1.0], "frequencies": [-1.0]}}, ParameterError,
     r"disturbance\.frequencies"),
    ({"disturbance": {"kind": "constant", "value": 1.0, "enters": "zeta"}}, ParameterError,
     r"disturbance\.enters = 'zeta' is not allowed: expected \"input\" or a state of the plant: r, rdot"),
    ({"disturbance": {"kind": "step", "value": 1.0}}, ScenarioError, r"disturbance\.kind = 'step'"),
    ({"noise": {"measured": {"kind": "band_limited", "amplitude": 0.1, "bandwidth": 1e300, "seed": 1}}},
     ParameterError, r"noise\.measured\.bandwidth = 1e\+300 is not allowed: expected a frequency in \(0, 10000\]"),
    ({"disturbance": {"kind": "sines", "amplitudes": [1.0], "frequencies": [1e5]}}, ParameterError,
     r"disturbance\.frequencies = \[100000\.0\] is not allowed: expected angular frequencies in \[0, 10000\]"),
    ({"disturbance": {"kind": "sines", "amplitudes": [1.0] * 1001, "frequencies": [1.0] * 1001}},
     ParameterError, r"disturbance\.amplitudes = .* expected at most 1000 sines"),
    ({"disturbance": {"kind": "constant", "value": float("nan")}}, ParameterError,
     r"disturbance\.value = nan is not allowed"),
], ids=lambda v: None)
def test_bad_noise_and_disturbance_tables_name_the_key(overrides, error, text):
    with pytest.raises(error, match=text):
        sc = oa.load_scenario("hardening-spring").with_overrides(overrides)
        sc.schedule()


NOISE = {"measured": {"kind": "band_limited", "amplitude": 0.05, "bandwidth": 10.0, "seed": 3}}


@pytest.mark.parametrize("overrides", [
    {"noise": NOISE},
    {"noise": NOISE, "controller.robust": {"kind": "sigma", "sigma": 0.1}},
    {"disturbance": {"kind": "sines", "amplitudes": [0.2], "frequencies": [1.5], "enters": "rddot"}},
    {"disturbance": {"kind": "constant", "value": 0.3}},
], ids=["noise", "noise-sigma", "state-disturbance", "input-disturbance"])
def test_noise_and_disturbances_on_a_state_space_loop(overrides):
    base = oa.load_scenario(str(EXAMPLES / "third-order-canonical.toml"))
    sc = base.with_overrides(overrides)
    fast, ref = oa.simulate(sc, engine="fast"), oa.simulate(sc, engine="reference")
    plain = oa.simulate(base, engine="fast")
    for col in ref.columns[1:]:
        np.testing.assert_allclose(fast[col], ref[col], rtol=0, atol=1e-6 * max(1.0, np.abs(ref[col]).max()))
    assert np.abs(fast["u"] - plain["u"]).max() > 1e-3  # it acts
    np.testing.assert_allclose(fast["x1"], fast["r"] - 1.0, atol=1e-12)  # recorded: the true error
    assert "lyapunov" not in fast.diagnostics  # the [model]'s V does not hold with them


def test_a_constant_input_disturbance_is_absorbed_by_phi_on_a_state_space_loop():
    base = oa.load_scenario(str(EXAMPLES / "third-order-canonical.toml"))
    plain = oa.simulate(base, engine="fast")
    dist = oa.simulate(base.with_overrides({"disturbance": {"kind": "constant", "value": 0.3}}), engine="fast")
    assert dist["phi"][-1] == pytest.approx(plain["phi"][-1] - 0.3, abs=1e-3)


def test_a_matched_disturbance_needs_a_single_input():
    with pytest.raises(ParameterError, match=r"disturbance\.enters = 'input' is not allowed"):
        oa.load_scenario(str(EXAMPLES / "mimo-theorem1.toml")).with_overrides(
            {"disturbance": {"kind": "constant", "value": 0.3}})
