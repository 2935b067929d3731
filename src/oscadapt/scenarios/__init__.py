"""Scenarios as data: the paper's experiments (``paper/*.toml``) and user files."""

from .scenario import Claim, Scenario, all_ids, load_scenario, paper_ids, scenario_ids

__all__ = ["Claim", "Scenario", "all_ids", "load_scenario", "paper_ids", "scenario_ids"]
