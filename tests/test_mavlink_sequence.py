"""MAVLink sequence numbers: every link counts its own, up by one per frame, mod 256.

A receiver that counts sequence gaps (as MAVProxy's ``link`` does) must see none: on the plant's links to
its agent and to a ground station (telemetry, resends and ACKs to one peer only), on the agent's link to its
plant, on the swarm link (resends included), and on every link of a real ``jsbsim_5uav`` run.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import textwrap
import time
from pathlib import Path

import pytest
from _gcs_session import MavproxySession
from _mavlink_util import ROOT, SCENARIO, free_bases, port_sets, sitl_argv

from bridge.agent_link import AgentLink, ProfileSettings
from bridge.commands import CommandLimits
from bridge.lockstep import TickClock
from bridge.mapping import MotionCommand, SwarmPacket, VehicleSample, encode_agent_heartbeat
from bridge.plant_endpoint import PlantEndpoint
from bridge.swarm import NetworkModel, SwarmHub
from bridge.wire import COMP_AGENT, SEQ_MODULUS, SeqTracker, UdpSocket, frame, mavlink, new_codec, wait_readable

LIMITS = CommandLimits(1.0, 0.35, 14.0, 28.0)
CLOCK = TickClock(20)
#: More ticks than one turn of the counter, so the wrap from 255 to 0 is crossed.
N_TICKS = 300
HOST = "127.0.0.1"
LINK_CONNECT_S = 15.0
"""How long MAVProxy may take to detect the vehicle, and to answer ``link`` [s]."""
LINK_LISTEN_S = 8.0
"""How long MAVProxy counts the plant's frames before ``link`` [s]."""


def _drain(sock: UdpSocket, tracker: SeqTracker) -> int:
    """Feed every frame waiting on ``sock`` to ``tracker``; returns the number of frames."""
    n = 0
    while wait_readable([sock], 0.05) and (got := sock.receive()) is not None:
        data, pos = got[0], 0
        while pos + 10 <= len(data):
            tracker.see(data[pos:pos + 10])
            pos += 12 + data[pos + 1] + (13 if data[pos + 2] & 1 else 0)
            n += 1
    return n


def _sample(k: int) -> VehicleSample:
    return VehicleSample(CLOCK.time_ms(k), 20.0 * k * CLOCK.dt_s, 0.0, -100.0, 20.0, 0.0, 0.0)


def test_tracker_counts_gaps_like_mavproxy_and_wraps() -> None:
    t = SeqTracker()
    for seq in [*range(250, 256), 0, 1, 2, 5]:  # a wrap, then 3 and 4 lost
        t.see(bytes([0xFD, 0, 0, 0, seq, 1, 1, 0, 0, 0]))
    assert (t.frames, t.gaps) == (10, 2)
    t.see(bytes([0xFD, 0, 0, 0, 5, 1, 1, 0, 0, 0]))  # a repeated frame counts as a full turn lost
    assert t.gaps == 2 + SEQ_MODULUS - 1


def test_frame_advances_the_sequence_per_codec() -> None:
    a, b = new_codec(1, 1), new_codec(1, 1)
    msg = mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3)
    seqs = [frame(a, msg)[4] for _ in range(SEQ_MODULUS + 2)]
    assert seqs[:3] == [0, 1, 2] and seqs[SEQ_MODULUS:] == [0, 1]
    assert frame(b, msg)[4] == 0  # another link starts its own count


def test_plant_links_have_no_gaps_with_resends_and_acks_to_one_peer() -> None:
    with UdpSocket(HOST, 0) as agent_rx, UdpSocket(HOST, 0) as gcs, \
            PlantEndpoint(1, (HOST, 0), LIMITS, CLOCK, 20.0, static_peers=(gcs.address,)) as plant:
        to_gcs, to_agent = SeqTracker(), SeqTracker()
        agent_rx.send(encode_agent_heartbeat(new_codec(1, COMP_AGENT)), plant.socket.address)  # the agent's hello
        wait_readable([plant.socket], 0.2)
        plant.poll()
        gcs_codec = new_codec(255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
        speed = mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 0, 21, -1, 0, 0, 0, 0)
        for k in range(N_TICKS):
            plant.publish(k, _sample(k), 20.0, heartbeat=k % 50 == 0)
            if k % 7 == 0:
                plant.resend()
            if k % 11 == 0:  # a command from the ground station: its ACK goes to the ground station only
                gcs.send(frame(gcs_codec, speed), plant.socket.address)
                wait_readable([plant.socket], 0.2)
                plant.poll()
            _drain(gcs, to_gcs)
            _drain(agent_rx, to_agent)
        assert to_agent.frames > N_TICKS and to_gcs.frames > N_TICKS // 5
        assert (to_agent.gaps, to_gcs.gaps) == (0, 0)
        assert plant.counters.acks_sent == len(range(0, N_TICKS, 11))


