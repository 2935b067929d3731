"""The reference engine converges (SPEC section 7): a loose accuracy (rtol 1e-6, atol 1e-8, the
scenario's max_step: none but input-deadzone's 0.05) against a tighter solution (rtol 1e-10,
atol 1e-12, max_step 0.005) changes r by < 1e-4 and K1, K2, phi by < 1e-3 relative (to each
signal's largest magnitude) at every sample."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import oscadapt as oa

CASES = [(sid, v) for sid in oa.paper_ids() for v in ["main", *oa.load_scenario(sid).variant_names]]
LOOSE = {"solver.rtol": 1e-6, "solver.atol": 1e-8}
TIGHT = {"solver.rtol": 1e-10, "solver.atol": 1e-12, "solver.max_step": 0.005}


@pytest.mark.slow
@pytest.mark.parametrize("scenario_id, variant", CASES, ids=[f"{s}:{v}" for s, v in CASES])
def test_tightening_tolerance_changes_little(scenario_id, variant):
    scenario = oa.load_scenario(scenario_id).variant(variant)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", oa.DivergenceWarning)
        loose = oa.simulate(scenario.with_overrides(LOOSE))
        tight = oa.simulate(scenario.with_overrides(TIGHT))
    assert loose.status == tight.status
    n = min(len(loose.t), len(tight.t))
    assert abs(len(loose.t) - len(tight.t)) <= 1
    assert np.max(np.abs(loose["r"][:n] - tight["r"][:n])) < 1e-4
    for key in ("K1", "K2", "phi"):
        scale = max(float(np.max(np.abs(tight[key][:n]))), 1e-12)
        assert np.max(np.abs(loose[key][:n] - tight[key][:n])) / scale < 1e-3, key
