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

Who flies: each packet says whether its UAV flies the formation, as the plant's HEARTBEAT says
(:attr:`bridge.agent_link.AgentLink.flies_formation`); the other agents then take it into their rows as a
non-cooperative body (``SensedUavs.cooperative``, ``controller.hocbf``), and each change of the flag a process
publishes is an event of its part (kind :data:`SWARM_EVENT`).

Joining (lockstep): an agent answers the tick its plants are at.  At start it takes the newest tick any link
has telemetry of (tick 0 in a normal run: a plant does not step before its agent answered; a restarted agent
is sent only the ticks open now, and UAVs in failsafe fly on each on its own clock, so the others reach that
tick within a control period), and whenever
every link holds telemetry newer than the tick it was about to wait for (it was stopped and resumed, and the
plant flew on in failsafe) it jumps there and starts its controller afresh.  A restarted agent so takes
control again; in a run where nothing was lost no jump can happen, so repeatability is unchanged.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from bridge.agent_link import AgentLink, ProfileSettings, poll_links, wait_fixes, wait_latest
from bridge.lockstep import TickClock
from bridge.mapping import MotionCommand, PlanarFix, SwarmPacket
from bridge.swarm import NetworkModel, SwarmHub
from bridge.wire import Address, mavlink
from controller.agent import AgentState, Measurement, StepOutput
from controller.neighbours import SensedUavs
from controller.observer import Inbox, InboxRouter, LeaderEstimate
from controller.staleness import predict_states, sense_stale, sense_stale_batch, senses_in_batch, stack_sensed
from sitl.builders import build_group_controller, staleness_params, tick_clock
from sitl.leader import LeaderTrajectory
from sitl.parts import PartWriter, event_arrays
from sitl.run import leader_message
from sitl.runlog import RunLog
from sitl.scenario import Scenario

log = logging.getLogger(__name__)

#: The leader's sender id on the swarm link (UAV ids are 1..N).
LEADER_ID = 0
MAV_RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
SWARM_EVENT = "swarm"
"""Kind of the events of a UAV's cooperative status on the swarm link (summary ``link_events``)."""


@dataclass(frozen=True)
class AgentProcessOptions:
    """UAV ids (1-based) this process flies, the plant endpoints, this hub's swarm address and its peers."""

    uav_ids: tuple[int, ...]
    plants: tuple[Address, ...]
    swarm_bind: Address
    swarm_peers: tuple[Address, ...]
    part_path: Path | None = None
    signing_key: bytes | None = None  #: the run's key (from the supervisor); None: the scenario's, if any
    report: Callable[[str], None] | None = None  #: where a started-by-hand process says what it does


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
    cooperative: np.ndarray | None = None
    """(G, n) bool: False for a UAV whose newest packet says it does not fly the formation (None: all do)."""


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
        coop = np.ones((len(self.ids), n), dtype=bool)
        for r, i in enumerate(self.ids):
            arr, age = views[r], ages[r]
            for sender, p in view[i].items():
                arr[sender - 1] = p.state
                age[sender - 1] = (k - self.clock.tick_of_us(p.time_us)) * self.clock.dt_s
                coop[r, sender - 1] = p.cooperative
        cooperative = None if coop.all() else coop
        if not senses_in_batch(n):
            return Heard(views, ages, cooperative=cooperative)
        return Heard(views, ages, *predict_states(views[:, :, :2], views[:, :, 2], views[:, :, 3], ages,
                                                  self.staleness), cooperative=cooperative)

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
            sensed = stack_sensed([sense_stale(i - 1, views[r, :, :2], views[r, :, 2], views[r, :, 3], ages[r],
                                               self.radius, self.staleness) for r, i in enumerate(self.ids)],
                                  width=max(self.n - 1, 1))
        else:
            sensed = sense_stale_batch(views, heard.position_m, heard.error_m, np.array(self.ids) - 1, self.radius)
        if heard.cooperative is None:
            return sensed
        coop = np.take_along_axis(heard.cooperative, np.maximum(sensed.ids, 0), axis=1) | (sensed.ids < 0)
        return replace(sensed, cooperative=coop)


def _winds(fixes: list[PlanarFix]) -> np.ndarray | None:
    """The measured winds of a tick's fixes (G, 2) [m/s], NaN where a fix came without one; None if none did."""
    if all(f.wind_ned_m_s is None for f in fixes):
        return None
    return np.array([(np.nan, np.nan) if f.wind_ned_m_s is None else f.wind_ned_m_s for f in fixes])


@dataclass
class _Tick:
    """What one tick of the local agents has in hand between its phases."""

    k: int
    fixes: list[PlanarFix]
    position_m: np.ndarray  # (G, 2)
    speed_m_s: np.ndarray  # (G,)
    course_rad: np.ndarray  # (G,)
    packets: list[SwarmPacket]
    heard_now: bool  # this tick's packets are heard this tick (no delay, or tick 0): publish before the wait


