"""The plant side: one UDP MAVLink endpoint per UAV (system id = UAV id), like one ArduPilot SITL instance.

It sends each peer (its *link*: own encoder and sequence numbers, own rates, :mod:`bridge.streams`) the
telemetry of :mod:`bridge.mapping` and :mod:`bridge.identity`, answers every COMMAND_LONG / COMMAND_INT with
a COMMAND_ACK whose result is true, and keeps the agent's commands in force in a
:class:`~bridge.commands.CommandState`.  Peers are learnt from what arrives (as with ``udpin:``) plus any given
at start (e.g. a ground station listening on ``udpin:``); a learnt peer whose first frames came from this
UAV's agent is the agent's link, any other a ground station's.

A ground station sees an ArduPlane (``docs/ground-station.md``): modes and arming (:mod:`bridge.modes`),
parameters (:mod:`bridge.params`), the mission protocol (:mod:`bridge.mission`), and the operator's modes
flown by :mod:`bridge.navigation` (path following in :mod:`aircraft.guidance`).  In the formation mode
(GUIDED) the agent flies the UAV; any other mode, or a guided goto, hands it to the operator, and
:meth:`PlantEndpoint.command` then returns the operator mode's (a, omega) instead of the agent's.  Every
hand-over, mode, parameter and mission event lands in :attr:`PlantEndpoint.events`.

Lockstep (:mod:`bridge.lockstep`): :meth:`PlantEndpoint.publish` opens tick k; the tick is *released* when a
setpoint stamped with tick k arrives (SET_POSITION_TARGET_LOCAL_NED, or the GUIDED pair's SET_ATTITUDE_TARGET),
accepted (a rejected one, e.g. a NaN stamped for the open tick, releases nothing); :func:`wait_ready` blocks
until some endpoint of a process can fly its tick (so each UAV steps as soon as its own command is in).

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

import math
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from aircraft.geodesy import LocalTangent
from aircraft.guidance import Pose
from bridge import identity
from bridge.closing import Closing
from bridge.commands import FAILSAFE_AFTER_S, CommandLimits, CommandState
from bridge.guard import FrameGuard, sign_outgoing
from bridge.lockstep import TickClock
from bridge.mapping import (
    SPEED_UNCHANGED,
    AuxSample,
    MappingError,
    VehicleSample,
    attitude_msg,
    command_ack_msg,
    global_position_msg,
    local_position_msg,
    native_command,
    roll_target,
    speed_target,
    vfr_hud_msg,
    wind_cov_msg,
)
from bridge.mission import GLOBAL_FRAMES, Mission
from bridge.modes import AUTO, FORCE_DISARM, GUIDED, LOITER, RTL, ModeState, mode_name
from bridge.navigation import Navigator, NavSettings
from bridge.params import GainsHolder, build_table
from bridge.streams import NEEDS_AUX, STREAMABLE, StreamTable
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

M = mavlink
#: At most this many peers get telemetry (the least recently heard one gives way to a new one).
MAX_PEERS = 8
#: Datagrams one poll() handles at most (bounded work per call under a flood).
MAX_DATAGRAMS_PER_POLL = 256
#: What a ground station may send besides commands (parameters, mission, modes, rates, guided targets).
GCS_MESSAGES = frozenset({
    M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, M.MAVLINK_MSG_ID_PARAM_REQUEST_READ, M.MAVLINK_MSG_ID_PARAM_SET,
    M.MAVLINK_MSG_ID_MISSION_COUNT, M.MAVLINK_MSG_ID_MISSION_ITEM, M.MAVLINK_MSG_ID_MISSION_ITEM_INT,
    M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, M.MAVLINK_MSG_ID_MISSION_REQUEST, M.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
    M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL, M.MAVLINK_MSG_ID_MISSION_SET_CURRENT, M.MAVLINK_MSG_ID_MISSION_ACK,
    M.MAVLINK_MSG_ID_SET_MODE, M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM, M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT,
})
#: The message ids a plant endpoint decodes; every other id is counted ``unused_msgid`` undecoded.
PLANT_WANTS = frozenset({
    mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
    mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, mavlink.MAVLINK_MSG_ID_COMMAND_LONG,
    mavlink.MAVLINK_MSG_ID_COMMAND_INT,
}) | GCS_MESSAGES
SETPOINT_TYPES = ("SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET")
SPEED_COMMANDS = (mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, mavlink.MAV_CMD_DO_CHANGE_SPEED)
#: MISSION_ITEM(_INT).current values of ArduPilot's guided goto and (unsupported here) altitude change.
GUIDED_ITEM = 2
#: The HOME_POSITION, AUTOPILOT_VERSION and streamable messages REQUEST_MESSAGE may ask for.
REQUESTABLE = STREAMABLE | {M.MAVLINK_MSG_ID_AUTOPILOT_VERSION}
#: STATUSTEXT goes out at most this often per reason [s of wall time] (a flood of refusals is not echoed).
STATUSTEXT_PERIOD_S = 1.0
#: A link gets the whole parameter list at most this often [s of wall time]: one small request must not make
#: the plant send a kilobyte each time (a flood of requests would be an amplifier).
PARAM_LIST_PERIOD_S = 1.0
SET_POSITION_IGNORE_XY = M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE


@dataclass(frozen=True)
class Home:
    """The scenario's home point: the local NED origin (ground level, altitude above mean sea level)."""

    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0


