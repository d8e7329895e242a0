"""The plant side: one UDP MAVLink endpoint per UAV (system id = UAV id), like one ArduPilot SITL instance.

It publishes what :mod:`bridge.mapping` lists (HEARTBEAT, LOCAL_POSITION_NED, ATTITUDE, VFR_HUD,
GLOBAL_POSITION_INT) to every peer it knows, answers COMMAND_LONG / COMMAND_INT with COMMAND_ACK, and keeps the
commands in force in a :class:`~bridge.commands.CommandState`.  Peers are learnt from what arrives (as with
``udpin:``) plus any given at start (e.g. a ground station listening on ``udpin:``).

Lockstep (:mod:`bridge.lockstep`): :meth:`PlantEndpoint.publish` opens tick k; the tick is *released* when a
setpoint stamped with tick k arrives (SET_POSITION_TARGET_LOCAL_NED, or the GUIDED pair's SET_ATTITUDE_TARGET),
accepted (a rejected one, e.g. a NaN stamped for the open tick, releases nothing); :func:`wait_ready` blocks
until some endpoint of a process can fly its tick (so each UAV steps as soon as its own command is in) and
:func:`wait_released` until every one can.

Hostile input: every datagram goes through a :class:`~bridge.guard.FrameGuard` (header walk, message-id
whitelist, signing) before anything is decoded, then the decoded commands are checked: addressed to this
system (``foreign_target`` otherwise), setpoints from this UAV's agent (system = UAV id, component
MAV_COMP_ID_ONBOARD_COMPUTER; ``wrong_source`` otherwise), stamped with the open tick, values finite and inside
the limits (:mod:`bridge.commands`).  :attr:`PlantEndpoint.rejected_packets` counts every refusal by reason.
One :meth:`PlantEndpoint.poll` handles at most :data:`MAX_DATAGRAMS_PER_POLL` datagrams, so a flood costs
bounded work per call and the lockstep wait keeps checking its deadlines; datagrams are served in arrival
order, so the agent's command behind a flood is reached.  Peers (where telemetry goes) are learnt only from
datagrams that carried at least one valid (and, with signing, authentic) frame; when :data:`MAX_PEERS` are
known, the one heard least recently gives way.

Link loss (lockstep): an endpoint whose agent has been heard but whose tick command has not come within
``failsafe_wait_s`` of wall time is marked ``lost`` and flies on in the failsafe of :mod:`bridge.commands`;
while lost, a tick waits at most one control period of wall time for its command (real-time pacing, so that a
returning or restarted agent can answer an open tick); the first accepted command gives it control again.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from types import TracebackType

from bridge.commands import FAILSAFE_AFTER_S, CommandLimits, CommandState
from bridge.guard import FrameGuard, sign_outgoing
from bridge.lockstep import TickClock
from bridge.mapping import (
    AuxSample,
    MappingError,
    VehicleSample,
    aux_msgs,
    command_ack_msg,
    heartbeat_msg,
    local_position_msg,
    native_command,
    roll_target,
    speed_target,
)
from bridge.wire import (
    COMP_AGENT,
    COMP_AUTOPILOT,
    Address,
    LinkError,
    UdpSocket,
    frame,
    mavlink,
    new_codec,
    wait_readable,
)

#: At most this many peers get telemetry (the least recently heard one gives way to a new one).
MAX_PEERS = 8
#: Datagrams one poll() handles at most (bounded work per call under a flood).
MAX_DATAGRAMS_PER_POLL = 256
#: The message ids a plant endpoint decodes; every other id is counted ``unused_msgid`` undecoded.
PLANT_WANTS = frozenset({
    mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
    mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, mavlink.MAVLINK_MSG_ID_COMMAND_LONG,
    mavlink.MAVLINK_MSG_ID_COMMAND_INT,
})
SETPOINT_TYPES = ("SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET")
SPEED_COMMANDS = (mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, mavlink.MAV_CMD_DO_CHANGE_SPEED)


@dataclass
class EndpointCounters:
    """What an endpoint saw besides accepted commands (the refused ones are in ``CommandState.rejected``)."""

    bad_data: int = 0
    stale_setpoints: int = 0
    """Setpoints stamped for an earlier tick (resent duplicates in lockstep)."""
    future_setpoints: int = 0
    duplicate_setpoints: int = 0
    """Resends of the setpoint last accepted (same stamp, same values): harmless, not counted as refusals."""
    foreign: int = 0
    """Messages addressed to another system."""
    acks_sent: int = 0
    unsupported_commands: int = 0


class PlantEndpoint:
    """UAV ``uav_id``'s endpoint bound to ``bind``; ``initial_speed_m_s`` is the speed held before any command."""

    def __init__(self, uav_id: int, bind: Address, limits: CommandLimits, clock: TickClock,
                 initial_speed_m_s: float, static_peers: Sequence[Address] = (), signing_key: bytes | None = None,
                 failsafe_after_s: float = FAILSAFE_AFTER_S) -> None:
        self.uav_id = uav_id
        self.clock = clock
        self.commands = CommandState(limits, initial_speed_m_s, failsafe_after_s=failsafe_after_s)
        self.counters = EndpointCounters()
        self.guard = FrameGuard(PLANT_WANTS, signing_key)
        self.socket = UdpSocket(*bind)
        self._key = signing_key
        self._rx = new_codec(uav_id, COMP_AUTOPILOT)
        self._static = frozenset(static_peers)
        self.peers: dict[Address, mavlink.MAVLink] = {p: self._new_link() for p in static_peers}
        """Where telemetry goes, each with its own encoder (a link counts its own sequence numbers)."""
        self._spare = self._new_link()
        """The encoder of replies to a peer that is not kept (every kept slot is a static peer)."""
        self._accepted: tuple[object, ...] | None = None
        self.lost = False
        """Lockstep: the agent stopped answering and this endpoint flies in failsafe."""
        self.refused: Counter[str] = Counter()
        """Refusals of the endpoint itself (foreign_target, wrong_source, stale/future setpoints)."""
        self.tick = -1
        self.released = False
        self.opened_s = time.monotonic()
        """Wall time [s, monotonic] the open tick was published (lockstep waits count from it)."""
        self.resend_at_s = self.opened_s + clock.resend_s
        """When the open tick's telemetry is sent again if its command has not come [s, monotonic]."""
        self.speed_m_s = initial_speed_m_s
        self._open: list[mavlink.MAVLink_message] = []
        """The open tick's telemetry (packed afresh for each link and each resend)."""
        self._last_setpoint_ms = -1

    def _new_link(self) -> mavlink.MAVLink:
        codec = new_codec(self.uav_id, COMP_AUTOPILOT)
        if self._key is not None:
            sign_outgoing(codec, self._key)
        return codec

    def _send(self, msgs: Sequence[mavlink.MAVLink_message], peer: Address) -> None:
        """Pack ``msgs`` on ``peer``'s link into one datagram (pymavlink and MAVProxy parse several per datagram)."""
        codec = self.peers.get(peer, self._spare)
        self.socket.send(b"".join(frame(codec, m) for m in msgs), peer)

    # ---- publishing ---------------------------------------------------------------------------------
    def publish(self, tick: int, sample: VehicleSample, speed_m_s: float, aux: AuxSample | None = None,
                heartbeat: bool = False) -> None:
        """Open tick k: send its telemetry to every peer (and remember it for :meth:`resend`)."""
        self.tick, self.released, self.speed_m_s = tick, False, speed_m_s
        self.opened_s = time.monotonic()
        self.resend_at_s = self.opened_s + self.clock.resend_s
        msgs = [local_position_msg(sample)]
        if aux is not None:
            msgs += aux_msgs(sample, aux)
        if heartbeat:
            msgs.append(heartbeat_msg())
        self._open = msgs
        for peer in self.peers:
            self._send(msgs, peer)

    def resend(self) -> None:
        """Send the open tick's telemetry again (a lost datagram costs a delay, never a deadlock)."""
        self.resend_at_s = time.monotonic() + self.clock.resend_s
        for peer in self.peers:
            self._send(self._open, peer)

    # ---- receiving ----------------------------------------------------------------------------------
    @property
    def rejected_packets(self) -> Counter[str]:
        """Every refused datagram, frame or command of this endpoint, by reason."""
        out = Counter(self.guard.rejected)
        out.update(self.refused)
        out.update(self.commands.rejected)
        return out

    def poll(self, budget: int = MAX_DATAGRAMS_PER_POLL) -> int:
        """Handle up to ``budget`` waiting datagrams; returns how many were handled."""
        handled = 0
        while handled < budget and (got := self.socket.receive()) is not None:
            handled += 1
            data, peer = got
            msgs = self.guard.messages(self._rx, data)
            if not msgs:
                continue
            self._heard_from(peer)
            for msg in msgs:
                self._handle(msg, peer)
        return handled

    def _heard_from(self, peer: Address) -> None:
        """A valid datagram came from ``peer``: keep it (most recent last) as a telemetry destination."""
        if peer in self.peers:
            if peer not in self._static:
                self.peers[peer] = self.peers.pop(peer)
            return
        if len(self.peers) >= MAX_PEERS:
            oldest = next((p for p in self.peers if p not in self._static), None)
            if oldest is None:
                return
            del self.peers[oldest]
        self.peers[peer] = self._new_link()
        if self._open:
            self._send(self._open, peer)  # a new peer gets the open tick at once

    def _refuse(self, reason: str) -> bool:
        self.refused[reason] += 1
        return False

    def _for_me(self, msg: mavlink.MAVLink_message) -> bool:
        if msg.target_system in (0, self.uav_id):
            return True
        self.counters.foreign += 1
        return self._refuse("foreign_target")

    def _from_agent(self, msg: mavlink.MAVLink_message) -> bool:
        if msg.get_srcSystem() == self.uav_id and msg.get_srcComponent() == COMP_AGENT:
            return True
        return self._refuse("wrong_source")

    def _handle(self, msg: mavlink.MAVLink_message, peer: Address) -> None:
        kind = msg.get_type()
        if kind in SETPOINT_TYPES:
            if not (self._for_me(msg) and self._from_agent(msg)):
                return
            content = _setpoint_content(msg)
            if content == self._accepted:
                self.counters.duplicate_setpoints += 1
                return
            if not self._current(msg.time_boot_ms):
                return
            now_s = self.clock.time_s(self.tick)
            try:
                if kind == "SET_POSITION_TARGET_LOCAL_NED":
                    ok = self.commands.native(native_command(msg), now_s)
                else:
                    ok = self.commands.roll(roll_target(msg), self.speed_m_s, now_s)
            except MappingError:
                self.commands.rejected["native.profile" if kind == "SET_POSITION_TARGET_LOCAL_NED"
                                       else "roll.message"] += 1
                return
            if ok:
                self._accepted = content
                self._take_tick(msg.time_boot_ms)
        elif kind in ("COMMAND_INT", "COMMAND_LONG") and self._for_me(msg):
            self._command(msg, peer)

    def _current(self, time_ms: int) -> bool:
        """Is a setpoint stamped ``time_ms`` the one for the open tick (not yet released)?"""
        if not self.clock.lockstep:
            if time_ms < self._last_setpoint_ms:
                self.counters.stale_setpoints += 1
                return self._refuse("stale_setpoint")
            return True
        now_ms = self.clock.time_ms(self.tick)
        if time_ms < now_ms or (time_ms == now_ms and self.released):
            self.counters.stale_setpoints += 1
            return self._refuse("stale_setpoint")
        if time_ms > now_ms:
            self.counters.future_setpoints += 1
            return self._refuse("future_setpoint")
        return True

    def _take_tick(self, time_ms: int) -> None:
        """An accepted setpoint: it releases the open tick (lockstep) and ends a lockstep link loss."""
        if self.clock.lockstep:
            self.released = True
            self.lost = False
        else:
            self._last_setpoint_ms = time_ms

    def lose_link(self, why: str) -> None:
        """Lockstep: stop waiting for this agent; fly the failsafe until it answers an open tick again."""
        self.lost = True
        self.commands.enter_failsafe(self.clock.time_s(self.tick), self.speed_m_s, why)

    def _command(self, msg: mavlink.MAVLink_message, peer: Address) -> None:
        if msg.command in SPEED_COMMANDS:
            guided = msg.command == mavlink.MAV_CMD_GUIDED_CHANGE_SPEED
            if guided and not self._from_agent(msg):
                result = mavlink.MAV_RESULT_DENIED
            else:
                result = self.commands.speed(speed_target(msg), guided=guided, now_s=self.clock.time_s(self.tick))
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
            self.counters.unsupported_commands += 1
            self.refused["unsupported_command"] += 1
        self._send([command_ack_msg(msg.command, result, msg.get_srcSystem(), msg.get_srcComponent())], peer)
        self.counters.acks_sent += 1

    # ---- plant input --------------------------------------------------------------------------------
    def command(self, dt_s: float) -> tuple[float, float]:
        """u = (a [m/s^2], omega [rad/s]) to hold over the open tick."""
        return self.commands.output(self.speed_m_s, self.clock.time_s(self.tick), dt_s)

    def close(self) -> None:
        self.socket.close()

    def __enter__(self) -> PlantEndpoint:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def _setpoint_content(msg: mavlink.MAVLink_message) -> tuple[object, ...]:
    """What makes two setpoints the same command (a resend differs only in sequence number and signature)."""
    if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
        return (msg.get_type(), msg.time_boot_ms, msg.coordinate_frame, msg.type_mask, msg.afx, msg.afy, msg.afz,
                msg.yaw_rate)
    return (msg.get_type(), msg.time_boot_ms, msg.type_mask, *msg.q)


