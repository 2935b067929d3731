"""The reference (scipy) hybrid engine on problems whose answers are known independently."""

from __future__ import annotations

import csv
import math
import re

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

import oscadapt as oa
from oscadapt.control import AdaptiveStateFeedback, Constant, LinearStateFeedback, Sine
from oscadapt.nonlinear import (
    Deadzone, HysteresisRelay, IdealRelay, Linear, LinearPlusRelay, Play, RateSign,
)
from oscadapt.plants import LinearDamping, Oscillator
from oscadapt.sim import ClosedLoop, Schedule, Segment, SolverOptions, simulate_reference

TIGHT = SolverOptions(rtol=1e-10, atol=1e-12)
U_ZERO = LinearStateFeedback((0.0, 0.0))


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------
def run(plant, initial, t_end, controller=U_ZERO, command=Constant(0.0), options=TIGHT,
        output_dt=0.01):
    """One segment [0, t_end] of the closed loop, through the reference engine."""
    loop = ClosedLoop(plant, controller, command)
    schedule = Schedule(segments=(Segment(0.0, t_end, loop),), initial=initial,
                        output_dt=output_dt, options=options)
    return simulate_reference(schedule)


def relay_switches_independently(k, h, c, delta, y0, mode, t_end):
    """Switching instants of r'' + c r' + k r + h R_delta(r) = 0 by solve_ivp at rtol 1e-12:
    in mode s the motion is a damped oscillator under the constant force -h s, left when r
    crosses -s delta in the direction -s."""
    t, y, out = 0.0, np.asarray(y0, dtype=float), []
    while True:
        def rhs(_, yy, s=mode):
            return [yy[1], -c * yy[1] - k * yy[0] - h * s]

        def leave(_, yy, s=mode):
            return yy[0] + s * delta

        leave.terminal, leave.direction = True, -mode
        sol = solve_ivp(rhs, (t, t_end), y, method="DOP853", rtol=1e-12, atol=1e-14, events=leave)
        if sol.status != 1:
            return out
        t, y = float(sol.t_events[0][0]), sol.y_events[0][0]
        out.append((t, mode, -mode))
        mode = -mode


# --------------------------------------------------------------------------------------------
# the closed loop the engine integrates
# --------------------------------------------------------------------------------------------
def test_closed_loop_slot_rates_along_the_flow():
    """The slot inputs' rates (r' and u', with a time-varying command and adapting gains) are
    the derivatives of the slot inputs along the flow, by central differences."""
    plant = Oscillator(stiffness=Deadzone(-0.5, 0.5), damping=LinearDamping(0.4),
                       input_map=Play(0.2), b=2.0)
    loop = ClosedLoop(plant, AdaptiveStateFeedback.second_order(1.0, 3.0, 2.0, 5.0, lambda12=0.5),
                      Sine(amplitude=0.8, omega=1.7, phase=0.3, offset=0.1))
    assert loop.state_names == ("r", "rdot", "K1", "K2", "phi")
    t, y = 0.9, np.array([0.7, -0.4, -1.2, 0.5, 0.3])
    modes, mems = [1, 0], [0.0, 0.25]
    f = loop.derivative(t, y, modes, mems)
    v, vdot = loop.slot_inputs(t, y, modes, mems)

    def inputs(tt, yy):
        rd = loop.command.derivatives(tt)
        x = (yy[0] - rd[0], yy[1] - rd[1])
        return np.array([yy[0], loop.controller.control(x, yy[2:])])

    h = 1e-6
    fd = (inputs(t + h, y + h * f) - inputs(t - h, y - h * f)) / (2 * h)
    np.testing.assert_allclose(v, inputs(t, y), rtol=1e-14)
    np.testing.assert_allclose(vdot, fd, rtol=1e-7, atol=1e-8)


