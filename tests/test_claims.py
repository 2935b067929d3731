"""Every claim of the paper (SPEC section 4a): simulate, measure, and assert its expected verdict."""

from __future__ import annotations

import math

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.claims import check_claims

CASES = [(sid, claim.id) for sid in oa.paper_ids() for claim in oa.load_scenario(sid).claims]


def test_every_paper_scenario_has_claims():
    assert len(oa.paper_ids()) == 11
    assert {sid for sid, _ in CASES} == set(oa.paper_ids())


@pytest.mark.parametrize("scenario_id, claim_id", CASES, ids=[f"{s}:{c}" for s, c in CASES])
def test_claim_has_expected_verdict(scenario_id, claim_id, runs_of):
    scenario = oa.load_scenario(scenario_id)
    result = next(r for r in check_claims(scenario, runs_of(scenario_id)) if r.claim.id == claim_id)
    assert math.isfinite(result.measured) or result.claim.measure == "diverged_at"
    assert result.holds == result.claim.expect, (
        f"{scenario_id} {claim_id}: measured {result.measured:.6g}, "
        f"check {result.claim.measure} {result.claim.op} {result.claim.threshold}")


def test_expected_non_reproduction_is_data_with_a_reason():
    claims = [c for sid in oa.paper_ids() for c in oa.load_scenario(sid).claims if not c.expect]
    assert [c.id for c in claims] == ["linear-input-u-negative"]
    assert "positive" in claims[0].reason


def test_stick_slip_matches_independent_solution(runs_of):
    """SPEC section 8: DOP853 (rtol 1e-10) and Radau agree on K1 -> -1262.24, phi -> 2.5."""
    traj = runs_of("stick-slip")["main"]
    assert traj["K1"][-1] == pytest.approx(-1262.24, rel=1e-5)
    assert traj["phi"][-1] == pytest.approx(2.5, rel=1e-6)


def test_relay_m1_divergence_keeps_trajectory(runs_of, tmp_path):
    traj = runs_of("input-relay")["relay-M1"]
    assert traj.diverged and traj.t_stop < 10
    assert "diverged at t =" in traj.message and "exceeds the divergence bound" in traj.message
    assert traj.t[-1] <= traj.t_stop and traj.t_stop - traj.t[-1] < 0.011
    path = traj.to_csv(tmp_path / "m1.csv")
    table = np.genfromtxt(path, delimiter=",", names=True)
    assert table["t"][-1] == pytest.approx(traj.t[-1])
    assert len(table) == len(traj.t) > 100
