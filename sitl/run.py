"""The in-process run loop: leader, N agents and a plant wired tick by tick (no math of its own).

Per control tick k (t = k dt): read the plant, let the swarm link deliver the estimate messages made
``delay_ticks`` ticks ago (and not lost, ``sitl.inproc_link``), sense the UAVs within the sensing radius, step
every agent, hold the commands over [t, t + dt] in the plant.
Everything a run produces is kept in a :class:`RunLog` of arrays.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable

import numpy as np

from aircraft.base import Plant
from aircraft.kinematic import UnicyclePlant
from controller.agent import AgentController, Measurement
from controller.neighbours import sense_uavs
from controller.observer import InboxRouter, LeaderEstimate
from sitl.builders import build_controller, disturbance_model, measures_wind
from sitl.inproc_link import InProcessLink
from sitl.leader import LeaderTrajectory
from sitl.runlog import WIND_EXTRAS, RunLog
from sitl.scenario import Scenario

__all__ = ["RunLog", "build_plant", "leader_message", "run_scenario"]

ProgressFn = Callable[[int, int], None]


def build_plant(s: Scenario) -> Plant:
    """The plant a scenario names (the kinematic unicycle here)."""
    return UnicyclePlant(s.initial_state(), disturbance_model(s), substeps=s.kinematic.substeps)


def leader_message(leader_row: np.ndarray, t_s: float) -> LeaderEstimate:
    """The leader's exact state as a one-row estimate message."""
    r = leader_row
    return LeaderEstimate(
        r[None, 0:2].copy(), r[2:3].copy(), r[4:5].copy(), r[3:4].copy(), r[5:6].copy(), np.array([t_s])
    )


def run_scenario(
    s: Scenario,
    plant: Plant | None = None,
    controller: AgentController | None = None,
    progress: ProgressFn | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> RunLog:
    """Fly scenario ``s``; returns the log (truncated to what was flown if interrupted by KeyboardInterrupt,
    which is re-raised after the log is attached to the exception as ``run_log``)."""
    n, n_ticks, dt = s.n_uav, s.n_ticks, s.control_dt_s
    own_plant = plant is None
    plant = build_plant(s) if plant is None else plant
    ctrl = controller if controller is not None else build_controller(s)
    leader = LeaderTrajectory(s.leader, s.duration_s, dt)
    router = InboxRouter(s.comm_graph())
    obstacles = s.obstacles()
    slot = -s.offsets_d_m()
    sensing = s.safety.sensing_radius_m
    log = RunLog.allocate(n_ticks, n)
    measure_wind = measures_wind(s)  # the controller takes the wind; it is recorded wherever the plant has air
    has_air = plant.wind_ned() is not None
    if has_air:
        log.extras.update({name: np.full((n_ticks + 1, n), np.nan) for name in WIND_EXTRAS})
    st = plant.state()
    state = ctrl.initial_state(st.position_m(), st.speed_m_s, st.course_rad, 0.0)
    delay = s.swarm_link.delay_ticks
    history: deque[LeaderEstimate] = deque(maxlen=delay + 1)
    # a link with delay or loss carries the states for the rows too (as over MAVLink); an ideal one is exact
    link = InProcessLink(s, router) if delay > 0 or s.swarm_link.loss_prob > 0 else None
    wall0 = clock()
    states_recorded = 0  # state rows (time, position, ...) written so far
    try:
        for k in range(n_ticks + 1):
            t = k * dt
            st = plant.state()
            pos = st.position_m()
            lead = leader.state_at_index(k)
            log.time_s[k] = t
            log.record_state(k, pos, st.speed_m_s, st.course_rad)
            log.leader[k] = lead
            log.slot_m[k] = lead[None, :2] + slot
            wind = plant.wind_ned() if has_air else None
            if has_air:
                for column, name in enumerate(WIND_EXTRAS):
                    log.extras[name][k] = wind[:, column]
            states_recorded = k + 1
            if k == n_ticks:
                break
            est = state.estimate
            if link is None:  # ideal link: synchronous estimates, exact states
                history.append(est)
                src = max(k - delay, 0)
                inbox = router.route(history[0], leader_message(leader.state_at_index(src), src * dt))
                sensed = sense_uavs(pos, st.speed_m_s, st.course_rad, sensing)
            else:  # what was sent `delay` ticks ago and not lost arrives now
                link.publish(k, est, leader_message(lead, t), pos, st.speed_m_s, st.course_rad)
                inbox, sensed = link.inbox(k), link.sensed(k)
            t_step = clock()
            meas = Measurement(pos, st.speed_m_s, st.course_rad, sensed, obstacles, wind if measure_wind else None)
            state, out = ctrl.step(state, meas, inbox, t, dt, clock)
            step_s = clock() - t_step
            plant.step(out.u[:, 0], out.u[:, 1], dt)
            tel = plant.telemetry()
            log.record_tick(k, out, est, lead, step_s)
            if tel is not None:
                log.disturbance_a[k] = tel.disturbance_a_m_s2
                log.disturbance_omega[k] = tel.disturbance_omega_rad_s
            log.ticks_done = k + 1
            if progress is not None:
                progress(k + 1, n_ticks)
    except KeyboardInterrupt as exc:
        log.wall_time_s = clock() - wall0
        # an interrupt between a tick's end and the next state row leaves row ticks_done unwritten (zeros):
        # keep only ticks whose end state was recorded
        log.ticks_done = min(log.ticks_done, max(states_recorded - 1, 0))
        log.states_missing = states_recorded == 0
        exc.run_log = log.truncated()  # type: ignore[attr-defined]
        raise
    finally:
        if own_plant:
            plant.close()
    log.wall_time_s = clock() - wall0
    return log