def test_closed_loop_derivative_by_hand():
    # r'' = (b f_in(u) - c r' - f(r)) / m with u = K x + phi, x = (r - r_des, r' - r_des')
    plant = Oscillator(stiffness=Deadzone(-0.5, 0.5), damping=LinearDamping(0.4), b=2.0)
    loop = ClosedLoop(plant, AdaptiveStateFeedback.second_order(1.0, 3.0, 2.0, 5.0), Constant(0.2))
    y = [0.7, -0.4, -1.0, 0.5, 0.3]
    x1, x2 = 0.5, -0.4
    u = -1.0 * x1 + 0.5 * x2 + 0.3                  # = -0.4
    rddot = (2.0 * u - 0.4 * -0.4 - 0.2) / 1.0      # f(0.7) = 0.2 in mode +1
    s = x1 + x2                                      # p x1 + x2
    expected = [-0.4, rddot, -3.0 * s * x1, -2.0 * s * x2, -5.0 * s]
    np.testing.assert_allclose(loop.derivative(0.0, y, [1, 0], [0.0, 0.0]), expected, atol=1e-15)
    held = ClosedLoop(plant, loop.controller, loop.command, adapting=False)
    np.testing.assert_allclose(held.derivative(0.0, y, [1, 0], [0.0, 0.0]), expected[:2] + [0, 0, 0],
                               atol=1e-15)


@pytest.mark.parametrize("y", [
    [1.0, -3.0, 2.0], [-0.0], [math.nan, 1.0], [1.0, math.nan], [math.inf, -math.inf],
    [-math.inf, 2.0], [1e308, 1e308, -1e308], [[1.0, -2.0], [3.0, 4.0]], list(np.arange(100.0) - 50.5),
])
def test_magnitude_is_max_abs_with_nan(y):
    # the hybrid tolerances' scale: a small state is reduced as a list, where max() alone
    # would skip a nan that is not first
    from oscadapt.sim.closedloop import magnitude

    y = np.array(y)
    assert magnitude(y) == pytest.approx(float(np.abs(y).max()), nan_ok=True, rel=0.0)


def test_closed_loop_rejects_controller_of_wrong_order():
    with pytest.raises(oa.ParameterError) as info:
        ClosedLoop(Oscillator(stiffness=Linear()), LinearStateFeedback((1.0, 2.0, 3.0)), Constant())
    assert info.value.name == "controller"


# --------------------------------------------------------------------------------------------
# (a) a linear loop: no events, against the matrix exponential
# --------------------------------------------------------------------------------------------
def test_linear_loop_matches_matrix_exponential():
    m, c, k, b = 2.0, 0.3, 2.0, 1.5
    gains = (-2.0, -4.0)
    plant = Oscillator(stiffness=Linear(k), damping=LinearDamping(c), b=b, mass=m)
    traj = run(plant, {"r": 1.0, "rdot": -0.5}, 10.0, controller=LinearStateFeedback(gains))
    # m r'' = b (g1 r + g2 r') - c r' - k r
    A = np.array([[0.0, 1.0], [(b * gains[0] - k) / m, (b * gains[1] - c) / m]])
    exact = np.array([expm(A * t) @ [1.0, -0.5] for t in traj.t])
    assert traj.status == "ok"
    assert traj.events == []
    assert traj.t[-1] == 10.0
    assert np.max(np.abs(traj["r"] - exact[:, 0])) < 1e-8
    assert np.max(np.abs(traj["rdot"] - exact[:, 1])) < 1e-8
    np.testing.assert_allclose(traj["u"], gains[0] * exact[:, 0] + gains[1] * exact[:, 1], atol=1e-7)


def test_sample_grid():
    traj = run(Oscillator(stiffness=Linear(1.0)), {"r": 1.0, "rdot": 0.0}, 1.05, output_dt=0.1)
    np.testing.assert_allclose(traj.t, [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.05],
                               atol=1e-12)
    np.testing.assert_allclose(traj["r"], np.cos(traj.t), atol=1e-9)


