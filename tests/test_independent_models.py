"""Both engines against closed loops written by hand from the mathematics.

For four loop families (the hardening spring, a relay with hysteresis at the input, stick-slip
friction and Theorem 1 on a MIMO state-space plant) the right-hand side of the closed loop is
written here in plain numpy, straight from the equations of Hong & Bernstein (2001): nothing of
oscadapt's wiring, parts' declared methods or ``oscadapt.sim`` is called; only the parameter
values are read from the loaded scenario's data. The hand model is integrated with scipy's
``solve_ivp`` (DOP853, rtol = atol = 1e-12), switching elements with terminal ``events`` and a
restart at each switch, and compared at the output samples with ``oscadapt.simulate`` on both
engines, run at rtol = atol = 1e-12 too.

Each state is compared with a tolerance ``TOL * max(1, max |signal|)`` (the scale of the signal
over the run), ``TOL`` per family chosen about ten times above the largest difference measured
(the measured values are in each test's docstring). A change of the engines' model (a sign in an
update law, a switching direction, a coefficient) moves the trajectories by far more.
"""

from __future__ import annotations

import functools
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import oscadapt as oa

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
ENGINES = ("reference", "fast")
#: The engines' tolerances: tight, so that differences measure the engines, not the tolerance.
TIGHT = {"solver.rtol": 1e-12, "solver.atol": 1e-12}
#: The hand models' tolerances (solve_ivp, DOP853).
HAND_RTOL = HAND_ATOL = 1e-12


# --------------------------------------------------------------------------------------------
# helpers: a hybrid integrator and the comparison
# --------------------------------------------------------------------------------------------
def integrate_hybrid(rhs, guards, switch, t0, t1, y0, mode, max_switches=100_000):
    """Integrate ``y' = rhs(t, y, mode)`` on [t0, t1], restarting at every switch.

    ``guards(mode)`` lists the (function of (t, y), crossing direction) that leave ``mode``;
    ``switch(mode, k, t, y)`` is the mode entered when guard ``k`` fires. Returns the pieces
    (t_start, t_end, dense output, mode) and the switches (time, mode before, mode after).
    """
    pieces, switches = [], []
    y = np.asarray(y0, dtype=float)
    while True:
        events = []
        for fn, direction in guards(mode):
            event = (lambda t, yy, *_, fn=fn: fn(t, yy))
            event.terminal, event.direction = True, direction
            events.append(event)
        sol = solve_ivp(rhs, (t0, t1), y, method="DOP853", rtol=HAND_RTOL, atol=HAND_ATOL,
                        events=events or None, dense_output=True, args=(mode,))
        assert sol.success, sol.message
        pieces.append((t0, float(sol.t[-1]), sol.sol, mode))
        if sol.status == 0:
            return pieces, switches
        k = next(i for i, te in enumerate(sol.t_events) if te.size)
        t0, y = float(sol.t_events[k][-1]), sol.y_events[k][-1].copy()
        new = switch(mode, k, t0, y)
        switches.append((t0, mode, new))
        mode = new
        assert len(switches) <= max_switches, "the hand model switches without end"


def sample(pieces, t):
    """(the states at the times ``t``, shape (n, len(t)); the mode in force at each time)."""
    starts = np.array([p[0] for p in pieces])
    idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(pieces) - 1)
    out = np.empty((pieces[0][2](pieces[0][0]).size, t.size))
    for i in np.unique(idx):
        out[:, idx == i] = pieces[i][2](t[idx == i])
    return out, [pieces[i][3] for i in idx]


def simulate(scenario, engine):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", oa.DivergenceWarning)
        traj = oa.simulate(scenario, engine=engine)
    assert traj.status == "ok", traj.message
    return traj


