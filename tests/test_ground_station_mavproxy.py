"""MAVProxy 1.8.75 (scripted, no GUI) against a plant endpoint, as against an ArduPlane: in a wall-clock run of
one plant, and in a lockstep run of the whole jsbsim_5uav stack (the ground station takes UAV 4 over).

param fetch gets every parameter and a param set shows in flight; wp load of a 4-point mission then mode AUTO
flies it, each waypoint reached within its acceptance radius (checked on the plant's own record); mode GUIDED
then guided LAT LON ALT flies there and loiters; mode RTL returns home; link shows 0 % loss; arm and disarm
behave as ArduPlane's in the air.
"""

from __future__ import annotations

import math
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from _gcs_session import (
    NEAR_M,
    OPERATOR_PASSPHRASE,
    RADIUS_M,
    RUN_S,
    SPEEDUP,
    TANGENT,
    MavproxySession,
    operator_key_file,
    write_mission,
)
from _mavlink_util import ROOT, SCENARIO, free_bases, load_parts, port_sets, sitl_argv, wait_for

pytest.importorskip("MAVProxy")
pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]

LOITER_RAD_M = 120.0
"""WP_LOITER_RAD set over MAVLink: the guided loiter must fly this radius."""
LEG_M = 250.0
MISSION_TIMEOUT_S = 240.0
"""Wall time the mission may take [s] (about 60 s of flight; the lockstep run may be slower than real time)."""
SET_SETTLE_S = 2.0
STOP_TIMEOUT_S = 60.0
"""How long a plant or run may take to stop and write its outputs after Ctrl-C [s]."""


def _script(gcs: MavproxySession, tmp: Path) -> dict[str, object]:
    """The scripted session; returns what the plant's record is checked against."""
    gcs.expect(r"Detected vehicle \d+:1", 60.0)
    count = int(gcs.command("param fetch", r"Received (\d+) parameters", 60.0).group(1))
    assert count > 10
    gcs.send(f"param set WP_LOITER_RAD {LOITER_RAD_M:g}")
    time.sleep(SET_SETTLE_S)  # MAVProxy queues the set
    got = gcs.command("param fetch WP_LOITER_RAD", r"WP_LOITER_RAD = ([\d.]+)", 10.0)  # read back from the plant
    assert float(got.group(1)) == LOITER_RAD_M
    # a 4-point mission around a square ahead and to the right of where the aircraft is now
    n0, e0 = gcs.position_ned()
    points = [(n0 + 200.0, e0 + 150.0), (n0 + 200.0, e0 + 150.0 + LEG_M), (n0 - 50.0, e0 + 150.0 + LEG_M),
              (n0 - 50.0, e0 + 150.0)]
    gcs.command(f"wp load {write_mission(tmp / 'mission.txt', points, RADIUS_M, 100.0)}", r"Sent all 5 waypoints",
                30.0)
    gcs.command("mode AUTO", r"DO_SET_MODE: ACCEPTED")
    for seq in range(1, 5):
        gcs.expect(rf"Reached waypoint #{seq}\b", MISSION_TIMEOUT_S)
    gcs.expect(r"Mission complete, changing mode to RTL", 30.0)
    # guided goto: fly to a point and loiter about it at the radius just set
    gcs.command("mode GUIDED", r"DO_SET_MODE: ACCEPTED")
    n1, e1 = gcs.position_ned()
    target = (n1 + 500.0, e1 - 300.0)
    lat, lon = TANGENT.to_geodetic_deg(*target)
    gcs.command(f"guided {lat:.7f} {lon:.7f} 100", r"DO_REPOSITION: ACCEPTED")
    gcs.wait_near(*target, LOITER_RAD_M + NEAR_M, MISSION_TIMEOUT_S, hold_s=10.0)
    guided_t = gcs.position_ned()
    assert abs(math.hypot(guided_t[0] - target[0], guided_t[1] - target[1]) - LOITER_RAD_M) < NEAR_M
    gcs.command("mode RTL", r"DO_SET_MODE: ACCEPTED")
    gcs.wait_near(0.0, 0.0, LOITER_RAD_M + NEAR_M, MISSION_TIMEOUT_S * 2, hold_s=5.0)
    link = gcs.command("link", r"\((\d+) packets, .*?(\d+) lost, ([\d.]+)% loss")
    assert int(link.group(1)) > 100 and int(link.group(2)) == 0 and float(link.group(3)) == 0.0
    gcs.command("arm throttle", r"COMPONENT_ARM_DISARM: ACCEPTED")
    gcs.command("disarm", r"COMPONENT_ARM_DISARM: FAILED")
    gcs.command("disarm force", r"COMPONENT_ARM_DISARM: DENIED")
    return {"points": points, "target": target}