class AgentProcess:
    """The agents ``opts.uav_ids`` of one process, tick by tick, in named phases: :meth:`join` (the tick the plants
    are at), :meth:`take` (tick k's fixes), :meth:`sense` (the swarm view), :meth:`act` (commands, sent at once),
    :meth:`advance` (estimates moved on while the plants fly) and :meth:`prefetch` (the next view, if it is in).
    Everything flown is kept in :attr:`log`, a :class:`~sitl.runlog.RunLog` of the process's G UAV columns."""

    def __init__(self, s: Scenario, opts: AgentProcessOptions, links: list[AgentLink], hub: SwarmHub,
                 clock: TickClock) -> None:
        self.s, self.opts, self.links, self.hub, self.clock = s, opts, links, hub, clock
        self.ids = opts.uav_ids
        self.ctrl = build_group_controller(s, np.array(self.ids) - 1)
        self.obstacles = s.obstacles()
        self.leader = LeaderTrajectory(s.leader, s.duration_s, s.control_dt_s)
        self.ears = _Ears(s, self.ids, hub, clock)
        self.delay = s.swarm_link.delay_ticks
        self.log = RunLog.allocate(s.n_ticks, len(self.ids))
        self.state: AgentState | None = None
        self._early: tuple[int, dict[int, dict[int, SwarmPacket]], Heard] | None = None
        self._last_ms = [-1] * len(self.ids)
        self.events: list[tuple[float, int, str, str]] = []
        """(sim time [s], UAV id, kind, text): each change of a local UAV's cooperative flag it published."""
        self._published_coop = [True] * len(self.ids)

    def join(self) -> int:
        """The first tick to fly: in lockstep the newest tick a plant has sent (0 in a normal run), else 0."""
        for link in self.links:
            link.hello()
        if not self.clock.lockstep:
            return 0
        k = max(f.time_ms for f in wait_latest(self.links, self._last_ms, self.clock)) // self.clock.dt_ms
        self.hub.join(k)
        return k

    def take(self, k: int) -> _Tick | None:
        """Tick k's fixes (lockstep; a plant found ahead moves k there) or the newest ones (wall); None past
        the end."""
        clock, links = self.clock, self.links
        if clock.lockstep:
            poll_links(links, 0.0)
            ahead = _newest_common_tick(links)
            if ahead > k:
                log.warning("agents %s: plants are at tick %d, not %d; joining there", self.ids, ahead, k)
                k, self.state = ahead, None
                self.hub.join(k)
            fixes = wait_fixes(links, k, clock)
        else:
            fixes = wait_latest(links, self._last_ms, clock)
            k = clock.tick_of_ms(fixes[0].time_ms)
            self._last_ms = [f.time_ms for f in fixes]
            if k > self.s.n_ticks:
                return None
        pos = np.array([(f.north_m, f.east_m) for f in fixes])
        spd = np.array([f.speed_m_s for f in fixes])
        crs = np.array([f.course_rad for f in fixes])
        if self.state is None:
            self.state = self.ctrl.initial_state(pos, spd, crs, clock.time_s(k))
        est = self.state.estimate
        packets = [
            SwarmPacket(i, clock.time_us(k), (pos[r, 0], pos[r, 1], spd[r], crs[r]),
                        (est.position_m[r, 0], est.position_m[r, 1], est.speed_m_s[r], est.accel_m_s2[r],
                         est.course_rad[r], est.course_rate_rad_s[r]), links[r].flies_formation)
            for r, i in enumerate(self.ids)
        ]
        self._note_cooperation(k)
        return _Tick(k, fixes, pos, spd, crs, packets, max(k - self.delay, 0) == k)

    def _note_cooperation(self, k: int) -> None:
        """An event for each local UAV whose cooperative flag changes at tick k."""
        for r, (i, link) in enumerate(zip(self.ids, self.links, strict=True)):
            if link.flies_formation != self._published_coop[r]:
                self._published_coop[r] = link.flies_formation
                text = ("cooperative again on the swarm link" if link.flies_formation
                        else "not flying the formation: the others treat it as a non-cooperative body")
                self.events.append((self.clock.time_s(k), i, SWARM_EVENT, f"{link.pilot} flies; {text}"))
                log.info("UAV %d at t = %.2f s: %s flies; %s", i, self.clock.time_s(k), link.pilot, text)

    def sense(self, tick: _Tick) -> tuple[dict[int, dict[int, SwarmPacket]], Heard]:
        """The swarm view of tick k: made early while the plants flew the last tick, or waited for now."""
        k = tick.k
        if tick.heard_now:
            self.hub.publish(tick.packets)
        early, self._early = self._early, None
        if early is not None and early[0] == k:
            return early[1], early[2]
        if self.clock.lockstep:
            self.hub.wait(k)
        else:
            self.hub.poll()
        view = self.hub.view(k)
        return view, self.ears.heard(view, k)

    def act(self, tick: _Tick, heard: Heard) -> tuple[StepOutput, float]:
        """The commands of tick k, sent at once; returns them and the wall time they took [s]."""
        assert self.state is not None
        t0 = time.perf_counter()
        self.state, out = self.ctrl.act(self.state, Measurement(
            tick.position_m, tick.speed_m_s, tick.course_rad, self.ears.sensed_from(heard, tick.fixes), self.obstacles,
            _winds(tick.fixes)), self.s.control_dt_s, time.perf_counter)
        act_s = time.perf_counter() - t0
        for r, link in enumerate(self.links):
            link.send(MotionCommand(tick.fixes[r].time_ms, float(out.u[r, 0]), float(out.u[r, 1])),
                      tick.speed_m_s[r])
        return out, act_s

    def advance(self, tick: _Tick, view: dict[int, dict[int, SwarmPacket]], out: StepOutput, act_s: float) -> None:
        """While the plants fly tick k: the packets go out (heard from tick k + delay on, so sending them now
        changes nothing), the estimates move on with the inbox and the tick is recorded."""
        assert self.state is not None
        k, est = tick.k, self.state.estimate
        if not tick.heard_now:
            self.hub.publish(tick.packets)
        t0 = time.perf_counter()
        self.state = self.ctrl.advance(self.state, self.ears.inbox(view, k), self.clock.time_s(k),
                                       self.s.control_dt_s)
        self.log.record_tick(k, out, est, self.leader.state_at_index(k), act_s + time.perf_counter() - t0)
        self.log.ticks_done = k + 1

    def prefetch(self, k: int) -> None:
        """While the plants fly: tick k's view, if every packet it needs is already in (the same packets as after
        waiting for them, so the same view)."""
        if self.clock.lockstep and self.delay > 0 and k < self.s.n_ticks:
            self.hub.poll()
            if self.hub.complete(k - self.delay):
                view = self.hub.view(k)
                self._early = (k, view, self.ears.heard(view, k))

    def fly(self, on_tick: Callable[[], None] = lambda: None) -> None:
        """Every tick from :meth:`join` to the end of the scenario; ``on_tick`` after each."""
        k = self.join()
        while k <= self.s.n_ticks:
            tick = self.take(k)
            if tick is None or tick.k == self.s.n_ticks:
                break
            view, heard = self.sense(tick)
            out, act_s = self.act(tick, heard)
            self.advance(tick, view, out, act_s)
            k = tick.k + 1
            self.prefetch(k)
            on_tick()

    def part(self) -> dict[str, np.ndarray]:
        """What this process has flown, for the supervisor (:mod:`sitl.parts`)."""
        links, counters = self.links, self.hub.counters
        accepted = np.array([link.acks.get(MAV_RESULT_ACCEPTED, 0) for link in links], dtype=int)
        refused = np.array([sum(link.acks.values()) for link in links], dtype=int) - accepted
        return {
            **{name: v for name, v in self.log.arrays().items() if name not in STATE_FIELDS},
            "uav_ids": np.array(self.ids), "ticks_done": np.array(self.log.ticks_done),
            "acks_accepted": accepted, "acks_refused": refused,
            "swarm_lost_by_model": np.array(counters.lost_by_model), "swarm_received": np.array(counters.received),
            **event_arrays(self.events),
        }


