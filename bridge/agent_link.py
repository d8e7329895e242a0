"""The agent side of one UAV: a UDP link to its plant endpoint (or to a real ArduPlane's MAVLink port).

The link binds a free local port, says hello with a HEARTBEAT (so the plant learns where to send telemetry),
keeps the LOCAL_POSITION_NED fixes it receives by tick, and sends u = (a, omega) in one of the two command
profiles of :mod:`bridge.mapping`.  COMMAND_ACKs are counted by result.  The plant's HEARTBEAT (1 Hz, and in
the first tick's telemetry after a hand-over) tells who flies the UAV: :attr:`AgentLink.flies_formation`
(:func:`bridge.modes.flies_formation`; True until a HEARTBEAT says otherwise), which the agent puts in its swarm
packets.  :func:`wait_fixes` is the agent's lockstep wait for tick k's telemetry on all its links.  Received
datagrams pass a :class:`~bridge.guard.FrameGuard` (only LOCAL_POSITION_NED, WIND_COV, COMMAND_ACK and
HEARTBEAT are decoded; with a signing key, only authentic fresh frames); refusals are counted by reason in
``AgentLink.guard.rejected``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, replace

from bridge.closing import Closing
from bridge.guard import FrameGuard, sign_outgoing
from bridge.lockstep import Deadline, TickClock
from bridge.mapping import (
    PROFILES,
    MotionCommand,
    PlanarFix,
    encode_agent_heartbeat,
    encode_guided,
    encode_native,
    measured_wind,
    planar_fix,
)
from bridge.modes import flies_formation, pilot_text
from bridge.wire import COMP_AGENT, Address, LinkError, UdpSocket, mavlink, new_codec, wait_readable

#: What an agent decodes of its plant's traffic (the rest, ATTITUDE and so on, is skipped unread).
AGENT_WANTS = frozenset({mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_COMMAND_ACK,
                         mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_WIND_COV})


@dataclass(frozen=True)
class ProfileSettings:
    """Which command profile a link speaks and, for ``guided``, the speed-target lead [s] and clamp [m/s]."""

    profile: str = "native"
    guided_lead_s: float = 1.0
    v_min_m_s: float = 0.0
    v_max_m_s: float = float("inf")

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f"command profile must be one of {PROFILES}, got {self.profile!r}")


class AgentLink(Closing):
    """UAV ``uav_id``'s agent talking to the plant endpoint at ``plant``."""

    def __init__(self, uav_id: int, plant: Address, clock: TickClock, settings: ProfileSettings,
                 bind_host: str = "127.0.0.1", signing_key: bytes | None = None) -> None:
        self.uav_id = uav_id
        self.plant = plant
        self.clock = clock
        self.settings = settings
        self.socket = UdpSocket(bind_host, 0)
        self._tx = new_codec(uav_id, COMP_AGENT)
        if signing_key is not None:
            sign_outgoing(self._tx, signing_key)
        self._rx = new_codec(uav_id, COMP_AGENT)
        self.guard = FrameGuard(AGENT_WANTS, signing_key)
        self.fixes: dict[int, PlanarFix] = {}
        self.winds: dict[int, tuple[float, float]] = {}
        """Measured winds by tick (WIND_COV; a plant sends it in the same datagram as the tick's fix)."""
        self.latest: PlanarFix | None = None
        self.acks: Counter[int] = Counter()
        self.bad_data = 0
        self._last: tuple[MotionCommand, float] | None = None
        self.flies_formation = True
        """Does the plant's last HEARTBEAT say this agent flies the UAV (not an operator, not its failsafe)?"""
        self.pilot = "its agent"
        """Who flies the UAV by that HEARTBEAT, in words (:func:`bridge.modes.pilot_text`)."""

    def hello(self) -> None:
        """Tell the plant this link exists (and keep telling it while nothing has been sent)."""
        self.socket.send(encode_agent_heartbeat(self._tx), self.plant)

    def poll(self) -> None:
        while (got := self.socket.receive()) is not None:
            data, _ = got
            for msg in self.guard.messages(self._rx, data):
                kind = msg.get_type()
                if kind == "LOCAL_POSITION_NED" and msg.get_srcSystem() == self.uav_id:
                    fix = planar_fix(msg)
                    self.fixes[self.clock.tick_of_ms(fix.time_ms)] = fix
                    if self.latest is None or fix.time_ms >= self.latest.time_ms:
                        self.latest = fix
                elif kind == "WIND_COV" and msg.get_srcSystem() == self.uav_id:
                    time_ms, wind = measured_wind(msg)
                    self.winds[self.clock.tick_of_ms(time_ms)] = wind
                    if self.latest is not None and self.latest.time_ms == time_ms:  # wall mode reads the latest
                        self.latest = replace(self.latest, wind_ned_m_s=wind)
                elif kind == "COMMAND_ACK":
                    self.acks[int(msg.result)] += 1
                elif kind == "HEARTBEAT" and msg.get_srcSystem() == self.uav_id:
                    self.flies_formation = flies_formation(msg.custom_mode, msg.base_mode, msg.system_status)
                    self.pilot = pilot_text(msg.custom_mode, msg.base_mode, msg.system_status)
                elif kind == "BAD_DATA":
                    self.bad_data += 1

    def take(self, tick: int) -> PlanarFix | None:
        """The fix of tick k with that tick's measured wind, if any (dropping older ones), or None if it has not
        arrived."""
        fix = self.fixes.get(tick)
        if fix is not None:
            for old in [t for t in self.fixes if t <= tick]:
                del self.fixes[old]
            wind = self.winds.get(tick)
            for old in [t for t in self.winds if t <= tick]:
                del self.winds[old]
            if wind is not None:
                fix = replace(fix, wind_ned_m_s=wind)
        return fix

    def send(self, cmd: MotionCommand, speed_m_s: float) -> None:
        """Send u for the tick stamped ``cmd.time_ms``, measured speed ``speed_m_s`` (used by ``guided``)."""
        s = self.settings
        if s.profile == "native":
            packets = encode_native(self._tx, self.uav_id, cmd)
        else:
            packets = encode_guided(self._tx, self.uav_id, cmd, speed_m_s, s.guided_lead_s, s.v_min_m_s,
                                    s.v_max_m_s)
        self._last = (cmd, speed_m_s)
        for data in packets:
            self.socket.send(data, self.plant)

    def resend(self) -> None:
        """Send the last command again, encoded afresh (with signing, a byte-for-byte copy is a replay)."""
        if self._last is None:
            self.hello()
        else:
            self.send(*self._last)

    def close(self) -> None:
        self.socket.close()


