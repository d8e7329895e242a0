"""Every MAVLink message this stack sends or reads, mapped both ways to plain values (SI units in the names).

This module is the one place where the wire formats are written down.  Frame: local NED about the scenario's
home point; course over ground clockwise from north; omega = course rate (> 0 right turn).  Sim time travels in
``time_boot_ms`` (and ``time_usec``): in lockstep it is the plant's simulation time, tick k at k * dt.

Plant -> agent / ground station (source system = UAV id, component MAV_COMP_ID_AUTOPILOT1)
---------------------------------------------------------------------------------------------
* HEARTBEAT: type MAV_TYPE_FIXED_WING, autopilot MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode = the ArduPlane
  mode, base_mode and system_status true to the state (:mod:`bridge.modes`, :mod:`bridge.identity`) (1 Hz;
  to the agent also with the first tick's telemetry after a hand-over between agent and operator or failsafe).
* LOCAL_POSITION_NED: x, y, z = north_m, east_m, down_m; vx, vy, vz = v_north_m_s, v_east_m_s, v_down_m_s
  (every control tick: the agent's planar state is speed = hypot(vx, vy), course = atan2(vy, vx)).
* ATTITUDE: roll, pitch, yaw [rad], rollspeed, pitchspeed, yawspeed [rad/s] (body rates).
* VFR_HUD: airspeed, groundspeed [m/s], heading [deg 0..359], throttle [%], alt [m above mean sea level],
  climb [m/s].
* GLOBAL_POSITION_INT: lat, lon [degE7] (the aircraft's geodetic position; the plant started it from the
  scenario's home point plus its local start), alt [mm MSL], relative_alt [mm above home], vx, vy, vz [cm/s NED],
  hdg [cdeg] (course over ground).
* COMMAND_ACK: one for every COMMAND_LONG / COMMAND_INT addressed to the UAV, with its true result.
* To a ground station also (rates per link, :mod:`bridge.streams`): SYS_STATUS, GPS_RAW_INT, HOME_POSITION,
  EXTENDED_SYS_STATE, SYSTEM_TIME, BATTERY_STATUS, AUTOPILOT_VERSION (:mod:`bridge.identity`), PARAM_VALUE
  (:mod:`bridge.params`), the mission protocol (:mod:`bridge.mission`), STATUSTEXT.  What a ground station may
  send and what it gets back is written down in ``docs/ground-station.md``.
* Every link (one peer of an endpoint, one agent link, one swarm sender) counts its own sequence numbers
  (:func:`bridge.wire.frame`).

Agent -> plant: two command profiles (the agent's u = (a [m/s^2], omega [rad/s]) for one tick)
-----------------------------------------------------------------------------------------------
``native``: one SET_POSITION_TARGET_LOCAL_NED per tick, coordinate_frame MAV_FRAME_BODY_FRD,
  type_mask = :data:`NATIVE_TYPE_MASK` (position, velocity and yaw ignored; acceleration and yaw rate used),
  afx = a (along the ground track), afy = afz = 0, yaw_rate = omega, z ignored (altitude held by the plant),
  time_boot_ms = the sim time of the telemetry the command answers.  Setpoints are a stream: MAVLink gives them
  no ACK; a rejected one is counted and ignored (the previous setpoint stays in force).
``guided``: the ArduPlane GUIDED pair, so the same agent can fly an ArduPlane:
  1. COMMAND_INT MAV_CMD_GUIDED_CHANGE_SPEED (43000): param1 = 0 (airspeed; other types are DENIED),
     param2 = target speed clamp(V + a * lead_s, v_min, v_max) [m/s], param3 = |a| [m/s^2] (0 = as fast as
     possible).  V is the speed in the telemetry answered; ``lead_s`` keeps param2 different from V, since
     ArduPlane ignores a target equal to the current one.  ACKed.
  2. SET_ATTITUDE_TARGET, type_mask 0xC6 (ATTITUDE | THROTTLE | PITCH_RATE | YAW_RATE ignored: ArduPlane then
     takes the roll of q), q = roll-only quaternion of phi = atan(V omega / g) (a coordinated turn),
     time_boot_ms as in ``native``.  ArduPlane's forced roll expires 3 s after the last one: it is streamed.
  The plant inverts both with its own speed: a = sgn(param2 - V) param3 until the target is reached, and
  omega = g tan(phi) / V.  Our plant holds ground speed, so param2 acts on ground speed (an ArduPlane holds
  airspeed: in wind the difference is part of the measured disturbance).  On loopback both packets of a tick
  arrive in order; lockstep is released by the SET_ATTITUDE_TARGET.
Ground station -> plant: COMMAND_LONG MAV_CMD_DO_CHANGE_SPEED (178): param1 = 0 or 1 (air or ground speed),
  param2 = target speed [m/s] (-1 = unchanged), reached at :data:`GCS_ACCEL_FRACTION` of a_max when no agent
  flies the UAV (TEMPORARILY_REJECTED while one does), the speed of the operator's modes otherwise; ACKed.
  Modes, arming, guided goto, parameters and missions: :mod:`bridge.plant_endpoint` and the modules it names.

Agent <-> agent: the swarm link (source system = UAV id, component MAV_COMP_ID_ONBOARD_COMPUTER)
---------------------------------------------------------------------------------------------
* DEBUG_FLOAT_ARRAY, name "SWARM", array_id :data:`SWARM_ARRAY_ID`, time_usec = sim time of the tick it was
  made [us]; data[0:4] = the sender's planar state (north_m, east_m, speed_m_s, course_rad) as its plant
  reported it at that tick; data[4:10] = its observer estimate of the leader (north_m, east_m, speed_m_s,
  accel_m_s2, course_rad, course_rate_rad_s), valid at time_usec; data[10] (:data:`SWARM_NOT_FORMATION_INDEX`)
  = 1 when the sender's UAV does not fly the formation (its plant reports an operator's mode or its failsafe:
  :func:`bridge.modes.flies_formation`), 0 when it does; the rest zero (MAVLink 2 trims them, so a
  cooperative packet is the same bytes as before the flag).

What a plant refuses, signing and link loss (details in :mod:`bridge.guard`, :mod:`bridge.plant_endpoint`,
:mod:`bridge.commands`)
------------------------------------------------------------------------------------------------------------
* Before decoding: datagrams that are not MAVLink 2 (``not_mavlink2``), cut frames (``truncated``), junk after the
  last frame (``trailing_bytes``), ids a plant does not handle, unknown ones included (``unused_msgid``; a plant
  decodes HEARTBEAT, SET_POSITION_TARGET_LOCAL_NED, SET_ATTITUDE_TARGET, COMMAND_LONG, COMMAND_INT and the
  ground-station messages of :data:`bridge.plant_endpoint.GCS_MESSAGES`), bad checksums (``bad_crc``). After
  decoding: another target system (``foreign_target``), a setpoint or GUIDED_CHANGE_SPEED not from this UAV's
  agent (system = UAV id, component MAV_COMP_ID_ONBOARD_COMPUTER: ``wrong_source``), a setpoint stamped for
  another tick (``stale_setpoint``, ``future_setpoint``), non-finite or out-of-bound values (``native.*``,
  ``roll.*``, ``speed.*``), other COMMAND_LONG / COMMAND_INT (``unsupported_command``, ACKed UNSUPPORTED), refused
  ground-station requests (``param.*``, ``mission.*``, ``mode.*``, ...). A resend of the setpoint last accepted is
  counted apart (``duplicate_setpoints``), not refused. All of them end in summary.json as ``rejected_packets``
  (by reason) and ``rejected_packets_total``; only accepted setpoints release a lockstep tick.
* Signing (``[mavlink] signing_key_file``): every frame of agent -> plant and plant -> agent is MAVLink 2
  signed (link id 0, timestamp from the wall clock); receivers refuse ``unsigned`` frames except HEARTBEAT,
  ``bad_signature`` and ``replayed`` (timestamp not newer than the stream's last).  The swarm link is not
  signed yet (it carries no command; see the README); its hubs encode resent packets afresh, so signing it
  would not make them replays.
* Link loss: failsafe = hold altitude, hold the speed flown at entry (clipped to [v_min, v_max]), wings
  level; entered after ``failsafe_after_s`` (0.2 s) of sim time without an agent command, or in lockstep after
  ``failsafe_wait_s`` (3 s) of wall time waiting for a tick's command (then at the next tick: 0.02 s of sim
  time after the last command); recorded as ``link_events`` / ``failsafe_events`` in summary.json and on
  ``/events`` of the recording; the next accepted agent command ends it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bridge.wire import frame, mavlink

GRAVITY_M_S2 = 9.80665
PROFILES = ("native", "guided")

#: SET_POSITION_TARGET_LOCAL_NED type_mask of the native profile: ignore x y z, vx vy vz and yaw.
NATIVE_TYPE_MASK = (
    mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
)
NATIVE_FRAME = mavlink.MAV_FRAME_BODY_FRD
#: SET_ATTITUDE_TARGET type_mask of the GUIDED roll-only command (ArduPlane reads the roll of q).
GUIDED_ROLL_TYPE_MASK = (
    mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)
#: ArduPlane's test on the inverted mask: the roll of q is used when bit 0 or bit 7 of ~mask is set.
ROLL_USED_BITS = 0x81
SPEED_TYPE_AIRSPEED = 0
SPEED_TYPE_GROUNDSPEED = 1
#: DO_CHANGE_SPEED param2 meaning "no change".
SPEED_UNCHANGED = -1.0
#: Fraction of a_max at which a ground station's DO_CHANGE_SPEED target is approached.
GCS_ACCEL_FRACTION = 0.5
SWARM_NAME = b"SWARM"
SWARM_ARRAY_ID = 5000
SWARM_FLOATS = 58
"""DEBUG_FLOAT_ARRAY data length (the full array must be given)."""
SWARM_NOT_FORMATION_INDEX = 10
"""data index of the swarm packet's flag: 1.0 = the sender does not fly the formation, 0.0 = it does."""
HEARTBEAT_BASE_MODE = (
    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    | mavlink.MAV_MODE_FLAG_SAFETY_ARMED
)
US_PER_S = 1_000_000
MS_PER_S = 1000
US_PER_MS = US_PER_S // MS_PER_S
DEG_E7 = 1e7
MM_PER_M = 1000.0
CM_PER_M = 100.0
PERCENT = 100.0
UINT16_MAX = 65535  #: "unknown" in several uint16 telemetry fields
INT16_MAX = 32767
#: HEARTBEAT.mavlink_version (the value pymavlink writes: the MAVLink 1 protocol version field).
MAVLINK_WIRE_VERSION = 3


