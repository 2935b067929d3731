"""The fast (numba) engine against the reference engine, and its batches.

Both engines run at tight tolerances (rtol 1e-10, atol 1e-12) so that their difference measures
the engines' errors, not the tolerances.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings

import numba
import numpy as np
import pytest

import oscadapt as oa
from oscadapt.claims import check_claims
from oscadapt.nonlinear import CATALOGUE, Cubic
from oscadapt.sim.fast import simulate_fast, simulate_many

TIGHT = {"solver.rtol": 1e-10, "solver.atol": 1e-12}
#: Scenarios whose every run is smooth enough for r to agree to 1e-5 at every sample (issue 4).
SMOOTH = ("hardening-spring", "vanderpol-regulation", "vanderpol-tracking", "input-quadratic",
          "deadzone-stiffness")
R_TOL_SMOOTH = 1e-5
R_TOL_HYBRID = 1e-4
GAIN_RTOL = 1e-3
#: Absolute floor of the gain comparison, for gains that converge to 0 (phi ~ 1e-10 at the end).
GAIN_ATOL = 1e-8


@functools.lru_cache(maxsize=None)
def _runs(scenario_id: str):
    """{variant: (fast, reference)} of every run of a paper scenario at tight tolerances."""
    sc = oa.load_scenario(scenario_id)
    out = {}
    for name in ["main", *sc.variant_names]:
        sched = sc.variant(name).with_overrides(TIGHT).schedule()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", oa.DivergenceWarning)
            out[name] = (simulate_fast(sched, name), oa.simulate_reference(sched, name))
    return out


def _all_runs():
    for sid in oa.paper_ids():
        for name in ["main", *oa.load_scenario(sid).variant_names]:
            yield pytest.param(sid, name, id=f"{sid}:{name}")


@pytest.mark.parametrize("scenario_id, variant", list(_all_runs()))
def test_fast_agrees_with_reference(scenario_id, variant):
    fast, ref = _runs(scenario_id)[variant]
    assert fast.columns == ref.columns
    assert fast.status == ref.status
    assert fast.t_stop == pytest.approx(ref.t_stop, abs=1e-6)
    if fast.status == "ok":
        np.testing.assert_array_equal(fast.t, ref.t)
    n = min(fast.t.size, ref.t.size)
    assert abs(fast.t.size - ref.t.size) <= 1
    tol = R_TOL_SMOOTH if scenario_id in SMOOTH else R_TOL_HYBRID
    assert np.max(np.abs(fast["r"][:n] - ref["r"][:n])) < tol
    for key in ("K1", "K2", "phi"):
        if key in ref:
            a, b = fast[key][n - 1], ref[key][n - 1]
            assert abs(a - b) <= GAIN_RTOL * abs(b) + GAIN_ATOL, (key, a, b)


@pytest.mark.parametrize("scenario_id", oa.paper_ids())
def test_fast_gives_the_same_claim_verdicts(scenario_id):
    sc = oa.load_scenario(scenario_id)
    runs = _runs(scenario_id)
    fast = check_claims(sc, {name: pair[0] for name, pair in runs.items()})
    ref = check_claims(sc, {name: pair[1] for name, pair in runs.items()})
    assert [(c.claim.id, c.holds) for c in fast] == [(c.claim.id, c.holds) for c in ref]


def test_fast_reports_the_reference_diagnostics_and_events():
    fast, ref = _runs("relay-stiffness")["main"]
    assert {"nfev", "njev", "nlu", "steps", "events", "restarts", "sliding_entries"} <= set(fast.diagnostics)
    assert fast.diagnostics["events"] == len(fast.events) == len(ref.events)
    for (ta, sa, fa, ga), (tb, sb, fb, gb) in zip(fast.events, ref.events):
        assert (sa, fa, ga) == (sb, fb, gb)
        assert ta == pytest.approx(tb, abs=1e-7)


def test_fast_slides_like_the_reference():
    """An ideal relay on u reached from both sides slides (Filippov) in both engines."""
    sc = oa.load_scenario("input-relay").with_overrides({
        "plant.input": {"kind": "ideal_relay", "M": 2.0}, "t_end": 10.0,
        "controller": {"kind": "linear", "gains": [-2.0, -4.0]}, **TIGHT})
    fast = simulate_fast(sc.schedule())
    ref = oa.simulate_reference(sc.schedule())
    assert fast.diagnostics["sliding_entries"] == ref.diagnostics["sliding_entries"] >= 1
    assert np.max(np.abs(fast["r"] - ref["r"])) < 1e-6
    assert np.max(np.abs(fast["f_u"] - ref["f_u"])) < 1e-6


@pytest.mark.parametrize("element", [
    {"kind": "rate_sign", "h": 0.5}, {"kind": "saturation", "limit": 3.0},
    {"kind": "ideal_relay", "M": 8.0}, {"kind": "cubic", "k1": 1.0, "k3": 0.5},
], ids=lambda e: e["kind"])
def test_fast_input_elements_outside_the_paper(element):
    sc = oa.load_scenario("input-quadratic").with_overrides(
        {"plant.input": element, "t_end": 20.0, **TIGHT})
    fast = simulate_fast(sc.schedule())
    ref = oa.simulate_reference(sc.schedule())
    assert len(fast.events) == len(ref.events)
    assert np.max(np.abs(fast["r"] - ref["r"])) < 1e-6
    assert np.max(np.abs(fast["phi"] - ref["phi"])) < 1e-6


def test_fast_play_operator_in_the_stiffness():
    sc = oa.load_scenario("backlash-stiffness").with_overrides(
        {"plant.stiffness": {"kind": "play", "h": 0.3}, "t_end": 40.0, **TIGHT})
    fast = simulate_fast(sc.schedule())
    ref = oa.simulate_reference(sc.schedule())
    assert [e[1:] for e in fast.events] == [e[1:] for e in ref.events]
    assert np.max(np.abs(fast["r"] - ref["r"])) < 1e-6


def test_diverged_run_stops_with_a_message_and_keeps_its_samples():
    sc = oa.load_scenario("input-relay").variant("relay-M1")
    with pytest.warns(oa.DivergenceWarning, match="divergence bound"):
        traj = simulate_fast(sc.schedule(), sc.name)
    assert traj.diverged and traj.t_stop < 10.0
    assert traj.t[-1] < traj.t_stop and np.all(np.isfinite(traj["r"]))


# -- batches ---------------------------------------------------------------------------------
SWEEP = {"controller.lambda3": np.logspace(0, 2, 5), "initial.r": np.linspace(-1.0, 0.5, 5)}


def test_batch_equals_individual_runs():
    sc = oa.load_scenario("hardening-spring")
    trajs = simulate_many(sc, SWEEP)
    summary = simulate_many(sc, SWEEP, summary=True)
    for i, traj in enumerate(trajs):
        one = simulate_fast(sc.with_overrides({k: float(v[i]) for k, v in SWEEP.items()}).schedule())
        assert traj.columns == one.columns
        for col in one.columns:
            np.testing.assert_array_equal(traj[col], one[col])
        final = traj.window(0.9 * sc.t_end, sc.t_end)
        assert summary.err_final[i] == np.max(np.maximum(np.abs(traj["x1"][final]), np.abs(traj["x2"][final])))
        assert summary.max_abs_u[i] == np.max(np.abs(traj["u"]))
        assert summary.final_abs_x1[i] == abs(traj["x1"][-1])
    assert not summary.diverged.any()


def test_a_batch_builds_each_checked_run_once(monkeypatch):
    """oa.simulate_many checks each key at its extremes as full scenarios; the batch then needs
    some of the same runs (first, last, a probe per key) and takes their schedules from the
    checks instead of building them again. lambda3 = logspace(0, 2, 50): the checks build runs
    0, 1 (the first value that is not an integer) and 49, and the batch nothing more."""
    from oscadapt.scenarios import Scenario

    calls = []
    original = Scenario.with_overrides
    monkeypatch.setattr(Scenario, "with_overrides",
                        lambda self, overrides: calls.append(dict(overrides)) or original(self, overrides))
    lam = np.logspace(0, 2, 50)
    summary = oa.simulate_many(oa.load_scenario("hardening-spring"), {"controller.lambda3": lam},
                               summary=True)
    assert sorted(c["controller.lambda3"] for c in calls) == [lam[0], lam[1], lam[-1]]
    assert summary.status.tolist() == ["ok"] * 50


@pytest.mark.parametrize("built", ["x", 5, {"[('controller.lambda3', 1.0)]": "not a schedule"}])
def test_a_bad_built_argument_is_a_clear_error(built):
    with pytest.raises(oa.ParameterError, match=r"built"):
        simulate_many(oa.load_scenario("hardening-spring"), {"controller.lambda3": [1.0, 2.0]},
                      summary=True, built=built)


def test_batch_reports_divergence():
    sc = oa.load_scenario("input-relay")
    summary = simulate_many(sc, {"plant.input.M": [1.0, 2.0]}, summary=True)
    assert list(summary.diverged) == [True, False]
    assert summary.t_diverged[0] < 10.0 and np.isnan(summary.t_diverged[1])
    assert np.isinf(summary.err_final[0]) and summary.err_final[1] < 0.01


def test_batch_of_a_derived_parameter_encodes_each_run():
    """a0 enters the stick-slip saturation limit a0 + a1: not a direct copy, still exact."""
    sc = oa.load_scenario("stick-slip").with_overrides({"t_end": 1.0})
    a0 = [0.9, 1.1]
    trajs = simulate_many(sc, {"plant.a0": a0})
    for value, traj in zip(a0, trajs):
        one = simulate_fast(sc.with_overrides({"plant.a0": value}).schedule())
        np.testing.assert_array_equal(traj["r"], one["r"])


def test_batch_is_bit_identical_whatever_the_thread_count():
    sc = oa.load_scenario("input-relay")
    sweep = {"plant.input.M": np.linspace(0.8, 2.2, 7), "controller.lambda3": np.logspace(2, 3.5, 7)}
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = simulate_many(sc, sweep, summary=True)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two = simulate_many(sc, sweep, summary=True)
    finally:
        numba.set_num_threads(before)
    for field in one.__dataclass_fields__:
        a, b = getattr(one, field), getattr(two, field)
        np.testing.assert_array_equal(a, b)


def test_batch_rejects_bad_overrides():
    sc = oa.load_scenario("hardening-spring")
    with pytest.raises(oa.ParameterError, match="length"):
        simulate_many(sc, {"controller.lambda3": [1.0, 2.0], "plant.b": [1.0]})
    with pytest.raises(oa.ParameterError, match="lambda3"):
        simulate_many(sc, {"controller.lambda3": [1.0, -2.0]})
    with pytest.raises(oa.ScenarioError, match="t_end"):
        simulate_many(sc, {"t_end": [30.0, 40.0]})


def test_batch_trajectories_carry_the_events_of_single_runs(monkeypatch):
    """More events than a batch keeps in its first pass: those runs are run again."""
    from oscadapt.sim.fast import engine
    monkeypatch.setattr(engine, "EVENTS_PER_RUN", 64)
    EVENTS_PER_RUN = 64
    sc = oa.load_scenario("input-relay").with_overrides({"t_end": 5.0})
    values = [1.5, 2.0]
    trajs = simulate_many(sc, {"plant.input.M": values})
    for value, traj in zip(values, trajs):
        one = simulate_fast(sc.with_overrides({"plant.input.M": value}).schedule())
        assert traj.events == one.events and traj.diagnostics == one.diagnostics
        np.testing.assert_array_equal(traj["r"], one["r"])
    assert max(len(t.events) for t in trajs) > EVENTS_PER_RUN


def test_batch_trajectories_with_few_events():
    sc = oa.load_scenario("relay-stiffness")
    trajs = simulate_many(sc, {"controller.lambda3": [1.0, 10.0]})
    for value, traj in zip([1.0, 10.0], trajs):
        one = simulate_fast(sc.with_overrides({"controller.lambda3": value}).schedule())
        assert traj.events == one.events


# -- the implicit path -----------------------------------------------------------------------
def test_stick_slip_runs_rodas4_and_agrees_with_the_reference():
    """solver.method = "Radau" selects the Rosenbrock path (it factorises matrices)."""
    sc = oa.load_scenario("stick-slip")
    assert sc.schedule().options.method == "Radau"
    fast, ref = _runs("stick-slip")["main"]
    assert fast.diagnostics["njev"] > 0 and fast.diagnostics["nlu"] >= fast.diagnostics["steps"]
    assert np.max(np.abs(fast["r"] - ref["r"])) < 1e-5
    explicit = simulate_fast(sc.with_overrides({"solver.method": "DOP853", **TIGHT}).schedule())
    assert explicit.diagnostics["njev"] == 0
    assert np.max(np.abs(fast["r"] - explicit["r"])) < 1e-6


def test_rodas4_has_order_four_on_a_smooth_loop():
    """Tolerances 1e4 times tighter take about 10 times the steps (steps ~ rtol^(-1/4))."""
    sc = oa.load_scenario("hardening-spring").with_overrides({"solver.method": "Radau"})
    truth = oa.simulate_reference(sc.with_overrides({"solver.rtol": 1e-12, "solver.atol": 1e-14})
                                  .schedule())
    steps, errors = [], []
    for rtol in (1e-6, 1e-10):
        traj = simulate_fast(sc.with_overrides({"solver.rtol": rtol, "solver.atol": rtol * 1e-2}).schedule())
        steps.append(traj.diagnostics["steps"])
        errors.append(np.max(np.abs(traj["r"] - truth["r"])))
    assert 6 < steps[1] / steps[0] < 16
    assert errors[1] < 1e-9 and errors[0] < 1e-5


# -- loops the compiled engine cannot build -------------------------------------------------
@dataclasses.dataclass(frozen=True)
class BadCubic(Cubic):
    """A declaration whose map forgot a parameter (k3)."""

    @staticmethod
    def map(mode, mem, z, v, k1):
        return k1 * v


def test_a_declaration_that_does_not_match_its_parameters_is_refused_naming_the_part():
    """A declared method whose parameter list does not match the part's fields is an error at
    build time that names the part and the method."""
    import dataclasses

    from oscadapt.sim.fast.codegen import generate

    loop = oa.load_scenario("hardening-spring").schedule().segments[0].loop
    with pytest.raises(TypeError, match=r"BadCubic.map\(mode, mem, z, v, k1\) takes the parameters of "
                                        r"BadCubic out of order: .* \(k1, k3\), or none"):
        # refused when the part is made (before, only when the loop was compiled)
        generate(dataclasses.replace(loop, plant=dataclasses.replace(loop.plant, stiffness=BadCubic())))


def test_fast_engine_refuses_a_callable_plant_with_a_one_line_message():
    from oscadapt.control import corollary2
    from oscadapt.plants import CallablePlant
    from oscadapt.sim import Schedule, Segment, StateSpaceLoop

    plant = CallablePlant(lambda t, x, u, params: [x[1], -x[0] + u[0]], n_states=2)
    loop = StateSpaceLoop(plant, corollary2(sign_b=1, poles=[-1.0, -2.0], Lambda=np.eye(2), lam=1.0))
    with pytest.raises(oa.OscadaptError, match=r"runs a CallablePlant only when f .*numba.njit.*use engine='reference'"):
        simulate_fast(Schedule((Segment(0.0, 1.0, loop),), initial={"x": [1.0, 0.0]}))


def test_dop853_sums_are_exactly_the_nonzero_coefficients_of_scipy_tables():
    """The compiled DOP853 writes its stage, solution, error and dense-output sums term by term;
    they must name every non-zero coefficient of scipy's tables and no other."""
    import inspect
    import re

    from scipy.integrate._ivp import dop853_coefficients as tables

    from oscadapt.sim.fast import dense, steppers

    source = "".join(inspect.getsource(f.py_func) for f in (
        steppers._dop853_step, steppers._dop853_dense_stages, dense._dense_coefficients))

    def named(table):
        return {tuple(int(i) for i in m.split(", ")) for m in re.findall(rf"\b{table}\[([\d, ]+)\]", source)}

    assert named("DOP_A") == {(s, j) for s in [*range(1, 12), 13, 14, 15] for j in range(s)
                              if tables.A[s, j] != 0.0}
    assert named("DOP_C") == {(s,) for s in [*range(1, 12), 13, 14, 15]}
    assert named("DOP_B") == {(j,) for j in range(12) if tables.B[j] != 0.0}
    assert named("DOP_E5") == {(j,) for j in range(13) if tables.E5[j] != 0.0}
    assert named("DOP_E3") == {(j,) for j in range(13) if tables.E3[j] != 0.0}
    assert named("DOP_D") == {(i, j) for i in range(4) for j in range(16) if tables.D[i, j] != 0.0}
    # and each coefficient multiplies its own stage: TABLE[.., j] * K[j, k] (or the local kj)
    products = re.findall(r"\b(DOP_A|DOP_B|DOP_E5|DOP_E3|DOP_D)\[([\d, ]+)\] \* (?:K\[(\d+), k\]|k(\d+)\b)",
                          source)
    assert len(products) == sum(len(named(t)) for t in ("DOP_A", "DOP_B", "DOP_E5", "DOP_E3", "DOP_D"))
    assert all(int(index.split(", ")[-1]) == int(stage or local) for _, index, stage, local in products)
