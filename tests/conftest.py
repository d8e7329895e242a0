"""Shared fixtures (the paper scenario flown once per session) and the test markers.

Every test is either ``unit`` (in one process, no subprocess, socket, JSBSim or whole-scenario run: the set
``make test-fast`` runs) or ``integration`` (everything else).  A test module is listed in exactly one of the two
module lists below; in a unit module, a test is integration when it is marked so explicitly, is marked ``slow``
or ``jsbsim``, or uses a fixture that flies a whole scenario (``INTEGRATION_FIXTURES``).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from sitl.run import RunLog, run_scenario
from sitl.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"

UNIT_MODULES = frozenset({
    "test_baselines", "test_bridge_mapping", "test_dispersion", "test_dob", "test_fcs_autopilot", "test_formation_law",
    "test_graph_observer", "test_ground_station_guidance", "test_head_on", "test_hocbf", "test_mavlink_signing",
    "test_metrics", "test_nominal", "test_outputs", "test_overrides", "test_qp", "test_sampled_data", "test_scale",
    "test_scenario", "test_speed_paths", "test_swarm_faults",
})
INTEGRATION_MODULES = frozenset({
    "test_bad_scenarios", "test_cli", "test_cli_messages", "test_closed_loop", "test_compare", "test_digests",
    "test_docs_commands", "test_formation_law_jsbsim", "test_ground_station", "test_ground_station_docs",
    "test_ground_station_hostile", "test_ground_station_mavproxy", "test_ground_station_mavsdk",
    "test_ground_station_takeover", "test_honest_runs", "test_jsbsim_plant", "test_lockstep_waits",
    "test_mavlink_hygiene", "test_mavlink_link_loss", "test_mavlink_lockstep", "test_mavlink_mavproxy",
    "test_mavlink_security", "test_mavlink_sequence", "test_monte_carlo", "test_recorder", "test_sweep",
})
#: Fixtures that fly a whole scenario: a unit-module test that uses one is an integration test.
INTEGRATION_FIXTURES = frozenset({"paper_run", "mpc_crossing"})
#: Markers that make a test an integration test wherever it is.
INTEGRATION_MARKERS = ("integration", "slow", "jsbsim")


def _is_integration(item: pytest.Item) -> bool:
    module = Path(str(item.fspath)).stem
    if module in INTEGRATION_MODULES:
        return True
    if module not in UNIT_MODULES:
        raise pytest.UsageError(f"tests/{module}.py is in neither UNIT_MODULES nor INTEGRATION_MODULES "
                                "of tests/conftest.py")
    if any(item.get_closest_marker(name) is not None for name in INTEGRATION_MARKERS):
        return True
    return bool(INTEGRATION_FIXTURES & set(getattr(item, "fixturenames", ())))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        item.add_marker(pytest.mark.integration if _is_integration(item) else pytest.mark.unit)


@pytest.fixture(scope="session")
def paper_scenario() -> Scenario:
    return load_scenario(SCENARIOS / "paper_5uav.toml")


@pytest.fixture(scope="session")
def paper_run(paper_scenario: Scenario) -> RunLog:
    return run_scenario(paper_scenario)