# --------------------------------------------------------------------------------------------
# (b) the deadzone scenario while adaptation is held
# --------------------------------------------------------------------------------------------
def test_deadzone_scenario_held_part_closed_form():
    scenario = oa.load_scenario("deadzone-stiffness")
    traj = oa.simulate(scenario)
    held = traj.t <= 10.0
    # u = 0 (K = phi = 0 held) and |r| < 0.5 inside the zone: r'' = -c r', c = 1
    r0, v0, c = 0.1, 0.2, 1.0
    exact = r0 + (v0 / c) * (1.0 - np.exp(-c * traj.t[held]))
    assert np.max(np.abs(traj["r"][held] - exact)) < 1e-7
    assert np.max(np.abs(traj["rdot"][held] - v0 * np.exp(-c * traj.t[held]))) < 1e-7
    assert np.all(traj["K1"][held] == 0.0) and np.all(traj["phi"][held] == 0.0)
    # once adaptation is released the gains move
    assert np.max(np.abs(traj["phi"][traj.t > 10.5])) > 0


def deadzone_free_motion(t, e1, e2):
    """r'' = -f(r) with the deadzone f, r(0) = 0, r'(0) = 1 (c = 0, u = 0): coasting at unit speed
    inside the zone, half a unit-frequency oscillation about each edge outside it."""
    d = e2 - e1
    period = 2 * math.pi + 2 * d
    tau = np.mod(t - e2, period)
    r = np.select(
        [tau < math.pi, tau < math.pi + d, tau < 2 * math.pi + d],
        [e2 + np.sin(tau), e2 - (tau - math.pi), e1 - np.sin(tau - math.pi - d)],
        e1 + (tau - 2 * math.pi - d))
    return np.where(t < e2, t, r)


def test_deadzone_kinks_free_oscillation_closed_form():
    e1, e2 = -0.3, 0.5
    traj = run(Oscillator(stiffness=Deadzone(e1, e2)), {"r": 0.0, "rdot": 1.0}, 20.0)
    assert traj.status == "ok"
    assert np.max(np.abs(traj["r"] - deadzone_free_motion(traj.t, e1, e2))) < 1e-8
    d = e2 - e1
    starts = [e2, e2 + math.pi, e2 + math.pi + d, e2 + 2 * math.pi + d]
    period = 2 * math.pi + 2 * d
    expected = [(s + j * period, mode) for j in range(3) for s, mode in
                zip(starts, [(0, 1), (1, 0), (0, -1), (-1, 0)]) if s + j * period < 20.0]
    assert [e[2:] for e in traj.events] == [m for _, m in expected]
    assert [e[0] for e in traj.events] == pytest.approx([t for t, _ in expected], abs=1e-8)


# --------------------------------------------------------------------------------------------
# (c) switching instants of a relay with hysteresis, located inside steps
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("element, k", [(HysteresisRelay(M=1.0, delta=0.1), 0.0),
                                        (LinearPlusRelay(h=1.0, delta=0.1), 1.0)],
                         ids=["relay", "linear+relay"])
def test_relay_switching_times(element, k):
    c, delta, h = 1.0, 0.1, 1.0
    traj = run(Oscillator(stiffness=element, damping=LinearDamping(c)),
               {"r": 0.6, "rdot": 0.9}, 30.0)
    expected = relay_switches_independently(k, h, c, delta, [0.6, 0.9], 1, 30.0)
    assert len(expected) >= 10                      # a sustained oscillation, not a decay
    assert [(slot, a, b) for _, slot, a, b in traj.events] == [("stiffness", a, b) for _, a, b in expected]
    for (t_engine, *_), (t_exact, *_) in zip(traj.events, expected):
        assert t_engine == pytest.approx(t_exact, abs=1e-7)
    assert traj.diagnostics["events"] == len(expected)


def test_relay_switches_where_r_crosses_the_band_edges():
    """From the last sample before each switch, the exact in-mode flow of r'' = -c r' - M s
    reaches r = -s delta at the recorded switching time."""
    c, M, delta = 1.0, 1.0, 0.1
    traj = run(Oscillator(stiffness=HysteresisRelay(M, delta), damping=LinearDamping(c)),
               {"r": 0.6, "rdot": 0.9}, 20.0, output_dt=0.05)
    assert len(traj.events) >= 5
    for t_switch, _, s, _ in traj.events:
        j = np.searchsorted(traj.t, t_switch) - 1           # the last sample before the switch
        tau = t_switch - traj.t[j]
        r, v = traj["r"][j], traj["rdot"][j]
        r_switch = r - (M * s / c) * tau + (v + M * s / c) * (1.0 - math.exp(-c * tau)) / c
        assert r_switch == pytest.approx(-s * delta, abs=1e-8)


