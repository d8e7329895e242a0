"""The swarm link of the in-process loop with delay and loss (wiring only; the rule for stale data is
``controller.staleness``).

It follows the MAVLink swarm link (``bridge.swarm``) message for message: the packet of tick j from sender s
(UAV id, 0 = the virtual leader) becomes visible to receiver r at tick j + ``delay_ticks`` unless it is lost,
drawn by the same :class:`~bridge.swarm.NetworkModel` from the scenario's seed, so a run is repeatable and tick
0 always arrives.  At tick k receiver r uses, per sender, the newest visible packet: the sender's leader
estimate (the observer predicts it forward by its stamp) and its planar state, from which the rows are built
by the staleness rule.
"""

from __future__ import annotations

import numpy as np

from bridge.swarm import NetworkModel
from controller.neighbours import SensedUavs
from controller.observer import Inbox, InboxRouter, LeaderEstimate
from controller.staleness import predict_states, sense_stale, sense_stale_batch, senses_in_batch, stack_sensed
from sitl.builders import staleness_params
from sitl.scenario import Scenario

#: The leader's sender id on the swarm link (UAV ids are 1..N), as in ``sitl.agent_proc``.
LEADER_ID = 0


class InProcessLink:
    """Histories of every message of a run and, per tick, each receiver's inbox and sensed set.

    ``publish`` stores tick k's follower estimates (N rows), the leader's exact message and the UAVs' planar
    states; ``inbox`` and ``sensed`` then give what the network model lets each agent hear at tick k.
    """

    def __init__(self, s: Scenario, router: InboxRouter) -> None:
        n, n_ticks = s.n_uav, s.n_ticks
        self.n, self.dt, self.radius = n, s.control_dt_s, s.safety.sensing_radius_m
        self.delay = s.swarm_link.delay_ticks
        self.router = router
        self.params = staleness_params(s)
        model = NetworkModel(self.delay, s.swarm_link.loss_prob, s.seed)
        ticks = np.arange(n_ticks + 1)
        # newest tick <= j whose packet from sender s (0 = leader, 1..n) reached receiver r (0-based), (n+1, n, T+1)
        self.last_ok = np.broadcast_to(ticks, (n + 1, n, n_ticks + 1)).copy()
        for snd in range(n + 1):
            for r in range(n):
                if snd != r + 1:
                    lost = model.lost(snd, r + 1, n_ticks)
                    self.last_ok[snd, r] = np.maximum.accumulate(np.where(lost, 0, ticks))
        self.lost_count = int(sum(np.sum(model.lost(snd, r + 1, n_ticks)) for snd in range(n + 1)
                                  for r in range(n) if snd != r + 1))
        # estimate pool per tick: columns 0..n-1 the followers, column n the leader (InboxRouter's numbering)
        self.est_pos = np.zeros((n_ticks + 1, n + 1, 2))
        self.est = np.zeros((5, n_ticks + 1, n + 1))  # speed, accel, course, course rate, stamp
        self.state = np.zeros((n_ticks + 1, n, 4))  # north, east, speed, course

    def publish(self, k: int, est: LeaderEstimate, leader: LeaderEstimate, position_m: np.ndarray,
                speed_m_s: np.ndarray, course_rad: np.ndarray) -> None:
        pool = LeaderEstimate.concat([est, leader])
        self.est_pos[k] = pool.position_m
        for q, f in enumerate((pool.speed_m_s, pool.accel_m_s2, pool.course_rad, pool.course_rate_rad_s,
                               pool.stamp_s)):
            self.est[q, k] = f
        self.state[k, :, :2] = position_m
        self.state[k, :, 2] = speed_m_s
        self.state[k, :, 3] = course_rad

    def _source_tick(self, k: int, sender_ids: np.ndarray, receivers: np.ndarray) -> np.ndarray:
        """Tick of the newest packet from each sender id visible to each 0-based receiver at tick k."""
        return self.last_ok[sender_ids, receivers, max(k - self.delay, 0)]

    def inbox(self, k: int) -> Inbox:
        idx = self.router.index  # (N, K) 0-based follower, or n for the leader
        sender = np.where(idx == self.n, LEADER_ID, idx + 1)
        src = self._source_tick(k, sender, np.arange(self.n)[:, None])
        msgs = LeaderEstimate(self.est_pos[src, idx], *(self.est[q, src, idx] for q in range(5)))
        return Inbox(weight=self.router.weight, msgs=msgs)

    def sensed(self, k: int) -> SensedUavs:
        """What each agent senses at tick k: its own state exact, the others' from the newest packets it heard."""
        n = self.n
        if senses_in_batch(n):  # all agents' views at once, sensed in one batch, as an agent process does
            src = self._source_tick(k, np.arange(1, n + 1)[None, :], np.arange(n)[:, None])  # (receiver, sender)
            src[np.arange(n), np.arange(n)] = k  # the agent's own state is exact and current
            views = self.state[src, np.arange(n)[None, :]]  # (N, N, 4)
            ages = (k - src) * self.dt
            pos, err = predict_states(views[:, :, :2], views[:, :, 2], views[:, :, 3], ages, self.params)
            return sense_stale_batch(views, pos, err, np.arange(n), self.radius)
        rows = []
        senders = np.arange(1, self.n + 1)
        for r in range(self.n):
            src = self._source_tick(k, senders, np.full(self.n, r))
            src[r] = k  # the agent's own state is exact and current
            st = self.state[src, np.arange(self.n)]
            age = (k - src) * self.dt
            rows.append(sense_stale(r, st[:, :2], st[:, 2], st[:, 3], age, self.radius, self.params))
        return stack_sensed(rows)
