"""``sitl agent``: the distributed controller of one or more UAVs, each on its own MAVLink link (wiring only).

Per tick k and agent i: take tick k's LOCAL_POSITION_NED from i's plant, wait for what the network model lets
i hear (its graph neighbours' estimates, the other UAVs' states), sense the UAVs inside the sensing radius
from those states, compute and send u in the scenario's command profile, stamped with tick k; then, while
the plant flies the tick, publish i's state and leader estimate on the swarm link and move the estimate on
with the inbox.  The order changes nothing that is computed: a packet of tick k is heard from tick k + d on
(d, the link's delay; with d = 0, and at tick 0, it is published before the wait), and the command uses the
estimate of now (``FormationController.act`` then ``advance`` is one ``step``).  Follower i with a_i0 > 0 hears the
virtual leader, whose trajectory every agent can compute from the scenario, through the same network model
(sender id 0).  Agents grouped in one process run as one batched controller call: each row is still its
own agent with its own inbox, link and sensed set, so the batch changes nothing an agent computes.

Joining (lockstep): an agent answers the tick its plants are at.  At start it takes the newest tick any link
has telemetry of (tick 0 in a normal run: a plant does not step before its agent answered; a restarted agent
is sent only the ticks open now, and UAVs in failsafe fly on each on its own clock, so the others reach that
tick within a control period), and whenever
every link holds telemetry newer than the tick it was about to wait for (it was stopped and resumed, and the
plant flew on in failsafe) it jumps there and starts its controller afresh.  A restarted agent so takes
control again; in a run where nothing was lost no jump can happen, so repeatability is unchanged.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge.agent_link import AgentLink, ProfileSettings, poll_links, wait_fixes, wait_latest
from bridge.lockstep import TickClock
from bridge.mapping import MotionCommand, PlanarFix, SwarmPacket
from bridge.swarm import NetworkModel, SwarmHub
from bridge.wire import Address, mavlink
from controller.agent import FormationController
from controller.geometry import wrap_angle
from controller.neighbours import GRID_MIN_UAVS, SensedUavs
from controller.observer import Inbox, InboxRouter, LeaderEstimate
from controller.staleness import predict_states, sense_stale, sense_stale_batch, stack_sensed
from sitl.inproc_link import staleness_params
from sitl.leader import LeaderTrajectory
from sitl.parts import write_part
from sitl.plant_proc import tick_clock
from sitl.run import leader_message
from sitl.scenario import Scenario

log = logging.getLogger(__name__)

#: The leader's sender id on the swarm link (UAV ids are 1..N).
LEADER_ID = 0
MAV_RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED


@dataclass(frozen=True)
class AgentProcessOptions:
    """UAV ids (1-based) this process flies, the plant endpoints, this hub's swarm address and its peers."""

    uav_ids: tuple[int, ...]
    plants: tuple[Address, ...]
    swarm_bind: Address
    swarm_peers: tuple[Address, ...]
    part_path: Path | None = None


def build_group_controller(s: Scenario, idx: np.ndarray) -> FormationController:
    """The scenario's controller for the followers ``idx`` (0-based)."""
    ctrl = FormationController(s.controller_params(), s.offsets_d_m()[idx])
    return ctrl.with_rows(s.hocbf_params(robust=False)) if s.method == "hocbf_nonrobust" else ctrl


def _newest_common_tick(links: list[AgentLink]) -> int:
    """The newest tick every link has telemetry of (-1 when a link has none): where a joining agent starts."""
    return min((max(link.fixes) if link.fixes else -1) for link in links)


@dataclass(frozen=True)
class Heard:
    """What the local agents heard at a tick: views (G, n, 4) north, east, speed, course of every UAV (NaN: never
    heard; the own rows are filled in from the fixes), report ages (G, n) [s] and, for the batched sensing,
    the reports predicted forward (G, n, 2) [m] with their error bounds (G, n) [m]."""

    views: np.ndarray
    ages: np.ndarray
    position_m: np.ndarray | None = None
    error_m: np.ndarray | None = None