def _session(port: int, tmp: Path, flight: subprocess.Popen[str], first: str = "") -> dict[str, object]:
    """The scripted session against the plant on ``port`` (MAVProxy's ``first`` line before it), then the
    ``flight`` it belongs to is stopped as Ctrl-C would; what ``_script`` returns."""
    gcs = MavproxySession(port, tmp)
    if first:
        gcs.send(first)
    try:
        plan = _script(gcs, tmp)
    finally:
        out = gcs.close()
        flight.send_signal(signal.SIGINT)
        flight.communicate(timeout=STOP_TIMEOUT_S)
    assert "Traceback" not in out, out
    return plan


def _check_track(track: np.ndarray, plan: dict[str, object]) -> None:
    """Every waypoint was passed within its acceptance radius, by the plant's own record."""
    points = plan["points"]
    assert isinstance(points, list)
    for n, e in points:
        assert np.hypot(track[:, 0] - n, track[:, 1] - e).min() <= RADIUS_M


def test_mavproxy_flies_a_wall_clock_plant_like_an_arduplane(tmp_path: Path) -> None:
    plant_base, _ = free_bases()
    part = tmp_path / "plant.npz"
    plant = subprocess.Popen(
        sitl_argv("plant", str(SCENARIO), "--uav", "1", "--clock", "wall", "--speedup", str(SPEEDUP),
                  "--duration", str(RUN_S),
                  "--part", str(part), *port_sets(plant_base, plant_base + 10)),
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True)
    plan = _session(plant_base + 1, tmp_path, plant)
    assert wait_for(part.is_file, 10.0)
    with np.load(part) as p:
        track = p["position_m"][: int(p["ticks_done"]) + 1, 0]
        kinds = list(p["event_kind"])
    _check_track(track, plan)
    assert kinds.count("param") == 1 and kinds.count("mission") >= 4


def test_mavproxy_takes_uav_4_of_a_lockstep_jsbsim_5uav_run(tmp_path: Path) -> None:
    plant_base, swarm_base = free_bases()
    run = subprocess.Popen(
        sitl_argv("run", str(SCENARIO), "--out", str(tmp_path / "run"), "--quiet", "--no-record",
                  "--set", f"duration_s={RUN_S}", *port_sets(plant_base, swarm_base),
                  "--set", f'mavlink.signing_key_file="{operator_key_file(tmp_path)[0]}"'),
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    # a sitl run's plants take commands signed with its key only
    plan = _session(plant_base + 4, tmp_path, run, first=f"signing key {OPERATOR_PASSPHRASE}")
    parts = load_parts(tmp_path / "run")
    plant = next(p for p in parts.values() if "uav_ids" in p and 4 in p["uav_ids"] and "position_m" in p)
    col = list(plant["uav_ids"]).index(4)
    track = plant["position_m"][: int(plant["ticks_done"]) + 1, col]
    _check_track(track, plan)
    texts = [str(t) for t in plant["event_text"]]
    assert any(re.search(r"-> AUTO .*operator flies", t) for t in texts), texts
    assert any(re.search(r"-> GUIDED .*agent flies", t) for t in texts), texts
