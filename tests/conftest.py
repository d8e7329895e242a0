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
    "test_measured_wind",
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
#: Tests that mostly wait on a wall-clock plant (a ground station beside it): under ``make test``'s pytest-xdist
#: workers they form one group, run one after another on one worker while the other runs the CPU-bound rest.
WALL_CLOCK_TESTS = frozenset({
    "test_ground_station_docs.py::test_the_commands_of_the_page_work_as_written",
    "test_ground_station_mavproxy.py::test_mavproxy_flies_a_wall_clock_plant_like_an_arduplane",
    "test_ground_station_mavsdk.py::test_mavsdk_connects_reads_and_flies_a_plant[wall]",
    "test_mavlink_mavproxy.py::test_mavproxy_sees_a_fixed_wing_and_its_speed_command_is_acked_and_flown",
    "test_mavlink_sequence.py::test_mavproxy_link_reports_no_loss",
})
WALL_CLOCK_GROUP = "wall_clock"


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
        if item.nodeid.split("/")[-1] in WALL_CLOCK_TESTS:
            item.add_marker(pytest.mark.xdist_group(WALL_CLOCK_GROUP))


@pytest.fixture(scope="session")
def paper_scenario() -> Scenario:
    return load_scenario(SCENARIOS / "paper_5uav.toml")


@pytest.fixture(scope="session")
def paper_run(paper_scenario: Scenario) -> RunLog:
    return run_scenario(paper_scenario)
