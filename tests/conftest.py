"""Shared fixtures: each packaged scenario is simulated once per test session and engine."""

from __future__ import annotations

import warnings

import pytest

import oscadapt as oa
from oscadapt.reproduce import run_scenario

_RUNS: dict[tuple[str, str], dict] = {}


def scenario_runs(scenario_id: str, engine: str = "reference") -> dict:
    """The main run and every variant of a packaged scenario on ``engine``, cached."""
    if (scenario_id, engine) not in _RUNS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", oa.DivergenceWarning)
            _RUNS[scenario_id, engine] = run_scenario(oa.load_scenario(scenario_id), engine)
    return _RUNS[scenario_id, engine]


def paper_runs(scenario_id: str) -> dict:
    """The main run and every variant of a paper scenario (reference engine), cached."""
    return scenario_runs(scenario_id)


@pytest.fixture
def runs_of():
    return paper_runs