def assert_agrees(traj, expected: dict, tol: float, family: str, mask=None):
    """Each signal of ``traj`` within ``tol * max(1, max |expected|)`` of the hand model."""
    for name, want in expected.items():
        got = traj[name] if mask is None else traj[name][mask]
        want = want if mask is None else want[mask]
        scale = max(1.0, float(np.max(np.abs(want))))
        diff = float(np.max(np.abs(got - want)))
        assert diff <= tol * scale, (
            f"{family}: {name} differs from the hand model by {diff:.3g}, more than "
            f"{tol:g} * {scale:.3g} (tolerance {tol:g} relative to max(1, max |{name}|))")


def away_from(t, switch_times, gap=1e-6):
    """The samples farther than ``gap`` from every switch (where a mode is unambiguous)."""
    s = np.concatenate([[-np.inf], np.sort(np.asarray(switch_times, dtype=float)), [np.inf]])
    k = np.searchsorted(s, t)
    return np.minimum(t - s[k - 1], s[k] - t) > gap


# --------------------------------------------------------------------------------------------
# 1. the hardening spring (Fig. 1)
# --------------------------------------------------------------------------------------------
#: Measured max |engine - hand| / max(1, scale): 4e-11 (rdot, both engines).
TOL_HARDENING = 1e-9
HARDENING = oa.load_scenario("hardening-spring").with_overrides(TIGHT)


@functools.lru_cache(maxsize=None)
def hardening_by_hand():
    """m r'' + c r' + k1 r + k3 r^3 = b u, u = K1 x1 + K2 x2 + phi, x = [r - r_des, r'],
    s = sign(b) (p x1 + x2), K_i' = -lambda_i s x_i, phi' = -lambda3 s (eqs. (22)-(24));
    at the event k3 and r_des take their new values (the states are continuous)."""
    d = HARDENING.data
    plant, ctrl = d["plant"], d["controller"]
    b, mass = plant["b"], plant.get("mass", 1.0)
    c, k1 = plant["damping"]["c"], plant["stiffness"]["k1"]
    p, l1, l2, l3 = ctrl["p"], ctrl["lambda1"], ctrl["lambda2"], ctrl["lambda3"]
    sign_b = float(ctrl.get("sign_b", 1))

    def rhs(t, y, mode):
        k3, r_des = mode
        r, rdot, K1, K2, phi = y
        x1, x2 = r - r_des, rdot
        u = K1 * x1 + K2 * x2 + phi
        s = sign_b * (p * x1 + x2)
        return [rdot, (b * u - c * rdot - k1 * r - k3 * r ** 3) / mass, -l1 * s * x1, -l2 * s * x2, -l3 * s]

    (event,) = d["events"]
    y0 = [d["initial"]["r"], d["initial"]["rdot"], 0.0, 0.0, 0.0]
    before, _ = integrate_hybrid(rhs, lambda m: [], None, 0.0, event["t"], y0,
                                 (plant["stiffness"]["k3"], d["command"]["value"]))
    after, _ = integrate_hybrid(rhs, lambda m: [], None, event["t"], d["t_end"], before[-1][2](event["t"]),
                                (event["set"]["plant.stiffness.k3"], event["set"]["command.value"]))
    return before + after


@pytest.mark.parametrize("engine", ENGINES)
def test_hardening_spring_agrees_with_the_hand_model(engine):
    """The adaptive loop of Fig. 1 (k3 and r_des step at t = 20) on ``engine`` against the hand
    model: r, r', K1, K2, phi and u within 1e-9 relative to max(1, scale) (measured 4e-11)."""
    traj = simulate(HARDENING, engine)
    Y, modes = sample(hardening_by_hand(), traj.t)
    r_des = np.array([m[1] for m in modes])
    u = Y[2] * (Y[0] - r_des) + Y[3] * Y[1] + Y[4]
    # adaptation really happens: phi balances the static force (k1 r + k3 r^3) / b = 37 at the end
    assert np.max(np.abs(Y[2])) > 0.1 and np.max(np.abs(Y[3])) > 0.1 and Y[4][-1] > 30.0
    assert_agrees(traj, {"r": Y[0], "rdot": Y[1], "K1": Y[2], "K2": Y[3], "phi": Y[4], "u": u},
                  TOL_HARDENING, f"hardening-spring ({engine})")


