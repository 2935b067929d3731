"""Hostile input to batches (issue 16): one validation path, usability, messages, engine agreement.

- **One validation path.** Every run of a batch (``oscadapt.simulate_many``, the fast engine's own
  ``simulate_many``, and so every chunk of a sweep) passes every check a single run passes,
  checks across keys included, whatever the run's place in the arrays (not only the first,
  last, smallest and largest values of each key); a refused run is named with its values.
  A run that a single run accepts is never refused.
- **Integer keys** take integral floats (``noise.measured.seed = 1.0``, as a sweep's axis
  gives it) and Python ints in batches; a fraction is still refused.
- **Variants** are checked when they are asked for: an override of the main run is not
  refused for a variant that is not run.
- **Messages** name the key that is wrong (``model.A``, not ``model.B``).
- **Tolerance-sensitive results** (drift's dead-zone at width 0.211583) are flagged in the
  run's diagnostics (``short_excursions``), in both engines.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.cli import main
from oscadapt.sim.fast import simulate_many as fast_many

EXAMPLES = __import__("pathlib").Path(__file__).resolve().parents[1] / "examples"


def _bouc_wen():
    """relay-stiffness with a Bouc-Wen spring (beta + gamma > 0 is a check across two keys)."""
    return oa.load_scenario("relay-stiffness").with_overrides(
        {"plant.stiffness": {"kind": "bouc_wen", "k": 1.5, "alpha": 0.3, "beta": 0.5, "gamma": 0.3},
         "t_end": 2.0})


def _hs(**overrides):
    return oa.load_scenario("hardening-spring").with_overrides({"t_end": 2.0, "events": None, **overrides})


# -- every run checked: a combination hidden among the others ----------------------------------
# each value alone is accepted with the scenario's other values; run 2 (not an end, not an
# extreme of any key) combines two of them into a run a single run refuses
HIDDEN = [
    (_bouc_wen, {"plant.stiffness.beta": [0.5, -0.25, -0.2, 0.49, 0.45],
                 "plant.stiffness.gamma": [0.3, 0.5, -0.1, -0.45, 0.35]}, r"beta \+ gamma > 0"),
    (_hs, {"solver.min_step": [0.0, 0.0, 0.004, 0.008, 0.0],
           "solver.max_step": [0.1, 0.0005, 0.002, 0.2, 0.1]}, r"min_step = 0\.004 .* max_step = 0\.002"),
    (_hs, {"solver.max_step": [0.1, 0.05, 1e-4, 0.2, 0.1],
           "solver.max_steps": [10_000_000, 100, 1000, 20, 10_000_000]}, r"solver\.max_steps = 1000"),
    (_hs, {"controller.lambda1": [1.0, 4.0, 0.5, 1.0, 0.3],
           "controller.lambda12": [0.0, 1.0, 0.9, -0.5, 0.0]}, r"lambda12\^2 < lambda1 lambda2"),
]


@pytest.mark.parametrize("make, overrides, match", HIDDEN, ids=["bouc-wen", "min-max-step",
                                                                  "step-budget", "gain-matrix"])
@pytest.mark.parametrize("entry", ["api", "fast", "fast-summary"])
def test_every_run_of_a_batch_is_checked_as_a_single_run(make, overrides, match, entry):
    sc = make()
    row = {k: v[2] for k, v in overrides.items()}
    with pytest.raises(oa.OscadaptError, match=match):
        sc.with_overrides(row)  # the single run is refused ...
    for i in (0, 1, 3, 4):  # ... and every other run is accepted
        sc.with_overrides({k: v[i] for k, v in overrides.items()})
    call = {"api": lambda: oa.simulate_many(sc, overrides, summary=True),
            "fast": lambda: fast_many(sc, {k: np.asarray(v, dtype=float) for k, v in overrides.items()}),
            "fast-summary": lambda: fast_many(sc, overrides, summary=True)}[entry]
    with pytest.raises(oa.OscadaptError, match=match) as info:
        call()
    message = str(info.value)
    assert message.startswith("run 2 of the overrides (") and "\n" not in message
    for key, values in overrides.items():
        assert f"{key}[2] = {float(values[2])!r}" in message


def test_a_batch_of_runs_each_accepted_alone_runs():
    """The old checks judged each key alone against the scenario's other values and refused
    beta = -0.3 (with gamma = 0.3 of the scenario), though its run has gamma = 0.5."""
    sc = _bouc_wen()
    s = oa.simulate_many(sc, {"plant.stiffness.beta": [0.5, -0.3], "plant.stiffness.gamma": [0.3, 0.5]},
                         summary=True)
    assert list(s.status) == ["ok", "ok"]


def test_sweep_values_refuse_a_combination_a_single_run_refuses(tmp_path, capsys):
    code = main(["sweep", "hardening-spring", "--set", "t_end=2", "--set", "events=[]",
                 "--values", "solver.min_step=0,0.004", "--values", "solver.max_step=0.002,0.1",
                 "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "min_step = 0.004" in err and "max_step = 0.002" in err and "Traceback" not in err


def test_batch_results_are_unchanged_by_the_checks():
    lams = [1.0, 10.0, 100.0]
    runs = oa.simulate_many("hardening-spring", {"controller.lambda3": lams})
    for lam, traj in zip(lams, runs):
        single = oa.simulate(oa.load_scenario("hardening-spring").with_overrides({"controller.lambda3": lam}),
                             engine="fast")
        np.testing.assert_array_equal(traj["r"], single["r"])


def test_check_runs_memory_stays_bounded_and_duplicates_are_checked_once(monkeypatch):
    from oscadapt.scenarios import scenario as module

    monkeypatch.setattr(module, "MAX_KEPT_BUILDS", 3)
    sc = _hs()
    values = [1.0, 2.0, 3.0, 4.0, 5.0] * 3 + [0.0]
    with pytest.raises(oa.ParameterError, match=r"run 15 of the overrides \(controller\.lambda3\[15\] = 0\.0\)"):
        sc.check_runs({"controller.lambda3": values})
    sc.check_runs({"controller.lambda3": values[:-1]})


# -- integer keys ------------------------------------------------------------------------------
@pytest.mark.parametrize("values", [[1, 2, 3], [1.0, 2.0, 3.0], np.array([1, 2, 3]), np.array([1.0, 2.0, 3.0])],
                         ids=["ints", "floats", "int-array", "float-array"])
def test_seed_can_be_swept(values):
    sc = oa.load_scenario("drift").with_overrides({"t_end": 2.0})
    s = oa.simulate_many(sc, {"noise.measured.seed": values}, summary=True)
    single = [oa.simulate(sc.with_overrides({"noise.measured.seed": int(v)}), engine="fast") for v in values]
    assert list(s.status) == ["ok"] * 3
    for i, traj in enumerate(single):
        assert s.final_abs_x1[i] == pytest.approx(abs(traj["x1"][-1]), rel=1e-9, abs=1e-15)
    assert len(set(s.final_abs_x1.tolist())) == 3  # three seeds, three noises


@pytest.mark.parametrize("key, value, match", [
    ("noise.measured.seed", 1.5, r"noise\.measured\.seed = 1\.5 .* integer >= 0"),
    ("noise.measured.seed", -1.0, r"seed = -1\.0 .* integer >= 0"),
    ("noise.measured.components", 2.5, r"components = 2\.5 .* integer in \[1, "),
    ("noise.measured.components", 0.0, r"components = 0\.0"),
    ("figure", 3.5, r"figure = 3\.5 .* \[0, 9999\]"),
])
def test_integer_keys_refuse_fractions(key, value, match):
    with pytest.raises(oa.ParameterError, match=match):
        oa.load_scenario("drift").with_overrides({key: value})


def test_integer_keys_take_integral_floats_everywhere():
    sc = oa.load_scenario("drift").with_overrides({"noise.measured.seed": 7.0, "noise.measured.components": 4.0,
                                                   "figure": 3.0, "solver.max_events": 1000.0})
    assert sc.schedule() == oa.load_scenario("drift").with_overrides({"solver.max_events": 1000}).schedule()


def test_integers_a_float_cannot_hold_are_refused_in_batches():
    with pytest.raises(oa.ParameterError, match=r"noise\.measured\.seed\[1\] = 9007199254740993 .* exactly"):
        oa.simulate_many("drift", {"noise.measured.seed": [1, 2**53 + 1]}, summary=True)


# -- variants checked when asked for -----------------------------------------------------------
def test_an_override_of_the_main_run_is_not_refused_for_a_variant(tmp_path, capsys):
    sc = oa.load_scenario("unknown-sign").with_overrides({"t_end": 5.0})
    assert sc.t_end == 5.0
    with pytest.raises(oa.OscadaptError, match=r"variants\.b-flip: events\[0\]\.t = 20\.0 .* t_end = 5"):
        sc.variant("b-flip")
    assert main(["run", "unknown-sign", "--set", "t_end=5", "--out", str(tmp_path / "a")]) == 0
    assert main(["run", "unknown-sign", "--variant", "b-flip", "--set", "t_end=5",
                 "--out", str(tmp_path / "b")]) == 2
    assert "events[0].t = 20" in capsys.readouterr().err


def test_a_file_with_a_bad_variant_is_still_refused_on_load(tmp_path):
    text = oa.load_scenario("unknown-sign").source.replace("t_end = ", "t_end = 5.0\n# ", 1)
    (tmp_path / "s.toml").write_text(text, encoding="utf-8")
    with pytest.raises(oa.OscadaptError, match=r"variants\.b-flip"):
        oa.load_scenario(tmp_path / "s.toml")


# -- messages ----------------------------------------------------------------------------------
@pytest.mark.parametrize("key, value, match", [
    ("model.A", [[1.0, 0.0], [0.0, 1.0]], r"^model\.A = .* 3 x 3 matrix, the shape of the plant's A \(got 2 x 2\)"),
    ("model.A", [1.0, 2.0, 3.0], r"^model\.A = .* 3 x 3 matrix.*\(got 3\)"),
    ("model.B", [[1.0], [0.0], [0.0]], r"^model\.B = .* 3 x 2 matrix.*\(got 3 x 1\)"),
    ("model.d", [1.0, 2.0], r"^model\.d = .* vector of 3 numbers.*\(got 2\)"),
])
def test_a_wrong_shaped_model_entry_is_named(key, value, match):
    with pytest.raises(oa.ParameterError, match=match):
        oa.load_scenario(str(EXAMPLES / "mimo-theorem1.toml")).with_overrides({key: value})


@pytest.mark.parametrize("overrides", [{"plant.b": -3.0}, {"plant.b": -3.0, "solver.divergence_bound": 100.0},
                                       {"controller.lambda3": 1e4, "plant.b": -1.0}])
def test_a_diverged_run_names_the_state_beyond_the_bound(overrides):
    sc = oa.load_scenario("hardening-spring").with_overrides(overrides)
    bound = sc.schedule().options.divergence_bound
    messages = []
    for engine in oa.ENGINES:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", oa.DivergenceWarning)
            traj = oa.simulate(sc, engine=engine)
        assert traj.status == "diverged"
        name, value = traj.message.split(": ", 1)[1].split(" exceeds")[0].split(" = ")
        assert abs(float(value)) >= bound * (1 - 1e-9)
        assert name in traj.columns
        messages.append(traj.message)
    assert messages[0] == messages[1]


# -- engine agreement: a tolerance-sensitive run is flagged ------------------------------------
def _deadzone(**extra):
    return oa.load_scenario("drift").variant("deadzone").with_overrides(
        {"t_end": 30.0, "controller.robust.width": 0.211583, **extra})


def test_tolerance_sensitive_deadzone_run_is_flagged_in_both_engines():
    for engine in oa.ENGINES:
        traj = oa.simulate(_deadzone(), engine=engine)
        d = traj.diagnostics
        assert traj.status == "ok"
        assert d["short_excursions"] >= 1, engine
        assert 0 < d["shortest_excursion"] < 0.01
        assert 23.5 < d["shortest_excursion_at"] < 23.6  # the 3.7 ms excursion across |e| = width
    tight = {"solver.rtol": 1e-11, "solver.atol": 1e-13}
    r = [oa.simulate(_deadzone(**tight), engine=e)["r"][-1] for e in oa.ENGINES]
    assert r[0] == pytest.approx(r[1], abs=1e-4)  # the engines agree once the tolerance is tight


def test_runs_without_short_excursions_are_not_flagged(tmp_path, capsys):
    traj = oa.simulate("hardening-spring", engine="fast")
    assert traj.diagnostics["short_excursions"] == 0 and "shortest_excursion" not in traj.diagnostics
    assert main(["run", "hardening-spring", "--out", str(tmp_path)]) == 0
    assert "note:" not in capsys.readouterr().err


def test_cli_notes_a_tolerance_sensitive_run(tmp_path, capsys):
    assert main(["run", "drift", "--variant", "deadzone", "--set", "t_end=30", "--set",
                 "controller.robust.width=0.211583", "--engine", "fast", "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "switching excursion(s) shorter than the mean step" in err and "solver.rtol" in err
    assert len(err.strip().splitlines()) == 1
