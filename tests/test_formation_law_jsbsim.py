"""The lookahead law on the fw110 (JSBSim over MAVLink): no wing rocking in settled flight, recovery after the
obstacles, a tight final formation in calm air."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from _mavlink_util import SCENARIO, free_bases, port_sets, run_sitl

from sitl.builders import nominal_law
from sitl.merge import merge_parts
from sitl.scenario import load_scenario
from sitl.settling import settling_report

pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]

#: Acceptance of the wing-rocking and recovery figures (issue 12).
OMEGA_P2P_MAX_RAD_S = 0.01
ROLL_P2P_MAX_DEG = 1.0
RECOVERY_AFTER_OBSTACLES_S = 25.0
FINAL_ERROR_MAX_M = 0.5
RUN_TIMEOUT_S = 1800.0


def test_no_wing_rocking_and_recovery_on_jsbsim_5uav(tmp_path: Path) -> None:
    plant_base, swarm_base = free_bases()
    sets = port_sets(plant_base, swarm_base)
    proc = run_sitl("run", str(SCENARIO), "--out", str(tmp_path), "--quiet", "--no-record", *sets,
                    timeout_s=RUN_TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["completed"] and summary["collisions"] == 0
    s = load_scenario(SCENARIO, [a for a in sets if a != "--set"])
    assert nominal_law(s) == "lookahead"
    log = merge_parts(s, tmp_path / "parts", 1.0)
    rep = settling_report(s, log, log.extras.get("roll_rad"))
    assert max(rep["omega_cmd_p2p_rad_s"]) <= OMEGA_P2P_MAX_RAD_S, rep
    assert rep["roll_p2p_deg"] is not None and max(rep["roll_p2p_deg"]) <= ROLL_P2P_MAX_DEG, rep
    assert rep["recovered_s"] is not None
    assert rep["recovered_s"] - rep["last_obstacle_passed_s"] <= RECOVERY_AFTER_OBSTACLES_S, rep
    assert summary["final_formation_error_m"] < FINAL_ERROR_MAX_M