@pytest.mark.parametrize("r0, first", [(-0.05, (-1, 1)), (0.05, (1, -1)), (0.0, (1, -1))])
def test_relay_starting_inside_its_band(r0, first):
    # starts at M sign(r(0)) (+M at 0): at -M it is pushed up through +delta, at +M down
    traj = run(Oscillator(stiffness=HysteresisRelay(1.0, 0.1), damping=LinearDamping(1.0)),
               {"r": r0, "rdot": 0.0}, 3.0)
    assert traj.events[0][2:] == first


def test_play_stiffness_latches_at_velocity_reversals():
    """r'' = -w with w the play (h = 0.5) of r, from r = 0, r' = 1: w(0) = 0 (free); coasts
    to r = h at t1 = 0.5 and engages (w = r - h, unit oscillation about h, amplitude 1); the
    velocity turns at t2 = t1 + pi/2, r = 1.5, latching w = 1 (free: r'' = -1); engages
    downward at r = w - h = 0.5 at t3 = t2 + sqrt 2 with r' = -sqrt 2 (w = r + h: oscillation
    about -h, amplitude sqrt 3); turns again at t4 = t3 + pi - atan(sqrt 2)."""
    h = 0.5
    traj = run(Oscillator(stiffness=Play(h)), {"r": 0.0, "rdot": 1.0}, 6.0)
    theta = math.atan(math.sqrt(2.0))
    t1, t2 = 0.5, 0.5 + math.pi / 2
    t3 = t2 + math.sqrt(2.0)
    t4 = t3 + math.pi - theta
    assert [e[0] for e in traj.events] == pytest.approx([t1, t2, t3, t4], abs=1e-8)
    assert [e[2:] for e in traj.events] == [(0, 1), (1, 0), (0, -1), (-1, 0)]
    t = traj.t
    exact = np.select(
        [t <= t1, t <= t2, t <= t3, t <= t4],
        [t, 0.5 + np.sin(t - t1), 1.5 - (t - t2) ** 2 / 2, -0.5 + math.sqrt(3.0) * np.cos(t - t3 + theta)],
        -0.5 - math.sqrt(3.0) + math.sqrt(3.0) * (t - t4) ** 2 / 2)   # free again, w = -sqrt 3
    assert np.max(np.abs(traj["r"] - exact)) < 1e-8


# --------------------------------------------------------------------------------------------
# (d) rate switches and sliding
# --------------------------------------------------------------------------------------------
def test_rate_sign_stiffness_switches_at_velocity_reversals():
    """f(r) = r - h sign(r') with c = 0, u = 0: m r'' = -r + h sign(r') pushes *along* the
    motion (negative Coulomb friction), so r' = 0 repels from both sides and is crossed, never
    slid on. In each mode r oscillates about +-h with unit frequency: from (0.5, 0.5) about +h
    with amplitude A0 = sqrt(0.5); the velocity turns at t = 3 pi / 4 + j pi, and the turning
    points are h + A0, -(A0 + 3h), A0 + 5h, ... (the amplitude grows by 2h per half cycle)."""
    h = 1.0
    traj = run(Oscillator(stiffness=RateSign(h)), {"r": 0.5, "rdot": 0.5}, 10.0)
    assert traj.status == "ok"
    assert traj.diagnostics["sliding_entries"] == 0
    a0 = math.sqrt(0.5)
    times = [3 * math.pi / 4 + j * math.pi for j in range(3)]
    assert [e[0] for e in traj.events] == pytest.approx(times, abs=1e-8)
    assert [e[2:] for e in traj.events] == [(1, -1), (-1, 1), (1, -1)]
    # piecewise closed form: before turn j, r = c_j + (T_j - c_j) cos(t - t_j), with the
    # centre c_j = (-1)^j h and the turning point T_j = (-1)^j (A0 + (2 j + 1) h)
    turns = times + [3 * math.pi / 4 + 3 * math.pi]
    j = np.searchsorted(turns, traj.t)
    centre = (-1.0) ** j * h
    turning_point = (-1.0) ** j * (a0 + (2 * j + 1) * h)
    exact = centre + (turning_point - centre) * np.cos(traj.t - np.take(turns, j))
    assert np.max(np.abs(traj["r"] - exact)) < 1e-8
    assert len(traj.events) < 20


