"""Describing functions and predicted limit cycles (oscadapt.analysis, docs/analysis.md).

Every catalogue element's describing function is checked against its closed form (to 1e-9, the
numerical path from the declaration against the formula), against a brute-force harmonic
analysis of a long, finely sampled response (``HybridElement.respond``), and, for the three
python-control ships, against python-control. The predicted limit cycles are checked against
the exact hybrid simulation of the same fixed loop.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass

import numpy as np
import pytest
from scipy import integrate

import oscadapt as oa
from oscadapt.analysis import (CLOSED_FORMS, FixedLoop, check_prediction, damping_describing_function,
                               describing_function, fixed_loop, fixed_scenario, harmonic_balance,
                               limit_cycles, measure_oscillation, numerical_describing_function,
                               periodic_response)
from oscadapt.cli import main
from oscadapt.errors import AnalysisError, ParameterError
from oscadapt.nonlinear import CATALOGUE, HybridElement
from oscadapt.nonlinear import catalogue as cat
from oscadapt.parts import param
from oscadapt.plants.oscillator import VanDerPolDamping

#: One instance of every catalogue element, with parameters away from the defaults.
ELEMENTS = {
    "identity": cat.Identity(), "linear": cat.Linear(k=-1.5), "cubic": cat.Cubic(k1=0.5, k3=-0.2),
    "tanh": cat.Tanh(k=2.0, w=0.4), "deadzone": cat.Deadzone(e1=-0.3, e2=0.5),
    "saturation": cat.Saturation(limit=0.7), "odd_quadratic": cat.OddQuadratic(),
    "ideal_relay": cat.IdealRelay(M=2.0), "sign": cat.Sign(), "rate_sign": cat.RateSign(h=0.3),
    "relay_hysteresis": cat.HysteresisRelay(M=2.0, delta=0.1),
    "linear_relay": cat.LinearPlusRelay(h=0.8, delta=0.15), "play": cat.Play(h=0.2),
    "prandtl_ishlinskii": cat.PrandtlIshlinskii(widths=(0.1, 0.25, 0.5), weights=(1.0, -0.3, 0.6),
                                                linear=0.4),
    "bouc_wen": cat.BoucWen(k=1.5, alpha=0.3, A=1.0, beta=0.6, gamma=0.2, n=1.5),
}
AMPLITUDES = (0.26, 0.55, 0.7000001, 1.3, 6.0)


def test_every_catalogue_element_is_covered():
    assert set(ELEMENTS) == set(CATALOGUE)
    # the closed forms the module documents; tanh and Bouc-Wen go through the declaration
    assert {cls for cls in CLOSED_FORMS} == set(CATALOGUE.values()) - {cat.Tanh, cat.BoucWen}


@pytest.mark.parametrize("kind", sorted(k for k in ELEMENTS if type(ELEMENTS[k]) in CLOSED_FORMS))
def test_closed_form_matches_the_declarations_first_harmonic(kind):
    el = ELEMENTS[kind]
    for A in AMPLITUDES:
        for omega in (0.3, 1.0, 7.0):
            closed = describing_function(el, A, omega)
            walked = numerical_describing_function(el, A, omega)
            assert abs(closed - walked) <= 1e-9 * max(1.0, abs(closed)), (kind, A, omega)


@pytest.mark.parametrize("kind", sorted(ELEMENTS))
def test_brute_force_harmonic_analysis_of_a_sampled_response(kind):
    """The fundamental of ``respond`` (the engines' mode logic on samples, internal states by
    Euler) over the last 10 of 20 periods, 4000 samples each, by the trapezoidal rule."""
    el = ELEMENTS[kind]
    A = 1.3
    t = np.linspace(0.0, 40 * math.pi, 80001)
    w = el.respond(A * np.sin(t), t)
    keep = t >= 20 * math.pi
    b1 = np.trapezoid(w[keep] * np.sin(t[keep]), t[keep]) / (10 * math.pi)
    a1 = np.trapezoid(w[keep] * np.cos(t[keep]), t[keep]) / (10 * math.pi)
    N = describing_function(el, A)
    assert abs(complex(b1, a1) / A - N) <= 3e-3 * max(1.0, abs(N)), (kind, complex(b1, a1) / A, N)


def test_tanh_against_direct_quadrature():
    el = ELEMENTS["tanh"]
    for A in (0.05, 1.0, 20.0):
        b1 = integrate.quad(lambda th: el.k * el.w * math.tanh(A * math.sin(th) / el.w) * math.sin(th),
                            0, 2 * math.pi, epsabs=1e-14, epsrel=1e-13, limit=200)[0] / math.pi
        assert abs(describing_function(el, A) - b1 / A) <= 1e-11


def test_known_values_and_signs():
    # the ideal relay: 4M / (pi A); a relay with hysteresis lags (Im < 0), Bouc-Wen dissipates
    assert describing_function(cat.IdealRelay(M=2.0), 0.5) == pytest.approx(8 / (math.pi * 0.5), rel=1e-14)
    assert describing_function(cat.HysteresisRelay(M=1.0, delta=0.1), 0.2).imag < 0
    assert describing_function(cat.BoucWen(), 1.0).imag > 0
    # the cubic: k1 + 3/4 k3 A^2
    assert describing_function(cat.Cubic(k1=1.0, k3=4.0), 2.0) == pytest.approx(13.0, rel=1e-14)


def test_bouc_wen_is_rate_independent_and_periodic():
    el = ELEMENTS["bouc_wen"]
    slow, fast = periodic_response(el, 0.8, 0.2), periodic_response(el, 0.8, 5.0)
    assert abs(slow.N - fast.N) <= 1e-10
    assert len(slow.switches) == 2  # the reversals of v', at theta = pi/2 and 3 pi/2
    assert [round(th, 12) for th, _ in slow.switches] == [round(math.pi / 2, 12), round(1.5 * math.pi, 12)]


def test_van_der_pol_damping_closed_form():
    law = VanDerPolDamping(eps=0.4)
    for A, omega in ((0.5, 1.0), (2.0, 3.0), (3.0, 0.5)):
        assert abs(damping_describing_function(law, A, omega)
                   - (-1j * omega * 0.4 * (1 - A * A / 4))) <= 1e-12


@dataclass(frozen=True)
class ThreeLevelRelay(HybridElement):
    """A user's element: M sign(v) outside the band |v| <= d, 0 inside (not in the catalogue)."""

    M: float = param(1.0, "positive")
    d: float = param(0.3, "positive")
    modes = (-1, 0, 1)
    n_guards = 2

    @staticmethod
    def map(mode, mem, z, v, M, d):
        return M * mode

    @staticmethod
    def start(v, vd, mem, M, d):
        return 1 if v > d else (-1 if v < -d else 0)

    @staticmethod
    def switch(mode, j, M, d):
        if mode == 0:
            return (1, 1, False) if j == 0 else (-1, -1, False)
        if j == 0:
            return -mode, 0, False
        return 0, mode, False

    @staticmethod
    def surface(mode, j, mem, z, v, vd, M, d):
        if mode > 0 or (mode == 0 and j == 0):
            return v - d
        return v + d


