"""The scenarios beyond the paper (``scenarios/beyond``): every claim holds on both engines and
the engines agree on every run.

Agreement: same status; where a run finished, r within 1e-4 at every sample and the gains'
final values within 1e-3 (relative to max(1, |value|)). Under noise a gate's input grazes
its surface again and again; the time of a near-tangent crossing is ill-conditioned (an error
of the order of the square root of the tolerance), so the dead-zone's phi after 71 switches
differs by 2.6e-4 between the engines while the switch sequences agree. The event counts are
not compared here (tests/test_robust.py compares event sequences on loops where they are
well defined).
"""

from __future__ import annotations

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.claims import check_claims
from oscadapt.scenarios import scenario_ids

from conftest import scenario_runs

BEYOND = scenario_ids("beyond")


def _runs(sid: str, engine: str):
    return scenario_runs(sid, engine)


def test_the_collection_is_not_empty():
    assert {"drift", "saturation", "disturbance", "unknown-sign"} <= set(BEYOND)


@pytest.mark.parametrize("engine", ["fast", "reference"])
@pytest.mark.parametrize("sid", BEYOND)
def test_claims_hold(sid, engine):
    sc = oa.load_scenario(sid)
    assert sc.claims, f"{sid} has no claims"
    bad = [(r.claim.id, r.measured) for r in check_claims(sc, _runs(sid, engine)) if not r.as_expected]
    assert bad == []


@pytest.mark.parametrize("sid", BEYOND)
def test_engines_agree(sid):
    fast, ref = _runs(sid, "fast"), _runs(sid, "reference")
    assert fast.keys() == ref.keys()
    for name in ref:
        a, b = fast[name], ref[name]
        assert a.status == b.status, name
        if b.status != "ok":
            assert a.t_stop == pytest.approx(b.t_stop, rel=1e-3), name
            continue
        np.testing.assert_allclose(a.t, b.t, rtol=0, atol=1e-12)
        first = a.columns[0]
        np.testing.assert_allclose(a[first], b[first], rtol=0, atol=1e-4, err_msg=f"{name}: {first}")
        for col in ("K1", "K2", "phi", "k"):
            if col in b:
                assert a[col][-1] == pytest.approx(b[col][-1], rel=1e-3, abs=1e-3), f"{name}: {col}"