def test_coulomb_sticking_slides_on_zero_velocity():
    """Coulomb friction through an ideal relay on u = -r': r'' = -r - sign(r') (M = 1).
    From (0.5, 0.5) the mass moves about -1 with amplitude A = sqrt(2.5) and stops at
    t_s = atan(1/3) at r_s = A - 1 < M: then it sticks (slides on r' = 0) for good."""
    plant = Oscillator(stiffness=Linear(1.0), input_map=IdealRelay(1.0))
    traj = run(plant, {"r": 0.5, "rdot": 0.5}, 10.0, controller=LinearStateFeedback((0.0, -1.0)))
    assert traj.status == "ok"
    t_stick, r_stick = math.atan(1.0 / 3.0), math.sqrt(2.5) - 1.0
    assert traj.diagnostics["sliding_entries"] >= 1
    assert len(traj.events) < 20
    assert traj.events[0][0] == pytest.approx(t_stick, abs=1e-8)
    moving = traj.t < t_stick
    phase = traj.t[moving] - t_stick
    assert np.max(np.abs(traj["r"][moving] - (-1.0 + math.sqrt(2.5) * np.cos(phase)))) < 1e-8
    stuck = traj.t > t_stick
    r_after = traj["r"][stuck]
    assert np.max(np.abs(r_after - r_after[0])) < 1e-8
    assert np.max(np.abs(r_after - r_stick)) < 1e-8
    assert np.max(np.abs(traj["rdot"][stuck])) < 1e-8
    # the friction holds the spring: f(u) = M alpha = r_s (Filippov's equivalent value)
    np.testing.assert_allclose(traj["f_u"][stuck], r_stick, atol=1e-7)


def test_ideal_relay_input_slides_on_the_linear_surface():
    """r'' = sign(-2 r - 4 r') from (1, 0): at -1 until -2 r - 4 r' = 0, reached at
    t_s = sqrt(6) - 2; then it slides on r' = -r / 2, so r = r_s exp(-(t - t_s) / 2)."""
    plant = Oscillator(stiffness=Linear(0.0), input_map=IdealRelay(1.0))
    traj = run(plant, {"r": 1.0, "rdot": 0.0}, 10.0, controller=LinearStateFeedback((-2.0, -4.0)))
    t_s = math.sqrt(6.0) - 2.0
    r_s = 1.0 - t_s**2 / 2.0
    assert traj.status == "ok"
    assert traj.diagnostics["sliding_entries"] == 1
    assert len(traj.events) == 1
    assert traj.events[0][0] == pytest.approx(t_s, abs=1e-8)
    before, after = traj.t < t_s, traj.t > t_s
    np.testing.assert_allclose(traj["r"][before], 1.0 - traj.t[before] ** 2 / 2.0, atol=1e-8)
    np.testing.assert_allclose(traj["r"][after], r_s * np.exp(-(traj.t[after] - t_s) / 2.0), atol=1e-8)
    np.testing.assert_allclose(traj["u"][after], 0.0, atol=1e-7)


# --------------------------------------------------------------------------------------------
# (e) divergence
# --------------------------------------------------------------------------------------------
def test_divergence_is_reported_and_samples_are_kept():
    scenario = oa.load_scenario("input-relay").variant("relay-M1")
    with pytest.warns(oa.DivergenceWarning, match="relay-M1"):
        traj = oa.simulate(scenario)
    assert traj.status == "diverged"
    assert traj.diverged
    assert 0.0 < traj.t_stop < 10.0
    when = re.search(r"t = ([0-9.eE+-]+)", traj.message)
    assert when is not None and float(when.group(1)) == pytest.approx(traj.t_stop, rel=1e-5)
    signal = re.search(r"(\w+) = -?[0-9.eE+-]+ exceeds", traj.message)
    assert signal is not None and signal.group(1) in traj.data
    assert traj.t[-1] <= traj.t_stop
    assert traj.t_stop - traj.t[-1] <= 0.01 + 1e-9       # kept up to the last sample
    assert np.all(np.isfinite(traj["r"]))
    assert np.all(np.diff(traj.t) > 0)