def test_a_user_element_through_its_declaration():
    """The three-level relay's closed form (4M / (pi A)) sqrt(1 - d^2/A^2) (Gelb & Vander
    Velde 1968, ch. 2), from the declaration alone."""
    el = ThreeLevelRelay(M=1.5, d=0.3)
    for A in (0.31, 0.6, 4.0):
        expected = 4 * 1.5 / (math.pi * A) * math.sqrt(1 - (0.3 / A) ** 2)
        assert abs(describing_function(el, A) - expected) <= 1e-11
    assert describing_function(el, 0.2) == 0  # never leaves the band: no output


@dataclass(frozen=True)
class Drifting(HybridElement):
    """A user's element whose internal state grows without end: no periodic response."""

    def state_names(self):
        return ("z",)

    @staticmethod
    def map(mode, mem, z, v):
        return v + z[0]

    @staticmethod
    def rates(mode, mem, z, v, vd, dz):
        dz[0] = 1.0


def test_no_periodic_response_is_refused():
    with pytest.raises(AnalysisError, match="no periodic response"):
        describing_function(Drifting(), 1.0)


@pytest.mark.parametrize("A", [0, 0.0, -1.0, float("nan"), float("inf"), "1", None, True])
def test_bad_amplitudes(A):
    with pytest.raises(ParameterError, match="^A = "):
        describing_function(cat.Saturation(), A)


@pytest.mark.parametrize("kind, A", [("relay_hysteresis", 0.1), ("relay_hysteresis", 0.05),
                                     ("linear_relay", 0.1), ("play", 0.15),
                                     ("prandtl_ishlinskii", 0.09)])
def test_no_switching_below_the_threshold_is_refused(kind, A):
    with pytest.raises(ParameterError, match="no periodic response"):
        describing_function(ELEMENTS[kind], A)
    with pytest.raises(ParameterError):
        numerical_describing_function(ELEMENTS[kind], A)


