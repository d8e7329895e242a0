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
from dataclasses import dataclass

import numpy as np

from aircraft.base import Plant
from aircraft.kinematic import UnicyclePlant
from controller.agent import AgentController
from controller.geometry import wrap_angle
from controller.neighbours import sense_uavs
from controller.observer import InboxRouter, LeaderEstimate
from sitl.inproc_link import InProcessLink
from sitl.leader import LeaderTrajectory
from sitl.methods import build_controller
from sitl.scenario import Scenario

ProgressFn = Callable[[int, int], None]


@dataclass
class RunLog:
    """Arrays of one run; T = number of ticks, N = UAVs.  States have T + 1 rows (the last is the end).

    Shapes: ``time_s`` (T+1,), ``position_m`` (T+1, N, 2), ``speed_m_s`` / ``course_rad`` (T+1, N),
    ``leader`` (T+1, 6) (north, east, speed, course, a0, omega0), ``slot_m`` (T+1, N, 2); per tick (T, N):
    ``a_cmd`` / ``omega_cmd`` (sent), ``a_nom`` / ``omega_nom``, ``infeasible``, ``active_rows``,
    ``slack``, ``disturbance_a`` / ``disturbance_omega`` (applied or measured), ``obs_err_pos_m``,
    ``obs_err_speed_m_s``, ``obs_err_course_rad``; ``qp_time_s`` (T,) for the whole batch.
    Optional (None in a log built by hand): ``a_raw`` / ``omega_raw`` (T, N), what the method commanded before
    any actuator limit; ``step_time_s`` (T,), the wall time of the whole controller step of all agents;
    ``d_hat_a`` / ``d_hat_omega`` and ``e_bound_a`` / ``e_bound_omega`` (T, N), a disturbance observer's estimate
    and the error bound its rows assumed (zero for a method without one).
    """

    time_s: np.ndarray
    position_m: np.ndarray
    speed_m_s: np.ndarray
    course_rad: np.ndarray
    leader: np.ndarray
    slot_m: np.ndarray
    a_cmd: np.ndarray
    omega_cmd: np.ndarray
    a_nom: np.ndarray
    omega_nom: np.ndarray
    infeasible: np.ndarray
    active_rows: np.ndarray
    slack: np.ndarray
    disturbance_a: np.ndarray
    disturbance_omega: np.ndarray
    obs_err_pos_m: np.ndarray
    obs_err_speed_m_s: np.ndarray
    obs_err_course_rad: np.ndarray
    qp_time_s: np.ndarray
    nonfinite_input: np.ndarray
    wall_time_s: float = 0.0
    ticks_done: int = 0
    a_raw: np.ndarray | None = None
    omega_raw: np.ndarray | None = None
    step_time_s: np.ndarray | None = None
    d_hat_a: np.ndarray | None = None
    d_hat_omega: np.ndarray | None = None
    e_bound_a: np.ndarray | None = None
    e_bound_omega: np.ndarray | None = None

    @staticmethod
    def allocate(n_ticks: int, n_uav: int) -> RunLog:
        t1, n = n_ticks + 1, n_uav
        tick = {name: np.zeros((n_ticks, n)) for name in (
            "a_cmd", "omega_cmd", "a_nom", "omega_nom", "slack", "disturbance_a", "disturbance_omega",
            "obs_err_pos_m", "obs_err_speed_m_s", "obs_err_course_rad", "a_raw", "omega_raw", "d_hat_a", "d_hat_omega",
            "e_bound_a", "e_bound_omega")}
        return RunLog(
            time_s=np.zeros(t1),
            position_m=np.zeros((t1, n, 2)),
            speed_m_s=np.zeros((t1, n)),
            course_rad=np.zeros((t1, n)),
            leader=np.zeros((t1, 6)),
            slot_m=np.zeros((t1, n, 2)),
            infeasible=np.zeros((n_ticks, n), dtype=bool),
            active_rows=np.zeros((n_ticks, n), dtype=int),
            qp_time_s=np.zeros(n_ticks),
            step_time_s=np.zeros(n_ticks),
            nonfinite_input=np.zeros((n_ticks, n), dtype=bool),
            **tick,
        )

    def truncated(self) -> RunLog:
        """The part actually flown (for an interrupted run)."""
        k = self.ticks_done
        out = {}
        for name, value in self.__dict__.items():
            if isinstance(value, np.ndarray):
                rows = k + 1 if value.shape[0] == self.time_s.shape[0] else k
                out[name] = value[:rows]
            else:
                out[name] = value
        return RunLog(**out)


def build_plant(s: Scenario) -> Plant:
    """The plant a scenario names (the kinematic unicycle here)."""
    return UnicyclePlant(s.initial_state(), s.disturbance_model(), substeps=s.kinematic.substeps)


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
            log.position_m[k] = pos
            log.speed_m_s[k] = st.speed_m_s
            log.course_rad[k] = st.course_rad
            log.leader[k] = lead
            log.slot_m[k] = lead[None, :2] + slot
            states_recorded = k + 1
            if k == n_ticks:
                break
            est = state.estimate
            log.obs_err_pos_m[k] = np.hypot(*(est.position_m - lead[None, :2]).T)
            log.obs_err_speed_m_s[k] = np.abs(est.speed_m_s - lead[2])
            log.obs_err_course_rad[k] = np.abs(wrap_angle(est.course_rad - lead[3]))
            if link is None:  # ideal link: synchronous estimates, exact states
                history.append(est)
                src = max(k - delay, 0)
                inbox = router.route(history[0], leader_message(leader.state_at_index(src), src * dt))
                sensed = sense_uavs(pos, st.speed_m_s, st.course_rad, sensing)
            else:  # what was sent `delay` ticks ago and not lost arrives now
                link.publish(k, est, leader_message(lead, t), pos, st.speed_m_s, st.course_rad)
                inbox, sensed = link.inbox(k), link.sensed(k)
            t_step = clock()
            state, out = ctrl.step(state, pos, st.speed_m_s, st.course_rad, inbox, sensed, obstacles, t, dt, clock)
            log.step_time_s[k] = clock() - t_step
            raw = out.u if out.u_raw is None else out.u_raw
            log.a_raw[k], log.omega_raw[k] = raw[:, 0], raw[:, 1]
            plant.step(out.u[:, 0], out.u[:, 1], dt)
            tel = plant.telemetry()
            log.a_cmd[k], log.omega_cmd[k] = out.u[:, 0], out.u[:, 1]
            log.a_nom[k], log.omega_nom[k] = out.u_nom[:, 0], out.u_nom[:, 1]
            log.infeasible[k] = out.qp.infeasible
            log.active_rows[k] = out.qp.active_rows
            log.slack[k] = out.qp.slack_max
            log.qp_time_s[k] = out.qp_time_s
            log.nonfinite_input[k] = out.nonfinite_input
            if out.d_hat is not None and out.e_bound is not None:
                log.d_hat_a[k], log.d_hat_omega[k] = out.d_hat[:, 0], out.d_hat[:, 1]
                log.e_bound_a[k], log.e_bound_omega[k] = out.e_bound[:, 0], out.e_bound[:, 1]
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
        exc.run_log = log.truncated()  # type: ignore[attr-defined]
        raise
    finally:
        if own_plant:
            plant.close()
    log.wall_time_s = clock() - wall0
    return log