def test_divergence_bound_of_a_free_unstable_oscillator():
    """r'' = r from (1, 1): r = e^t, leaves |r| <= 100 at t = ln 100."""
    options = SolverOptions(rtol=1e-10, atol=1e-12, divergence_bound=100.0)
    with pytest.warns(oa.DivergenceWarning):
        traj = run(Oscillator(stiffness=Linear(-1.0)), {"r": 1.0, "rdot": 1.0}, 10.0, options=options)
    assert traj.status == "diverged"
    assert traj.t_stop == pytest.approx(math.log(100.0), abs=1e-8)
    assert "r = " in traj.message or "rdot = " in traj.message


# --------------------------------------------------------------------------------------------
# (f) CSV output
# --------------------------------------------------------------------------------------------
def test_to_csv_writes_header_and_rows_and_no_temp_file(tmp_path):
    traj = run(Oscillator(stiffness=Linear(1.0)), {"r": 1.0, "rdot": 0.0}, 2.0,
               controller=LinearStateFeedback((-2.0, -4.0)), output_dt=0.1)
    target = tmp_path / "out.csv"
    assert traj.to_csv(target) == target
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]
    with open(target, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t", "r", "rdot", "r_des", "rdot_des", "x1", "x2", "K1", "K2", "phi", "u", "f_u"]
    assert len(rows) == 1 + len(traj.t)
    table = np.genfromtxt(target, delimiter=",", names=True)
    for column in ("t", "r", "rdot", "u"):                   # written to 12 significant digits
        np.testing.assert_allclose(table[column], traj[column], rtol=1e-11, atol=0.0)
    assert np.all(table["K1"] == -2.0) and np.all(table["K2"] == -4.0) and np.all(table["phi"] == 0.0)


def test_to_csv_overwrites_whole(tmp_path):
    target = tmp_path / "out.csv"
    target.write_text("stale\n" * 1000)
    traj = run(Oscillator(stiffness=Linear(1.0)), {"r": 1.0, "rdot": 0.0}, 0.5, output_dt=0.1)
    traj.to_csv(target)
    lines = target.read_text().splitlines()
    assert lines[0].startswith("t,r,rdot")
    assert len(lines) == 1 + 6
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]


def test_dop853_interpolant_at_one_time_is_scipys_to_rounding():
    """The engine sums DOP853's interpolant at one time itself (reference.dop853_at, five
    times cheaper): it must be scipy's polynomial, to a few units in the last place, at every
    point of a step (a change of scipy's Dop853DenseOutput makes this fail)."""
    from scipy.integrate import DOP853

    from oscadapt.sim.reference import dop853_at

    def field(t, y):
        return np.array([y[1], -y[0] - 0.3 * y[1] ** 3 + np.sin(2 * t), y[0] * y[1], -2.0 * y[3]])

    solver = DOP853(field, 0.0, np.array([1.0, 0.0, 0.5, 1.0]), 10.0, rtol=1e-9, atol=1e-12)
    for _ in range(5):
        solver.step()
        interp = solver.dense_output()
        for q in np.linspace(0.0, 1.0, 101):
            t = float(interp.t_old + q * (interp.t - interp.t_old))
            want = interp(t)
            ulp = 8 * np.finfo(float).eps
            assert np.allclose(dop853_at(interp, t), want, rtol=ulp, atol=ulp * np.abs(want).max())


