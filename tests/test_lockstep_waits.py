"""The lockstep hand-over between plant and agent: each UAV flies as soon as its own command is in, a wait
may poll before it sleeps, and the supervisor turns polling off when its processes outnumber the CPUs."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from itertools import pairwise
from pathlib import Path

import pytest
from _hostile import PORT_BASES
from _mavlink_util import ROOT, port_free, wait_released

from bridge.agent_link import AgentLink, ProfileSettings
from bridge.commands import CommandLimits
from bridge.lockstep import TickClock
from bridge.mapping import MotionCommand, VehicleSample
from bridge.modes import GUIDED
from bridge.plant_endpoint import PlantEndpoint, wait_ready
from bridge.wire import UdpSocket, wait_readable
from sitl import mavlink_run
from sitl.mavlink_run import child_specs
from sitl.ports import PortReservation
from sitl.scenario import load_scenario

LIMITS = CommandLimits(a_max_m_s2=1.0, omega_max_rad_s=0.35, v_min_m_s=14.0, v_max_m_s=28.0)
DT_MS = 20
SPEED_M_S = 20.0
FAILSAFE_WAIT_S = 0.3
SCENARIO = ROOT / "scenarios" / "jsbsim_5uav.toml"


def _base() -> int:
    for base in PORT_BASES[2::4]:
        if all(port_free(base + k) for k in range(1, 4)):
            return base
    raise RuntimeError("no free port range in 19000-19999")


def _sample(k: int) -> VehicleSample:
    return VehicleSample(k * DT_MS, SPEED_M_S * k * DT_MS / 1000, 0.0, -100.0, SPEED_M_S, 0.0, 0.0)


def _fix_of(agent: AgentLink, plant: PlantEndpoint, k: int) -> None:
    deadline = time.monotonic() + 2.0
    while agent.take(k) is None:
        assert time.monotonic() < deadline, f"no telemetry of tick {k}"
        plant.poll()
        agent.poll()


def _open(k: int, plants: tuple[PlantEndpoint, ...], agents: tuple[AgentLink, ...]) -> None:
    """Publish tick k on every plant and wait until its agent has the telemetry."""
    for plant, agent in zip(plants, agents, strict=True):
        plant.publish(k, _sample(k), SPEED_M_S)
        _fix_of(agent, plant, k)


@contextmanager
def _two_uavs(clock: TickClock) -> Iterator[tuple[tuple[PlantEndpoint, ...], tuple[AgentLink, ...]]]:
    """Two plant endpoints of one process and their agents' links, tick 0 open and heard by both agents."""
    base = _base()
    with PlantEndpoint(1, ("127.0.0.1", base + 1), LIMITS, clock, SPEED_M_S) as p1, \
            PlantEndpoint(2, ("127.0.0.1", base + 2), LIMITS, clock, SPEED_M_S) as p2, \
            AgentLink(1, ("127.0.0.1", base + 1), clock, ProfileSettings()) as a1, \
            AgentLink(2, ("127.0.0.1", base + 2), clock, ProfileSettings()) as a2:
        a1.hello()
        a2.hello()
        _open(0, (p1, p2), (a1, a2))
        yield (p1, p2), (a1, a2)


@pytest.mark.parametrize("spin_s", [0.0, 0.002])
def test_each_endpoint_is_ready_as_soon_as_its_own_command_is_in(spin_s: float) -> None:
    clock = TickClock(DT_MS, timeout_s=5.0, spin_s=spin_s)
    with _two_uavs(clock) as (plants, agents):
        (p1, p2), (a1, a2) = plants, agents
        for k in range(3):
            if k > 0:
                _open(k, plants, agents)
            a2.send(MotionCommand(k * DT_MS, 0.1 * k, 0.0), SPEED_M_S)
            assert wait_ready([p1, p2], clock, FAILSAFE_WAIT_S) == [1]  # UAV 2 flies, UAV 1 still waits
            assert not p1.released and p2.command(clock.dt_s) == pytest.approx((0.1 * k, 0.0))
            a1.send(MotionCommand(k * DT_MS, -0.2, 0.05), SPEED_M_S)
            assert wait_ready([p1], clock, FAILSAFE_WAIT_S) == [0]
            wait_released([p1, p2], clock, FAILSAFE_WAIT_S)  # both in: returns at once
            assert p1.command(clock.dt_s) == pytest.approx((-0.2, 0.05))
            assert not p1.lost and not p2.lost


def test_a_silent_agent_does_not_hold_up_the_other_uav_of_its_process() -> None:
    clock = TickClock(DT_MS, timeout_s=5.0, spin_s=0.002)
    with _two_uavs(clock) as ((p1, p2), (a1, a2)):
        for link in (a1, a2):
            link.send(MotionCommand(0, 0.0, 0.0), SPEED_M_S)
        wait_released([p1, p2], clock, FAILSAFE_WAIT_S)
        a1.close()  # UAV 1's agent goes silent; UAV 2's keeps answering
        for p in (p1, p2):
            p.publish(1, _sample(1), SPEED_M_S)
        t0 = time.monotonic()
        _fix_of(a2, p2, 1)
        a2.send(MotionCommand(DT_MS, 0.3, 0.0), SPEED_M_S)
        assert wait_ready([p1, p2], clock, FAILSAFE_WAIT_S) == [1]
        assert time.monotonic() - t0 < FAILSAFE_WAIT_S and not p1.lost  # UAV 2 flies before UAV 1's failsafe
        assert wait_ready([p1], clock, FAILSAFE_WAIT_S) == [0]  # UAV 1 flies on in failsafe
        assert time.monotonic() - t0 >= FAILSAFE_WAIT_S
        assert p1.lost and p1.commands.in_failsafe and not p2.lost