#: RunLog fields the plants own (an agent part leaves them out).
STATE_FIELDS = frozenset({"time_s", "position_m", "speed_m_s", "course_rad", "leader", "slot_m",
                          "disturbance_a", "disturbance_omega"})


def run_agent_process(s: Scenario, opts: AgentProcessOptions) -> int:
    """Fly the agents ``opts.uav_ids`` to the end of the scenario; returns 0 when every tick was flown."""
    clock = tick_clock(s)
    m, b = s.mavlink, s.bounds
    settings = ProfileSettings(m.command_profile, m.guided_lead_s, b.v_min_m_s, b.v_max_m_s)
    model = NetworkModel(s.swarm_link.delay_ticks, s.swarm_link.loss_prob, s.seed)
    key = opts.signing_key if opts.signing_key is not None else m.signing_key()
    with contextlib.ExitStack() as stack:
        links = [stack.enter_context(AgentLink(i, addr, clock, settings, m.host, key))
                 for i, addr in zip(opts.uav_ids, opts.plants, strict=True)]
        hub = stack.enter_context(SwarmHub(opts.uav_ids, range(1, s.n_uav + 1), opts.swarm_bind, opts.swarm_peers,
                                           model, clock, s.n_ticks))
        agents = AgentProcess(s, opts, links, hub, clock)
        writer = PartWriter(opts.part_path, agents.part)
        if opts.report is not None:
            opts.report(f"agent: UAV(s) {','.join(map(str, opts.uav_ids))} -> plant(s) "
                        f"{', '.join(f'{h}:{p}' for h, p in opts.plants)}, swarm hub {opts.swarm_bind[0]}:"
                        f"{opts.swarm_bind[1]} ({m.clock} clock, {'signed' if key else 'unsigned'} links)")
        try:
            agents.fly(writer.update)
        finally:
            writer.write()
            if opts.report is not None:
                opts.report(f"agent: UAV(s) {','.join(map(str, opts.uav_ids))} flew {agents.log.ticks_done} of "
                            f"{s.n_ticks} ticks")
    return 0