def test_bad_frequency():
    with pytest.raises(ParameterError, match="^omega = "):
        describing_function(cat.Saturation(), 1.0, omega=0.0)


def test_python_control_agrees():
    ct = pytest.importorskip("control")
    for A in (0.75, 1.0001, 2.0, 9.0):
        sat = ct.saturation_nonlinearity(0.7)
        assert abs(ct.describing_function(sat, A) - describing_function(cat.Saturation(limit=0.7), A)) <= 1e-9
        relay = ct.relay_hysteresis_nonlinearity(2.0, 0.1)
        ours = describing_function(cat.HysteresisRelay(M=2.0, delta=0.1), A)
        assert abs(ct.describing_function(relay, A) - ours) <= 1e-9
        backlash = ct.friction_backlash_nonlinearity(0.4)  # its b is the full width: h = 0.2
        assert abs(ct.describing_function(backlash, A) - describing_function(cat.Play(h=0.2), A)) <= 1e-9
        # and the numerical path from our declarations agrees with theirs
        assert abs(ct.describing_function(relay, A)
                   - numerical_describing_function(cat.HysteresisRelay(M=2.0, delta=0.1), A)) <= 1e-9


# -- limit cycles ----------------------------------------------------------------------------
def test_relay_on_a_third_order_plant():
    """An ideal relay M = 1 on G = 1/(s (s+1) (s+2)): omega = sqrt 2, A = 4/(6 pi), stable
    (Slotine & Li 1991, Example 5.8's family)."""
    lp = FixedLoop("test", "stiffness", "r", cat.IdealRelay(M=1.0), (1.0,), (1.0, 3.0, 2.0, 0.0),
                   (0.0, 0.0), "test")
    (cy,) = harmonic_balance(lp).cycles
    assert cy.frequency == pytest.approx(math.sqrt(2), rel=1e-9)
    assert cy.amplitude == pytest.approx(4 / (6 * math.pi), rel=1e-9)
    assert cy.stable


def test_relay_stiffness_prediction_matches_the_simulation():
    ch = check_prediction("relay-stiffness", periods=20, min_t_end=40)
    (cy,) = ch.prediction.cycles
    assert cy.stable and ch.measured.status == "periodic"
    assert abs(ch.amplitude_error) < 3 and abs(ch.frequency_error) < 2
    assert ch.measured.distortion < 0.1


def test_van_der_pol_prediction_matches_the_simulation():
    (cy,) = limit_cycles("vanderpol-regulation").cycles
    assert cy.amplitude == pytest.approx(2.0, rel=1e-9) and cy.frequency == pytest.approx(1.0, rel=1e-9)
    assert cy.stable


def test_input_relay_linear_variant_two_cycles():
    """A stable fast cycle (the relay chattering, a triangle wave of u: the describing function
    is low by the classic pi^2/8 in frequency) and an unstable slow one that bounds the region
    of attraction: from inside it the loop chatters, from outside it diverges."""
    ch = check_prediction("input-relay", "linear", periods=10, min_t_end=20)
    slow, fast = ch.prediction.cycles
    assert not slow.stable and fast.stable
    assert ch.measured.status == "periodic"
    assert ch.predicted is fast
    assert ch.measured.frequency == pytest.approx(fast.frequency * math.pi ** 2 / 8, rel=0.02)
    assert ch.measured.amplitude == pytest.approx(0.8 / math.pi ** 2, rel=0.02)  # triangle +-0.1
    assert ch.measured.distortion == pytest.approx(0.121, abs=0.005)
    sc = oa.load_scenario("input-relay").variant("linear")
    for r0, diverges in ((-0.6 * slow.amplitude_r, False), (-1.2 * slow.amplitude_r, True)):
        run = fixed_scenario(sc, None, 40.0).with_overrides({"initial.r": r0, "initial.rdot": 0.0})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", oa.DivergenceWarning)
            assert oa.simulate(run).diverged is diverges


def test_no_cycle_predicted_and_none_simulated():
    ch = check_prediction("deadzone-stiffness", min_t_end=30)
    assert ch.prediction.cycles == () and ch.measured.status == "rest" and ch.agrees
    assert "no cycle predicted" in ch.prediction.describe()


def test_frozen_gains():
    pred = limit_cycles("relay-stiffness", freeze_gains=(-1.0, -0.3, 0.0))
    assert pred.loop.den == (1.0, 2.5, 5.0)
    assert [c.stable for c in pred.cycles] == [True]