def test_a_wait_that_polls_sees_data_at_once_and_still_times_out() -> None:
    with UdpSocket("127.0.0.1", 0) as rx, UdpSocket("127.0.0.1", 0) as tx:
        t0 = time.perf_counter()
        assert wait_readable([rx], 0.05, spin_s=0.01) == []
        assert time.perf_counter() - t0 >= 0.05  # polling for 10 ms, then sleeping the other 40 ms
        timer = threading.Timer(0.005, tx.send, (b"x", rx.address))
        timer.start()
        try:
            assert wait_readable([rx], 1.0, spin_s=0.5) == [rx]  # arrives while polling
        finally:
            timer.cancel()
        assert rx.receive() is not None


def test_tick_clock_refuses_a_negative_poll_budget() -> None:
    with pytest.raises(ValueError, match="spin_s"):
        TickClock(DT_MS, spin_s=-1.0)
    assert TickClock(DT_MS, mode="wall", spin_s=0.5).lockstep_spin_s == 0.0  # wall mode paces, never polls


@pytest.mark.parametrize(("grouping", "runs", "cpus", "polls"), [
    ((5, 5), 1, 2, True),    # one plant and one agent process on two CPUs
    ((3, 5), 1, 2, False),   # three processes on two CPUs: polling would starve one
    ((1, 1), 1, 16, True),   # ten processes on sixteen CPUs
    ((5, 5), 2, 2, False),   # two runs of a sweep side by side: four processes on two CPUs
    ((5, 5), 4, 8, True),
])
def test_the_supervisor_turns_polling_off_when_processes_outnumber_cpus(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path, grouping: tuple[int, int], runs: int, cpus: int,
        polls: bool) -> None:
    monkeypatch.setattr(mavlink_run, "usable_cpus", lambda: cpus)
    sets = [f"mavlink.plants_per_process={grouping[0]}", f"mavlink.agents_per_process={grouping[1]}"]
    s = load_scenario(SCENARIO, [*sets, "mavlink.plant_base_port=0", "mavlink.swarm_base_port=0"])
    assert s.mavlink.busy_wait_s > 0
    with PortReservation(s) as ports:
        specs = child_specs(ports.scenario, SCENARIO, sets, tmp_path, ports, None, concurrent_runs=runs)
    for spec in specs:
        turned_off = "mavlink.busy_wait_s=0" in spec.argv
        assert turned_off != polls, spec.name
        child = load_scenario(SCENARIO, [v for flag, v in pairwise(spec.argv) if flag == "--set"])
        assert (child.mavlink.busy_wait_s > 0) == polls


def test_a_waiting_uav_keeps_resending_while_another_flies_on_in_failsafe() -> None:
    """Each open tick has its own resend clock: a UAV whose agent has not answered (its telemetry may have been
    lost) is sent again every resend_s, even while the other UAV of its process, in failsafe, flies a tick per
    control period."""
    resend_s = 0.1
    clock = TickClock(DT_MS, resend_s=resend_s, timeout_s=5.0, spin_s=0.002)
    # UAV 2's agent is there but never answers: no failsafe for it, the timeout rule
    with _two_uavs(clock) as ((p1, p2), (a1, a2)):
        a1.send(MotionCommand(0, 0.0, 0.0), SPEED_M_S)
        assert wait_ready([p1, p2], clock, FAILSAFE_WAIT_S) == [0]
        a1.close()  # UAV 1's agent is gone: after FAILSAFE_WAIT_S it flies on in failsafe
        k1 = 1
        p1.publish(k1, _sample(k1), SPEED_M_S)
        t0 = time.monotonic()
        while time.monotonic() - t0 < FAILSAFE_WAIT_S + 4 * resend_s:
            assert wait_ready([p1, p2], clock, FAILSAFE_WAIT_S) == [0]  # only UAV 1 flies
            k1 += 1
            p1.publish(k1, _sample(k1), SPEED_M_S)
        copies = 0
        while a2.socket.receive() is not None:
            copies += 1
        assert p1.lost and k1 > 5 and not p2.lost and not p2.released
        assert copies >= 6  # tick 0 sent once, then again every resend_s


def test_the_agent_hears_at_the_next_tick_that_an_operator_took_its_uav_or_gave_it_back() -> None:
    """Between the 1 Hz HEARTBEATs (ticks 0, 50, ...) a hand-over is told in the next tick's telemetry."""
    clock = TickClock(DT_MS, timeout_s=5.0)
    with _two_uavs(clock) as (plants, agents):
        (p1, _), (a1, a2) = plants, agents
        _open(1, plants, agents)
        assert a1.flies_formation and a2.flies_formation
        p1.modes.take_guided(p1.now_s, "DO_REPOSITION")
        _open(2, plants, agents)
        assert not a1.flies_formation and a2.flies_formation and "operator" in a1.pilot
        _open(3, plants, agents)
        assert not a1.flies_formation
        p1.modes.set_mode(GUIDED, p1.now_s, "DO_SET_MODE")
        _open(4, plants, agents)
        assert a1.flies_formation and a2.flies_formation
