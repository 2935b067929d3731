"""Scenarios as data: the paper's experiments (``paper/*.toml``) and user files."""

from .scenario import Claim, Scenario, load_scenario, paper_ids

__all__ = ["Claim", "Scenario", "load_scenario", "paper_ids"]
