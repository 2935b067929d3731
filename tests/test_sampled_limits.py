"""The largest sampling period at which a scenario's claims still hold (``oscadapt max-ts``).

Each limit found is checked by simulating again: at the period found every claim of the run
has its expected verdict, at the period beyond it the claim named fails.
"""

from __future__ import annotations

import warnings

import pytest

import oscadapt as oa
from oscadapt.claims import check_claims
from oscadapt.digital.limits import sampling_limit


def _verdicts(sc, Ts, method="exact"):
    sampled = sc.with_overrides({"controller.sample_period": Ts, "controller.sample_method": method})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", oa.DivergenceWarning)
        traj = oa.simulate(sampled, engine="fast")
    return {r.claim.id: r for r in check_claims(sampled, {"main": traj}) if r.claim.run == "main"}


@pytest.fixture(scope="module")
def hardening():
    sc = oa.load_scenario("hardening-spring")
    return sc, sampling_limit(sc, rtol=0.05)


def test_the_limit_keeps_every_claim_and_beyond_it_the_named_claim_fails(hardening):
    sc, limit = hardening
    assert limit.period is not None and limit.beyond is not None
    assert limit.period < limit.beyond <= 1.05 * limit.period + 1e-15
    assert all(r.as_expected for r in _verdicts(sc, limit.period).values())
    beyond = _verdicts(sc, limit.beyond)
    assert not beyond[limit.failing.claim.id].as_expected
    assert limit.failing.measured == pytest.approx(beyond[limit.failing.claim.id].measured, nan_ok=True)
    line = limit.summary()
    assert "hardening-spring" in line and limit.failing.claim.id in line and "\n" not in line


def test_a_larger_adaptation_gain_lowers_the_largest_safe_period(hardening):
    """Owens' effect: gains that grow faster leave less room for sampling."""
    sc, limit = hardening
    faster = sampling_limit(sc.with_overrides({"controller.lambda3": 500.0}), rtol=0.05)
    assert faster.period is not None and faster.period < limit.period


@pytest.mark.parametrize("kwargs, message", [
    ({"method": "zoh"}, "method = 'zoh'"),
    ({"run": "nope"}, "variant = 'nope'"),
    ({"smallest": 1.0, "largest": 0.5}, "smallest = 1"),
    ({"rtol": 0.0}, "rtol = 0"),
])
def test_bad_arguments_are_refused_naming_them(kwargs, message):
    with pytest.raises(oa.OscadaptError, match=message):
        sampling_limit("hardening-spring", **kwargs)


def test_a_run_without_claims_is_refused():
    sc = oa.load_scenario("input-relay")
    without = next((v for v in sc.variant_names if not any(c.run == v for c in sc.claims)), None)
    assert without is not None
    with pytest.raises(oa.ScenarioError, match=f"run '{without}' has no claims"):
        sampling_limit(sc, without)


def test_the_cli_prints_the_limit_in_one_line(capsys):
    from oscadapt.cli import main

    assert main(["max-ts", "deadzone-stiffness"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and out[0].startswith("deadzone-stiffness (main, exact)")
    assert main(["max-ts", "deadzone-stiffness", "--method", "zoh"]) == 2
    assert "method = 'zoh'" in capsys.readouterr().err
