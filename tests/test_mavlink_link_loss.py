"""Link loss: a plant whose agent stops (killed or silent) enters the failsafe within 0.5 s of sim time, records
it, never hangs in lockstep, and gives control back to an agent that returns or is restarted (issue 7)."""

from __future__ import annotations

import math
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
from _hostile import PORT_BASES, two_uav_scenario
from _mavlink_util import ROOT, flown_ticks, port_free, processes_with, sitl_argv, wait_for, wait_released

from bridge.agent_link import AgentLink, ProfileSettings
from bridge.commands import FAILSAFE, FAILSAFE_AFTER_S, LINK_REGAINED, CommandLimits, CommandState
from bridge.lockstep import TickClock
from bridge.mapping import MotionCommand, VehicleSample
from bridge.plant_endpoint import PlantEndpoint

LIMITS = CommandLimits(a_max_m_s2=1.0, omega_max_rad_s=0.35, v_min_m_s=14.0, v_max_m_s=28.0)
DT_MS = 20
#: The acceptance bound: failsafe within this much sim time of the last command [s].
FAILSAFE_BOUND_S = 0.5
#: Lockstep wall time a plant waits for a silent agent before its failsafe in these tests [s].
FAILSAFE_WAIT_S = 0.3
SPEED_M_S = 20.0


def test_wall_mode_failsafe_starts_within_half_a_second_and_ends_on_the_next_command() -> None:
    cmds = CommandState(LIMITS, SPEED_M_S, failsafe_after_s=FAILSAFE_AFTER_S)
    dt = DT_MS / 1000
    last_s = 1.0
    entered = None
    for k in range(200):
        now = k * dt
        if now <= last_s:
            assert cmds.native(MotionCommand(k * DT_MS, 0.5, 0.2), now)
        a, w = cmds.output(SPEED_M_S + 0.3, now, dt)
        if cmds.in_failsafe and entered is None:
            entered = now
        if entered is not None:
            assert w == 0.0 and a == 0.0  # wings level, holding the speed flown at entry (20.3 m/s)
    assert entered is not None and 0.0 < entered - last_s <= FAILSAFE_BOUND_S
    assert [e[1] for e in cmds.events] == [FAILSAFE]
    assert cmds.output(SPEED_M_S, 199 * dt, dt) == (LIMITS.a_max_m_s2, 0.0)  # slowed down: back up to 20.3
    assert cmds.native(MotionCommand(200 * DT_MS, 0.1, 0.0), 200 * dt)
    assert not cmds.in_failsafe and [e[1] for e in cmds.events] == [FAILSAFE, LINK_REGAINED]


def _base(offset: int) -> int:
    for base in PORT_BASES[offset::4]:
        if all(port_free(base + k) for k in range(1, 15)):
            return base
    raise RuntimeError("no free port range in 19000-19999")


def _sample(k: int) -> VehicleSample:
    return VehicleSample(k * DT_MS, SPEED_M_S * k * DT_MS / 1000, 0.0, -100.0, SPEED_M_S, 0.0, 0.0)


def test_lockstep_plant_turns_a_silent_agent_into_failsafe_and_takes_a_restarted_one_back() -> None:
    clock = TickClock(DT_MS, timeout_s=5.0)
    port = _base(3) + 1
    with PlantEndpoint(1, ("127.0.0.1", port), LIMITS, clock, SPEED_M_S) as plant:
        agent = AgentLink(1, ("127.0.0.1", port), clock, ProfileSettings())
        agent.hello()
        k = 0
        for k in range(10):  # the agent answers ticks 0..9
            plant.publish(k, _sample(k), SPEED_M_S)
            assert wait_for(lambda: (plant.poll(), agent.poll(), agent.take(k))[2] is not None, 2.0)  # noqa: B023
            agent.send(MotionCommand(k * DT_MS, 0.2, 0.1), SPEED_M_S)
            wait_released([plant], clock, FAILSAFE_WAIT_S)
            assert plant.released and plant.command(clock.dt_s) == pytest.approx((0.2, 0.1))
        agent.close()  # the agent is gone: the next tick must not hang
        k = 10
        plant.publish(k, _sample(k), SPEED_M_S)
        wait_released([plant], clock, FAILSAFE_WAIT_S)
        assert plant.lost and plant.commands.in_failsafe and plant.command(clock.dt_s) == (0.0, 0.0)
        (t_fs, kind, _), = plant.commands.events
        assert kind == FAILSAFE and t_fs - 9 * clock.dt_s <= FAILSAFE_BOUND_S
        restarted = AgentLink(1, ("127.0.0.1", port), clock, ProfileSettings())
        restarted.hello()
        for k in range(11, 40):  # lost: every tick waits at most one control period for its command
            plant.publish(k, _sample(k), SPEED_M_S)
            restarted.poll()
            fix = restarted.take(k)
            if fix is not None:
                restarted.send(MotionCommand(fix.time_ms, -0.3, -0.05), SPEED_M_S)
            wait_released([plant], clock, FAILSAFE_WAIT_S)
            if plant.released:
                break
        restarted.close()
        assert plant.released and not plant.lost and plant.command(clock.dt_s) == pytest.approx((-0.3, -0.05))
        assert [e[1] for e in plant.commands.events] == [FAILSAFE, LINK_REGAINED]