def _two_nonlinearities(tmp_path):
    text = oa.load_scenario("relay-stiffness").source.replace(
        'stiffness = { kind = "relay_hysteresis", M = 1.0, delta = 0.1 }',
        'stiffness = { kind = "relay_hysteresis", M = 1.0, delta = 0.1 }\n'
        'input = { kind = "deadzone", e1 = -0.5, e2 = 0.5 }')
    path = tmp_path / "two.toml"
    path.write_text(text)
    return path


def test_where_the_method_does_not_apply(tmp_path):
    cases = [
        (oa.load_scenario(_two_nonlinearities(tmp_path)), {}, "2 non-linearities in the loop "
         r"\(stiffness relay_hysteresis, input deadzone\)"),
        (oa.load_scenario("vanderpol-tracking"), {}, "not constant: the loop is forced"),
        (oa.load_scenario("stick-slip"), {}, "dynamic model"),
        (oa.load_scenario("drift"), {}, "measurement noise"),
        (oa.load_scenario("unknown-sign-third-order"), {}, "state-space plant"),
        (oa.load_scenario("input-relay").variant("linear-no-relay"), {}, "the loop is linear"),
        (oa.load_scenario("input-relay"), {}, r"adapts from t = 0.*\(linear, linear-no-relay\)"),
        (oa.load_scenario("relay-stiffness"), {"freeze_gains": (0.0, 0.0, 0.5)}, "biased point"),
    ]
    for sc, kwargs, message in cases:
        with pytest.raises(AnalysisError, match=message):
            fixed_loop(sc, **kwargs)
    with pytest.raises(ParameterError, match="3 values, one per gain"):
        limit_cycles("relay-stiffness", freeze_gains=(1.0, 2.0))
    with pytest.raises(ParameterError, match="freeze_gains"):
        limit_cycles("relay-stiffness", freeze_gains=(1.0, 2.0, float("nan")))


def test_measure_oscillation():
    t = np.linspace(0, 100, 200001)
    x = 0.3 + 2.0 * np.sin(1.7 * t) + 0.2 * np.sin(3 * 1.7 * t + 0.4)
    m = measure_oscillation(t, x)
    assert m.status == "periodic"
    assert m.amplitude == pytest.approx(2.0, rel=1e-4) and m.frequency == pytest.approx(1.7, rel=1e-5)
    assert m.distortion == pytest.approx(0.1, rel=1e-3) and m.mean == pytest.approx(0.3, abs=1e-3)
    assert measure_oscillation(t, np.exp(-0.01 * t) * np.sin(t)).status == "not periodic"
    assert measure_oscillation(t, 0.5 + 0 * t).status == "rest"


# -- the command line ------------------------------------------------------------------------
def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_analyze_writes_the_figure_and_the_data(capsys, tmp_path):
    code, out, err = run_cli(capsys, "analyze", "input-relay", "--variant", "linear",
                             "--amplitude", "0.5", "--out", str(tmp_path / "o"))
    assert code == 0, err
    assert "cycle 1:" in out and "unstable by Loeb" in out and "cycle 2:" in out
    assert "N(A = 0.5) = " in out
    png, js = tmp_path / "o" / "input-relay--linear-nyquist.png", tmp_path / "o" / "input-relay--linear-cycles.json"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads(js.read_text())
    assert [c["stable"] for c in data["cycles"]] == [False, True]
    code, out, _ = run_cli(capsys, "analyze", "input-relay", "--freeze-gains=-2,-4,0",
                           "--out", str(tmp_path / "o"))
    assert code == 0 and "gains frozen at K1 = -2, K2 = -4, phi = 0" in out


@pytest.mark.parametrize("argv, message", [
    (["--amplitude", "0"], "--amplitude = '0' is not allowed"),
    (["--amplitude", "-1"], "--amplitude = '-1' is not allowed"),
    (["--amplitude", "nan"], "--amplitude = 'nan' is not allowed: expected a finite number"),
    (["--amplitude", "0.05"], "no periodic response"),
    (["--freeze-gains", "1,x,0"], "--freeze-gains = '1,x,0' is not allowed"),
    (["--freeze-gains", "1,2"], "3 values, one per gain"),
    (["--variant", "nope"], "has no variant 'nope'"),
])
def test_cli_analyze_bad_input(capsys, tmp_path, argv, message):
    code, out, err = run_cli(capsys, "analyze", "relay-stiffness", *argv, "--out", str(tmp_path / "o"))
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and message in err and "Traceback" not in err