# --------------------------------------------------------------------------------------------
# 2. the relay with hysteresis at the input (Fig. 14)
# --------------------------------------------------------------------------------------------
#: Measured over t in [0, 10] (2068 switches): max |engine - hand| / max(1, scale) 6.4e-9
#: (u and r', where the relay's jumps of b M meet switch times 2e-9 apart), both engines.
TOL_RELAY = 5e-8
TOL_RELAY_SWITCH = 2e-8
#: Shortened from 30: the chattering from t ~ 2 on (a switch every few ms) accumulates the
#: difference in the switch times (7e-9 at t = 30); 10 s keeps 2000 switches.
RELAY = oa.load_scenario("input-relay").with_overrides({**TIGHT, "t_end": 10.0})


@functools.lru_cache(maxsize=None)
def relay_by_hand():
    """r'' + c r' + k r = b f(u), f the relay: +M once u rises above +delta, -M once it falls
    below -delta, else its last value (+M at u(0) = 0); the adaptive law of the hardening spring."""
    d = RELAY.data
    plant, ctrl = d["plant"], d["controller"]
    b, mass = plant["b"], plant.get("mass", 1.0)
    c, k = plant["damping"]["c"], plant["stiffness"]["k"]
    M, delta = plant["input"]["M"], plant["input"]["delta"]
    p, l1, l2, l3 = ctrl["p"], ctrl["lambda1"], ctrl["lambda2"], ctrl["lambda3"]
    sign_b = float(ctrl.get("sign_b", 1))
    r_des = d["command"]["value"]

    def control(y):
        return y[2] * (y[0] - r_des) + y[3] * y[1] + y[4]

    def rhs(t, y, mode):
        r, rdot, K1, K2, phi = y
        x1, x2 = r - r_des, rdot
        s = sign_b * (p * x1 + x2)
        return [rdot, (b * M * mode - c * rdot - k * r) / mass, -l1 * s * x1, -l2 * s * x2, -l3 * s]

    def guards(mode):
        if mode > 0:
            return [(lambda t, y: control(y) + delta, -1)]
        return [(lambda t, y: control(y) - delta, +1)]

    y0 = np.array([d["initial"]["r"], d["initial"]["rdot"], 0.0, 0.0, 0.0])
    u0 = control(y0)
    mode0 = 1 if u0 > delta else -1 if u0 < -delta else (1 if u0 >= 0 else -1)
    pieces, switches = integrate_hybrid(rhs, guards, lambda m, k, t, y: -m, 0.0, d["t_end"], y0, mode0)
    return pieces, switches, control, M


@pytest.mark.parametrize("engine", ENGINES)
def test_input_relay_agrees_with_the_hand_model(engine):
    """The adaptive loop of Fig. 14 (t_end 10) on ``engine`` against the hand model: the same
    switches (count, order, times within 2e-8; measured 2e-9), r, r', K1, K2, phi, u within 5e-8
    relative to max(1, scale) (measured 6.4e-9), f_u = +-M away from the switches."""
    pieces, switches, control, M = relay_by_hand()
    traj = simulate(RELAY, engine)
    Y, modes = sample(pieces, traj.t)
    assert len(switches) > 1000 and np.max(np.abs(Y[3])) > 10.0  # it chatters, and adapts
    assert len(traj.events) == len(switches), (
        f"input-relay ({engine}): {len(traj.events)} switches, the hand model {len(switches)}")
    times = np.array([e[0] for e in traj.events])
    want = np.array([s[0] for s in switches])
    assert [(e[2], e[3]) for e in traj.events] == [(s[1], s[2]) for s in switches]
    assert {e[1] for e in traj.events} == {"input"}
    assert np.max(np.abs(times - want)) <= TOL_RELAY_SWITCH, (
        f"input-relay ({engine}): switch times differ by {np.max(np.abs(times - want)):.3g}, "
        f"more than {TOL_RELAY_SWITCH:g}")
    u = np.array([control(Y[:, i]) for i in range(traj.t.size)])
    assert_agrees(traj, {"r": Y[0], "rdot": Y[1], "K1": Y[2], "K2": Y[3], "phi": Y[4], "u": u},
                  TOL_RELAY, f"input-relay ({engine})")
    keep = away_from(traj.t, want)
    assert_agrees(traj, {"f_u": M * np.array(modes, dtype=float)}, 0.0, f"input-relay ({engine})", keep)


