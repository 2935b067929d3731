"""Shared fixtures: each paper scenario is simulated once per test session."""

from __future__ import annotations

import warnings

import pytest

import oscadapt as oa
from oscadapt.reproduce import run_scenario

_RUNS: dict[str, dict] = {}


def paper_runs(scenario_id: str) -> dict:
    """The main run and every variant of a paper scenario (reference engine), cached."""
    if scenario_id not in _RUNS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", oa.DivergenceWarning)
            _RUNS[scenario_id] = run_scenario(oa.load_scenario(scenario_id))
    return _RUNS[scenario_id]


@pytest.fixture
def runs_of():
    return paper_runs
