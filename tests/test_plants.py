"""Plants: the oscillator family (incl. Van der Pol) and the stick-slip friction model (34)-(42)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.control import Constant, LinearStateFeedback
from oscadapt.nonlinear import Cubic, Deadzone, Identity, Linear, Saturation, Sign
from oscadapt.plants import LinearDamping, Oscillator, StickSlip, VanDerPolDamping
from oscadapt.sim import ClosedLoop, Schedule, Segment, simulate_reference


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------
def slot_outputs(plant, y, u):
    """The slot outputs w as the engine computes them at the start: each element in the mode
    its input selects (sign switches off their surface, so no sliding value is needed)."""
    w = []
    for slot, v in zip(plant.slots, plant.slot_values(y, u)):
        mode, memory = slot.element.initial_state(v, 0.0)
        w.append(slot.element.output(mode, v, memory))
    return w


def free_run(plant, initial, t_end, output_dt=0.01):
    """The plant with u = 0 (LinearStateFeedback((0, 0)), command 0) on [0, t_end]."""
    loop = ClosedLoop(plant, LinearStateFeedback((0.0, 0.0)), Constant(0.0))
    return simulate_reference(Schedule(segments=(Segment(0.0, t_end, loop),), initial=initial,
                                       output_dt=output_dt))


# --------------------------------------------------------------------------------------------
# the oscillator family
# --------------------------------------------------------------------------------------------
def test_oscillator_derivative_cubic_stiffness_mass_two():
    plant = Oscillator(stiffness=Cubic(1.0, 2.0), damping=LinearDamping(0.5), input_map=Identity(),
                       b=3.0, mass=2.0)
    y, u = [0.5, -1.0], 0.4
    w = slot_outputs(plant, y, u)
    assert w == pytest.approx([0.5 + 2.0 * 0.125, 0.4])      # f(r) = r + 2 r^3, f_in(u) = u
    # r'' = (b w_in - c r' - w_stiff) / m = (1.2 + 0.5 - 0.75) / 2
    assert plant.derivative(y, u, w) == pytest.approx([-1.0, 0.475], abs=1e-15)
    assert plant.outputs(y, u, w) == {"f_u": pytest.approx(0.4)}


def test_oscillator_derivative_deadzone_input_and_negative_b():
    plant = Oscillator(stiffness=Linear(-1.0), damping=LinearDamping(-2.0),
                       input_map=Deadzone(-0.5, 0.5), b=-2.0, mass=1.0)
    y, u = [0.3, 0.2], 1.5
    w = slot_outputs(plant, y, u)
    assert w == pytest.approx([-0.3, 1.0])
    # r'' = (-2 * 1.0 + 2 * 0.2 + 0.3) / 1
    assert plant.derivative(y, u, w)[1] == pytest.approx(-1.3, abs=1e-15)


def test_oscillator_slots_and_sources():
    plant = Oscillator(stiffness=Cubic(), input_map=Deadzone())
    assert [(s.name, s.source) for s in plant.slots] == [("stiffness", "r"), ("input", "u")]
    assert plant.slot_values([1.5, -2.0], 0.7) == [1.5, 0.7]
    assert plant.slot_rates([1.5, -2.0], [-2.0, 3.0], 0.7, -0.4) == [-2.0, -0.4]
    assert plant.state_names == ("r", "rdot")


def test_oscillator_static_force():
    assert Oscillator(stiffness=Deadzone(-0.5, 0.5)).static_force(0.7) == pytest.approx(0.2)
    assert Oscillator(stiffness=Cubic(1.0, 4.0)).static_force(3.0) == pytest.approx(111.0)


@pytest.mark.parametrize("r, rdot, eps", [(0.5, -1.0, 0.4), (2.0, 3.0, 1.0), (0.0, 2.0, 0.8)])
def test_vanderpol_damping_sign(r, rdot, eps):
    # g(r) = -eps (1 - r^2): the force is -eps (1 - r^2) r' (negative damping near the origin)
    assert VanDerPolDamping(eps).force(r, rdot) == pytest.approx(-eps * (1.0 - r * r) * rdot)


def test_vanderpol_force_hand_value():
    assert VanDerPolDamping(0.4).force(0.5, -1.0) == pytest.approx(0.3)    # = -0.4 * 0.75 * -1
    plant = Oscillator(stiffness=Linear(1.0), damping=VanDerPolDamping(0.4), b=1.0)
    # r'' = (u - 0.3 - 0.5) / 1 with u = 0.2
    assert plant.derivative([0.5, -1.0], 0.2, [0.5, 0.2])[1] == pytest.approx(-0.6)


def test_linear_damping_force():
    assert LinearDamping(0.5).force(3.0, -2.0) == pytest.approx(-1.0)


@pytest.mark.parametrize("r0", [0.1, 4.0])
def test_vanderpol_limit_cycle_amplitude_about_two(r0):
    plant = Oscillator(stiffness=Linear(1.0), damping=VanDerPolDamping(0.4), b=1.0)
    traj = free_run(plant, {"r": r0, "rdot": 0.0}, t_end=80.0)
    assert traj.status == "ok"
    late = traj.t >= 50.0
    peak = np.max(np.abs(traj["r"][late]))
    assert abs(peak - 2.0) <= 0.02 * 2.0
    # the peaks of the last cycles are steady (a limit cycle, not a slow growth or decay)
    early_peak = np.max(np.abs(traj["r"][(traj.t >= 50.0) & (traj.t < 65.0)]))
    late_peak = np.max(np.abs(traj["r"][traj.t >= 65.0]))
    assert abs(early_peak - late_peak) < 1e-3


@pytest.mark.parametrize("build, name", [
    (lambda: Oscillator(stiffness=Linear(), b=0.0), "b"),
    (lambda: Oscillator(stiffness=Linear(), b=float("nan")), "b"),
    (lambda: Oscillator(stiffness=Linear(), mass=0.0), "mass"),
    (lambda: Oscillator(stiffness=Linear(), mass=-1.0), "mass"),
    (lambda: Oscillator(stiffness=lambda r: r), "stiffness"),
    (lambda: Oscillator(stiffness=Linear(), input_map="identity"), "input_map"),
    (lambda: VanDerPolDamping(eps=0.0), "eps"),
    (lambda: VanDerPolDamping(eps=-0.4), "eps"),
    (lambda: LinearDamping(c="x"), "c"),
    (lambda: StickSlip(m=0.0), "m"),
    (lambda: StickSlip(tau_r=-1e-3), "tau_r"),
    (lambda: StickSlip(v_s=0.0), "v_s"),
    (lambda: StickSlip(L=float("inf")), "L"),
])
def test_plant_parameter_validation(build, name):
    with pytest.raises(oa.ParameterError) as info:
        build()
    assert info.value.name == name
    assert str(info.value).startswith(f"{name} = ")


# --------------------------------------------------------------------------------------------
# stick-slip friction, eqs. (34)-(42), written out independently
# --------------------------------------------------------------------------------------------
PARAMS = dict(m=1.0, k=100.0, L=10.0, a0=1.0, a1=1.5, a2=0.6, tau_k=0.01, tau_r=0.001,
              ks=1.0e4, ds=1100.0, v_s=0.04)


def stick_slip_by_hand(r, rdot, eta, kappa, u, p=PARAMS):
    """(r', r'', eta', kappa', zeta, F_f, sat argument) from (34)-(42)."""
    eta_dot = (1 - kappa) * rdot - kappa * eta / p["tau_r"]                        # (40)
    arg = p["ks"] * eta + p["ds"] * eta_dot
    limit = p["a0"] + p["a1"]
    F_s = limit if arg >= limit else (-limit if arg <= -limit else arg)            # (37), (41)
    F_d = p["a0"] * np.sign(eta_dot) + p["a2"] * eta_dot                           # (38)
    F_f = (1 - kappa) * F_s + kappa * F_d                                          # (36)
    kappa_dot = (-kappa + 1 - math.exp(-(eta_dot / p["v_s"]) ** 2)) / p["tau_k"]   # (39)
    rddot = (u - F_f) / p["m"]                                                     # (34)-(35), (42)
    zeta = r - p["L"] + u / p["k"]                                                 # (35)
    return rdot, rddot, eta_dot, kappa_dot, zeta, F_f, arg


STATES = [
    # (r, r', eta, kappa, u, saturation mode): positive saturation, eta' = 0.025, arg = 27.6 > 2.5
    (0.2, 0.04, 1e-5, 0.3, 1.0, +1),
    # linear part of the saturation: eta' = 9e-4 - 1e-3 = -1e-4, arg = 0.1 - 0.11 = -0.01
    (-1.0, 1e-3, 1e-5, 0.1, -0.5, 0),
    # negative saturation: eta' = -0.05 - 0.18 = -0.23, arg = 2 - 253 = -251; kappa = 0.9
    (3.0, -0.5, 2e-4, 0.9, 2.0, -1),
]


@pytest.mark.parametrize("state", STATES)
def test_stick_slip_rhs_matches_equations(state):
    r, rdot, eta, kappa, u, regime = state
    plant = StickSlip()
    y = [r, rdot, eta, kappa]
    expect = stick_slip_by_hand(r, rdot, eta, kappa, u)
    assert plant.slots[0].element.mode_of(expect[6]) == regime
    w = slot_outputs(plant, y, u)
    limit = PARAMS["a0"] + PARAMS["a1"]
    assert w[0] == pytest.approx(np.clip(expect[6], -limit, limit), rel=1e-13)
    assert w[1] == np.sign(expect[2])
    assert plant.derivative(y, u, w) == pytest.approx(list(expect[:4]), rel=1e-12, abs=1e-12)
    out = plant.outputs(y, u, w)
    assert out["zeta"] == pytest.approx(expect[4], rel=1e-14)
    assert out["F_f"] == pytest.approx(expect[5], rel=1e-13)


def test_stick_slip_saturated_state_hand_numbers():
    # r = 0.2, r' = 0.04, eta = 1e-5, kappa = 0.3, u = 1:
    # eta' = 0.7 * 0.04 - 0.3 * 1e-5 / 1e-3 = 0.025; ks eta + ds eta' = 0.1 + 27.5 = 27.6 -> F_s = 2.5
    # F_d = 1 + 0.6 * 0.025 = 1.015; F_f = 0.7 * 2.5 + 0.3 * 1.015 = 2.0545; r'' = 1 - 2.0545
    # kappa' = (0.7 - exp(-(0.025 / 0.04)^2)) / 0.01; zeta = 0.2 - 10 + 0.01
    plant = StickSlip()
    y, u = [0.2, 0.04, 1e-5, 0.3], 1.0
    assert plant.slot_values(y, u) == pytest.approx([27.6, 0.025], rel=1e-13)
    w = [2.5, 1.0]
    dy = plant.derivative(y, u, w)
    assert dy == pytest.approx([0.04, -1.0545, 0.025, (0.7 - math.exp(-0.390625)) / 0.01], rel=1e-12)
    assert plant.outputs(y, u, w) == {"zeta": pytest.approx(-9.79), "F_f": pytest.approx(2.0545)}


def test_stick_slip_slots():
    plant = StickSlip(a0=1.0, a1=1.5)
    assert [s.name for s in plant.slots] == ["stick", "slip_sign"]
    assert plant.slots[0].element == Saturation(2.5)
    assert plant.slots[1].element == Sign()
    assert plant.state_names == ("r", "rdot", "eta", "kappa")


def test_stick_slip_slot_rates_by_finite_differences():
    plant = StickSlip()
    y = np.array([0.2, 0.03, 2e-5, 0.4])
    u, w = 1.0, [1.5, 1.0]
    dy = np.array(plant.derivative(list(y), u, w))
    h = 1e-9
    fd = (np.array(plant.slot_values(list(y + h * dy), u))
          - np.array(plant.slot_values(list(y - h * dy), u))) / (2 * h)
    assert plant.slot_rates(list(y), list(dy), u, 0.0) == pytest.approx(list(fd), rel=1e-5)


def test_static_force_of_an_ideal_relay_stiffness():
    from oscadapt.nonlinear import IdealRelay

    # a memoryless sign switch evaluated statically is M sign(r), never its sliding mode
    assert Oscillator(stiffness=IdealRelay(1.5)).static_force(0.5) == 1.5