# --------------------------------------------------------------------------------------------
# 3. stick-slip friction (Fig. 12)
# --------------------------------------------------------------------------------------------
#: Measured max |engine - hand| / max(1, scale): 1.2e-9 (kappa; DOP853 and Radau/Rodas4 alike);
#: switch times 7e-11.
TOL_STICK = 1e-8
TOL_STICK_SWITCH = 1e-9
#: Switches are compared before this time: after it kappa ~ 1e-10 and eta' ~ 2e-10 are at the
#: integration noise (kappa even dips below 0 by ~1e-10), and the hand model's eta' crosses zero at
#: that level (16 times in [7.6, 10], some 2e-14 s apart) where the engines log none; the sgn
#: term kappa a0 sgn(eta') then weighs ~1e-10 and the states agree all the same.
T_RESOLVED = 5.0


def stick_slip_scenario(method):
    return oa.load_scenario("stick-slip").with_overrides({**TIGHT, "solver.method": method})


@functools.lru_cache(maxsize=None)
def stick_slip_by_hand():
    """Eqs. (34)-(42): m r'' = u - F_f, F_f = (1 - kappa) sat_(a0 + a1)(ks eta + ds eta')
    + kappa (a0 sgn(eta') + a2 eta'), eta' = (1 - kappa) r' - kappa eta / tau_r,
    tau_k kappa' = 1 - kappa - exp(-(eta'/v_s)^2), with the adaptive law of the hardening spring
    (x = [r - r_des, r']). The saturation (modes -1, 0, +1) and the sign (modes -1, +1) switch by
    events; a switch of the sign followed at once by its return would be a Filippov slide, which
    this model does not write (the test checks none happens before T_RESOLVED)."""
    d = stick_slip_scenario("DOP853").data
    P, ctrl = d["plant"], d["controller"]
    m, a0, a1, a2 = P["m"], P["a0"], P["a1"], P["a2"]
    tau_k, tau_r, ks, ds, v_s = P["tau_k"], P["tau_r"], P["ks"], P["ds"], P["v_s"]
    limit = a0 + a1
    p, l1, l2, l3 = ctrl["p"], ctrl["lambda1"], ctrl["lambda2"], ctrl["lambda3"]
    sign_b = float(ctrl.get("sign_b", 1))
    r_des = d["command"]["value"]

    def eta_rate(y):
        return (1.0 - y[3]) * y[1] - y[3] * y[2] / tau_r

    def bristle(y):
        return ks * y[2] + ds * eta_rate(y)

    def friction(y, mode):
        sat, sgn = mode
        ed = eta_rate(y)
        f_s = bristle(y) if sat == 0 else sat * limit
        return (1.0 - y[3]) * f_s + y[3] * (a0 * sgn + a2 * ed)

    def control(y):
        return y[4] * (y[0] - r_des) + y[5] * y[1] + y[6]

    def rhs(t, y, mode):
        r, rdot, eta, kappa, K1, K2, phi = y
        x1, x2 = r - r_des, rdot
        s = sign_b * (p * x1 + x2)
        ed = eta_rate(y)
        return [rdot, (control(y) - friction(y, mode)) / m, ed,
                (1.0 - kappa - math.exp(-(ed / v_s) ** 2)) / tau_k,
                -l1 * s * x1, -l2 * s * x2, -l3 * s]

    def guards(mode):
        sat, sgn = mode
        out = []
        if sat >= 0:  # leaving +limit downwards, or the linear band upwards
            out.append((lambda t, y: bristle(y) - limit, -1 if sat > 0 else +1))
        if sat <= 0:
            out.append((lambda t, y: bristle(y) + limit, +1 if sat < 0 else -1))
        out.append((lambda t, y: eta_rate(y), -sgn))
        return out

    def switch(mode, k, t, y):
        sat, sgn = mode
        which = ([+1] if sat >= 0 else []) + ([-1] if sat <= 0 else []) + [None]
        if which[k] is None:
            return (sat, -sgn)
        return (0 if sat != 0 else which[k], sgn)

    y0 = np.array([d["initial"]["r"], d["initial"]["rdot"], 0.0, 0.0, 0.0, 0.0, 0.0])
    v0, e0 = bristle(y0), eta_rate(y0)
    mode0 = (1 if v0 >= limit else -1 if v0 <= -limit else 0, 1 if e0 >= 0 else -1)
    pieces, switches = integrate_hybrid(rhs, guards, switch, 0.0, d["t_end"], y0, mode0)
    return pieces, switches, control, friction