# ---- plain values -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class VehicleSample:
    """What the plant publishes every tick (LOCAL_POSITION_NED, and WIND_COV where the agent takes the wind)."""

    time_ms: int
    north_m: float
    east_m: float
    down_m: float
    v_north_m_s: float
    v_east_m_s: float
    v_down_m_s: float
    wind_ned_m_s: tuple[float, float] | None = None
    """The wind the aircraft's air data measure [m/s, towards north and east]; None: a plant without air."""


@dataclass(frozen=True)
class AuxSample:
    """What the plant publishes at the aux rate (ATTITUDE, VFR_HUD, GLOBAL_POSITION_INT)."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    roll_rate_rad_s: float
    pitch_rate_rad_s: float
    yaw_rate_rad_s: float
    airspeed_m_s: float
    climb_rate_m_s: float
    throttle: float
    """0..1"""
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    alt_rel_m: float


@dataclass(frozen=True)
class PlanarFix:
    """The agent's reading of one LOCAL_POSITION_NED: the controller's planar state at ``time_ms``, and the
    wind of the same tick's WIND_COV [m/s, towards north and east] (None: none came)."""

    system_id: int
    time_ms: int
    north_m: float
    east_m: float
    speed_m_s: float
    course_rad: float
    wind_ned_m_s: tuple[float, float] | None = None