class _Ears:
    """What every local agent hears: builds its inbox and sensed set from the swarm hub's view."""

    def __init__(self, s: Scenario, ids: tuple[int, ...], hub: SwarmHub, clock: TickClock) -> None:
        self.s, self.ids, self.hub, self.clock = s, ids, hub, clock
        self.n = s.n_uav
        router = InboxRouter(s.comm_graph())
        idx = np.array(ids) - 1
        self.index = router.index[idx]  # (G, K) 0-based follower, or n for the leader
        self.weight = router.weight[idx]
        self.leader = LeaderTrajectory(s.leader, s.duration_s, s.control_dt_s)
        self.leader_lost = {i: hub.model.lost(LEADER_ID, i, s.n_ticks) for i in ids}
        self.leader_msg: dict[int, LeaderEstimate] = {}
        self.radius = s.safety.sensing_radius_m
        self.staleness = staleness_params(s)

    def leader_for(self, i: int, k: int) -> LeaderEstimate:
        j = max(k - self.hub.model.delay_ticks, 0)
        if i not in self.leader_msg or not self.leader_lost[i][min(j, self.s.n_ticks)]:
            self.leader_msg[i] = leader_message(self.leader.state_at_index(j), self.clock.time_s(j))
        return self.leader_msg[i]

    def inbox(self, view: dict[int, dict[int, SwarmPacket]], k: int) -> Inbox:
        g, kk = self.index.shape
        pos = np.zeros((g, kk, 2))
        fields = np.zeros((5, g, kk))  # speed, accel, course, course rate, stamp
        for r, i in enumerate(self.ids):
            for c in range(kk):
                if self.weight[r, c] <= 0:
                    continue
                j = int(self.index[r, c])
                if j == self.n:
                    m = self.leader_for(i, k)
                    pos[r, c] = m.position_m[0]
                    fields[:, r, c] = (m.speed_m_s[0], m.accel_m_s2[0], m.course_rad[0], m.course_rate_rad_s[0],
                                       m.stamp_s[0])
                    continue
                p = view[i].get(j + 1)
                if p is None:
                    continue  # never heard (wall mode only): the slot stays empty (weight below)
                e = p.estimate
                pos[r, c] = e[0:2]
                fields[:, r, c] = (e[2], e[3], e[4], e[5], self.clock.time_s(self.clock.tick_of_us(p.time_us)))
        heard = np.array([[self.index[r, c] == self.n or (int(self.index[r, c]) + 1) in view[i]
                           for c in range(kk)] for r, i in enumerate(self.ids)])
        return Inbox(np.where(heard, self.weight, 0.0), LeaderEstimate(pos, *fields))

    def heard(self, view: dict[int, dict[int, SwarmPacket]], k: int) -> Heard:
        """The part of :meth:`sensed_from` that needs only the swarm view of tick k (not the agents' own fixes)."""
        n = self.n
        views = np.full((len(self.ids), n, 4), np.nan)  # never heard (wall mode only): never sensed
        ages = np.zeros((len(self.ids), n))
        for r, i in enumerate(self.ids):
            arr, age = views[r], ages[r]
            for sender, p in view[i].items():
                arr[sender - 1] = p.state
                age[sender - 1] = (k - self.clock.tick_of_us(p.time_us)) * self.clock.dt_s
        if not 1 < n < GRID_MIN_UAVS:
            return Heard(views, ages)
        return Heard(views, ages, *predict_states(views[:, :, :2], views[:, :, 2], views[:, :, 3], ages,
                                                  self.staleness))

    def sensed_from(self, heard: Heard, fixes: list[PlanarFix]) -> SensedUavs:
        """What each local agent senses: its own fix exact (age 0), every other UAV from the newest packet it
        heard (:meth:`heard`), predicted forward by the packet's age with the safety distance inflated by the rule
        of :mod:`controller.staleness` (as :func:`~controller.staleness.sense_stale` on each agent's own view)."""
        views, ages = heard.views.copy(), heard.ages.copy()
        for r, i in enumerate(self.ids):
            f = fixes[r]
            views[r, i - 1] = (f.north_m, f.east_m, f.speed_m_s, f.course_rad)
            ages[r, i - 1] = 0.0
        if heard.position_m is None or heard.error_m is None:
            # n - 1 slots, as the batched path: the same width whatever the agents' grouping
            return stack_sensed([sense_stale(i - 1, views[r, :, :2], views[r, :, 2], views[r, :, 3], ages[r],
                                             self.radius, self.staleness) for r, i in enumerate(self.ids)],
                                width=max(self.n - 1, 1))
        return sense_stale_batch(views, heard.position_m, heard.error_m, np.array(self.ids) - 1, self.radius)


