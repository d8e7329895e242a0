"""Operator take-over in a lockstep jsbsim_5uav run: at t = 40 s a ground station sends UAV 3 (GUIDED goto) to
a point 350 m to the right of its track, across the formation's side, and gives it back (mode GUIDED) 15 s later.

While the operator flies it, the plant flies the operator's path and not the agent's commands (which still
release the lockstep ticks) and UAV 3's swarm packets say it does not fly the formation (the others' rows take
it as a non-cooperative body); both hand-overs and both changes of the flag are events of the summary; there
is no collision; the other four UAVs keep their slots (all four within 5 m 30 s after the take-over, 2 and 5
having passed the north-east leg's obstacle meanwhile, and at the end); UAV 3 rejoins its slot after it is given
back.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from _gcs_session import TANGENT, operator_key_file
from _mavlink_util import ROOT, SCENARIO, free_bases, load_parts, port_sets, reaped, sitl_argv

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from sitl.leader import LeaderTrajectory
from sitl.scenario import load_scenario

pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]

DURATION_S = 130.0
"""The scenario's own length [s]: UAV 3 is back within SLOT_TOL_M of its slot from about 104 s on."""
T_TAKE_S, T_BACK_S = 40.0, 55.0
UAV = 3
AHEAD_M, RIGHT_M = 150.0, 350.0
"""Where the operator sends UAV 3, from where it is at the take-over, along and to the right of its course."""
SLOT_TOL_M = 5.0
BACK_IN_SLOT_S = 30.0
"""The other four UAVs are within SLOT_TOL_M of their slots this long [s] after the take-over."""
FORMATION_MODE = 15
FLAG_LAG_S = 0.1
"""The agent hears who flies its UAV in the HEARTBEAT its plant adds to the first tick after a hand-over."""
RUN_TIMEOUT_S = 900.0


def _operator(port: int, run: subprocess.Popen[str], key: bytes) -> None:
    """The ground-station script: goto at T_TAKE_S, mode GUIDED at T_BACK_S (sim time of the telemetry), its
    commands signed with the run's operator ``key``."""
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    gcs.setup_signing(key, sign_outgoing=True)
    stage = 0
    try:
        while run.poll() is None and stage < 2:
            gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            m = gcs.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=1.0)
            if m is None:
                continue
            t_s = m.time_boot_ms / 1000.0
            if stage == 0 and t_s >= T_TAKE_S:
                c = math.atan2(m.vy, m.vx)
                north = m.x + AHEAD_M * math.cos(c) - RIGHT_M * math.sin(c)
                east = m.y + AHEAD_M * math.sin(c) + RIGHT_M * math.cos(c)
                lat, lon = TANGENT.to_geodetic_deg(north, east)
                gcs.mav.command_int_send(UAV, 1, mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                         mavutil.mavlink.MAV_CMD_DO_REPOSITION, 0, 0, -1,
                                         mavutil.mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, 0,
                                         round(lat * 1e7), round(lon * 1e7), 100.0)
                stage = 1
            elif stage == 1 and t_s >= T_BACK_S:
                gcs.mav.command_long_send(UAV, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                                          mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, FORMATION_MODE,
                                          0, 0, 0, 0, 0)
                stage = 2
    finally:
        gcs.close()


def test_an_operator_takes_uav_3_out_of_the_formation_and_gives_it_back(tmp_path: Path) -> None:
    plant_base, swarm_base = free_bases()
    out = tmp_path / "run"
    key_file, key = operator_key_file(tmp_path)
    run = subprocess.Popen(
        sitl_argv("run", str(SCENARIO), "--out", str(out), "--quiet", "--no-record",
                  "--set", f"duration_s={DURATION_S}", *port_sets(plant_base, swarm_base),
                  "--set", f'mavlink.signing_key_file="{key_file}"'),
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    with reaped(run):
        _operator(plant_base + UAV, run, key)
        _, err = run.communicate(timeout=RUN_TIMEOUT_S)
    assert run.returncode == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] and summary["collisions"] == 0, summary
    events = [(e["t_s"], e["text"]) for e in summary["link_events"] if e["uav"] == UAV and e["kind"] == "operator"]
    assert len(events) == 2 and events[0][0] == pytest.approx(T_TAKE_S, abs=0.5), events
    assert "operator flies" in events[0][1] and "agent flies" in events[1][1]
    t_back = events[1][0]
    # the swarm is told: UAV 3's packets say it does not fly the formation from the next tick on
    swarm = [(e["t_s"], e["text"]) for e in summary["link_events"] if e["uav"] == UAV and e["kind"] == "swarm"]
    assert len(swarm) == 2 and "non-cooperative body" in swarm[0][1] and "cooperative again" in swarm[1][1], swarm
    assert events[0][0] <= swarm[0][0] <= events[0][0] + FLAG_LAG_S, (events, swarm)
    assert t_back <= swarm[1][0] <= t_back + FLAG_LAG_S, (events, swarm)
    parts = load_parts(out)
    plant, agent = parts["plant_1"], parts["agent_1"]
    s = load_scenario(SCENARIO)
    dt = s.control_dt_s
    k = int(plant["ticks_done"])
    col = list(plant["uav_ids"]).index(UAV)
    # while the operator flies, the plant does not fly the agent's commands; before and after, it does
    applied, sent = plant["extra__a_applied"][:k, col], agent["a_cmd"][:k, list(agent["uav_ids"]).index(UAV)]
    take, back = round(T_TAKE_S / dt), round(t_back / dt)
    assert not np.allclose(applied[take + 1:back], sent[take + 1:back], atol=1e-3)
    np.testing.assert_allclose(applied[:take], sent[:take], atol=2e-5)
    np.testing.assert_allclose(applied[back + 1:], sent[back + 1:], atol=2e-5)
    # slots
    leader = LeaderTrajectory(s.leader, k * dt, dt)
    lead = np.array([leader.state_at_index(i)[:2] for i in range(k + 1)])
    slot = np.array([u.slot_ned_m for u in s.uav])
    err = np.hypot(*(plant["position_m"][: k + 1] - (lead[:, None, :] + slot[None])).transpose(2, 0, 1))
    ids = list(plant["uav_ids"])
    later = take + round(BACK_IN_SLOT_S / dt)
    others = [ids.index(i) for i in ids if i != UAV]
    assert (err[later, others] < SLOT_TOL_M).all(), err[later]
    assert (err[k, others] < SLOT_TOL_M).all(), err[k]
    away = err[back, col]
    assert away > 100.0  # it was taken far out ...
    assert err[k, col] < SLOT_TOL_M, (away, err[k, col])  # ... and is back in its slot