@dataclass(frozen=True)
class MotionCommand:
    """u = (a, omega) for the tick at ``time_ms``."""

    time_ms: int
    a_m_s2: float
    omega_rad_s: float


@dataclass(frozen=True)
class SpeedTarget:
    """A speed command (GUIDED_CHANGE_SPEED or DO_CHANGE_SPEED): target [m/s], approach rate (0 = fastest)."""

    speed_m_s: float
    accel_m_s2: float
    speed_type: int


@dataclass(frozen=True)
class RollTarget:
    """A roll-only attitude target at ``time_ms``."""

    time_ms: int
    roll_rad: float


@dataclass(frozen=True)
class SwarmPacket:
    """One agent's swarm message of the tick at ``time_us``: its planar state and its leader estimate."""

    sender_id: int
    time_us: int
    state: tuple[float, float, float, float]
    """north_m, east_m, speed_m_s, course_rad"""
    estimate: tuple[float, float, float, float, float, float]
    """north_m, east_m, speed_m_s, accel_m_s2, course_rad, course_rate_rad_s"""
    cooperative: bool = True
    """False when the sender's UAV does not fly the formation (an operator or its failsafe flies it)."""


class MappingError(ValueError):
    """A message cannot be mapped; the message names the packet and the field."""


# ---- plant -> agent / ground station ------------------------------------------------------------------------
# The ``*_msg`` builders make messages that a plant endpoint packs once per link (each link counts its own
# sequence numbers); the ``encode_*`` forms pack them with one codec.
def heartbeat_msg(custom_mode: int = 0, base_mode: int = HEARTBEAT_BASE_MODE,
                  autopilot: int = mavlink.MAV_AUTOPILOT_GENERIC,
                  system_status: int = mavlink.MAV_STATE_ACTIVE) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_FIXED_WING, autopilot, base_mode, custom_mode, system_status, MAVLINK_WIRE_VERSION)


