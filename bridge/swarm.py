"""The swarm link: agents exchange their planar state and leader estimate every tick, through a network model.

Every agent publishes one :class:`~bridge.mapping.SwarmPacket` per tick (DEBUG_FLOAT_ARRAY, system id = its
UAV id) to every other agent: the receiver keeps what its graph neighbours estimate and which UAVs are inside
its sensing radius, so sending to all is what a broadcast radio does.  Agents in one process share one
:class:`SwarmHub` (one UDP socket); a packet goes once to each other hub and, within the hub, through the same
encoder and decoder, so grouping agents changes no bit of what they hear.

Network model (:class:`NetworkModel`), applied by the receiver so that it is repeatable: the packet of tick j
from sender s becomes visible to receiver r at tick j + ``delay_ticks``, unless it is lost, which happens with
probability ``loss_prob``, drawn once per (seed, s, r, j); tick 0 is never lost (the link's first message), so
every receiver hears every sender from the first tick on.  At tick k receiver r uses, per sender, the newest
packet that became visible at or before k.  In lockstep a hub waits until every sender's packet of tick
k - delay has arrived (physically) before it answers, so nothing depends on timing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bridge.closing import Closing
from bridge.lockstep import Deadline, TickClock
from bridge.mapping import MappingError, SwarmPacket, encode_swarm, swarm_packet
from bridge.wire import (
    COMP_AGENT,
    HEADER_V2,
    MAGIC_V2,
    Address,
    LinkError,
    SeqTracker,
    UdpSocket,
    decode,
    mavlink,
    new_codec,
    wait_readable,
)


@dataclass(frozen=True)
class NetworkModel:
    """Fixed delay [ticks] and independent loss of the swarm link, repeatable from ``seed``."""

    delay_ticks: int = 1
    loss_prob: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.delay_ticks < 0:
            raise ValueError(f"NetworkModel.delay_ticks must be >= 0, got {self.delay_ticks}")
        if not 0.0 <= self.loss_prob < 1.0:
            raise ValueError(f"NetworkModel.loss_prob must be in [0, 1), got {self.loss_prob}")

    def lost(self, sender: int, receiver: int, n_ticks: int) -> np.ndarray:
        """(n_ticks + 1,) bool: is the packet of tick j from ``sender`` lost for ``receiver``."""
        if self.loss_prob == 0.0:
            return np.zeros(n_ticks + 1, dtype=bool)
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, sender, receiver]))
        out = rng.random(n_ticks + 1) < self.loss_prob
        out[0] = False
        return out


def as_received(p: SwarmPacket) -> SwarmPacket:
    """The packet as a hub decodes it off the wire (DEBUG_FLOAT_ARRAY carries float32): what a local agent
    hears of another agent of its own hub, bit for bit, without encoding and decoding a MAVLink frame."""
    d = np.asarray([*p.state, *p.estimate], dtype=np.float32).astype(float)
    return SwarmPacket(p.sender_id, int(p.time_us), (d[0], d[1], d[2], d[3]), (d[4], d[5], d[6], d[7], d[8], d[9]),
                       p.cooperative)


@dataclass
class SwarmCounters:
    published: int = 0
    received: int = 0
    lost_by_model: int = 0
    bad_data: int = 0
    foreign: int = 0


class SwarmHub(Closing):
    """The swarm link of the agents ``local_ids`` of one process (UAV ids), among agents ``all_ids``.

    ``bind`` is this hub's UDP address, ``peers`` the other hubs' addresses; ``n_ticks`` sizes the loss table.
    """

    def __init__(self, local_ids: Sequence[int], all_ids: Sequence[int], bind: Address, peers: Sequence[Address],
                 model: NetworkModel, clock: TickClock, n_ticks: int) -> None:
        self.local_ids = tuple(local_ids)
        self.all_ids = tuple(all_ids)
        self.model = model
        self.clock = clock
        self.peers = tuple(peers)
        self.counters = SwarmCounters()
        self.socket = UdpSocket(*bind) if self.peers else None
        self._tx = {i: new_codec(i, COMP_AGENT) for i in self.local_ids}
        self._rx = new_codec(0, COMP_AGENT)
        self.seq = SeqTracker()
        """Sequence gaps of the other hubs' senders (0 on a clean link)."""
        self._arrived: dict[int, dict[int, SwarmPacket]] = {s: {} for s in self.all_ids}
        self._lost = {(s, r): model.lost(s, r, n_ticks) for r in self.local_ids for s in self.all_ids if s != r}
        #: receiver -> sender -> the newest packet visible to it so far
        self._latest: dict[int, dict[int, SwarmPacket]] = {r: {} for r in self.local_ids}
        self._seen_tick = -1
        self._recent: list[list[SwarmPacket]] = []

    # ---- sending ------------------------------------------------------------------------------------
    def publish(self, packets: Sequence[SwarmPacket]) -> None:
        """Send this tick's packets of the local agents to every other hub and to the local agents."""
        for p in packets:
            self._arrive(as_received(p))
        if self.socket is not None:  # only other hubs need the bytes
            batch = list(packets)
            self._recent = [*self._recent[-(self.model.delay_ticks + 1):], batch]
            self._send(batch)
        self.counters.published += len(packets)

    def _send(self, batch: Sequence[SwarmPacket]) -> None:
        """Encode (each sender's link counts its own sequence numbers) and send to every other hub."""
        if self.socket is None:
            return
        frames = [encode_swarm(self._tx[p.sender_id], p) for p in batch]
        for peer in self.peers:
            for data in frames:
                self.socket.send(data, peer)

    def resend(self) -> None:
        """Send the last few ticks' packets again (a peer may have missed one), encoded afresh: a byte copy
        would repeat a sequence number, which a receiver counts as 255 frames lost."""
        for batch in self._recent:
            self._send(batch)

    # ---- receiving ----------------------------------------------------------------------------------
    def _deliver(self, data: bytes) -> None:
        if len(data) >= HEADER_V2 and data[0] == MAGIC_V2:  # one frame per datagram
            self.seq.see(data)
        for msg in decode(self._rx, data):
            kind = msg.get_type()
            if kind == "BAD_DATA":
                self.counters.bad_data += 1
                continue
            if kind != "DEBUG_FLOAT_ARRAY" or not isinstance(msg, mavlink.MAVLink_debug_float_array_message):
                continue
            try:
                p = swarm_packet(msg)
            except MappingError:
                self.counters.foreign += 1
                continue
            if p.sender_id not in self._arrived:
                self.counters.foreign += 1
                continue
            self._arrive(p)

    def _arrive(self, p: SwarmPacket) -> None:
        self._arrived[p.sender_id][self.clock.tick_of_us(p.time_us)] = p
        self.counters.received += 1

    def poll(self, timeout_s: float = 0.0, spin_s: float = 0.0) -> None:
        """Take in every packet waiting, after waiting up to ``timeout_s`` (polling for the first ``spin_s``)."""
        if self.socket is None:
            return
        if timeout_s > 0.0:
            wait_readable([self.socket], timeout_s, spin_s)
        while (got := self.socket.receive()) is not None:
            self._deliver(got[0])

    def complete(self, tick: int) -> bool:
        """Has every sender's packet of tick ``tick`` arrived (ticks < 0 count as 0)?"""
        j = max(tick, 0)
        return all(j in self._arrived[s] or j <= self._seen_tick for s in self.all_ids)

    def wait(self, tick: int) -> None:
        """Lockstep: block until every sender's packet of tick ``tick - delay`` is here; LinkError on timeout."""
        need = tick - self.model.delay_ticks
        self.poll()
        if self.complete(need):
            return
        deadline = Deadline(self.clock, f"swarm link of UAV(s) {list(self.local_ids)}: packets of tick {max(need, 0)}")
        while not self.complete(need):
            self.poll(deadline.slice_s(), self.clock.lockstep_spin_s)
            if deadline.due_resend():
                self.resend()
            if deadline.expired():
                missing = [s for s in self.all_ids if max(need, 0) not in self._arrived[s]]
                raise LinkError(f"{deadline.message()}; missing senders {missing}")

    def join(self, tick: int) -> None:
        """An agent that starts (or resumes) at ``tick``: ticks before it are never waited for."""
        self._seen_tick = max(self._seen_tick, tick - 1)

    def view(self, tick: int) -> dict[int, dict[int, SwarmPacket]]:
        """Receiver -> sender -> the newest packet visible at tick k under the network model.

        Ticks must not decrease between calls; each call admits the packets of the ticks up to k - delay.
        """
        j = max(tick - self.model.delay_ticks, 0)
        for t in range(self._seen_tick + 1, j + 1):
            for r in self.local_ids:
                for s in self.all_ids:
                    if s == r:
                        continue
                    p = self._arrived[s].get(t)
                    if p is None:
                        continue  # wall mode: not here (yet); the older packet stays in use
                    lost = self._lost[(s, r)]
                    if lost[min(t, lost.shape[0] - 1)]:
                        self.counters.lost_by_model += 1
                        continue
                    self._latest[r][s] = p
        if j > self._seen_tick:
            for s in self.all_ids:  # keep only what a later tick can still admit
                for old in [t for t in self._arrived[s] if t <= j]:
                    del self._arrived[s][old]
            self._seen_tick = j
        return {r: dict(self._latest[r]) for r in self.local_ids}

    def close(self) -> None:
        if self.socket is not None:
            self.socket.close()