def run_agent_process(s: Scenario, opts: AgentProcessOptions) -> int:
    """Fly the agents ``opts.uav_ids`` to the end of the scenario; returns 0 when every tick was flown."""
    clock = tick_clock(s)
    m, b = s.mavlink, s.bounds
    ids = opts.uav_ids
    idx = np.array(ids) - 1
    g, n_ticks, dt = len(ids), s.n_ticks, s.control_dt_s
    settings = ProfileSettings(m.command_profile, m.guided_lead_s, b.v_min_m_s, b.v_max_m_s)
    model = NetworkModel(s.swarm_link.delay_ticks, s.swarm_link.loss_prob, s.seed)
    delay = s.swarm_link.delay_ticks
    ctrl = build_group_controller(s, idx)
    obstacles = s.obstacles()
    leader = LeaderTrajectory(s.leader, s.duration_s, dt)
    tick_names = ("a_cmd", "omega_cmd", "a_nom", "omega_nom", "slack", "obs_err_pos_m", "obs_err_speed_m_s",
                  "obs_err_course_rad", "a_raw", "omega_raw", "d_hat_a", "d_hat_omega", "e_bound_a", "e_bound_omega")
    rec = {name: np.zeros((n_ticks, g)) for name in tick_names}
    rec |= {"infeasible": np.zeros((n_ticks, g), dtype=bool), "active_rows": np.zeros((n_ticks, g), dtype=int),
            "nonfinite_input": np.zeros((n_ticks, g), dtype=bool), "qp_time_s": np.zeros(n_ticks),
            "step_time_s": np.zeros(n_ticks)}
    done = 0
    links: list[AgentLink] = []
    hub: SwarmHub | None = None
    try:
        key = m.signing_key()
        links = [AgentLink(i, addr, clock, settings, m.host, key) for i, addr in zip(ids, opts.plants, strict=True)]
        hub = SwarmHub(ids, range(1, s.n_uav + 1), opts.swarm_bind, opts.swarm_peers, model, clock, n_ticks)
        ears = _Ears(s, ids, hub, clock)
        for link in links:
            link.hello()
        state = None
        early: tuple[int, dict[int, dict[int, SwarmPacket]], Heard] | None = None
        last_ms = [-1] * g
        k = 0
        if clock.lockstep:
            k = max(f.time_ms for f in wait_latest(links, last_ms, clock)) // clock.dt_ms
            hub.join(k)
        while k <= n_ticks:
            if clock.lockstep:
                poll_links(links, 0.0)
                ahead = _newest_common_tick(links)
                if ahead > k:
                    log.warning("agents %s: plants are at tick %d, not %d; joining there", ids, ahead, k)
                    k, state = ahead, None
                    hub.join(k)
                fixes = wait_fixes(links, k, clock)
            else:
                fixes = wait_latest(links, last_ms, clock)
                k = clock.tick_of_ms(fixes[0].time_ms)
                last_ms = [f.time_ms for f in fixes]
                if k > n_ticks:
                    break
            pos = np.array([(f.north_m, f.east_m) for f in fixes])
            spd = np.array([f.speed_m_s for f in fixes])
            crs = np.array([f.course_rad for f in fixes])
            if state is None:
                state = ctrl.initial_state(pos, spd, crs, clock.time_s(k))
            if k == n_ticks:
                break
            est = state.estimate
            packets = [
                SwarmPacket(i, clock.time_us(k), (pos[r, 0], pos[r, 1], spd[r], crs[r]),
                            (est.position_m[r, 0], est.position_m[r, 1], est.speed_m_s[r], est.accel_m_s2[r],
                             est.course_rad[r], est.course_rate_rad_s[r]))
                for r, i in enumerate(ids)
            ]
            heard_now = max(k - delay, 0) == k  # this tick's packets are heard this tick (no delay, or tick 0)
            if heard_now:
                hub.publish(packets)
            if early is not None and early[0] == k:
                _, view, heard = early  # made while the plants flew the last tick
            else:
                if clock.lockstep:
                    hub.wait(k)
                else:
                    hub.poll()
                view = hub.view(k)
                heard = ears.heard(view, k)
            early = None
            t0 = time.perf_counter()
            state, out = ctrl.act(state, pos, spd, crs, ears.sensed_from(heard, fixes), obstacles, dt,
                                   time.perf_counter)
            act_s = time.perf_counter() - t0
            for r, link in enumerate(links):
                link.send(MotionCommand(fixes[r].time_ms, float(out.u[r, 0]), float(out.u[r, 1])), spd[r])
            # the commands are out: the plants fly the tick while the packets go out (heard from tick k + delay
            # on, so sending them now changes nothing), the estimates move on and the tick is recorded
            if not heard_now:
                hub.publish(packets)
            t0 = time.perf_counter()
            state = ctrl.advance(state, ears.inbox(view, k), clock.time_s(k), dt)
            rec["step_time_s"][k] = act_s + time.perf_counter() - t0
            lead = leader.state_at_index(k)
            rec["obs_err_pos_m"][k] = np.hypot(*(est.position_m - lead[None, :2]).T)
            rec["obs_err_speed_m_s"][k] = np.abs(est.speed_m_s - lead[2])
            rec["obs_err_course_rad"][k] = np.abs(wrap_angle(est.course_rad - lead[3]))
            raw = out.u if out.u_raw is None else out.u_raw
            rec["a_cmd"][k], rec["omega_cmd"][k] = out.u[:, 0], out.u[:, 1]
            rec["a_raw"][k], rec["omega_raw"][k] = raw[:, 0], raw[:, 1]
            rec["a_nom"][k], rec["omega_nom"][k] = out.u_nom[:, 0], out.u_nom[:, 1]
            rec["infeasible"][k] = out.qp.infeasible
            rec["active_rows"][k] = out.qp.active_rows
            rec["slack"][k] = out.qp.slack_max
            rec["qp_time_s"][k] = out.qp_time_s
            rec["nonfinite_input"][k] = out.nonfinite_input
            if out.d_hat is not None and out.e_bound is not None:
                rec["d_hat_a"][k], rec["d_hat_omega"][k] = out.d_hat[:, 0], out.d_hat[:, 1]
                rec["e_bound_a"][k], rec["e_bound_omega"][k] = out.e_bound[:, 0], out.e_bound[:, 1]
            done = k + 1
            k += 1
            if clock.lockstep and delay > 0 and k < n_ticks:
                # while the plants fly: the next tick's view, if every packet it needs is already in (the
                # same packets as after waiting for them, so the same view)
                hub.poll()
                if hub.complete(k - delay):
                    view = hub.view(k)
                    early = (k, view, ears.heard(view, k))
        return 0
    finally:
        if opts.part_path is not None:
            accepted = np.array([link.acks.get(MAV_RESULT_ACCEPTED, 0) for link in links], dtype=int)
            refused = np.array([sum(link.acks.values()) for link in links], dtype=int) - accepted
            counters = hub.counters if hub is not None else None
            write_part(opts.part_path, {
                **rec, "uav_ids": np.array(ids), "ticks_done": np.array(done), "acks_accepted": accepted,
                "acks_refused": refused,
                "swarm_lost_by_model": np.array(counters.lost_by_model if counters else 0),
                "swarm_received": np.array(counters.received if counters else 0),
            })
        for link in links:
            link.close()
        if hub is not None:
            hub.close()
