"""The non-linearity catalogue: outputs, modes, guards, memory and parameter validation.

Every expected value below is computed by hand (or by an independent recursion) from the
definitions in SPEC section 3, never by calling the element under test a second time.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.nonlinear import (
    SLIDE, Cubic, Deadzone, HysteresisRelay, IdealRelay, Identity, Linear, LinearPlusRelay,
    OddQuadratic, Play, RateSign, Saturation, Sign, make_element,
)


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------
def guard_table(element, mode, v=0.0, vdot=0.0, memory=0.0):
    """(surface value at (v, vdot, memory), direction, target, on_rate) of each guard of ``mode``."""
    return [(g.surface(v, vdot, memory), g.direction, g.target, g.on_rate)
            for g in element.guards(mode)]


def play_recursion(v, h):
    """The discrete play operator w_k = min(max(w_{k-1}, v_k - h), v_k + h), w_0 = clip(0)."""
    w = np.empty(len(v))
    w[0] = min(max(0.0, v[0] - h), v[0] + h)
    for k in range(1, len(v)):
        w[k] = min(max(w[k - 1], v[k] - h), v[k] + h)
    return w


def relay_recursion(v, M, delta):
    """The relay with hysteresis sampled: +M above +delta, -M below -delta, else the last value."""
    out = np.empty(len(v))
    state = 1.0 if v[0] >= 0 else -1.0
    for k, x in enumerate(v):
        if x > delta:
            state = 1.0
        elif x < -delta:
            state = -1.0
        out[k] = M * state
    return out


def triangle(n_periods=3, amplitude=2.0, samples_per_leg=37):
    """0 -> +A -> -A -> +A ... sampled with an odd count so the peaks are not on samples only."""
    legs = [np.linspace(0.0, amplitude, samples_per_leg)]
    sign = -1.0
    for _ in range(2 * n_periods):
        start = legs[-1][-1]
        legs.append(np.linspace(start, sign * amplitude, 2 * samples_per_leg)[1:])
        sign = -sign
    return np.concatenate(legs)


# --------------------------------------------------------------------------------------------
# outputs of the memoryless elements
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("element, v, expected", [
    (Identity(), 3.5, 3.5),
    (Identity(), -0.25, -0.25),
    (Linear(2.5), -2.0, -5.0),
    (Linear(-0.5), 4.0, -2.0),
    (Cubic(1.0, 2.0), 2.0, 2.0 + 16.0),
    (Cubic(-1.0, 0.5), -2.0, 2.0 - 4.0),
    (Cubic(1.0, 1.0), 0.5, 0.5 + 0.125),
    # asymmetric deadzone e1 = -0.3, e2 = 0.6: v - e2 above, 0 on [e1, e2], v - e1 below
    (Deadzone(-0.3, 0.6), 1.0, 0.4),
    (Deadzone(-0.3, 0.6), 0.6, 0.0),
    (Deadzone(-0.3, 0.6), 0.59, 0.0),
    (Deadzone(-0.3, 0.6), 0.0, 0.0),
    (Deadzone(-0.3, 0.6), -0.3, 0.0),
    (Deadzone(-0.3, 0.6), -0.5, -0.2),
    (Deadzone(-0.3, 0.6), -2.3, -2.0),
    (Saturation(1.5), 2.0, 1.5),
    (Saturation(1.5), 1.5, 1.5),
    (Saturation(1.5), 0.7, 0.7),
    (Saturation(1.5), -1.5, -1.5),
    (Saturation(1.5), -3.0, -1.5),
    (OddQuadratic(), -3.0, -9.0),
    (OddQuadratic(), 0.5, 0.25),
    (OddQuadratic(), 0.0, 0.0),
])
def test_memoryless_outputs(element, v, expected):
    assert element(v) == pytest.approx(expected, abs=1e-15)
    assert isinstance(element(v), float)


def test_deadzone_is_continuous_at_its_edges():
    dz = Deadzone(-0.3, 0.6)
    for edge in (-0.3, 0.6):
        for side in (-1e-9, 1e-9):
            assert abs(dz(edge + side)) <= 1e-9 + 1e-15


def test_vectorised_call_keeps_shape():
    v = np.array([[-1.0, -0.5], [0.2, 0.9]])
    np.testing.assert_allclose(Deadzone(-0.5, 0.5)(v), [[-0.5, 0.0], [0.0, 0.4]], atol=1e-15)
    np.testing.assert_allclose(Saturation(0.5)(v), [[-0.5, -0.5], [0.2, 0.5]])
    np.testing.assert_allclose(OddQuadratic()(v), [[-1.0, -0.25], [0.04, 0.81]])
    np.testing.assert_allclose(Cubic(2.0, -1.0)(v), [[-1.0, -0.875], [0.392, 1.071]])


@pytest.mark.parametrize("element, v, expected", [
    (IdealRelay(2.0), 0.3, 2.0),
    (IdealRelay(2.0), -0.3, -2.0),
    (IdealRelay(2.0), 0.0, 2.0),
    (Sign(), -3.0, -1.0),
    (Sign(), 4.0, 1.0),
])
def test_sign_switches_called_as_static_maps(element, v, expected):
    assert element(v) == expected


@pytest.mark.parametrize("element, mode, v, memory, expected", [
    (IdealRelay(2.0), 1, -5.0, 0.0, 2.0),
    (IdealRelay(2.0), -1, 5.0, 0.0, -2.0),
    (IdealRelay(2.0), SLIDE, 0.0, 0.25, 0.5),       # Filippov: M alpha
    (Sign(), 1, -1.0, 0.0, 1.0),
    (Sign(), -1, 1.0, 0.0, -1.0),
    (Sign(), SLIDE, 0.0, -0.3, -0.3),
    (RateSign(0.7), 1, 2.0, 0.0, 2.0 - 0.7),         # v - h sign(v'), v' > 0
    (RateSign(0.7), -1, 2.0, 0.0, 2.0 + 0.7),
    (RateSign(0.7), SLIDE, 2.0, 0.5, 2.0 - 0.35),
    (HysteresisRelay(2.0, 0.1), 1, -0.05, 0.0, 2.0),
    (HysteresisRelay(2.0, 0.1), -1, 0.05, 0.0, -2.0),
    (LinearPlusRelay(1.0, 0.1), 1, 0.05, 0.0, 1.05),  # v + h R
    (LinearPlusRelay(1.0, 0.1), -1, 0.05, 0.0, -0.95),
    (Play(0.5), 1, 2.0, 0.0, 1.5),                   # engaged up: v - h
    (Play(0.5), -1, 2.0, 0.0, 2.5),                  # engaged down: v + h
    (Play(0.5), 0, 2.0, 0.4, 0.4),                   # free: the latched output
])
def test_per_mode_outputs(element, mode, v, memory, expected):
    assert element.output(mode, v, memory) == pytest.approx(expected, abs=1e-15)


@pytest.mark.parametrize("element", [HysteresisRelay(), LinearPlusRelay(), Play()])
def test_elements_with_memory_refuse_static_call(element):
    assert element.has_memory
    with pytest.raises(TypeError, match="respond"):
        element(0.3)


def test_element_flags():
    assert [e.has_memory for e in (Identity(), Deadzone(), IdealRelay(), Play(), HysteresisRelay())] \
        == [False, False, False, True, True]
    assert [e.slides for e in (IdealRelay(), RateSign(), Sign(), Deadzone(), HysteresisRelay())] \
        == [True, True, True, False, False]
    assert [e.uses_rate for e in (RateSign(), Play(), IdealRelay(), HysteresisRelay())] \
        == [True, True, False, False]


# --------------------------------------------------------------------------------------------
# modes and initial states (SPEC section 3, "Initial memory state")
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("element, v, mode", [
    (Deadzone(-0.5, 0.5), 0.6, 1),
    (Deadzone(-0.5, 0.5), 0.5, 0),
    (Deadzone(-0.5, 0.5), 0.0, 0),
    (Deadzone(-0.5, 0.5), -0.5, 0),
    (Deadzone(-0.5, 0.5), -0.6, -1),
    (Saturation(2.0), 2.0, 1),
    (Saturation(2.0), 1.99, 0),
    (Saturation(2.0), -1.99, 0),
    (Saturation(2.0), -2.0, -1),
    (OddQuadratic(), 0.0, 1),
    (OddQuadratic(), -1e-9, -1),
    (Identity(), 7.0, 0),
    (Cubic(), -7.0, 0),
])
def test_mode_of_memoryless(element, v, mode):
    assert element.mode_of(v) == mode
    assert element.initial_state(v) == (mode, 0.0)


@pytest.mark.parametrize("element, v, vdot, state", [
    (IdealRelay(), 0.2, -5.0, (1, 0.0)),
    (IdealRelay(), -0.2, 5.0, (-1, 0.0)),
    (IdealRelay(), 0.0, 0.0, (1, 0.0)),     # sign(0) = +1
    (Sign(), -1e-12, 0.0, (-1, 0.0)),
    (RateSign(), 5.0, -0.1, (-1, 0.0)),     # switches on the rate, not the value
    (RateSign(), -5.0, 0.1, (1, 0.0)),
    (RateSign(), -5.0, 0.0, (1, 0.0)),
])
def test_initial_state_sign_switches(element, v, vdot, state):
    assert element.initial_state(v, vdot) == state


@pytest.mark.parametrize("cls", [HysteresisRelay, LinearPlusRelay])
@pytest.mark.parametrize("v, mode", [
    (0.7, 1), (-0.7, -1),     # outside the band: the side it is on
    (0.2, 1), (-0.2, -1),     # inside the band: sign(v(0))
    (0.0, 1),                 # +M at 0
    (0.5, 1), (-0.5, -1),     # on the band's edges
])
def test_initial_state_relay_with_hysteresis(cls, v, mode):
    assert cls(delta=0.5).initial_state(v) == (mode, 0.0)


@pytest.mark.parametrize("v, vdot, state", [
    (2.0, 1.0, (1, 1.0)),      # w0 = clip(0, v - h, v + h) = 1, engaged, moving up
    (2.0, -1.0, (0, 1.0)),     # same w0, but moving down: free
    (2.0, 0.0, (0, 1.0)),
    (0.3, 1.0, (0, 0.0)),      # 0 is inside [v - h, v + h]
    (-0.9, -1.0, (0, 0.0)),
    (-3.0, -1.0, (-1, -2.0)),  # w0 = v + h, engaged moving down
    (-3.0, 1.0, (0, -2.0)),
    (1.0, 1.0, (1, 0.0)),      # on the edge w0 = 0 = v - h: engaged when moving up
])
def test_initial_state_play(v, vdot, state):
    assert Play(1.0).initial_state(v, vdot) == state


# --------------------------------------------------------------------------------------------
# guards
# --------------------------------------------------------------------------------------------
def test_smooth_elements_have_one_mode_and_no_guards():
    for el in (Identity(), Linear(3.0), Cubic(1.0, 4.0)):
        assert el.modes == (0,)
        assert el.guards(0) == ()


def test_guards_deadzone():
    dz = Deadzone(-0.3, 0.6)
    assert dz.modes == (-1, 0, 1)
    # inside: leaves upwards through v = e2 into +1, downwards through v = e1 into -1
    assert guard_table(dz, 0, v=0.2) == [(pytest.approx(-0.4), 1, 1, False),
                                         (pytest.approx(0.5), -1, -1, False)]
    assert guard_table(dz, 1, v=1.0) == [(pytest.approx(0.4), -1, 0, False)]
    assert guard_table(dz, -1, v=-1.0) == [(pytest.approx(-0.7), 1, 0, False)]


def test_guards_saturation():
    sat = Saturation(2.0)
    assert guard_table(sat, 0, v=0.5) == [(-1.5, 1, 1, False), (2.5, -1, -1, False)]
    assert guard_table(sat, 1, v=3.0) == [(1.0, -1, 0, False)]
    assert guard_table(sat, -1, v=-3.0) == [(-1.0, 1, 0, False)]


def test_guards_odd_quadratic():
    oq = OddQuadratic()
    assert guard_table(oq, 1, v=0.3) == [(0.3, -1, -1, False)]
    assert guard_table(oq, -1, v=-0.3) == [(-0.3, 1, 1, False)]


@pytest.mark.parametrize("element", [IdealRelay(2.0), Sign()])
def test_guards_value_sign_switches(element):
    assert element.modes == (-1, SLIDE, 1)
    assert guard_table(element, 1, v=0.4, vdot=-9.0) == [(0.4, -1, -1, False)]
    assert guard_table(element, -1, v=-0.4, vdot=9.0) == [(-0.4, 1, 1, False)]
    assert element.guards(SLIDE) == ()   # left through alpha = +-1 by the engine
    assert element.switching_value(0.4, -9.0) == 0.4


def test_guards_rate_sign():
    rs = RateSign(1.0)
    assert guard_table(rs, 1, v=3.0, vdot=0.2) == [(0.2, -1, -1, True)]
    assert guard_table(rs, -1, v=3.0, vdot=-0.2) == [(-0.2, 1, 1, True)]
    assert rs.guards(SLIDE) == ()
    assert rs.switching_value(3.0, -0.2) == -0.2


@pytest.mark.parametrize("cls", [HysteresisRelay, LinearPlusRelay])
def test_guards_relay_with_hysteresis(cls):
    el = cls(delta=0.25)
    # at +1 it leaves when v falls through -delta; at -1 when v rises through +delta
    assert guard_table(el, 1, v=0.0) == [(0.25, -1, -1, False)]
    assert guard_table(el, -1, v=0.0) == [(-0.25, 1, 1, False)]
    assert all(g.latch is None for m in (-1, 1) for g in el.guards(m))


def test_guards_play():
    play = Play(0.5)
    (up,) = play.guards(1)
    assert (up.surface(2.0, 0.3, 9.9), up.direction, up.target, up.on_rate) == (0.3, -1, 0, True)
    assert up.latch(2.0, 0.0, 9.9) == 1.5               # latches v - h when the input turns
    (down,) = play.guards(-1)
    assert (down.surface(2.0, -0.3, 9.9), down.direction, down.target, down.on_rate) == (-0.3, 1, 0, True)
    assert down.latch(2.0, 0.0, 9.9) == 2.5             # latches v + h
    engage_up, engage_down = play.guards(0)
    # free with memory w = 0.4: engages upwards at v = w + h, downwards at v = w - h
    assert (engage_up.surface(1.0, 0.0, 0.4), engage_up.direction, engage_up.target) \
        == (pytest.approx(0.1), 1, 1)
    assert (engage_down.surface(1.0, 0.0, 0.4), engage_down.direction, engage_down.target) \
        == (pytest.approx(1.1), -1, -1)
    # engaging keeps the latched output (the declared latch writes only when the input turns)
    assert engage_up.latch(1.0, 0.0, 0.4) == 0.4 and engage_down.latch(1.0, 0.0, 0.4) == 0.4


# --------------------------------------------------------------------------------------------
# memory: walking the hysteresis loops
# --------------------------------------------------------------------------------------------
def test_relay_with_hysteresis_walks_its_loop_both_ways():
    relay = HysteresisRelay(M=2.0, delta=0.5)
    v = [0.0, 0.3, 0.6, 0.2, -0.4, -0.6, -0.2, 0.4, 0.51, 0.0]
    #    +M at 0, still +M, past +delta, falling in band keeps +M, past -delta -> -M,
    #    rising in band keeps -M, past +delta -> +M, back in band keeps +M
    expected = [2, 2, 2, 2, 2, -2, -2, -2, 2, 2]
    np.testing.assert_array_equal(relay.respond(v), expected)


def test_relay_with_hysteresis_starting_low_in_band():
    relay = HysteresisRelay(M=1.0, delta=0.5)
    np.testing.assert_array_equal(relay.respond([-0.2, 0.3, 0.49, 0.51, -0.49, -0.51]),
                                  [-1, -1, -1, 1, 1, -1])


def test_relay_with_hysteresis_jumping_across_the_band():
    relay = HysteresisRelay(M=1.0, delta=0.1)
    np.testing.assert_array_equal(relay.respond([0.0, -1.0, 1.0, -1.0]), [1, -1, 1, -1])


def test_relay_with_hysteresis_random_walk():
    v = np.cumsum(np.random.default_rng(7).normal(0.0, 0.2, 2000))
    np.testing.assert_array_equal(HysteresisRelay(1.5, 0.3).respond(v), relay_recursion(v, 1.5, 0.3))


def test_linear_plus_relay_is_input_plus_relay():
    v = np.array([0.0, 0.3, 0.6, 0.2, -0.4, -0.6, -0.2, 0.4])
    expected = v + 1.0 * np.array([1, 1, 1, 1, 1, -1, -1, -1])
    np.testing.assert_allclose(LinearPlusRelay(h=1.0, delta=0.5).respond(v), expected, atol=1e-15)


@pytest.mark.parametrize("h", [0.1, 0.5, 1.0])
def test_play_triangle_wave(h):
    v = triangle()
    w = Play(h).respond(v)
    np.testing.assert_allclose(w, play_recursion(v, h), atol=1e-12)
    # on the returning legs the play is taken up: the output lags the input by exactly h
    assert np.max(w) == pytest.approx(2.0 - h)
    assert np.min(w) == pytest.approx(-2.0 + h)


@pytest.mark.parametrize("seed, step", [(1, 0.3), (2, 0.05), (3, 2.0)])
@pytest.mark.parametrize("h", [0.2, 1.0])
def test_play_random_walk(seed, step, h):
    v = np.cumsum(np.random.default_rng(seed).normal(0.0, step, 3000))
    np.testing.assert_allclose(Play(h).respond(v), play_recursion(v, h), atol=1e-12)


def test_play_hand_sequence():
    # h = 1: w0 = clip(0, 1, 3) = 1 (engaged upward), follows v - h, then free at 2 while the
    # input comes back 3 -> 1.5, engages downward at v = 1 (w = v + h), free again, ...
    v = [2.0, 3.0, 1.5, 0.5, 0.0, 1.0, 2.5]
    np.testing.assert_allclose(Play(1.0).respond(v), [1.0, 2.0, 2.0, 1.5, 1.0, 1.0, 1.5])


def test_deadzone_respond_matches_static_map():
    v = np.sin(np.linspace(0, 12, 400)) * 1.3
    dz = Deadzone(-0.5, 0.7)
    expected = np.where(v > 0.7, v - 0.7, np.where(v < -0.5, v + 0.5, 0.0))
    np.testing.assert_allclose(dz.respond(v), expected, atol=1e-15)


def test_ideal_relay_respond_switches_at_sign_changes():
    np.testing.assert_array_equal(IdealRelay(2.0).respond([0.3, -0.1, 0.2, 0.5, -0.4]),
                                  [2, -2, 2, 2, -2])


# --------------------------------------------------------------------------------------------
# parameter validation and the registry
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("build, name, shown", [
    (lambda: Deadzone(e1=0.2), "e1", "0.2"),
    (lambda: Deadzone(e1=0.0), "e1", "0.0"),
    (lambda: Deadzone(e2=-0.1), "e2", "-0.1"),
    (lambda: HysteresisRelay(delta=-1), "delta", "-1"),
    (lambda: HysteresisRelay(M=0.0), "M", "0.0"),
    (lambda: LinearPlusRelay(h=-1.0), "h", "-1.0"),
    (lambda: LinearPlusRelay(delta=float("inf")), "delta", "inf"),
    (lambda: Play(h=0), "h", "0"),
    (lambda: Saturation(limit=float("nan")), "limit", "nan"),
    (lambda: Saturation(limit=-2.0), "limit", "-2.0"),
    (lambda: Cubic(k1="a"), "k1", "'a'"),
    (lambda: Cubic(k3=None), "k3", "None"),
    (lambda: Linear(k=True), "k", "True"),
    (lambda: IdealRelay(M=-2.0), "M", "-2.0"),
    (lambda: RateSign(h=0.0), "h", "0.0"),
])
def test_invalid_parameters_name_parameter_and_value(build, name, shown):
    with pytest.raises(oa.ParameterError) as info:
        build()
    assert info.value.name == name
    message = str(info.value)
    assert message.startswith(f"{name} = ")
    assert shown in message


def test_numpy_scalars_are_accepted():
    assert Deadzone(np.float64(-0.2), np.int64(1)) == Deadzone(-0.2, 1.0)
    assert Saturation(np.float32(2.0)).limit == 2.0


ALL_KINDS = ("cubic", "deadzone", "ideal_relay", "identity", "linear", "linear_relay",
             "odd_quadratic", "play", "rate_sign", "relay_hysteresis", "saturation", "sign")


def test_make_element_unknown_kind_lists_allowed_kinds():
    with pytest.raises(oa.ParameterError) as info:
        make_element("nope")
    message = str(info.value)
    assert info.value.name == "kind"
    assert "'nope'" in message
    for kind in ALL_KINDS:
        assert kind in message


@pytest.mark.parametrize("kind, params, expected", [
    ("identity", {}, Identity()),
    ("linear", {"k": 2.0}, Linear(2.0)),
    ("cubic", {"k1": 1.0, "k3": 4.0}, Cubic(1.0, 4.0)),
    ("deadzone", {"e1": -1.0, "e2": 2.0}, Deadzone(-1.0, 2.0)),
    ("saturation", {"limit": 3.0}, Saturation(3.0)),
    ("odd_quadratic", {}, OddQuadratic()),
    ("ideal_relay", {"M": 2.0}, IdealRelay(2.0)),
    ("rate_sign", {"h": 0.5}, RateSign(0.5)),
    ("sign", {}, Sign()),
    ("relay_hysteresis", {"M": 2.0, "delta": 0.1}, HysteresisRelay(2.0, 0.1)),
    ("linear_relay", {"h": 1.0, "delta": 0.1}, LinearPlusRelay(1.0, 0.1)),
    ("play", {"h": 0.3}, Play(0.3)),
])
def test_make_element_round_trip(kind, params, expected):
    el = make_element(kind, **params)
    assert el == expected
    assert el.kind == kind


def test_elements_are_immutable():
    dz = Deadzone()
    with pytest.raises(Exception):
        dz.e1 = -2.0
    assert math.isclose(dz.e1, -0.5)