def encode_heartbeat(codec: mavlink.MAVLink) -> bytes:
    return frame(codec, heartbeat_msg())


def encode_agent_heartbeat(codec: mavlink.MAVLink) -> bytes:
    """The agent's heartbeat (an onboard controller): it also tells a plant where to send telemetry."""
    return frame(codec, codec.heartbeat_encode(
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE))


def local_position_msg(s: VehicleSample) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_local_position_ned_message(
        s.time_ms, s.north_m, s.east_m, s.down_m, s.v_north_m_s, s.v_east_m_s, s.v_down_m_s)


def wind_cov_msg(s: VehicleSample) -> mavlink.MAVLink_message | None:
    """WIND_COV of a sample's measured wind at ``time_ms`` (None when the sample has none); the wind is the
    whole measured wind (x north, y east, z 0 [m/s]); variances and accuracies 0: not estimated."""
    if s.wind_ned_m_s is None:
        return None
    north, east = s.wind_ned_m_s
    return mavlink.MAVLink_wind_cov_message(s.time_ms * US_PER_MS, north, east, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def measured_wind(msg: mavlink.MAVLink_wind_cov_message) -> tuple[int, tuple[float, float]]:
    """WIND_COV -> (time [ms], wind [m/s, towards north and east])."""
    return int(msg.time_usec) // US_PER_MS, (float(msg.wind_x), float(msg.wind_y))


def encode_local_position(codec: mavlink.MAVLink, s: VehicleSample) -> bytes:
    return frame(codec, local_position_msg(s))


def course_deg(s: VehicleSample) -> float:
    """Course over ground of a sample [deg, 0..360)."""
    return math.degrees(math.atan2(s.v_east_m_s, s.v_north_m_s)) % 360.0


def attitude_msg(s: VehicleSample, x: AuxSample) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_attitude_message(
        s.time_ms, x.roll_rad, x.pitch_rad, x.yaw_rad, x.roll_rate_rad_s, x.pitch_rate_rad_s, x.yaw_rate_rad_s)


def vfr_hud_msg(s: VehicleSample, x: AuxSample) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_vfr_hud_message(
        x.airspeed_m_s, math.hypot(s.v_north_m_s, s.v_east_m_s), round(math.degrees(x.yaw_rad)) % 360,
        round(min(max(x.throttle, 0.0), 1.0) * PERCENT), x.alt_msl_m, x.climb_rate_m_s)


def global_position_msg(s: VehicleSample, x: AuxSample) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_global_position_int_message(
        s.time_ms, round(x.lat_deg * DEG_E7), round(x.lon_deg * DEG_E7), round(x.alt_msl_m * MM_PER_M),
        round(x.alt_rel_m * MM_PER_M), _int16(s.v_north_m_s * CM_PER_M), _int16(s.v_east_m_s * CM_PER_M),
        _int16(s.v_down_m_s * CM_PER_M), round(course_deg(s) * 100.0) % 36000)


def aux_msgs(s: VehicleSample, x: AuxSample) -> list[mavlink.MAVLink_message]:
    """ATTITUDE, VFR_HUD and GLOBAL_POSITION_INT of one sample."""
    return [attitude_msg(s, x), vfr_hud_msg(s, x), global_position_msg(s, x)]


def encode_aux(codec: mavlink.MAVLink, s: VehicleSample, x: AuxSample) -> list[bytes]:
    """ATTITUDE, VFR_HUD and GLOBAL_POSITION_INT of one sample, packed."""
    return [frame(codec, m) for m in aux_msgs(s, x)]


def _int16(x: float) -> int:
    return int(min(max(round(x), -INT16_MAX), INT16_MAX))


def command_ack_msg(command: int, result: int, target_system: int, target_component: int) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_command_ack_message(command, result, 0, 0, target_system, target_component)


def encode_command_ack(codec: mavlink.MAVLink, command: int, result: int, target_system: int,
                       target_component: int) -> bytes:
    return frame(codec, command_ack_msg(command, result, target_system, target_component))


def planar_fix(msg: mavlink.MAVLink_local_position_ned_message) -> PlanarFix:
    """LOCAL_POSITION_NED -> the agent's planar state."""
    return PlanarFix(
        system_id=msg.get_srcSystem(),
        time_ms=int(msg.time_boot_ms),
        north_m=float(msg.x),
        east_m=float(msg.y),
        speed_m_s=math.hypot(msg.vx, msg.vy),
        course_rad=math.atan2(msg.vy, msg.vx),
    )


# ---- agent -> plant: the two command profiles ---------------------------------------------------------------
def roll_for_turn(speed_m_s: float, omega_rad_s: float) -> float:
    """Coordinated-turn bank phi = atan(V omega / g) [rad]."""
    return math.atan(speed_m_s * omega_rad_s / GRAVITY_M_S2)


def turn_for_roll(speed_m_s: float, roll_rad: float) -> float:
    """Inverse of :func:`roll_for_turn`: omega = g tan(phi) / V [rad/s]."""
    return GRAVITY_M_S2 * math.tan(roll_rad) / speed_m_s


def encode_native(codec: mavlink.MAVLink, target_system: int, cmd: MotionCommand) -> list[bytes]:
    msg = codec.set_position_target_local_ned_encode(
        cmd.time_ms, target_system, mavlink.MAV_COMP_ID_AUTOPILOT1, NATIVE_FRAME, NATIVE_TYPE_MASK,
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0, cmd.a_m_s2, 0.0, 0.0, 0.0, cmd.omega_rad_s,
    )
    return [frame(codec, msg)]


def encode_guided(codec: mavlink.MAVLink, target_system: int, cmd: MotionCommand, speed_m_s: float,
                  lead_s: float, v_min_m_s: float, v_max_m_s: float) -> list[bytes]:
    """The GUIDED pair for u at the measured speed ``speed_m_s`` (COMMAND_INT first, then the roll)."""
    target = min(max(speed_m_s + cmd.a_m_s2 * lead_s, v_min_m_s), v_max_m_s)
    speed = codec.command_int_encode(
        target_system, mavlink.MAV_COMP_ID_AUTOPILOT1, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_GUIDED_CHANGE_SPEED,
        0, 0, float(SPEED_TYPE_AIRSPEED), target, abs(cmd.a_m_s2), 0.0, 0, 0, 0.0,
    )
    half = 0.5 * roll_for_turn(speed_m_s, cmd.omega_rad_s)
    roll = codec.set_attitude_target_encode(
        cmd.time_ms, target_system, mavlink.MAV_COMP_ID_AUTOPILOT1, GUIDED_ROLL_TYPE_MASK,
        [math.cos(half), math.sin(half), 0.0, 0.0], 0.0, 0.0, 0.0, 0.0,
    )
    return [frame(codec, speed), frame(codec, roll)]


def native_command(msg: mavlink.MAVLink_set_position_target_local_ned_message) -> MotionCommand:
    """SET_POSITION_TARGET_LOCAL_NED of the native profile -> u; MappingError if it is not that profile."""
    if msg.coordinate_frame != NATIVE_FRAME or msg.type_mask != NATIVE_TYPE_MASK:
        raise MappingError(
            f"SET_POSITION_TARGET_LOCAL_NED: coordinate_frame {msg.coordinate_frame} / type_mask {msg.type_mask:#x}"
            f" is not the native profile ({NATIVE_FRAME} / {NATIVE_TYPE_MASK:#x})"
        )
    return MotionCommand(int(msg.time_boot_ms), float(msg.afx), float(msg.yaw_rate))


def roll_target(msg: mavlink.MAVLink_set_attitude_target_message) -> RollTarget:
    """SET_ATTITUDE_TARGET -> its roll (ArduPlane's rule); MappingError if q is unusable or no roll is set."""
    if not (~msg.type_mask & ROLL_USED_BITS):
        raise MappingError(f"SET_ATTITUDE_TARGET.type_mask {msg.type_mask:#x} sets no roll")
    w, x, y, z = (float(v) for v in msg.q)
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(norm) or abs(norm - 1.0) > QUATERNION_NORM_TOL:
        raise MappingError(f"SET_ATTITUDE_TARGET.q is not a unit quaternion (norm {norm})")
    return RollTarget(int(msg.time_boot_ms), math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)))