def _slot_log(switches):
    """The hand model's switches as the engines log them: (slot, mode before, mode after)."""
    out = []
    for _, before, after in switches:
        if before[0] != after[0]:
            out.append(("stick", before[0], after[0]))
        else:
            out.append(("slip_sign", before[1], after[1]))
    return out


@pytest.mark.parametrize("method", ["DOP853", "Radau"])
@pytest.mark.parametrize("engine", ENGINES)
def test_stick_slip_agrees_with_the_hand_model(engine, method):
    """The adaptive loop of Fig. 12 (full 10 s) on ``engine`` with ``method`` (Radau is the
    scenario's; the fast engine runs Rodas4 for it) against the hand model: r, r', eta, kappa,
    K1, K2, phi, u within 1e-8 relative to max(1, scale) (measured 1.2e-9), F_f away from the
    switches (measured 8e-10); the 12 switches before T_RESOLVED in order, times within 1e-9
    (measured 7e-11).

    No Filippov slide is entered by the engines (``sliding_entries`` 0) nor needed by the hand
    model before T_RESOLVED: the saturation passes through its linear band in microseconds and
    the bar comes to rest with kappa -> 0, where sgn(eta') no longer matters."""
    pieces, switches, control, friction = stick_slip_by_hand()
    traj = simulate(stick_slip_scenario(method), engine)
    Y, modes = sample(pieces, traj.t)
    early = [s for s in switches if s[0] < T_RESOLVED]
    gaps = np.diff([s[0] for s in early])
    assert len(early) >= 12 and np.min(gaps) > 1e-6, "the hand model would slide: it has no Filippov mode"
    assert np.max(Y[3]) > 0.5 and np.max(np.abs(Y[4])) > 100.0  # it slips, and adapts
    assert traj.diagnostics["sliding_entries"] == 0
    logged = [e for e in traj.events if e[0] < T_RESOLVED]
    assert [e[1:] for e in logged] == _slot_log(early), (
        f"stick-slip ({engine}, {method}): the switches differ from the hand model's")
    dt = np.max(np.abs(np.array([e[0] for e in logged]) - [s[0] for s in early]))
    assert dt <= TOL_STICK_SWITCH, (
        f"stick-slip ({engine}, {method}): switch times differ by {dt:.3g}, more than {TOL_STICK_SWITCH:g}")
    u = np.array([control(Y[:, i]) for i in range(traj.t.size)])
    names = ("r", "rdot", "eta", "kappa", "K1", "K2", "phi")
    assert_agrees(traj, {**dict(zip(names, Y)), "u": u}, TOL_STICK, f"stick-slip ({engine}, {method})")
    ff = np.array([friction(Y[:, i], modes[i]) for i in range(traj.t.size)])
    keep = away_from(traj.t, [s[0] for s in early]) & (traj.t < T_RESOLVED)
    assert_agrees(traj, {"F_f": ff}, TOL_STICK, f"stick-slip ({engine}, {method})", keep)


