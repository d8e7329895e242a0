"""The plant side: one UDP MAVLink endpoint per UAV (system id = UAV id), like one ArduPilot SITL instance.

It publishes what :mod:`bridge.mapping` lists (HEARTBEAT, LOCAL_POSITION_NED, ATTITUDE, VFR_HUD,
GLOBAL_POSITION_INT) to every peer it knows, answers COMMAND_LONG / COMMAND_INT with COMMAND_ACK, and keeps the
commands in force in a :class:`~bridge.commands.CommandState`.  Peers are learnt from what arrives (as with
``udpin:``) plus any given at start (e.g. a ground station listening on ``udpin:``).

Lockstep (:mod:`bridge.lockstep`): :meth:`PlantEndpoint.publish` opens tick k; the tick is *released* when a
setpoint stamped with tick k arrives (SET_POSITION_TARGET_LOCAL_NED, or the GUIDED pair's SET_ATTITUDE_TARGET),
accepted or rejected; :func:`wait_released` blocks until every endpoint of a process is released.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from types import TracebackType

from bridge.commands import CommandLimits, CommandState
from bridge.lockstep import Deadline, TickClock
from bridge.mapping import (
    AuxSample,
    MappingError,
    VehicleSample,
    encode_aux,
    encode_command_ack,
    encode_heartbeat,
    encode_local_position,
    native_command,
    roll_target,
    speed_target,
)
from bridge.wire import COMP_AUTOPILOT, Address, LinkError, UdpSocket, decode, mavlink, new_codec, wait_readable

#: At most this many peers get telemetry (the first ones heard stay).
MAX_PEERS = 8
SPEED_COMMANDS = (mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, mavlink.MAV_CMD_DO_CHANGE_SPEED)


@dataclass
class EndpointCounters:
    """What an endpoint saw besides accepted commands (the refused ones are in ``CommandState.rejected``)."""

    bad_data: int = 0
    stale_setpoints: int = 0
    """Setpoints stamped for an earlier tick (resent duplicates in lockstep)."""
    future_setpoints: int = 0
    foreign: int = 0
    """Messages addressed to another system."""
    acks_sent: int = 0
    unsupported_commands: int = 0


class PlantEndpoint:
    """UAV ``uav_id``'s endpoint bound to ``bind``; ``initial_speed_m_s`` is the speed held before any command."""

    def __init__(self, uav_id: int, bind: Address, limits: CommandLimits, clock: TickClock,
                 initial_speed_m_s: float, static_peers: Sequence[Address] = ()) -> None:
        self.uav_id = uav_id
        self.clock = clock
        self.commands = CommandState(limits, initial_speed_m_s)
        self.counters = EndpointCounters()
        self.socket = UdpSocket(*bind)
        self._tx = new_codec(uav_id, COMP_AUTOPILOT)
        self._rx = new_codec(uav_id, COMP_AUTOPILOT)
        self.peers: dict[Address, None] = dict.fromkeys(static_peers)
        self.tick = -1
        self.released = False
        self.speed_m_s = initial_speed_m_s
        self._last = b""
        self._last_setpoint_ms = -1

    # ---- publishing ---------------------------------------------------------------------------------
    def publish(self, tick: int, sample: VehicleSample, speed_m_s: float, aux: AuxSample | None = None,
                heartbeat: bool = False) -> None:
        """Open tick k: send its telemetry to every peer (and remember it for :meth:`resend`)."""
        self.tick, self.released, self.speed_m_s = tick, False, speed_m_s
        packets = [encode_local_position(self._tx, sample)]
        if aux is not None:
            packets += encode_aux(self._tx, sample, aux)
        if heartbeat:
            packets.append(encode_heartbeat(self._tx))
        self._last = b"".join(packets)  # one datagram per tick (pymavlink and MAVProxy parse several per datagram)
        for peer in self.peers:
            self.socket.send(self._last, peer)

    def resend(self) -> None:
        for peer in self.peers:
            self.socket.send(self._last, peer)

    # ---- receiving ----------------------------------------------------------------------------------
    def poll(self) -> None:
        """Handle every datagram waiting."""
        while (got := self.socket.receive()) is not None:
            data, peer = got
            if peer not in self.peers and len(self.peers) < MAX_PEERS:
                self.peers[peer] = None
                if self._last:
                    self.socket.send(self._last, peer)  # a new peer gets the open tick at once
            for msg in decode(self._rx, data):
                self._handle(msg, peer)

    def _for_me(self, msg: mavlink.MAVLink_message) -> bool:
        if msg.target_system in (0, self.uav_id):
            return True
        self.counters.foreign += 1
        return False

    def _handle(self, msg: mavlink.MAVLink_message, peer: Address) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.counters.bad_data += 1
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            if self._for_me(msg) and self._current(msg.time_boot_ms):
                try:
                    cmd = native_command(msg)
                except MappingError:
                    self.commands.rejected["native.profile"] += 1
                else:
                    self.commands.native(cmd, self.clock.time_s(self.tick))
        elif kind == "SET_ATTITUDE_TARGET":
            if self._for_me(msg) and self._current(msg.time_boot_ms):
                try:
                    target = roll_target(msg)
                except MappingError:
                    self.commands.rejected["roll.message"] += 1
                else:
                    self.commands.roll(target, self.speed_m_s, self.clock.time_s(self.tick))
        elif kind in ("COMMAND_INT", "COMMAND_LONG") and self._for_me(msg):
            self._command(msg, peer)

    def _current(self, time_ms: int) -> bool:
        """Is a setpoint stamped ``time_ms`` the one for the open tick?  Releases the tick when it is."""
        if not self.clock.lockstep:
            if time_ms < self._last_setpoint_ms:
                self.counters.stale_setpoints += 1
                return False
            self._last_setpoint_ms = time_ms
            return True
        now_ms = self.clock.time_ms(self.tick)
        if time_ms < now_ms or (time_ms == now_ms and self.released):
            self.counters.stale_setpoints += 1
            return False
        if time_ms > now_ms:
            self.counters.future_setpoints += 1
            return False
        self.released = True
        return True

    def _command(self, msg: mavlink.MAVLink_message, peer: Address) -> None:
        if msg.command in SPEED_COMMANDS:
            guided = msg.command == mavlink.MAV_CMD_GUIDED_CHANGE_SPEED
            result = self.commands.speed(speed_target(msg), guided=guided)
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
            self.counters.unsupported_commands += 1
        ack = encode_command_ack(self._tx, msg.command, result, msg.get_srcSystem(), msg.get_srcComponent())
        self.socket.send(ack, peer)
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


def poll_all(endpoints: Sequence[PlantEndpoint], timeout_s: float) -> None:
    """Wait up to ``timeout_s`` for traffic on any endpoint and handle what arrived."""
    by_fd = {ep.socket.fileno(): ep for ep in endpoints}
    for sock in wait_readable([ep.socket for ep in endpoints], timeout_s):
        by_fd[sock.fileno()].poll()


def wait_released(endpoints: Sequence[PlantEndpoint], clock: TickClock) -> None:
    """Block until every endpoint's open tick has its command (lockstep); LinkError after ``timeout_s``."""
    deadline: Deadline | None = None
    while True:
        pending = [ep for ep in endpoints if not ep.released]
        if not pending:
            return
        if deadline is None:
            ids = ", ".join(str(ep.uav_id) for ep in pending)
            deadline = Deadline(clock, f"plant endpoint(s) of UAV {ids}: command for tick {pending[0].tick}")
        poll_all(endpoints, deadline.slice_s())
        if deadline.due_resend():
            for ep in pending:
                ep.resend()
        if deadline.expired():
            raise LinkError(deadline.message())