#: Tolerance on |q| - 1 of an attitude target (float32 round-off is about 1e-7).
QUATERNION_NORM_TOL = 1e-3


def speed_target(msg: mavlink.MAVLink_message) -> SpeedTarget:
    """COMMAND_INT / COMMAND_LONG speed command -> SpeedTarget (values unchecked; the plant checks them)."""
    return SpeedTarget(float(msg.param2), float(msg.param3), round(msg.param1) if math.isfinite(msg.param1) else -1)


# ---- agent <-> agent: the swarm link ------------------------------------------------------------------------
def encode_swarm(codec: mavlink.MAVLink, p: SwarmPacket) -> bytes:
    data = [*p.state, *p.estimate, 0.0 if p.cooperative else 1.0]
    data += [0.0] * (SWARM_FLOATS - len(data))
    return frame(codec, codec.debug_float_array_encode(p.time_us, SWARM_NAME, SWARM_ARRAY_ID, data))


def swarm_packet(msg: mavlink.MAVLink_debug_float_array_message) -> SwarmPacket:
    """DEBUG_FLOAT_ARRAY -> SwarmPacket; MappingError when it is not a swarm packet."""
    if msg.array_id != SWARM_ARRAY_ID:
        raise MappingError(f"DEBUG_FLOAT_ARRAY.array_id {msg.array_id} is not the swarm link's {SWARM_ARRAY_ID}")
    d = np.asarray(msg.data[:10], dtype=float)
    flag = float(msg.data[SWARM_NOT_FORMATION_INDEX])
    if flag not in (0.0, 1.0):
        raise MappingError(f"SWARM data[{SWARM_NOT_FORMATION_INDEX}] (not flying the formation) must be 0 or 1, "
                           f"got {flag}")
    return SwarmPacket(
        sender_id=msg.get_srcSystem(),
        time_us=int(msg.time_usec),
        state=(d[0], d[1], d[2], d[3]),
        estimate=(d[4], d[5], d[6], d[7], d[8], d[9]),
        cooperative=flag == 0.0,
    )