def test_cli_analyze_where_the_method_does_not_apply(capsys, tmp_path):
    for target, message in ((str(_two_nonlinearities(tmp_path)), "2 non-linearities in the loop"),
                            ("vanderpol-tracking", "the loop is forced")):
        code, out, err = run_cli(capsys, "analyze", target, "--out", str(tmp_path / "o"))
        assert code == 2 and err.count("\n") == 1 and message in err
    assert not (tmp_path / "o").exists()  # refused before anything is written


@dataclass(frozen=True)
class FirstOrderLag(HybridElement):
    """A user's element with an internal state, w = z, z' = (v - z) / tau: N = 1 / (1 + j w tau),
    a describing function that depends on the frequency."""

    tau: float = param(0.5, "positive")

    def state_names(self):
        return ("z",)

    @staticmethod
    def map(mode, mem, z, v, tau):
        return z[0]

    @staticmethod
    def rates(mode, mem, z, v, vd, dz, tau):
        dz[0] = (v - z[0]) / tau


def test_internal_states_and_a_frequency_dependent_element():
    from oscadapt.nonlinear.base import CATALOGUE as cat_table, KIND_OF, register

    el = FirstOrderLag(tau=0.5)
    for A, omega in ((0.3, 0.5), (2.0, 4.0)):
        assert abs(describing_function(el, A, omega) - 1 / (1 + 0.5j * omega)) <= 1e-10
    register("first_order_lag_test")(FirstOrderLag)
    try:
        sc = oa.load_scenario("relay-stiffness").with_overrides(
            {"plant.stiffness": {"kind": "first_order_lag_test", "tau": 0.5}})
        with pytest.raises(AnalysisError, match="depends on the frequency"):
            fixed_loop(sc)
    finally:
        cat_table.pop("first_order_lag_test", None)
        KIND_OF.pop(FirstOrderLag, None)


# -- across a parameter ------------------------------------------------------------------------
def test_cycle_study_predicted_beside_simulated(tmp_path):
    ds = oa.analysis.cycle_study("relay-stiffness", "plant.stiffness.delta", [0.05, 0.2],
                                 periods=20, min_t_end=30)
    assert list(ds["simulated_status"].values) == ["periodic", "periodic"]
    rel_a = ds.predicted_amplitude / ds.simulated_amplitude - 1
    rel_w = ds.predicted_frequency / ds.simulated_frequency - 1
    assert float(abs(rel_a).max()) < 0.03 and float(abs(rel_w).max()) < 0.02
    # a wider band: a larger, slower cycle, in both
    assert ds.predicted_amplitude[1] > ds.predicted_amplitude[0]
    assert ds.simulated_frequency[1] < ds.simulated_frequency[0]
    png = oa.analysis.plot_cycle_study(ds, tmp_path / "study.png")
    assert png.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ParameterError, match="values"):
        oa.analysis.cycle_study("relay-stiffness", "plant.stiffness.delta", [])
    with pytest.raises(ParameterError, match=r"plant.stiffness.delta = -0.1: .*delta"):
        oa.analysis.cycle_study("relay-stiffness", "plant.stiffness.delta", [-0.1])


def test_a_sweep_carries_the_predictions():
    ds = oa.sweep("relay-stiffness", grid={"plant.stiffness.delta": "0.05:0.2:3"})
    out = oa.analysis.add_predictions(ds)
    for i, delta in enumerate(ds["plant.stiffness.delta"].values):
        (cy,) = limit_cycles(oa.load_scenario("relay-stiffness").with_overrides(
            {"plant.stiffness.delta": float(delta)})).cycles
        assert out.predicted_amplitude.values[i] == cy.amplitude
        assert out.predicted_frequency.values[i] == cy.frequency
    assert "converged" in out and "predicted_amplitude" not in ds


@pytest.mark.parametrize("sid", oa.paper_ids())
def test_cli_analyze_every_paper_scenario(capsys, tmp_path, sid):
    """Every paper scenario: its predictions (exit 0, the figure written) or one line saying why
    the method does not apply (exit 2, nothing written)."""
    code, out, err = run_cli(capsys, "analyze", sid, "--out", str(tmp_path / "o"))
    if code == 0:
        assert ("cycle 1:" in out or "no cycle predicted" in out) and err == ""
        assert (tmp_path / "o" / f"{sid}-nyquist.png").is_file()
    else:
        assert code == 2 and out == "" and err.count("\n") == 1 and sid in err
        assert not (tmp_path / "o").exists()