def poll_all(endpoints: Sequence[PlantEndpoint], timeout_s: float) -> None:
    """Wait up to ``timeout_s`` for traffic on any endpoint and handle what arrived (wall mode)."""
    by_fd = {ep.socket.fileno(): ep for ep in endpoints}
    for sock in wait_readable([ep.socket for ep in endpoints], timeout_s):
        by_fd[sock.fileno()].poll()


def _ready(ep: PlantEndpoint, now_s: float) -> bool:
    """Can ``ep``'s open tick be flown: its command came, or it is lost and waited one control period?"""
    return ep.released or (ep.lost and now_s - ep.opened_s >= ep.clock.dt_s)


def wait_ready(endpoints: Sequence[PlantEndpoint], clock: TickClock,
               failsafe_wait_s: float | None = None) -> list[int]:
    """Block until at least one endpoint's open tick can be flown (lockstep); the indices of all that can.

    An open tick can be flown when its command has come, or when its endpoint is lost and the tick has waited
    one control period of wall time.  Every wait counts per endpoint from its tick's
    :meth:`PlantEndpoint.publish`, so a UAV that flies on does not restart another's clocks: an endpoint whose
    tick is still open sends its telemetry again every ``clock.resend_s``; with ``failsafe_wait_s``, one whose
    agent has been heard before and has not answered within ``failsafe_wait_s`` [s of wall time] is put in
    failsafe (:meth:`PlantEndpoint.lose_link`); one never heard from (an agent still starting up is not a lost
    link), or any one without ``failsafe_wait_s``, gives LinkError after ``clock.timeout_s``.
    """
    sockets = [ep.socket for ep in endpoints]
    by_fd = {ep.socket.fileno(): ep for ep in endpoints}
    while True:
        now = time.monotonic()
        ready = [c for c, ep in enumerate(endpoints) if _ready(ep, now)]
        if ready:
            return ready
        wake_s = float("inf")  # until the next moment an endpoint's state changes without traffic
        for ep in endpoints:
            waited_s = now - ep.opened_s
            if not ep.lost and failsafe_wait_s is not None and ep.commands.linked and waited_s >= failsafe_wait_s:
                ep.lose_link(f"lockstep: no command for tick {ep.tick} within {failsafe_wait_s:g} s")
            if ep.lost:
                wake_s = min(wake_s, clock.dt_s - waited_s)
                continue
            if waited_s > clock.timeout_s:
                raise LinkError(f"plant endpoint of UAV {ep.uav_id}: command for tick {ep.tick}: nothing within "
                                f"{clock.timeout_s:.1f} s (lockstep timeout)")
            if now >= ep.resend_at_s:
                ep.resend()
            wake_s = min(wake_s, ep.resend_at_s - now, clock.timeout_s - waited_s)
            if failsafe_wait_s is not None and ep.commands.linked:
                wake_s = min(wake_s, failsafe_wait_s - waited_s)
        for sock in wait_readable(sockets, max(0.0, wake_s), clock.lockstep_spin_s):
            by_fd[sock.fileno()].poll()


def wait_released(endpoints: Sequence[PlantEndpoint], clock: TickClock,
                  failsafe_wait_s: float | None = None) -> None:
    """Block until every endpoint's open tick can be flown (lockstep), by the rules of :func:`wait_ready`."""
    while pending := [ep for ep in endpoints if not _ready(ep, time.monotonic())]:
        wait_ready(pending, clock, failsafe_wait_s)