# --------------------------------------------------------------------------------------------
# 4. Theorem 1 on a MIMO plant (examples/mimo-theorem1.toml)
# --------------------------------------------------------------------------------------------
#: Measured max |engine - hand| / max(1, scale): 3e-15 (both engines: the same DOP853 steps).
TOL_THEOREM1 = 1e-9
MIMO = oa.load_scenario(str(EXAMPLES / "mimo-theorem1.toml")).with_overrides(TIGHT)


@functools.lru_cache(maxsize=None)
def theorem1_by_hand():
    """x' = A x + B u + d, y = C x, z = E x, u = K y + phi, K' = -Gamma M z y^T Lambda,
    phi' = -lambda M z (Theorem 1), K and phi from 0."""
    d = MIMO.data
    plant, ctrl = d["plant"], d["controller"]
    A, B, C, E, dist = (np.array(plant[k], dtype=float) for k in ("A", "B", "C", "E", "d"))
    M, G, L = (np.array(ctrl[k], dtype=float) for k in ("M", "Gamma", "Lambda"))
    lam = float(ctrl["lambda"])
    n, nu, ny = A.shape[0], B.shape[1], C.shape[0]

    def rhs(t, w, mode):
        x, K, phi = w[:n], w[n:n + nu * ny].reshape(nu, ny), w[n + nu * ny:]
        y, Mz = C @ x, M @ (E @ x)
        u = K @ y + phi
        return np.concatenate([A @ x + B @ u + dist, (-np.outer(G @ Mz, L @ y)).ravel(), -lam * Mz])

    w0 = np.concatenate([np.asarray(d["initial"]["x"], dtype=float), np.zeros(nu * ny + nu)])
    pieces, _ = integrate_hybrid(rhs, lambda m: [], None, 0.0, d["t_end"], w0, None)
    names = ([f"x{i + 1}" for i in range(n)] + [f"K{i + 1}_{j + 1}" for i in range(nu) for j in range(ny)]
             + [f"phi{i + 1}" for i in range(nu)])
    return pieces, names, (C, n, nu, ny)


@pytest.mark.parametrize("engine", ENGINES)
def test_theorem1_mimo_agrees_with_the_hand_model(engine):
    """The two-input output-feedback example on ``engine`` against the hand model: x, K, phi,
    y = C x and u within 1e-9 relative to max(1, scale) (measured 3e-15)."""
    pieces, names, (C, n, nu, ny) = theorem1_by_hand()
    traj = simulate(MIMO, engine)
    W, _ = sample(pieces, traj.t)
    x, K, phi = W[:n], W[n:n + nu * ny], W[n + nu * ny:]
    y = C @ x
    u = np.einsum("ijt,jt->it", K.reshape(nu, ny, -1), y) + phi
    # adaptation really happens: the gains move and phi rejects the matched disturbance (-d)
    assert np.min(np.max(np.abs(K), axis=1)) > 0.5
    assert np.allclose(phi[:, -1], -np.asarray(MIMO.data["plant"]["d"])[:nu], atol=1e-6)
    expected = dict(zip(names, W))
    expected.update({f"y{i + 1}": y[i] for i in range(ny)})
    expected.update({f"u{i + 1}": u[i] for i in range(nu)})
    assert_agrees(traj, expected, TOL_THEOREM1, f"mimo-theorem1 ({engine})")