def test_agent_link_and_swarm_link_have_no_gaps_with_resends() -> None:
    base, _ = free_bases(2)
    with PlantEndpoint(1, (HOST, base + 1), LIMITS, CLOCK, 20.0) as plant, \
            AgentLink(1, (HOST, base + 1), CLOCK, ProfileSettings("guided", 1.0, 14.0, 28.0)) as link:
        link.hello()
        for k in range(N_TICKS // 2):
            link.send(MotionCommand(CLOCK.time_ms(k), 0.1, 0.01), 20.0)
            if k % 5 == 0:
                link.resend()
            wait_readable([plant.socket], 0.05)
            plant.poll()
        assert plant.guard.seq.frames > N_TICKS and plant.guard.seq.gaps == 0
    net = NetworkModel(delay_ticks=1)
    with SwarmHub([1], [1, 2], (HOST, base + 11), [(HOST, base + 12)], net, CLOCK, N_TICKS) as h1, \
            SwarmHub([2], [1, 2], (HOST, base + 12), [(HOST, base + 11)], net, CLOCK, N_TICKS) as h2:
        for k in range(N_TICKS):
            h1.publish([SwarmPacket(1, CLOCK.time_us(k), (0.0, 0.0, 20.0, 0.0), (0.0,) * 6)])
            if k % 9 == 0:
                h1.resend()
            h2.poll(0.01)
        h2.poll(0.05)
        assert h2.seq.frames > N_TICKS and h2.seq.gaps == 0


# ---- a whole run ----------------------------------------------------------------------------------------
#: Imported by every process of the run (it is on PYTHONPATH): records each process's sequence trackers.
SITECUSTOMIZE = textwrap.dedent("""
    import atexit, json, os
    from bridge import wire
    _trackers = []
    _init = wire.SeqTracker.__init__
    def _tracked(self):
        _init(self)
        _trackers.append(self)
    wire.SeqTracker.__init__ = _tracked
    def _dump():
        with open(os.path.join({out!r}, "seq_%d.json" % os.getpid()), "w") as f:
            json.dump([[t.frames, t.gaps] for t in _trackers], f)
    atexit.register(_dump)
""")
RUN_S = 6.0
#: Agents in three processes, so the swarm link crosses UDP between hubs.
GROUPING = ("--plants-per-process", "2", "--agents-per-process", "2")


@pytest.mark.slow
@pytest.mark.jsbsim
def test_every_link_of_a_jsbsim_5uav_run_has_no_sequence_gaps(tmp_path: Path) -> None:
    """Plant -> agent, agent -> plant and swarm links of a lockstep run, counted by their receivers."""
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(SITECUSTOMIZE.format(out=str(tmp_path)))
    plant_base, swarm_base = free_bases()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(hook), str(ROOT)])}
    proc = subprocess.run(
        sitl_argv("run", str(SCENARIO), "--out", str(tmp_path / "run"), "--quiet", "--no-record",
                  "--set", f"duration_s={RUN_S}", *port_sets(plant_base, swarm_base), *GROUPING),
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    counts = [c for path in tmp_path.glob("seq_*.json") for c in json.loads(path.read_text())]
    frames = sum(f for f, _ in counts)
    gaps = sum(g for _, g in counts)
    # 5 plants' guards + 5 agent links' guards + 3 swarm hubs: each heard a tick's traffic every 20 ms
    assert len([c for c in counts if c[0] > 0]) == 13, counts
    assert frames > 10 * RUN_S / CLOCK.dt_s, counts
    assert gaps == 0, counts


@pytest.mark.slow
@pytest.mark.jsbsim
def test_mavproxy_link_reports_no_loss(tmp_path: Path) -> None:
    pytest.importorskip("MAVProxy")
    plant_base, _ = free_bases()
    plant = subprocess.Popen(
        sitl_argv("plant", str(SCENARIO), "--uav", "1", "--clock", "wall", "--duration", "30",
                  *port_sets(plant_base, plant_base + 10)),
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    gcs = MavproxySession(plant_base + 1, tmp_path, modules="link")
    try:
        gcs.expect("Detected vehicle 1:1", LINK_CONNECT_S)
        time.sleep(LINK_LISTEN_S)
        gcs.command("link", r"\d+ packets", LINK_CONNECT_S)
    finally:
        out = gcs.close()
        plant.terminate()
        plant.wait(timeout=30)
    m = re.search(r"\((\d+) packets, .*?(\d+) lost, ([\d.]+)% loss", out)
    assert m, out
    assert int(m.group(1)) > 100 and int(m.group(2)) == 0 and float(m.group(3)) == 0.0, out