def poll_links(links: Sequence[AgentLink], timeout_s: float, spin_s: float = 0.0) -> None:
    """Wait up to ``timeout_s`` (polling for the first ``spin_s``) for telemetry on any link and take it in."""
    by_fd = {link.socket.fileno(): link for link in links}
    for sock in wait_readable([link.socket for link in links], timeout_s, spin_s):
        by_fd[sock.fileno()].poll()


def wait_fixes(links: Sequence[AgentLink], tick: int, clock: TickClock) -> list[PlanarFix]:
    """Tick k's fix of every link (lockstep), resending the last command to a silent plant; LinkError on timeout."""
    got: list[PlanarFix | None] = [link.take(tick) for link in links]
    deadline: Deadline | None = None
    while any(f is None for f in got):
        if deadline is None:
            ids = ", ".join(str(link.uav_id) for link, f in zip(links, got, strict=True) if f is None)
            deadline = Deadline(clock, f"agent link(s) of UAV {ids}: telemetry of tick {tick}")
        poll_links(links, deadline.slice_s(), clock.lockstep_spin_s)
        got = [f if f is not None else link.take(tick) for link, f in zip(links, got, strict=True)]
        if deadline.due_resend():
            for link, f in zip(links, got, strict=True):
                if f is None:
                    link.resend()
        if deadline.expired():
            raise LinkError(deadline.message())
    return [f for f in got if f is not None]


def wait_latest(links: Sequence[AgentLink], after_ms: Sequence[int], clock: TickClock) -> list[PlanarFix]:
    """Wall mode: every link's newest fix, once each is newer than ``after_ms``; LinkError on timeout."""
    deadline = Deadline(clock, "agent links: fresh telemetry")
    while True:
        poll_links(links, 0.0)
        if all(link.latest is not None and link.latest.time_ms > t for link, t in zip(links, after_ms, strict=True)):
            return [link.latest for link in links if link.latest is not None]
        poll_links(links, deadline.slice_s())
        if deadline.due_resend():
            for link in links:
                link.resend()
        if deadline.expired():
            raise LinkError(deadline.message())
