"""python-control interop: the exported controller, interconnected with a plant and simulated by
python-control, reproduces oscadapt's own simulation of the same loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

control = pytest.importorskip("control")

import oscadapt as oa  # noqa: E402
from oscadapt.control import AdaptiveStateFeedback, theorem1  # noqa: E402
from oscadapt.control.interop import to_control  # noqa: E402
from oscadapt.scenarios import Scenario  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TOL = dict(rtol=1e-10, atol=1e-12)
AGREE = 1e-7        # measured about 2.5e-10 on both loops below


def linear_plant_sys(A, B, C, E, d, name="plant"):
    n, nu, ny, nz = A.shape[0], B.shape[1], C.shape[0], E.shape[0]
    return control.nlsys(lambda t, x, u, p: A @ x + B @ u + d,
                         lambda t, x, u, p: np.concatenate([C @ x, E @ x]),
                         inputs=[f"u[{i}]" for i in range(nu)],
                         outputs=[f"y[{i}]" for i in range(ny)] + [f"z[{i}]" for i in range(nz)],
                         states=[f"x{i + 1}" for i in range(n)], name=name)


def respond(system, t, x0):
    return control.input_output_response(system, t, 0, x0, solve_ivp_method="DOP853", solve_ivp_kwargs=TOL)


def test_exported_controller_signals_and_law():
    ctrl = theorem1([[1.0, 0.0, 2.0], [0.0, 1.0, -1.0]], [[2.0, 0.0], [0.0, 3.0]], [[2.0, 0.5], [0.5, 1.0]], 4.0)
    sys_ = to_control(ctrl, name="ctl")
    assert sys_.name == "ctl"
    assert sys_.input_labels == ["y[0]", "y[1]", "z[0]", "z[1]", "z[2]"]
    assert sys_.output_labels == ["u[0]", "u[1]"]
    assert sys_.state_labels == ["K1_1", "K1_2", "K2_1", "K2_2", "phi1", "phi2"]
    rng = np.random.default_rng(1)
    c, inp = rng.normal(size=6), rng.normal(size=5)
    np.testing.assert_allclose(sys_.dynamics(0.0, c, inp), ctrl.derivative(inp[:2], inp[2:], c), rtol=1e-14)
    np.testing.assert_allclose(sys_.output(0.0, c, inp), ctrl.control(inp[:2], c), rtol=1e-14)
    single = to_control(AdaptiveStateFeedback.second_order(1.0, 2.0, 3.0, 4.0, lambda12=0.5, sign_b=-1))
    assert single.name == "adaptive"
    assert single.input_labels == ["y[0]", "y[1]", "z[0]", "z[1]"]
    assert single.output_labels == ["u[0]"]
    assert single.state_labels == ["K1", "K2", "phi"]


def test_mimo_example_matches_python_control():
    sc = oa.load_scenario(EXAMPLES / "mimo-theorem1.toml")
    sched0 = sc.schedule()
    loop = sched0.segments[0].loop
    pl = loop.plant
    sched = oa.Schedule((oa.Segment(0.0, sc.t_end, loop),), initial=sched0.initial, output_dt=0.01,
                        options=oa.SolverOptions(**TOL))
    traj = oa.simulate_reference(sched)
    assert traj.status == "ok"

    plant = linear_plant_sys(pl.A, pl.B, pl.C, pl.E, pl.d)
    ctrl = to_control(loop.controller)
    ny, nu = pl.C.shape[0], pl.B.shape[1]
    closed = control.interconnect([plant, ctrl], inplist=[], outlist=[f"y[{i}]" for i in range(ny)]
                                  + [f"u[{i}]" for i in range(nu)])
    assert closed.ninputs == 0 and closed.nstates == len(loop.state_names)
    assert closed.state_labels == [f"plant_x{i + 1}" for i in range(3)] + [f"adaptive_{s}" for s in loop.controller.state_names]
    resp = respond(closed, traj.t, sched.y0())
    np.testing.assert_array_equal(resp.time, traj.t)
    worst = 0.0
    for i, name in enumerate(loop.state_names):
        err = np.max(np.abs(resp.states[i] - traj[name]))
        assert err < AGREE, (name, err)
        worst = max(worst, err)
    for i in range(ny):
        assert np.max(np.abs(resp.outputs[i] - traj[f"y{i + 1}"])) < AGREE
    for i in range(nu):
        assert np.max(np.abs(resp.outputs[ny + i] - traj[f"u{i + 1}"])) < AGREE
    # the comparison is not vacuous: the run moves, and regulates
    assert np.ptp(traj["K1_1"]) > 0.1 and np.ptp(traj["phi1"]) > 0.1
    assert abs(traj["y1"][-1]) < 1e-3


def test_second_order_controller_on_a_linear_oscillator_matches_python_control():
    """The paper's controller (19)-(21) through to_theorem1, against oscadapt's oscillator engine."""
    m, c, k, b, r_des = 1.5, 0.3, -1.0, -2.0, 0.7      # unstable spring, negative b
    data = {"id": "linear-oscillator", "title": "linear oscillator", "t_end": 20.0,
            "plant": {"kind": "oscillator", "b": b, "mass": m, "damping": {"kind": "linear", "c": c},
                      "stiffness": {"kind": "linear", "k": k}},
            "command": {"kind": "constant", "value": r_des},
            "controller": {"kind": "adaptive", "p": 1.0, "lambda1": 2.0, "lambda2": 3.0, "lambda12": 0.5,
                           "lambda3": 4.0, "sign_b": -1},
            "initial": {"r": -0.5, "rdot": 0.2, "K1": 0.3, "K2": -0.1, "phi": 0.2},
            "solver": dict(TOL)}
    sc = Scenario(data)
    traj = oa.simulate(sc)
    assert traj.status == "ok"
    adaptive = sc.schedule().segments[0].loop.controller
    assert isinstance(adaptive, AdaptiveStateFeedback)

    plant = control.nlsys(lambda t, x, u, p: np.array([x[1], (b * u[0] - c * x[1] - k * x[0]) / m]),
                          lambda t, x, u, p: np.array([x[0] - r_des, x[1], x[0] - r_des, x[1]]),
                          inputs=["u[0]"], outputs=["y[0]", "y[1]", "z[0]", "z[1]"], states=["r", "rdot"],
                          name="plant")
    closed = control.interconnect([plant, to_control(adaptive, name="ctl")], inplist=[],
                                  outlist=["y[0]", "y[1]", "u[0]"])
    assert closed.state_labels == ["plant_r", "plant_rdot", "ctl_K1", "ctl_K2", "ctl_phi"]
    resp = respond(closed, traj.t, sc.schedule().y0())
    for i, name in enumerate(["r", "rdot", "K1", "K2", "phi"]):
        assert np.max(np.abs(resp.states[i] - traj[name])) < AGREE, name
    assert np.max(np.abs(resp.outputs[0] - traj["x1"])) < AGREE
    assert np.max(np.abs(resp.outputs[2] - traj["u"])) < AGREE
    # phi -> the static input k r_des / b, r -> r_des
    assert traj["phi"][-1] == pytest.approx(k * r_des / b, abs=1e-4)
    assert abs(traj["x1"][-1]) < 1e-4