@pytest.mark.parametrize("method", ["DOP853", "RK45", "RK23"])
def test_a_solver_restarted_in_place_steps_as_a_new_one_bit_for_bit(method):
    """The engine restarts scipy's explicit Runge-Kutta solvers in place at each piece instead
    of making new ones (reference._Integrator): after steps of another field elsewhere, the
    restarted solver must take exactly the steps, dense output and counts of a new solver (a
    change of scipy's solver state makes this fail)."""
    from scipy.integrate import DOP853, RK23, RK45

    from oscadapt.sim.reference import _METHODS, _Integrator, _restarts_exactly

    def reference_restarts(name):
        return _restarts_exactly(_METHODS[name])

    def field(t, y):
        return np.array([y[1], -y[0] - 0.3 * y[1] ** 3 + np.sin(2 * t), y[0] * y[1]])

    def other(t, y):
        return -3.0 * y + 1.0

    opts = SolverOptions(method=method, rtol=1e-8, atol=1e-10, max_step=0.5)
    integrator = _Integrator(opts)
    first = integrator.start(other, 0.0, np.array([2.0, -1.0, 4.0]), 5.0, None)
    for _ in range(4):
        first.step()
    first.dense_output()
    y0 = np.array([1.0, 0.0, 0.5])
    again = integrator.start(field, 1.0, y0.copy(), 7.0, 0.01)
    assert again is first and reference_restarts(method)
    new = {"DOP853": DOP853, "RK45": RK45, "RK23": RK23}[method](
        field, 1.0, y0.copy(), 7.0, rtol=1e-8, atol=1e-10, max_step=0.5, first_step=0.01)
    for _ in range(6):
        assert again.step() == new.step()
        assert (again.t, again.t_old, again.status) == (new.t, new.t_old, new.status)
        assert np.array_equal(again.y, new.y) and np.array_equal(again.f, new.f)
        ts = np.linspace(again.t_old, again.t, 7)
        assert np.array_equal(again.dense_output()(ts), new.dense_output()(ts))
    assert (again.nfev, again.njev, again.nlu) == (new.nfev, new.njev, new.nlu)


def test_a_restart_in_place_that_is_not_exact_makes_new_solvers(monkeypatch):
    """The engine checks once per process that the installed scipy's solver, restarted in
    place, steps as a new one; where it does not (here: a restart that forgets the field at
    the new point), every piece gets a new solver and the run is what new solvers give."""
    from scipy.integrate import DOP853

    from oscadapt.sim import reference

    assert reference._restarts_exactly(DOP853)  # the installed scipy: restarted in place
    schedule = oa.load_scenario("relay-stiffness").schedule()
    want = simulate_reference(schedule)

    def forgetful(solver, t, y, t_bound, first_step):
        solver.t, solver.y, solver.t_bound, solver.h_abs = t, y, t_bound, first_step
        solver.t_old = solver.y_old = solver.h_previous = None
        solver.status = "running"

    monkeypatch.setattr(reference, "_restart_in_place", forgetful)
    reference._restarts_exactly.cache_clear()
    try:
        assert not reference._restarts_exactly(DOP853)
        integrator = reference._Integrator(SolverOptions())
        first = integrator.start(lambda t, y: -y, 0.0, np.ones(2), 1.0, None)
        assert integrator.start(lambda t, y: -y, 0.5, np.ones(2), 1.0, 0.1) is not first
        got = simulate_reference(schedule)
    finally:
        reference._restarts_exactly.cache_clear()
    assert got.diagnostics["events"] == want.diagnostics["events"] > 0
    for key in ("r", "K1", "u"):
        assert np.array_equal(got[key], want[key])


