"""Sampled-data controllers inside the closed loop (``[controller] sample_period``): the sample
instants are time events of the schedule, the plant between them is integrated as always.

The engine's run is checked against an independent simulation of the same sampled loop: the
discrete controller of :mod:`oscadapt.digital` stepped by hand at each instant, and between
instants the hardening-spring plant written out here in numpy, integrated by ``solve_ivp`` at
rtol 1e-12 with u held.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import oscadapt as oa
from oscadapt.sim.sampling import APPLY, SAMPLE, Sampling, cut_at_samples

TIGHT = {"solver.rtol": 1e-12, "solver.atol": 1e-14}
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _scenario(**controller):
    sets = {f"controller.{k}": v for k, v in controller.items()}
    return oa.load_scenario("hardening-spring").with_overrides({"t_end": 3.0, "events": [], **TIGHT, **sets})


def _by_hand(sc, Ts, delay=0.0, quantization=None, method="exact"):
    """r(t_k), r'(t_k) and u_k of the sampled hardening-spring loop, simulated independently:
    m r'' + c r' + k1 r + k3 r^3 = b u with u held between instants (u_{k-1} until t_k + delay)."""
    plant = sc.data["plant"]
    b, c = plant["b"], plant["damping"]["c"]
    k1, k3 = plant["stiffness"]["k1"], plant["stiffness"]["k3"]
    r_des = sc.data["command"]["value"]
    ctrl = oa.digital.discretize(sc, Ts, method, delay=delay, quantization=quantization)

    def rhs(t, x, u):
        return [x[1], b * u - c * x[1] - k1 * x[0] - k3 * x[0] ** 3]

    x = np.array([sc.data["initial"]["r"], sc.data["initial"].get("rdot", 0.0)])
    n = round(sc.data["t_end"] / Ts)
    rows, u_old = [], 0.0
    for k in range(n):
        t = k * Ts
        u = ctrl.step(np.array([x[0] - r_des, x[1]]))
        rows.append((t, x[0], x[1], u))
        pieces = [(t, t + delay, u_old), (t + delay, (k + 1) * Ts, u)] if delay else [(t, (k + 1) * Ts, u)]
        for a, e, held in pieces:
            if e > a:
                x = solve_ivp(rhs, (a, e), x, args=(held,), method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
        u_old = u
    rows.append((n * Ts, x[0], x[1], math.nan))
    return np.array(rows)


def _engine_at(traj, times, column):
    return np.interp(times, traj.t, traj[column])


@pytest.mark.parametrize("settings", [
    {"sample_period": 0.05},
    {"sample_period": 0.05, "sample_method": "euler"},
    {"sample_period": 0.02, "delay": 0.008},
    {"sample_period": 0.02, "delay": 0.02},
    {"sample_period": 0.05, "quantization": {"bits": 8, "range": 2.0}},
], ids=["exact", "euler", "delay", "delay=Ts", "adc"])
def test_a_sampled_loop_agrees_with_the_controller_stepped_by_hand(settings):
    sc = _scenario(**settings).with_overrides({"output_dt": settings["sample_period"]})
    traj = oa.simulate(sc)
    assert traj.status == "ok"
    Ts = settings["sample_period"]
    ref = _by_hand(sc, Ts, settings.get("delay", 0.0), settings.get("quantization"),
                   settings.get("sample_method", "exact"))
    assert traj.diagnostics["samples"] == len(ref) - 1
    times = ref[:, 0]
    np.testing.assert_allclose(traj.t, times, atol=1e-12)   # the output grid is the instants here
    np.testing.assert_allclose(traj["r"], ref[:, 1], atol=1e-9)
    np.testing.assert_allclose(traj["rdot"], ref[:, 2], atol=1e-9)
    if not settings.get("delay"):  # the held u of each interval, sampled at its start
        np.testing.assert_allclose(traj["u"][:-1], ref[:-1, 3], atol=1e-9)


def test_the_sampled_loop_converges_like_the_continuous_one_at_a_small_period():
    cont = oa.simulate(oa.load_scenario("hardening-spring"))
    sampled = oa.simulate(oa.load_scenario("hardening-spring").with_overrides({"controller.sample_period": 0.005}))
    assert sampled.status == "ok"
    assert abs(sampled["r"][-1] - 3.0) < 1e-3 and abs(cont["r"][-1] - 3.0) < 1e-3
    assert abs(sampled["K1"][-1] - cont["K1"][-1]) < 0.2


def test_between_instants_u_and_the_gains_are_held_and_a_delayed_u_arrives_late():
    sc = _scenario(sample_period=0.05, delay=0.02).with_overrides({"output_dt": 0.005})
    traj = oa.simulate(sc)
    assert traj.status == "ok"
    t = traj.t
    for k in range(1, 20):
        inside = (t > k * 0.05 + 0.02 + 1e-9) & (t < (k + 1) * 0.05 + 0.02 - 1e-9)
        assert np.ptp(traj["u"][inside]) == 0.0          # held from t_k + delay to t_k+1 + delay
        gains = (t > k * 0.05 + 1e-9) & (t < (k + 1) * 0.05 - 1e-9)
        assert np.ptp(traj["K1"][gains]) == 0.0          # the states change only at instants
    before = t < 0.02 - 1e-9
    assert np.all(traj["u"][before] == 0.0)             # nothing has arrived yet


def test_a_hybrid_element_between_instants_switches_where_it_should():
    """backlash-stiffness sampled: the backlash on r (an element with memory) switches between
    instants, located as in the continuous loop; both engines agree (below)."""
    sc = oa.load_scenario("backlash-stiffness").with_overrides({"controller.sample_period": 0.01, "t_end": 20.0})
    traj = oa.simulate(sc)
    assert traj.status == "ok" and traj.diagnostics["samples"] == 2000 and traj.diagnostics["events"] > 0
    switch_times = np.array([e[0] for e in traj.events])
    assert np.all(np.abs(switch_times / 0.01 - np.round(switch_times / 0.01)) > 1e-9)  # inside intervals


def test_a_relay_with_hysteresis_on_the_held_u_switches_at_the_instants():
    """input-relay sampled: between instants u is constant, so the relay's output is too; at
    each instant the relay takes the new u (switching when it jumps past its band). Simulated
    independently: the discrete controller stepped by hand, the relay's state updated from u at
    each instant, the linear plant r'' + c r' + k r = b w integrated by solve_ivp between."""
    from oscadapt.nonlinear import HysteresisRelay

    sc = oa.load_scenario("input-relay").with_overrides({"t_end": 3.0, "output_dt": 0.01, **TIGHT,
                                                         "controller.sample_period": 0.01})
    traj = oa.simulate(sc)
    assert traj.status == "ok"
    plant = sc.data["plant"]
    b, c, k = plant["b"], plant["damping"]["c"], plant["stiffness"]["k"]
    M, delta = plant["input"]["M"], plant["input"]["delta"]
    ctrl = oa.digital.discretize(sc, 0.01)
    x = np.array([sc.data["initial"]["r"], sc.data["initial"]["rdot"]])
    rows, w = [], None
    for n in range(300):
        u = ctrl.step(x.copy())
        if w is None:
            w = M * HysteresisRelay(M=M, delta=delta).initial_state(u, 0.0)[0]
        w = M if u > delta else (-M if u < -delta else w)
        rows.append((x[0], x[1], u, w))
        x = solve_ivp(lambda t, z: [z[1], b * w - c * z[1] - k * z[0]], (n * 0.01, (n + 1) * 0.01), x,
                      method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
    ref = np.array(rows)
    np.testing.assert_allclose(traj["r"][:300], ref[:, 0], atol=1e-9)
    np.testing.assert_allclose(traj["u"][:300], ref[:, 2], atol=1e-8 * np.abs(ref[:, 2]).max())
    np.testing.assert_array_equal(traj["f_u"][:300], ref[:, 3])
    times = np.array([e[0] for e in traj.events])
    assert times.size >= 5 and np.allclose(times / 0.01, np.round(times / 0.01), atol=1e-9)  # at instants


@pytest.mark.parametrize("engine", ["reference", "fast"])
def test_a_command_jump_across_a_relays_band_switches_it_at_the_jump(engine):
    """input-relay following a square wave: each jump of r_des makes u jump; a relay with
    hysteresis must switch at the jump when u leaves its band, so at every sample its output
    agrees with u wherever |u| > delta."""
    sc = oa.load_scenario("input-relay").with_overrides({
        "t_end": 6.0, "output_dt": 0.002,
        "command": {"kind": "square", "amplitude": 0.5, "period": 2.0, "duty": 0.5, "offset": 0.0}})
    traj = oa.simulate(sc, engine=engine)
    M, delta = 2.0, 0.1
    u, w = traj["u"], traj["f_u"]
    assert np.all(w[u > delta + 1e-9] == M) and np.all(w[u < -delta - 1e-9] == -M)


def test_the_instants_are_exact_boundaries_and_coincident_ones_merge():
    from oscadapt.sim.schedule import Segment

    loop = _scenario(sample_period=0.1).schedule().segments[0].loop
    segs = cut_at_samples((Segment(0.0, 0.3, loop),), 10_000)
    assert [s.t_start for s in segs] == pytest.approx([0.0, 0.1, 0.2]) and all(s.events == (SAMPLE,) for s in segs)
    sampling = Sampling(period=0.1, delay=0.1)
    delayed = _scenario(sample_period=0.1, delay=0.1).schedule().segments[0].loop
    assert delayed.sampling == sampling
    segs = cut_at_samples((Segment(0.0, 0.3, delayed),), 10_000)
    assert [s.events for s in segs] == [(SAMPLE,), (APPLY, SAMPLE), (APPLY, SAMPLE)]


@pytest.mark.parametrize("sid, settings", [
    ("hardening-spring", {"sample_period": 0.05}),
    ("hardening-spring", {"sample_period": 0.02, "delay": 0.008, "quantization": {"bits": 10, "range": 2.0}}),
    ("hardening-spring", {"sample_period": 0.05, "sample_method": "tustin"}),
    ("backlash-stiffness", {"sample_period": 0.02}),
    ("input-deadzone", {"sample_period": 0.02}),
    ("input-relay", {"sample_period": 0.01}),
    ("input-backlash", {"sample_period": 0.005}),
    ("saturation", {"sample_period": 0.02}),
    ("drift", {"sample_period": 0.02}),
    ("unknown-sign", {"sample_period": 0.01}),
    (str(EXAMPLES / "mimo-theorem1.toml"), {"sample_period": 0.01}),
    (str(EXAMPLES / "mimo-theorem1.toml"), {"sample_period": 0.01, "delay": 0.003}),
    (str(EXAMPLES / "third-order-canonical.toml"), {"sample_period": 0.01, "sample_method": "tustin"}),
    ("unknown-sign-third-order", {"sample_period": 0.01}),
], ids=["exact", "delay-adc", "tustin", "backlash", "deadzone", "relay", "input-backlash", "hold",
         "sigma", "nussbaum", "theorem1-mimo", "theorem1-delay", "corollary2", "nussbaum-third-order"])
def test_both_engines_agree_on_sampled_loops(sid, settings):
    sc = oa.load_scenario(sid).with_overrides({"t_end": 4.0, "events": [], **TIGHT,
                                                **{f"controller.{k}": v for k, v in settings.items()}})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", oa.DivergenceWarning)
        ref, fast = oa.simulate(sc), oa.simulate(sc, engine="fast")
    assert fast.status == ref.status and fast.columns == ref.columns
    assert fast.diagnostics["samples"] == ref.diagnostics["samples"] > 0
    assert fast.diagnostics["events"] == ref.diagnostics["events"]
    for col in ref.columns[1:]:
        np.testing.assert_allclose(fast[col], ref[col], atol=1e-9 * max(1.0, np.abs(ref[col]).max()),
                                   err_msg=col)


@pytest.mark.parametrize("key, value, message", [
    ("sample_period", 0.0, r"controller.sample_period = 0(\.0)? is not allowed"),
    ("sample_period", -1.0, r"controller.sample_period = -1"),
    ("sample_period", float("nan"), r"controller.sample_period = nan"),
    ("sample_period", "fast", r"controller.sample_period = 'fast'"),
    ("sample_period", 10.0, r"controller.sample_period = 10(\.0)? .*t_end = 3"),
    ("delay", 0.2, r"controller.delay = 0.2 .*\[0, Ts = 0.1\]"),
    ("delay", -0.01, r"controller.delay = -0.01"),
    ("quantization", {"bits": 0, "range": 1.0}, r"controller.quantization.bits = 0"),
    ("quantization", {"bits": 32, "range": 1.0}, r"controller.quantization.bits = 32"),
    ("quantization", {"bits": 1.5, "range": 1.0}, r"controller.quantization.bits = 1.5"),
    ("quantization", {"bits": 8, "range": -1.0}, r"controller.quantization.range = -1"),
    ("quantization", {"bits": 8}, r"controller.quantization.range"),
    ("sample_method", "zoh", r"controller.sample_method = 'zoh'"),
])
def test_bad_sampling_is_refused_naming_the_key(key, value, message):
    settings = {"sample_period": 0.1, key: value}
    with pytest.raises(oa.OscadaptError, match=message) as info:
        _scenario(**settings).schedule()
    assert "\n" not in str(info.value)


def test_settings_of_a_sampled_controller_need_a_period():
    with pytest.raises(oa.ScenarioError, match="controller.delay needs controller.sample_period"):
        _scenario(delay=0.01).schedule()


def test_a_period_too_small_for_the_step_budget_is_refused_before_it_runs():
    with pytest.raises(oa.BudgetError, match="sample_period = 1e-07 .*solver.max_steps"):
        _scenario(sample_period=1e-7).schedule()


def test_a_period_whose_events_would_pass_the_memory_budget_is_refused_before_it_runs():
    with pytest.raises(oa.BudgetError, match="sample_period = 1e-05 .*MiB.*solver.max_memory_mb = 100"):
        _scenario(sample_period=1e-5).with_overrides({"solver.max_memory_mb": 100}).schedule()


def test_the_cli_refuses_a_bad_period_in_one_line(tmp_path, capsys):
    from oscadapt.cli import main

    code = main(["run", "hardening-spring", "--set", "controller.sample_period=0", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "controller.sample_period = 0" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_sampled_runs_write_their_held_input_and_instants(tmp_path):
    sc = _scenario(sample_period=0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        traj = oa.simulate(sc)
    assert "u_held" in traj.columns and "K1_next" in traj.columns
    assert traj.diagnostics["samples"] == 60
    text = traj.to_csv(tmp_path / "run.csv").read_text()
    assert text.splitlines()[0].split(",")[0] == "t" and "u_held" in text.splitlines()[0]


def test_a_batch_over_the_sampling_period_runs_each_period_as_its_own_schedule():
    """Each period is another layout of segments: the batch runs them group by group and
    gives the results in the order asked, equal to single runs."""
    periods = [0.08, 0.01, 0.04, 0.01]
    sc = _scenario()
    summary = oa.simulate_many(sc, {"controller.sample_period": periods, "controller.lambda3": [50.0] * 4},
                               summary=True)
    trajs = oa.simulate_many(sc, {"controller.sample_period": periods})
    for i, Ts in enumerate(periods):
        single = oa.simulate(sc.with_overrides({"controller.sample_period": Ts}), engine="fast")
        assert trajs[i].diagnostics["samples"] == single.diagnostics["samples"]
        assert single.status != "ok" or single.diagnostics["samples"] == round(3.0 / Ts)
        np.testing.assert_array_equal(trajs[i]["r"], single["r"])
        assert summary.status[i] == single.status
        assert summary.steps[i] == single.diagnostics["steps"]


def test_a_sweep_over_the_sampling_period(tmp_path, capsys):
    from oscadapt.cli import main

    code = main(["sweep", "hardening-spring", "--grid", "controller.sample_period=0.02:0.08:4",
                 "--out", str(tmp_path / "sw")])
    assert code == 0, capsys.readouterr().err
    import xarray as xr

    with xr.open_dataset(tmp_path / "sw" / "sweep.nc") as ds:
        assert ds.sizes["controller.sample_period"] == 4
        status = dict(zip(ds["controller.sample_period"].values.round(3).tolist(), ds["status"].values.tolist()))
    assert status[0.02] == "ok" and status[0.08] == "diverged"   # the limit is near 0.068


def test_a_sampled_theorem1_loop_agrees_with_its_controller_stepped_by_hand():
    """The two-input plant of examples/mimo-theorem1.toml, sampled: the discrete controller of
    oscadapt.digital stepped by hand at each instant on the measured [y, z], the plant
    x' = A x + B u + d integrated by solve_ivp between instants (rtol 1e-12)."""
    sc = oa.load_scenario(str(EXAMPLES / "mimo-theorem1.toml")).with_overrides(
        {"t_end": 2.0, "events": [], **TIGHT, "controller.sample_period": 0.02, "output_dt": 0.02})
    traj = oa.simulate(sc)
    loop = sc.schedule().segments[0].loop
    plant = loop.plant
    A, B, C, E = (np.asarray(getattr(plant, k), dtype=float) for k in ("A", "B", "C", "E"))
    d = np.zeros(A.shape[0]) if plant.d is None else np.asarray(plant.d, dtype=float)
    ctrl = oa.digital.discretize(sc, 0.02)
    x = np.asarray(sc.schedule().y0()[:A.shape[0]], dtype=float)
    rows = []
    for k in range(100):
        meas = np.concatenate([C @ x, E @ x]) if not ctrl.form.shared else C @ x
        u = np.array(ctrl.step(meas), dtype=float).reshape(-1).copy()
        rows.append(x.copy())
        x = solve_ivp(lambda t, z: A @ z + B @ u + d, (k * 0.02, (k + 1) * 0.02), x, method="DOP853",
                      rtol=1e-12, atol=1e-14).y[:, -1]
    ref = np.array(rows)
    for j, name in enumerate(plant.state_names):
        np.testing.assert_allclose(traj[name][:100], ref[:, j], atol=1e-9, err_msg=name)


def test_export_c_takes_the_scenarios_own_sampling(tmp_path):
    from oscadapt.digital.c_export import export_c

    sc = _scenario(sample_period=0.025, sample_method="euler")
    paths = export_c(sc, tmp_path / "c")
    text = "".join(p.read_text() for p in paths)
    plain = "".join(p.read_text() for p in export_c(_scenario(), tmp_path / "c0"))
    assert "0.025" in text and "0.025" not in plain
    assert text != plain
