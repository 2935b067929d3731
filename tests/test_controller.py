"""The adaptive law against the paper's closed forms (19)-(24), the linear baseline, commands."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import oscadapt as oa
from oscadapt.control import AdaptiveStateFeedback, Constant, LinearStateFeedback, Sine


# --------------------------------------------------------------------------------------------
# the paper's closed forms, written out
# --------------------------------------------------------------------------------------------
def paper_19_21(x1, x2, p, l1, l2, l3, l12, sb):
    """(K1', K2', phi') of eqs. (19)-(21)."""
    k1 = -sb * (l1 * p * x1**2 + (l1 + l12 * p) * x1 * x2 + l12 * x2**2)
    k2 = -sb * (l12 * p * x1**2 + (l12 + l2 * p) * x1 * x2 + l2 * x2**2)
    phi = -sb * l3 * (p * x1 + x2)
    return [k1, k2, phi]


def paper_22_24(x1, x2, p, l1, l2, l3, sb):
    """(K1', K2', phi') of eqs. (22)-(24) (lambda12 = 0)."""
    return [-sb * l1 * (p * x1**2 + x1 * x2),
            -sb * l2 * (x2**2 + p * x1 * x2),
            -sb * l3 * (p * x1 + x2)]


states = st.floats(-10.0, 10.0, allow_nan=False)
positive = st.floats(0.01, 100.0, allow_nan=False)
signs = st.sampled_from([1, -1])


def close(actual, expected, scale):
    """Entrywise agreement relative to the size of the terms that were summed."""
    assert np.allclose(actual, expected, rtol=1e-12, atol=1e-12 * scale)


@settings(max_examples=200, deadline=None)
@given(x1=states, x2=states, p=positive, l1=positive, l2=positive, l3=positive, sb=signs)
def test_second_order_lambda12_zero_is_eqs_22_24(x1, x2, p, l1, l2, l3, sb):
    ctrl = AdaptiveStateFeedback.second_order(p, l1, l2, l3, sign_b=sb)
    c = [0.3, -0.7, 0.1]
    scale = (1 + p) * max(l1, l2, l3) * (1 + x1 * x1 + x2 * x2)
    close(ctrl.derivative((x1, x2), c), paper_22_24(x1, x2, p, l1, l2, l3, sb), scale)


@settings(max_examples=200, deadline=None)
@given(x1=states, x2=states, p=positive, l1=positive, l2=positive, l3=positive,
       frac=st.floats(-0.99, 0.99), sb=signs)
def test_second_order_with_lambda12_is_eqs_19_21(x1, x2, p, l1, l2, l3, frac, sb):
    l12 = frac * math.sqrt(l1 * l2)          # lambda12^2 < lambda1 lambda2
    ctrl = AdaptiveStateFeedback.second_order(p, l1, l2, l3, lambda12=l12, sign_b=sb)
    scale = (1 + p) * max(l1, l2, l3) * (1 + x1 * x1 + x2 * x2)
    close(ctrl.derivative((x1, x2), [0.0, 0.0, 0.0]), paper_19_21(x1, x2, p, l1, l2, l3, l12, sb), scale)


def test_second_order_hand_values():
    # p = 2, l1 = 3, l2 = 5, l3 = 7, l12 = 1, sign b = -1 (so -sign b = +1).
    # x = (1, -2) lies on s = p x1 + x2 = 0: K1' = 6 - 10 + 4 = 0, K2' = 2 - 22 + 20 = 0, phi' = 0.
    # x = (1, 1): K1' = 3*2 + (3 + 2) + 1 = 12, K2' = 1*2 + (1 + 10) + 5 = 18, phi' = 7 * 3 = 21.
    ctrl = AdaptiveStateFeedback.second_order(2.0, 3.0, 5.0, 7.0, lambda12=1.0, sign_b=-1)
    assert ctrl.derivative((1.0, -2.0), [0, 0, 0]) == pytest.approx([0.0, 0.0, 0.0], abs=1e-14)
    assert ctrl.derivative((1.0, 1.0), [0, 0, 0]) == pytest.approx([12.0, 18.0, 21.0])
    assert ctrl.m == (-2.0, -1.0)                 # B0^T P = sign(b) [p, 1]
    assert ctrl.gain == ((3.0, 1.0), (1.0, 5.0))
    assert ctrl.lam == 7.0


def test_adaptive_state_names_and_initial_state():
    ctrl = AdaptiveStateFeedback.second_order(1.0, 1.0, 1.0, 1.0)
    assert ctrl.n == 2
    assert ctrl.state_names == ("K1", "K2", "phi")
    assert ctrl.initial_state({"K2": -0.5, "phi": 2.0, "r": 9.0}) == [0.0, -0.5, 2.0]


@settings(max_examples=100, deadline=None)
@given(x1=states, x2=states, k1=states, k2=states, phi=states)
def test_control_is_K_x_plus_phi(x1, x2, k1, k2, phi):
    ctrl = AdaptiveStateFeedback.second_order(1.0, 2.0, 3.0, 4.0)
    assert ctrl.control((x1, x2), [k1, k2, phi]) == pytest.approx(k1 * x1 + k2 * x2 + phi, abs=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_control_rate_matches_finite_difference(seed):
    rng = np.random.default_rng(seed)
    ctrl = AdaptiveStateFeedback.second_order(1.5, 2.0, 3.0, 4.0, lambda12=0.5, sign_b=-1)
    x0, xdot = rng.normal(size=2), rng.normal(size=2)
    c0, cdot = rng.normal(size=3), rng.normal(size=3)

    def u(t):
        return ctrl.control(x0 + t * xdot, c0 + t * cdot)

    h = 1e-5
    fd = (u(h) - u(-h)) / (2 * h)      # exact up to rounding: u is quadratic in t
    assert ctrl.control_rate(x0, xdot, c0, cdot) == pytest.approx(fd, rel=1e-8, abs=1e-9)


@pytest.mark.parametrize("kwargs, name", [
    (dict(p=0.0), "p"),
    (dict(p=-1.0), "p"),
    (dict(lambda1=0.0), "lambda1"),
    (dict(lambda2=-2.0), "lambda2"),
    (dict(lambda3=0.0), "lambda3"),
    (dict(lambda12=2.0), "lambda12"),          # 4 >= lambda1 lambda2 = 4
    (dict(lambda12=-3.0), "lambda12"),
    (dict(lambda12=float("nan")), "lambda12"),
    (dict(sign_b=0), "sign_b"),
    (dict(sign_b=2), "sign_b"),
])
def test_second_order_validation(kwargs, name):
    args = dict(p=1.0, lambda1=2.0, lambda2=2.0, lambda3=1.0, lambda12=0.0, sign_b=1)
    args.update(kwargs)
    with pytest.raises(oa.ParameterError) as info:
        AdaptiveStateFeedback.second_order(**args)
    assert info.value.name == name
    assert str(info.value).startswith(f"{name} = ")


def test_lambda12_just_inside_the_bound_is_accepted():
    ctrl = AdaptiveStateFeedback.second_order(1.0, 2.0, 2.0, 1.0, lambda12=1.999)
    assert ctrl.gain == ((2.0, 1.999), (1.999, 2.0))


@pytest.mark.parametrize("kwargs, name", [
    (dict(m=(1.0, float("nan")), gain=((1, 0), (0, 1)), lam=1.0), "m"),
    (dict(m=(1.0, 1.0), gain=((1, 0, 0), (0, 1, 0)), lam=1.0), "gain"),
    (dict(m=(1.0, 1.0), gain=((1, 2), (0, 1)), lam=1.0), "gain"),       # not symmetric
    (dict(m=(1.0, 1.0), gain=((1, 2), (2, 1)), lam=1.0), "gain"),       # indefinite
    (dict(m=(1.0, 1.0), gain=((1, 0), (0, 1)), lam=-1.0), "lambda3"),
])
def test_general_form_validation(kwargs, name):
    with pytest.raises(oa.ParameterError) as info:
        AdaptiveStateFeedback(**kwargs)
    assert info.value.name == name


# --------------------------------------------------------------------------------------------
# the linear baseline
# --------------------------------------------------------------------------------------------
def test_linear_state_feedback_paper_baseline():
    ctrl = LinearStateFeedback((-2, -4))
    assert ctrl.gains == (-2.0, -4.0)
    assert ctrl.n == 2
    assert ctrl.state_names == ()
    assert ctrl.initial_state({"K1": 3.0}) == []
    assert ctrl.control((1.0, 0.5), []) == pytest.approx(-4.0)          # -2 - 2
    assert ctrl.control((-0.3, 0.1), []) == pytest.approx(0.6 - 0.4)
    assert ctrl.derivative((1.0, 0.5), []) == []
    assert ctrl.control_rate((1.0, 0.5), (0.25, -1.0), [], []) == pytest.approx(-0.5 + 4.0)


@pytest.mark.parametrize("gains", [(), (1.0, float("inf")), ((1.0, 2.0),)])
def test_linear_state_feedback_validation(gains):
    with pytest.raises(oa.ParameterError) as info:
        LinearStateFeedback(gains)
    assert info.value.name == "gains"


# --------------------------------------------------------------------------------------------
# commands
# --------------------------------------------------------------------------------------------
def test_constant_command():
    assert Constant(0.7).derivatives(12.3) == (0.7, 0.0, 0.0)
    assert Constant().derivatives(0.0) == (0.0, 0.0, 0.0)


def test_sine_command_hand_values():
    # 1 + 2 sin(3 t + 0.5) at t = 0: value, 6 cos 0.5, -18 sin 0.5
    rd = Sine(amplitude=2.0, omega=3.0, phase=0.5, offset=1.0).derivatives(0.0)
    assert rd == pytest.approx((1.0 + 2.0 * math.sin(0.5), 6.0 * math.cos(0.5), -18.0 * math.sin(0.5)))
    # sin(t) at t = pi/2: (1, 0, -1)
    assert Sine().derivatives(math.pi / 2) == pytest.approx((1.0, 0.0, -1.0), abs=1e-15)


@pytest.mark.parametrize("t", [0.0, 0.4, 2.0, 7.7])
def test_sine_command_derivatives_by_finite_differences(t):
    cmd = Sine(amplitude=1.3, omega=2.2, phase=-0.4, offset=0.5)
    h = 1e-6
    up, down = cmd.derivatives(t + h), cmd.derivatives(t - h)
    value, rate, accel = cmd.derivatives(t)
    assert rate == pytest.approx((up[0] - down[0]) / (2 * h), rel=1e-7, abs=1e-8)
    assert accel == pytest.approx((up[1] - down[1]) / (2 * h), rel=1e-7, abs=1e-8)


@pytest.mark.parametrize("build, name", [
    (lambda: Constant("1"), "value"),
    (lambda: Sine(omega=float("nan")), "omega"),
    (lambda: Sine(amplitude=None), "amplitude"),
])
def test_command_validation(build, name):
    with pytest.raises(oa.ParameterError) as info:
        build()
    assert info.value.name == name