@pytest.mark.parametrize("method", ["Radau", "BDF"])
def test_an_implicit_solver_factoring_directly_steps_as_scipy_bit_for_bit(method):
    """The engine gives scipy's implicit solvers LAPACK's getrf and getrs themselves instead
    of scipy.linalg's lu_factor and lu_solve wrappers (reference._factor_directly): the solver
    must take exactly the steps, dense output and counts of one left as scipy made it, on a
    stiff non-linear field."""
    from oscadapt.sim.reference import _METHODS, _factor_directly, _factors_exactly

    def field(t, y):
        return np.array([y[1], -2e3 * (y[0] + y[0] ** 3) - 60.0 * y[1] + np.cos(3 * t), -50.0 * y[2] + y[0]])

    cls = _METHODS[method]
    assert _factors_exactly(cls)  # the installed scipy
    plain = cls(field, 0.0, np.array([0.5, 0.0, 1.0]), 3.0, rtol=1e-9, atol=1e-11)
    direct = cls(field, 0.0, np.array([0.5, 0.0, 1.0]), 3.0, rtol=1e-9, atol=1e-11)
    _factor_directly(direct)
    assert direct.solve_lu is not plain.solve_lu
    while plain.status == "running":
        assert plain.step() == direct.step()
        assert (plain.t, plain.status) == (direct.t, direct.status)
        assert np.array_equal(plain.y, direct.y)
        ts = np.linspace(plain.t_old, plain.t, 4)
        assert np.array_equal(plain.dense_output()(ts), direct.dense_output()(ts))
    assert plain.status == "finished" and plain.nlu > 10
    assert (plain.nfev, plain.njev, plain.nlu) == (direct.nfev, direct.njev, direct.nlu)


def test_direct_factoring_that_is_not_exact_keeps_scipys(monkeypatch):
    """The engine checks once per process that the direct factorizations step as scipy's own;
    where they do not (here: a solve that rounds its result), the solvers keep scipy.linalg's
    lu_factor and lu_solve, and stick-slip (Radau) runs as before."""
    from scipy.integrate import Radau

    from oscadapt.sim import reference

    schedule = oa.load_scenario("stick-slip").with_overrides({"t_end": 3.0}).schedule()
    want = simulate_reference(schedule)
    exact = reference._factor_directly

    def rounding(solver):
        exact(solver)
        solve = solver.solve_lu
        solver.solve_lu = lambda LU, b: np.round(solve(LU, b), 6)

    monkeypatch.setattr(reference, "_factor_directly", rounding)
    reference._factors_exactly.cache_clear()
    try:
        assert not reference._factors_exactly(Radau)
        integrator = reference._Integrator(SolverOptions(method="Radau"))
        solver = integrator.start(lambda t, y: -y, 0.0, np.ones(2), 1.0, None)
        assert solver.solve_lu.__module__.startswith("scipy")
        got = simulate_reference(schedule)
    finally:
        reference._factors_exactly.cache_clear()
    assert got.diagnostics["nlu"] == want.diagnostics["nlu"] > 0
    for key in ("r", "K1", "eta"):
        assert np.array_equal(got[key], want[key])


@pytest.mark.parametrize("as_log", [False, True])
def test_excursions_are_found_per_slot_in_the_order_of_the_log(as_log):
    """note_excursions: an event that takes a slot back to the mode its previous event left ends
    an excursion; slots interleave; the shortest is the first in the log among equals; a list
    of tuples (the reference engine) and the compiled engine's EventLog give the same."""
    from types import SimpleNamespace

    from oscadapt.sim.trajectory import EventLog, note_excursions

    events = [(0.1, "a", 0, 1), (0.15, "b", 0, 1), (0.2, "a", 1, 0), (0.3, "b", 1, 0),
              (0.35, "a", 0, 1), (0.4, "a", 1, 0), (0.5, "b", 0, -1), (0.55, "b", -1, 0)]
    if as_log:
        names = ("a", "b")
        events = EventLog(np.array([(t, names.index(s), b, a) for t, s, b, a in events], float), names)
    traj = SimpleNamespace(diagnostics={"steps": 10}, t=np.array([0.0, 1.2]), t_stop=1.2, events=events)
    note_excursions(traj)
    # a: 0.1 (ends 0.2), 0.15 (0.35), 0.05 (0.4); b: 0.15 (0.3), 0.05 (0.55); mean step 0.12
    assert traj.diagnostics["short_excursions"] == 3
    assert traj.diagnostics["shortest_excursion"] == pytest.approx(0.05)
    assert traj.diagnostics["shortest_excursion_at"] == (0.4 if 0.4 - 0.35 <= 0.55 - 0.5 else 0.55)
