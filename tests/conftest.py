"""Shared fixtures: the paper scenario flown once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from sitl.run import RunLog, run_scenario
from sitl.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


@pytest.fixture(scope="session")
def paper_scenario() -> Scenario:
    return load_scenario(SCENARIOS / "paper_5uav.toml")


@pytest.fixture(scope="session")
def paper_run(paper_scenario: Scenario) -> RunLog:
    return run_scenario(paper_scenario)
