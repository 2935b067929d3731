"""Scenario files: loading, overrides, variants, events, and clear errors for bad input."""

from __future__ import annotations

import copy
import tomllib

import numpy as np
import pytest

import oscadapt as oa

BASE = tomllib.loads(oa.load_scenario("hardening-spring").source)


def scenario_with(**changes):
    data = copy.deepcopy(BASE)
    for key, value in changes.items():
        node = data
        *parents, last = key.split("__")
        for p in parents:
            node = node[p]
        if value is None:
            del node[last]
        else:
            node[last] = value
    return oa.Scenario(data)


def test_every_paper_scenario_loads_and_builds_its_variants():
    for sid in oa.paper_ids():
        sc = oa.load_scenario(sid)
        assert sc.id == sid and sc.title and sc.claims
        for name in sc.variant_names:
            assert sc.variant(name).schedule().segments


def test_schedule_splits_at_events_and_adaptation_start():
    sched = oa.load_scenario("hardening-spring").schedule()
    assert [(s.t_start, s.t_end) for s in sched.segments] == [(0.0, 20.0), (20.0, 40.0)]
    assert sched.segments[1].loop.plant.stiffness.k3 == 4.0
    assert sched.segments[1].loop.command.value == 3.0
    held = oa.load_scenario("relay-stiffness").schedule()
    assert [s.loop.adapting for s in held.segments] == [False, True]
    assert held.segments[1].t_start == 30.0


def test_overrides_are_applied_and_validated():
    sc = oa.load_scenario("hardening-spring").with_overrides({"controller.lambda3": 10.0, "initial.r": 0.5})
    assert sc.data["controller"]["lambda3"] == 10.0
    assert sc.schedule().y0()[0] == 0.5
    with pytest.raises(oa.ParameterError, match=r"controller\.lambda3 = -1"):
        sc.with_overrides({"controller.lambda3": -1})
    with pytest.raises(oa.ScenarioError, match="nonsense"):
        sc.with_overrides({"nonsense.key": 1})


@pytest.mark.parametrize("changes, message", [
    ({"colour": "red"}, "colour is not a known key"),
    ({"t_end": None}, "t_end is missing"),
    ({"t_end": "long"}, r"t_end = 'long' is not allowed: expected a number"),
    ({"t_end": -1.0}, r"t_end = -1.0 is not allowed: expected a number > 0"),
    ({"t_end": float("nan")}, "finite"),
    ({"output_dt": 100.0}, "output_dt"),
    ({"plant__b": 0.0}, r"plant\.b = 0\.0 is not allowed"),
    ({"plant__stiffness__k9": 1.0}, r"plant\.stiffness\.k9 is not a known key"),
    ({"plant__stiffness__kind": "spring"}, r"plant\.stiffness\.kind = 'spring'.*cubic"),
    ({"plant__kind": None}, r"plant\.kind is missing"),
    ({"controller__lambda1": 0.0}, r"controller\.lambda1 = 0\.0 is not allowed: expected a number > 0"),
    ({"controller__p": None}, r"controller\.p is missing"),
    ({"controller__sign_b": 0}, r"controller\.sign_b = 0"),
    ({"controller__adapt_from": -2.0}, r"controller\.adapt_from"),
    ({"initial__r": None}, r"initial\.r is missing"),
    ({"initial__eta": 0.0}, r"initial\.eta is not a state"),
    ({"events": [{"t": 50.0, "set": {}}]}, r"events\[0\]\.t = 50\.0"),
    ({"events": [{"t": 5.0, "set": {"t_end": 3.0}}]}, "only plant"),
    ({"events": [{"t": 5.0, "set": {"plant.b": 0.0}}]}, r"after the events at t <= 5.*plant\.b"),
    ({"claims": [{"id": "x", "says": "y", "measure": "vibes", "op": "<", "threshold": 1}]}, "measure"),
    ({"solver": {"method": "Euler"}}, r"solver\.method = 'Euler'"),
    ({"solver": {"rtol": 0.0}}, r"solver\.rtol = 0\.0"),
])
def test_bad_scenarios_name_the_key(changes, message):
    with pytest.raises(oa.OscadaptError, match=message):
        scenario_with(**changes)


def test_unknown_id_malformed_and_missing_files(tmp_path):
    with pytest.raises(oa.ScenarioError, match="unknown scenario 'fig99'.*hardening-spring"):
        oa.load_scenario("fig99")
    with pytest.raises(oa.ScenarioError, match="no scenario file"):
        oa.load_scenario(tmp_path / "absent.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("id = 'x'\nt_end = = 3\n")
    with pytest.raises(oa.ScenarioError, match="malformed TOML"):
        oa.load_scenario(bad)


def test_a_copied_and_edited_file_runs(tmp_path):
    text = oa.load_scenario("deadzone-stiffness").source.replace("lambda3 = 10.0", "lambda3 = 20.0")
    path = tmp_path / "mine.toml"
    path.write_text(text.replace('id = "deadzone-stiffness"', 'id = "mine"'))
    sc = oa.load_scenario(path)
    assert sc.id == "mine" and sc.data["controller"]["lambda3"] == 20.0
    traj = oa.simulate(sc)
    assert traj.status == "ok" and np.all(np.isfinite(traj["r"]))


def test_a_scenario_keeps_its_schedule_and_sees_edits_of_its_data():
    """schedule() returns the schedule built at validation while the data is unchanged; an
    edit of the data in place is validated (and refused with the key) on the next call."""
    import pickle

    sc = oa.load_scenario("hardening-spring")
    first = sc.schedule()
    assert sc.schedule() is first
    with pytest.raises(TypeError):
        first.initial["r"] = 3.0  # the schedule handed out again is read-only
    sc.data["controller"]["lambda3"] = 20.0
    edited = sc.schedule()
    assert edited is not first and edited.segments[-1].loop.controller != first.segments[-1].loop.controller
    sc.data["controller"]["lambda3"] = -1.0
    with pytest.raises(oa.OscadaptError, match="controller.lambda3"):
        sc.schedule()
    sc.data["controller"]["lambda3"] = 10.0
    again = pickle.loads(pickle.dumps(sc))  # sweeps send scenarios to their workers
    assert again.data == sc.data and again.schedule().t_end == sc.schedule().t_end
    copied = pickle.loads(pickle.dumps(sc.schedule()))
    assert dict(copied.initial) == dict(sc.schedule().initial) and copied.memo == {}