@dataclass
class EndpointCounters:
    """What an endpoint saw besides accepted commands (the refused ones are in ``CommandState.rejected``)."""

    stale_setpoints: int = 0
    """Setpoints stamped for an earlier tick (resent duplicates in lockstep)."""
    future_setpoints: int = 0
    duplicate_setpoints: int = 0
    """Resends of the setpoint last accepted (same stamp, same values): harmless, not counted as refusals."""
    foreign: int = 0
    """Messages addressed to another system."""
    acks_sent: int = 0
    unsupported_commands: int = 0


@dataclass
class Link:
    """One peer's link: its encoder (own sequence numbers), whether it is this UAV's agent, its rates."""

    codec: mavlink.MAVLink
    agent: bool
    streams: StreamTable
    param_list_at_s: float = -math.inf
    """When this link last got the whole parameter list [s, monotonic]."""
    heartbeat_at_s: float = -math.inf
    """When this link last got a HEARTBEAT [s, monotonic] (a ground station's link)."""
    told: tuple[int, int, int] | None = None
    """What that HEARTBEAT said: (custom_mode, base_mode, system_status)."""


class PlantEndpoint(Closing):
    """UAV ``uav_id``'s endpoint bound to ``bind``; ``initial_speed_m_s`` is the speed held before any command.

    ``home`` is the local frame's origin, ``aux_every_ticks`` the agent's ATTITUDE / VFR_HUD /
    GLOBAL_POSITION_INT period, ``autopilot`` the inner loop whose gains are parameters (None: no gain
    parameters), ``agent_wind``: the agent also gets each tick's measured wind (WIND_COV, from the published
    samples).
    """

    def __init__(self, uav_id: int, bind: Address, limits: CommandLimits, clock: TickClock,
                 initial_speed_m_s: float, static_peers: Sequence[Address] = (), signing_key: bytes | None = None,
                 failsafe_after_s: float = FAILSAFE_AFTER_S, home: Home = Home(), aux_every_ticks: int = 1,
                 autopilot: GainsHolder | None = None, agent_wind: bool = False) -> None:
        self.uav_id = uav_id
        self.clock = clock
        self.commands = CommandState(limits, initial_speed_m_s, failsafe_after_s=failsafe_after_s)
        self.events = self.commands.events
        """Every event of this UAV, in order: link loss, hand-overs, mode and parameter changes, mission items."""
        self.counters = EndpointCounters()
        self.guard = FrameGuard(PLANT_WANTS, signing_key)
        self.socket = UdpSocket(*bind)
        self._key = signing_key
        self._rx = new_codec(uav_id, COMP_AUTOPILOT)
        self._aux_every = aux_every_ticks
        self._agent_wind = agent_wind
        self.home = home
        self.tangent = LocalTangent(home.lat_deg, home.lon_deg)
        self.modes = ModeState(events=self.events)
        self.mission = Mission(self.tangent, home.lat_deg, home.lon_deg, home.alt_m)
        self.nav_settings = NavSettings(cruise_speed_m_s=min(max(initial_speed_m_s, limits.v_min_m_s),
                                                             limits.v_max_m_s))
        self.navigator = Navigator(self.tangent, self.mission, self.nav_settings)
        self.navigator.events = self.events
        self.params = build_table(uav_id, self.commands, self.nav_settings, autopilot)
        self.params.events = self.events
        self.battery = identity.SimBattery()
        self._static = frozenset(static_peers)
        self.peers: dict[Address, Link] = {p: self._new_link(agent=False) for p in static_peers}
        """Where telemetry goes, each with its own encoder (a link counts its own sequence numbers)."""
        self._spare = self._new_link(agent=False)
        """The link of replies to a peer that is not kept (every kept slot is a static peer)."""
        self._accepted: tuple[object, ...] | None = None
        self.lost = False
        """Lockstep: the agent stopped answering and this endpoint flies in failsafe."""
        self.refused: Counter[str] = Counter()
        """Refusals of the endpoint itself (foreign_target, wrong_source, stale/future setpoints, commands)."""
        self.tick = -1
        self.released = False
        self.opened_s = time.monotonic()
        """Wall time [s, monotonic] the open tick was published (lockstep waits count from it)."""
        self.resend_at_s = self.opened_s + clock.resend_s
        """When the open tick's telemetry is sent again if its command has not come [s, monotonic]."""
        self.speed_m_s = initial_speed_m_s
        self._sample: VehicleSample | None = None
        self._aux: AuxSample | None = None
        self._pose = Pose(0.0, 0.0, initial_speed_m_s, 0.0)
        self._last_setpoint_ms = -1
        self._text_at: dict[str, float] = {}
        self._agent_was_flying = True
        self._tell_agent_tick = -1
        """The tick whose telemetry carries an extra HEARTBEAT to the agent: who flies changed before it."""

    def _new_link(self, agent: bool) -> Link:
        codec = new_codec(self.uav_id, COMP_AUTOPILOT)
        if self._key is not None:
            sign_outgoing(codec, self._key)
        streams = (StreamTable.for_agent(self._aux_every, self.clock.dt_s, self._agent_wind) if agent
                   else StreamTable.for_ground_station(self.clock.dt_s))
        return Link(codec, agent, streams)

    def _send(self, msgs: Sequence[mavlink.MAVLink_message], peer: Address) -> None:
        """Pack ``msgs`` on ``peer``'s link into one datagram (pymavlink and MAVProxy parse several per datagram)."""
        if not msgs:
            return
        codec = self.peers.get(peer, self._spare).codec
        self.socket.send(b"".join(frame(codec, m) for m in msgs), peer)

    def _to_ground_stations(self, msgs: Sequence[mavlink.MAVLink_message]) -> None:
        for peer, link in self.peers.items():
            if not link.agent:
                self._send(msgs, peer)

    # ---- publishing ---------------------------------------------------------------------------------
    def wants_aux(self, tick: int) -> bool:
        """Does any link send a message at tick k that needs the plant's extras (an :class:`AuxSample`)?"""
        return any(link.streams.wants(tick, NEEDS_AUX) for link in self.peers.values())

    def publish(self, tick: int, sample: VehicleSample, speed_m_s: float, aux: AuxSample | None = None,
                heartbeat: bool = False) -> None:
        """Open tick k: send each link what its rates make due at k (and remember the tick for :meth:`resend`).

        ``aux`` (when the plant's extras were read for this tick) updates attitude, position and battery;
        ``heartbeat`` is accepted for the callers that time it, the links' rates decide."""
        del heartbeat
        self.tick, self.released, self.speed_m_s = tick, False, speed_m_s
        self.opened_s = time.monotonic()
        self.resend_at_s = self.opened_s + self.clock.resend_s
        self._sample = sample
        self._pose = Pose(sample.north_m, sample.east_m, speed_m_s, math.atan2(sample.v_east_m_s, sample.v_north_m_s))
        if aux is not None:
            self._aux = aux
            self.battery.update(self.clock.time_s(tick), aux.throttle)
        flying = self.modes.agent_flies and not self.commands.in_failsafe
        if flying != self._agent_was_flying:
            self._agent_was_flying, self._tell_agent_tick = flying, tick
        for peer, link in self.peers.items():
            self._send(self._due(link, tick), peer)

    def _due(self, link: Link, tick: int) -> list[mavlink.MAVLink_message]:
        """What ``link`` gets at ``tick``: its rates' messages and, on the agent's link at a tick before which
        the operator or the failsafe took the UAV or gave it back, a HEARTBEAT that says so at once; on a
        ground station's link, a HEARTBEAT by :meth:`_ground_station_heartbeat` as well."""
        due = link.streams.due(tick)
        hb = M.MAVLINK_MSG_ID_HEARTBEAT
        if link.agent:
            if tick == self._tell_agent_tick and hb not in due:
                due = [*due, hb]
        else:
            state = self._heartbeat_state()
            if hb not in due and self._ground_station_heartbeat(link, state):
                due = [*due, hb]
            if hb in due:
                link.heartbeat_at_s, link.told = time.monotonic(), state
        return [m for msg_id in due if (m := self._message(msg_id)) is not None]

    def _heartbeat_state(self) -> tuple[int, int, int]:
        """What a HEARTBEAT says now: (custom_mode, base_mode, system_status)."""
        return (self.modes.mode, self.modes.base_mode(), self.modes.system_status(self.commands.in_failsafe))

    def _ground_station_heartbeat(self, link: Link, state: tuple[int, int, int]) -> bool:
        """Is a HEARTBEAT due on a ground station's link between its rate's ticks?  When what it says changed
        (the mode a ground station set is reported at the next tick, not up to a period later), and when its
        period has gone by in wall time: a ground station times a vehicle out by wall time (MAVSDK after 3 s
        without a HEARTBEAT), and a lockstep run may fly slower than real time.  Never on a link that switched
        its HEARTBEAT off."""
        every = link.streams.every.get(M.MAVLINK_MSG_ID_HEARTBEAT)
        if every is None:
            return False
        return state != link.told or time.monotonic() - link.heartbeat_at_s >= every * self.clock.dt_s

    def _message(self, msg_id: int) -> mavlink.MAVLink_message | None:
        """The message ``msg_id`` built from the latest state (None when it needs data not yet read)."""
        s, x = self._sample, self._aux
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return identity.heartbeat(self.modes, self.commands.in_failsafe)
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return identity.autopilot_version(self.uav_id)
        if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            return identity.sys_status(self.battery, sum(self.rejected_packets.values()))
        if msg_id == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            return identity.battery_status(self.battery)
        if msg_id == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return identity.extended_sys_state()
        if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
            return identity.home_position(self.home.lat_deg, self.home.lon_deg, self.home.alt_m,
                                          self.clock.time_ms(max(self.tick, 0)))
        if msg_id == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            return self.mission.current_msg(self.modes.mode == AUTO)
        if s is None:
            return None
        if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return local_position_msg(s)
        if msg_id == M.MAVLINK_MSG_ID_WIND_COV:
            return wind_cov_msg(s)
        if msg_id == M.MAVLINK_MSG_ID_SYSTEM_TIME:
            return identity.system_time(s.time_ms)
        if x is None:
            return None
        builders: dict[int, Callable[[VehicleSample, AuxSample], mavlink.MAVLink_message]] = {
            M.MAVLINK_MSG_ID_ATTITUDE: attitude_msg, M.MAVLINK_MSG_ID_VFR_HUD: vfr_hud_msg,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_msg,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: identity.gps_raw_int,
        }
        build = builders.get(msg_id)
        return None if build is None else build(s, x)

    def resend(self) -> None:
        """Send the open tick's telemetry again to the agent (packed afresh: a copy would repeat sequence
        numbers; a lost datagram costs a delay, never a deadlock)."""
        self.resend_at_s = time.monotonic() + self.clock.resend_s
        for peer, link in self.peers.items():
            if link.agent:
                self._send(self._due(link, self.tick), peer)

    # ---- receiving ----------------------------------------------------------------------------------
    @property
    def rejected_packets(self) -> Counter[str]:
        """Every refused datagram, frame, command, parameter and mission message of this endpoint, by reason."""
        out = Counter(self.guard.rejected)
        out.update(self.refused)
        out.update(self.commands.rejected)
        out.update(self.params.rejected)
        out.update(self.mission.rejected)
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
            self._heard_from(peer, msgs)
            for msg in msgs:
                self._handle(msg, peer)
        return handled

    def _heard_from(self, peer: Address, msgs: Sequence[mavlink.MAVLink_message]) -> None:
        """A valid datagram came from ``peer``: keep it (most recent last) as a telemetry destination; a new
        peer is this UAV's agent when the datagram came from it, a ground station otherwise."""
        if peer in self.peers:
            if peer not in self._static:
                self.peers[peer] = self.peers.pop(peer)
            return
        if len(self.peers) >= MAX_PEERS:
            oldest = next((p for p in self.peers if p not in self._static), None)
            if oldest is None:
                return
            del self.peers[oldest]
        agent = any(m.get_srcSystem() == self.uav_id and m.get_srcComponent() == COMP_AGENT for m in msgs)
        link = self.peers[peer] = self._new_link(agent)
        if self._sample is not None and self.tick >= 0:
            self._send(self._due(link, self.tick) if agent else self._due(link, 0), peer)  # the open tick at once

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

    def _is_agent(self, msg: mavlink.MAVLink_message) -> bool:
        return msg.get_srcSystem() == self.uav_id and msg.get_srcComponent() == COMP_AGENT

    def _handle(self, msg: mavlink.MAVLink_message, peer: Address) -> None:
        kind = msg.get_type()
        if kind in SETPOINT_TYPES:
            self._setpoint(msg, kind)
        elif kind == "HEARTBEAT":
            return
        elif kind == "REQUEST_DATA_STREAM":
            if self._for_me(msg) and not self._link(peer).streams.request_stream(
                    msg.req_stream_id, msg.req_message_rate, bool(msg.start_stop)):
                self._refuse("data_stream")
        elif hasattr(msg, "target_system") and not self._for_me(msg):
            return
        elif kind in ("COMMAND_INT", "COMMAND_LONG"):
            self._command(msg, peer)
        else:
            self._send(self._ground_station(msg, kind, peer), peer)

    def _link(self, peer: Address) -> Link:
        return self.peers.get(peer, self._spare)

    def _setpoint(self, msg: mavlink.MAVLink_message, kind: str) -> None:
        """The agent's setpoint: it releases the open tick; it is flown while the agent flies the UAV."""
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

    # ---- a ground station ---------------------------------------------------------------------------
    @property
    def now_s(self) -> float:
        return self.clock.time_s(max(self.tick, 0))

    def _text(self, severity: int, text: str, peer: Address | None = None) -> None:
        """A STATUSTEXT to ``peer`` (or every ground station), at most once a second per text."""
        now = time.monotonic()
        if now - self._text_at.get(text, -math.inf) < STATUSTEXT_PERIOD_S:
            return
        self._text_at[text] = now
        msg = identity.statustext(severity, text)
        if peer is None:
            self._to_ground_stations([msg])
        else:
            self._send([msg], peer)

    def _ground_station(self, msg: mavlink.MAVLink_message, kind: str,
                        peer: Address) -> list[mavlink.MAVLink_message]:
        """Parameters, mission, SET_MODE and guided targets: the replies to send back."""
        src = f"{msg.get_srcSystem()}:{msg.get_srcComponent()}"
        if kind == "PARAM_REQUEST_LIST":
            link, now = self._link(peer), time.monotonic()
            if now - link.param_list_at_s < PARAM_LIST_PERIOD_S:
                self.refused["param.list_repeat"] += 1
                return []
            link.param_list_at_s = now
            return self.params.all_msgs()
        if kind == "PARAM_REQUEST_READ":
            return self.params.read(msg.param_id, msg.param_index)
        if kind == "PARAM_SET":
            return self.params.set(msg.param_id, msg.param_value, self.now_s, src)
        if kind == "MISSION_COUNT":
            return self.mission.count(msg)
        if kind in ("MISSION_ITEM", "MISSION_ITEM_INT"):
            if msg.current == GUIDED_ITEM and msg.mission_type == M.MAV_MISSION_TYPE_MISSION:
                return [self._guided_item(msg)]
            return self.mission.item(msg)
        if kind == "MISSION_REQUEST_LIST":
            return self.mission.request_list(msg)
        if kind in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
            return self.mission.request(msg)
        if kind == "MISSION_CLEAR_ALL":
            return self.mission.clear_all(msg)
        if kind == "MISSION_SET_CURRENT":
            return [self.mission.current_msg(self.modes.mode == AUTO)] if self.mission.set_current(msg.seq) else []
        if kind == "SET_MODE":
            result = self._set_mode(float(msg.base_mode), float(msg.custom_mode), "SET_MODE", peer)
            return [command_ack_msg(M.MAVLINK_MSG_ID_SET_MODE, result, msg.get_srcSystem(), msg.get_srcComponent())]
        if kind == "SET_POSITION_TARGET_GLOBAL_INT":
            self._position_target(msg)
        return []  # MISSION_ACK ends a download: nothing to answer

    def _guided_item(self, msg: mavlink.MAVLink_message) -> mavlink.MAVLink_message:
        """MISSION_ITEM(_INT) with current = 2: ArduPilot's guided goto; answered by MISSION_ACK."""
        lat, lon = ((msg.x / 1e7, msg.y / 1e7) if msg.get_type() == "MISSION_ITEM_INT" else (msg.x, msg.y))
        ok = msg.frame in GLOBAL_FRAMES and self._goto(lat, lon, None, True, "guided mission item")
        result = M.MAV_MISSION_ACCEPTED if ok else M.MAV_MISSION_ERROR
        return M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), result,
                                             M.MAV_MISSION_TYPE_MISSION)

    def _position_target(self, msg: mavlink.MAVLink_message) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT from a ground station in GUIDED: a guided goto (ArduPlane's rule)."""
        if self._is_agent(msg) or self.modes.mode != GUIDED or msg.type_mask & SET_POSITION_IGNORE_XY \
                or msg.coordinate_frame not in GLOBAL_FRAMES:
            self._refuse("position_target")
            return
        if not self._goto(msg.lat_int / 1e7, msg.lon_int / 1e7, None, True, "SET_POSITION_TARGET_GLOBAL_INT"):
            self._refuse("position_target")

    def _goto(self, lat_deg: float, lon_deg: float, radius_m: float | None, clockwise: bool, why: str) -> bool:
        """Fly to a point and loiter there, in GUIDED, flown by the operator; False when out of reach."""
        if not self.tangent.within_range(lat_deg, lon_deg):
            self.refused["goto.position"] += 1
            return False
        north, east = self.tangent.to_ned_m(lat_deg, lon_deg)
        self.modes.take_guided(self.now_s, why)
        self.navigator.goto(north, east, radius_m, clockwise)
        self._text(M.MAV_SEVERITY_INFO, f"UAV {self.uav_id}: operator has control (GUIDED goto)")
        return True

    def _set_mode(self, base_mode: float, custom_mode: float, why: str, peer: Address) -> int:
        if not (math.isfinite(base_mode) and int(base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                and math.isfinite(custom_mode) and custom_mode == int(custom_mode)):
            self.refused["mode.flags"] += 1
            return M.MAV_RESULT_DENIED
        number = int(custom_mode)
        if number == AUTO and len(self.mission.items) < 2:
            self.refused["mode.no_mission"] += 1
            self._text(M.MAV_SEVERITY_WARNING, "Mode change to AUTO failed: no mission", peer)
            return M.MAV_RESULT_DENIED
        before = (self.modes.mode, self.modes.pilot)
        result = self.modes.set_mode(number, self.now_s, why)
        if result != M.MAV_RESULT_ACCEPTED:
            self.refused["mode.not_flown"] += 1
            self._text(M.MAV_SEVERITY_WARNING, f"Mode {mode_name(number)} is not simulated", peer)
            return result
        if (self.modes.mode, self.modes.pilot) != before:
            self.navigator.enter(self.modes.mode, self._pose)
            who = "its agent" if self.modes.agent_flies else "the operator"
            self._text(M.MAV_SEVERITY_INFO, f"UAV {self.uav_id}: {mode_name(number)}, {who} flies")
        return result

    def _command(self, msg: mavlink.MAVLink_message, peer: Address) -> None:
        result = self._command_result(msg, peer)
        self._send([command_ack_msg(msg.command, result, msg.get_srcSystem(), msg.get_srcComponent())], peer)
        self.counters.acks_sent += 1
        if result == M.MAV_RESULT_ACCEPTED:
            self._after_command(msg, peer)

    def _command_result(self, msg: mavlink.MAVLink_message, peer: Address) -> int:
        """The true MAV_RESULT of one COMMAND_LONG / COMMAND_INT (what it changed is done here)."""
        c = msg.command
        if c in SPEED_COMMANDS:
            return self._speed_command(msg)
        if c == M.MAV_CMD_DO_SET_MODE:
            return self._set_mode(msg.param1, msg.param2, "DO_SET_MODE", peer)
        if c == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._set_mode(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, RTL, "NAV_RETURN_TO_LAUNCH", peer)
        if c == M.MAV_CMD_NAV_LOITER_UNLIM:
            return self._set_mode(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LOITER, "NAV_LOITER_UNLIM", peer)
        if c == M.MAV_CMD_MISSION_START:
            return self._set_mode(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AUTO, "MISSION_START", peer)
        if c == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            return M.MAV_RESULT_ACCEPTED if self.mission.set_current(msg.param1) else M.MAV_RESULT_DENIED
        if c == M.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm(msg, peer)
        if c == M.MAV_CMD_DO_REPOSITION:
            return self._reposition(msg)
        if c == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._link(peer).streams.set_interval(msg.param1, msg.param2)
        if c in (M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE):
            ok = math.isfinite(msg.param1) and int(msg.param1) in REQUESTABLE
            return M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED
        if c in (M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_GET_HOME_POSITION):
            return M.MAV_RESULT_ACCEPTED
        self.counters.unsupported_commands += 1
        self.refused["unsupported_command"] += 1
        return M.MAV_RESULT_UNSUPPORTED

    def _after_command(self, msg: mavlink.MAVLink_message, peer: Address) -> None:
        """The message an ACCEPTED request asked for, after its ACK (as ArduPilot sends them)."""
        c = msg.command
        if c == M.MAV_CMD_REQUEST_MESSAGE:
            reply = self._message(int(msg.param1))
            self._send([reply] if reply is not None else [], peer)
        elif c == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            m = int(msg.param1)
            self._send([M.MAVLink_message_interval_message(m, self._link(peer).streams.interval_us(m))], peer)
        elif c == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send([identity.autopilot_version(self.uav_id)], peer)
        elif c == M.MAV_CMD_GET_HOME_POSITION:
            reply = self._message(M.MAVLINK_MSG_ID_HOME_POSITION)
            self._send([reply] if reply is not None else [], peer)
        elif c == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            self._send([self.mission.current_msg(self.modes.mode == AUTO)], peer)

    def _speed_command(self, msg: mavlink.MAVLink_message) -> int:
        """GUIDED_CHANGE_SPEED (the agent's) and DO_CHANGE_SPEED (a ground station's)."""
        guided = msg.command == M.MAV_CMD_GUIDED_CHANGE_SPEED
        if guided:
            if not self._from_agent(msg):
                return M.MAV_RESULT_DENIED
            if not self.modes.agent_flies:
                self.refused["speed.operator_flies"] += 1
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            return self.commands.speed(speed_target(msg), guided=True, now_s=self.now_s)
        target = speed_target(msg)
        result = self.commands.check_speed(target, guided=False)
        if result != M.MAV_RESULT_ACCEPTED:
            return result
        if self.modes.agent_flies:
            if self.commands.linked:  # the agent commands the speed
                self.refused["speed.agent_flies"] += 1
                self._text(M.MAV_SEVERITY_WARNING, "DO_CHANGE_SPEED: the formation agent flies the speed")
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            return self.commands.speed(target, guided=False, now_s=self.now_s)
        if target.speed_m_s != SPEED_UNCHANGED:
            self.navigator.set_speed(target.speed_m_s)
        return result

    def _arm(self, msg: mavlink.MAVLink_message, peer: Address) -> int:
        if not (math.isfinite(msg.param1) and msg.param1 in (0.0, 1.0)):
            self.refused["arm.param1"] += 1
            return M.MAV_RESULT_DENIED
        result, why = self.modes.arm(msg.param1 == 1.0, msg.param2 == FORCE_DISARM)
        if why:
            self.refused["arm.in_flight"] += 1
            self._text(M.MAV_SEVERITY_WARNING, why, peer)
        return result

    def _reposition(self, msg: mavlink.MAVLink_message) -> int:
        """DO_REPOSITION (COMMAND_INT only, as on ArduPilot): guided goto, radius param3, param4 = 1 CCW."""
        if msg.get_type() != "COMMAND_INT":
            self.refused["reposition.command_long"] += 1
            return M.MAV_RESULT_UNSUPPORTED
        change = math.isfinite(msg.param2) and int(msg.param2) & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
        if not (change or self.modes.mode == GUIDED) or msg.frame not in GLOBAL_FRAMES:
            self.refused["reposition.mode_or_frame"] += 1
            return M.MAV_RESULT_DENIED
        speed = msg.param1
        lim = self.commands.limits
        if math.isfinite(speed) and speed > 0 and not lim.v_min_m_s <= speed <= lim.v_max_m_s:
            self.refused["reposition.speed"] += 1
            return M.MAV_RESULT_DENIED
        radius = abs(msg.param3) if math.isfinite(msg.param3) and msg.param3 != 0 else None
        if not self._goto(msg.x / 1e7, msg.y / 1e7, radius, msg.param4 != 1.0, "DO_REPOSITION"):
            return M.MAV_RESULT_DENIED
        if math.isfinite(speed) and speed > 0:
            self.navigator.set_speed(speed)
        return M.MAV_RESULT_ACCEPTED

    # ---- plant input --------------------------------------------------------------------------------
    def command(self, dt_s: float) -> tuple[float, float]:
        """u = (a [m/s^2], omega [rad/s]) to hold over the open tick: the agent's commands in the formation
        mode, the operator's mode's path following otherwise (and the mission items it reached reported)."""
        now_s = self.clock.time_s(self.tick)
        if self.modes.agent_flies:
            return self.commands.output(self.speed_m_s, now_s, dt_s)
        nav = self.navigator
        u = nav.output(self.modes.mode, self._pose, self.commands.limits, now_s)
        if nav.reached:
            self._to_ground_stations([M.MAVLink_mission_item_reached_message(c) for c in nav.reached]
                                     + [self.mission.current_msg(self.modes.mode == AUTO)])
            for c in nav.reached:
                self._text(M.MAV_SEVERITY_INFO, f"Reached waypoint #{c}")
            nav.reached.clear()
        if nav.mode_request is not None:
            request, nav.mode_request = nav.mode_request, None
            self._text(M.MAV_SEVERITY_INFO, f"Mission complete, changing mode to {mode_name(request)}")
            self.modes.set_mode(request, now_s, "mission")
            nav.enter(self.modes.mode, self._pose)
        return u

    def close(self) -> None:
        self.socket.close()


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

