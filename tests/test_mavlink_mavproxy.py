"""A real ground station: MAVProxy (PyPI `mavproxy`) against one plant endpoint in wall-clock mode.

MAVProxy must detect a fixed-wing vehicle, receive its position, and have a DO_CHANGE_SPEED ACKed and acted on.
"""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from _gcs_session import MavproxySession
from _mavlink_util import ROOT, SCENARIO, free_bases, port_sets, sitl_argv, wait_for

pytest.importorskip("MAVProxy")
pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]

PLANT_RUN_S = 30.0
"""Wall-clock length of the plant run [s]; the test stops it earlier."""
TARGET_SPEED_M_S = 22.0
INITIAL_SPEED_M_S = 19.0
"""UAV 1's start speed in jsbsim_5uav."""
SETTLE_S = 4.0
"""Waits for MAVProxy's answers, and half the time the speed change takes at 0.5 m/s^2 [s]."""
CONNECT_S = 15.0
MAV_TYPE_FIXED_WING = 1


def test_mavproxy_sees_a_fixed_wing_and_its_speed_command_is_acked_and_flown(tmp_path: Path) -> None:
    plant_base, _ = free_bases()
    part = tmp_path / "plant.npz"
    plant = subprocess.Popen(
        sitl_argv("plant", str(SCENARIO), "--uav", "1", "--clock", "wall", "--duration", str(PLANT_RUN_S),
                  "--part", str(part), *port_sets(plant_base, plant_base + 10)),
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    gcs = MavproxySession(plant_base + 1, tmp_path, modules="cmdlong")
    try:
        gcs.expect("Detected vehicle 1:1", CONNECT_S)
        hb = gcs.poll("status HEARTBEAT", r"HEARTBEAT \{type : (\d+)", SETTLE_S)
        pos = gcs.poll("status GLOBAL_POSITION_INT", r"GLOBAL_POSITION_INT \{time_boot_ms : \d+, lat : (\d+), "
                       r"lon : (\d+)", SETTLE_S)
        gcs.command("long DO_CHANGE_SPEED 0 22 -1", "DO_CHANGE_SPEED: ACCEPTED", SETTLE_S)
        time.sleep(2 * SETTLE_S)
        hud = gcs.poll("status VFR_HUD", r"VFR_HUD \{airspeed : [\d.]+, groundspeed : ([\d.]+)", SETTLE_S)
    finally:
        out = gcs.close()
        plant.terminate()
        plant.wait(timeout=30)
    assert int(hb.group(1)) == MAV_TYPE_FIXED_WING, out
    assert abs(int(pos.group(1)) / 1e7 - 47.3977) < 0.01 and abs(int(pos.group(2)) / 1e7 - 8.5456) < 0.01, out
    assert "Got COMMAND_ACK: DO_CHANGE_SPEED: ACCEPTED" in out, out
    assert float(hud.group(1)) > TARGET_SPEED_M_S - 0.3, out
    # the plant's own record: it flew from 19 m/s up to the commanded 22 m/s and held it
    assert wait_for(part.is_file, 10.0)
    with np.load(part) as p:
        speed = p["speed_m_s"][: int(p["ticks_done"]) + 1, 0]  # state rows 0..ticks_done
    assert speed[0] == pytest.approx(INITIAL_SPEED_M_S, abs=0.05)
    assert abs(speed[-1] - TARGET_SPEED_M_S) < 0.3