# ---- the processes ------------------------------------------------------------------------------------------
DURATION_S = 40.0
STOP_AT_TICKS = 100
#: Ticks flown after a resume / restart before the next fault, to be sure the agent flies the plant again.
FLY_TICKS = 150
SILENT_WALL_S = 1.5
PROC_TIMEOUT_S = 120.0


@pytest.mark.jsbsim
@pytest.mark.slow
def test_agent_stopped_resumed_killed_and_restarted(tmp_path: Path) -> None:
    base = _base(3)
    scenario = two_uav_scenario(tmp_path / "s.toml", base, failsafe_wait_s=FAILSAFE_WAIT_S)
    progress, plant_part = tmp_path / "progress.txt", tmp_path / "plant.npz"
    sets = ["--duration", str(DURATION_S)]
    plant = subprocess.Popen(sitl_argv("plant", str(scenario), "--uav", "1,2", "--part", str(plant_part),
                                       "--progress", str(progress), *sets), cwd=ROOT, stderr=subprocess.PIPE, text=True)

    def agent(name: str) -> subprocess.Popen[str]:
        return subprocess.Popen(sitl_argv("agent", str(scenario), "--uav", "1,2", "--swarm-peers", "none", "--part",
                                          str(tmp_path / f"{name}.npz"), *sets), cwd=ROOT, stderr=subprocess.PIPE,
                                text=True)

    first = agent("agent_a")
    second = None
    try:
        assert wait_for(lambda: flown_ticks(progress) >= STOP_AT_TICKS, 60.0)
        first.send_signal(signal.SIGSTOP)  # silent
        stopped_at = flown_ticks(progress)
        assert wait_for(lambda: flown_ticks(progress) > stopped_at + 10, 10.0), "the plant hung on a silent agent"
        first.send_signal(signal.SIGCONT)  # back: it joins the plant's tick
        resumed_at = flown_ticks(progress)
        assert wait_for(lambda: flown_ticks(progress) >= resumed_at + FLY_TICKS, 30.0)
        first.kill()
        first.wait()
        killed_at = flown_ticks(progress)
        assert wait_for(lambda: flown_ticks(progress) > killed_at + 10, 10.0), "the plant hung on a dead agent"
        second = agent("agent_b")
        assert plant.wait(timeout=PROC_TIMEOUT_S) == 0, plant.stderr.read() if plant.stderr else ""
        assert second.wait(timeout=PROC_TIMEOUT_S) == 0
    finally:
        for proc in (first, second, plant):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
            if proc is not None and proc.stderr is not None:
                proc.stderr.close()
    assert wait_for(lambda: not processes_with(str(tmp_path)), 10.0)
    assert all(port_free(base + k) for k in (1, 2, 11)), "a port is still bound"
    with np.load(plant_part) as p:
        events = [(float(t), int(u), str(kind)) for t, u, kind in zip(p["event_t_s"], p["event_uav"],
                                                                     p["event_kind"], strict=True)]
        failsafe, applied = p["extra__failsafe"], np.stack([p["extra__a_applied"], p["extra__omega_applied"]], -1)
        done = int(p["ticks_done"])
    with np.load(tmp_path / "agent_b.npz") as b:
        u_b = np.stack([b["a_cmd"], b["omega_cmd"]], -1)
        b_ticks = int(b["ticks_done"])
    assert done == round(DURATION_S / (DT_MS / 1000)) and b_ticks == done
    for uav in (1, 2):
        kinds = [kind for _, u, kind in events if u == uav]
        assert kinds == [FAILSAFE, LINK_REGAINED, FAILSAFE, LINK_REGAINED], events
    dt = DT_MS / 1000
    for col in range(2):
        fs = failsafe[:, col]
        starts = np.flatnonzero(np.diff(fs.astype(int)) == 1) + 1
        assert starts.size == 2
        t_fs = [t for t, u, kind in events if u == col + 1 and kind == FAILSAFE]
        for start, t in zip(starts, t_fs, strict=True):
            assert t == pytest.approx(start * dt)  # recorded at the tick it started
            assert start * dt - (start - 1) * dt <= FAILSAFE_BOUND_S  # tick start - 1 flew the last command
        assert np.all(applied[fs, col, 1] == 0.0), "failsafe is wings level"
        assert np.all(np.isfinite(applied[:, col]))
        back = int(np.flatnonzero(np.diff(fs.astype(int)) == -1)[-1] + 1)
        # after the restart the plant flies agent B's commands again
        np.testing.assert_allclose(applied[back:, col], u_b[back:, col], atol=2e-5)
        assert not math.isnan(float(u_b[back:, col].sum()))
