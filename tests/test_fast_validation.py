"""The fast (numba) engine agrees with the reference engine on every paper scenario and variant:
r within 1e-5 at every output sample, K1, K2, phi at the end within 1e-3 relative to each
signal's largest magnitude, the same status, and every claim with the same verdict."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.claims import check_claims


@pytest.mark.parametrize("scenario_id", oa.paper_ids())
def test_fast_agrees_with_reference(scenario_id, runs_of):
    scenario = oa.load_scenario(scenario_id)
    reference = runs_of(scenario_id)
    fast = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", oa.DivergenceWarning)
        for name in ["main", *scenario.variant_names]:
            fast[name] = oa.simulate(scenario.variant(name), engine="fast")
    for name, ref in reference.items():
        got = fast[name]
        assert got.status == ref.status, name
        n = min(len(got.t), len(ref.t))
        assert abs(len(got.t) - len(ref.t)) <= 1
        np.testing.assert_allclose(got.t[:n], ref.t[:n], atol=1e-12)
        assert np.max(np.abs(got["r"][:n] - ref["r"][:n])) < 1e-5, name
        for key in ("K1", "K2", "phi"):
            scale = max(float(np.max(np.abs(ref[key][:n]))), 1e-12)
            assert abs(got[key][n - 1] - ref[key][n - 1]) / scale < 1e-3, (name, key)
    assert [r.holds for r in check_claims(scenario, fast)] == \
        [r.holds for r in check_claims(scenario, reference)]


def test_unknown_engine_is_refused():
    with pytest.raises(oa.ParameterError, match="engine = 'warp'"):
        oa.simulate("hardening-spring", engine="warp")


def test_batch_equals_single_runs():
    lams = np.array([1.0, 10.0, 100.0])
    runs = oa.simulate_many("hardening-spring", {"controller.lambda3": lams})
    summary = oa.simulate_many("hardening-spring", {"controller.lambda3": lams}, summary=True)
    for i, lam in enumerate(lams):
        single = oa.simulate(oa.load_scenario("hardening-spring").with_overrides({"controller.lambda3": lam}),
                             engine="fast")
        np.testing.assert_array_equal(runs[i]["r"], single["r"])
        np.testing.assert_array_equal(runs[i]["phi"], single["phi"])
        last = single.t >= 0.9 * single.t[-1] - 1e-9
        err = np.max(np.maximum(np.abs(single["x1"][last]), np.abs(single["x2"][last])))
        assert summary.err_final[i] == pytest.approx(err, rel=1e-6, abs=1e-12)
        assert summary.final_abs_x1[i] == pytest.approx(abs(single["x1"][-1]), rel=1e-9, abs=1e-15)
