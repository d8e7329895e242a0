"""Who a plant endpoint is and how healthy it is, in the messages a ground station reads (ArduPilot's way).

* HEARTBEAT: MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode / custom_mode / system_status from
  :class:`~bridge.modes.ModeState` (ArduPlane mode numbers).
* AUTOPILOT_VERSION: the capability bits of what is built (:data:`CAPABILITIES`), this project's version as
  flight_sw_version (major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE_DEV), uid = the UAV id.
* SYS_STATUS: the simulated sensors (gyro, accelerometer, magnetometer, barometer, airspeed, GPS, AHRS),
  the control loops and the battery, all present, enabled and healthy (the plant's sensors are exact);
  errors_comm = the datagrams, frames and commands the endpoint refused (saturated at 65535).
* GPS_RAW_INT: a 3-D fix at the aircraft's position (:data:`GPS_SATELLITES`, :data:`GPS_HDOP_CM`).
* HOME_POSITION: the scenario's home point (local NED origin, ground level).
* EXTENDED_SYS_STATE: in the air, not a VTOL.  SYSTEM_TIME: wall clock (Unix) and sim time (time_boot_ms).
* BATTERY_STATUS and SYS_STATUS' battery: :class:`SimBattery`, a pack drained by the throttle the plant
  flies.  It is for the ground station only: an empty pack does not stop the motor.
"""

from __future__ import annotations

import importlib.metadata
import time
from dataclasses import dataclass

from bridge.mapping import DEG_E7, MM_PER_M, UINT16_MAX, AuxSample, VehicleSample, course_deg, heartbeat_msg
from bridge.modes import ModeState
from bridge.wire import mavlink

CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
"""Only what is built: MISSION_ITEM and MISSION_ITEM_INT, float parameters, COMMAND_INT, the agent's two
setpoints and the ground station's SET_POSITION_TARGET_GLOBAL_INT, MAVLink 2 (no FTP, fence or rally)."""
SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)
GPS_FIX_3D = mavlink.GPS_FIX_TYPE_3D_FIX
GPS_SATELLITES = 12
GPS_HDOP_CM = 80
"""HDOP x 100 (0.8) and VDOP x 100 reported with the fix."""
GPS_VDOP_CM = 120
DISTRIBUTION_NAME = "formation-sitl"
UNKNOWN_VERSION = "0.0.0"
US_PER_S = 1_000_000
MV_PER_V = 1000.0
CA_PER_A = 100.0
BATTERY_CELLS_REPORTED = 10
"""BATTERY_STATUS.voltages has 10 entries; unused ones are UINT16_MAX."""
INT16_MAX = 32767
PERCENT = 100.0
SEC_PER_HOUR = 3600.0
MA_PER_A = 1000.0


def software_version() -> tuple[int, int, int]:
    """This project's (major, minor, patch), from its installed metadata (0.0.0 when not installed)."""
    try:
        text = importlib.metadata.version(DISTRIBUTION_NAME)
    except importlib.metadata.PackageNotFoundError:
        text = UNKNOWN_VERSION
    parts = [int(p) if p.isdigit() else 0 for p in text.split(".")[:3]]
    major, minor, patch = [*parts, 0, 0, 0][:3]
    return major, minor, patch


@dataclass(frozen=True)
class BatteryModel:
    """A LiPo pack: cells, capacity [mAh], cell voltage full / empty [V], current at idle and full throttle [A]."""

    cells: int = 4
    capacity_mah: float = 5000.0
    cell_full_v: float = 4.2
    cell_empty_v: float = 3.5
    idle_current_a: float = 0.5
    full_throttle_current_a: float = 35.0


class SimBattery:
    """State of charge of a :class:`BatteryModel`, drained by the throttle flown."""

    def __init__(self, model: BatteryModel = BatteryModel()) -> None:
        self.model = model
        self.consumed_mah = 0.0
        self.current_a = model.idle_current_a
        self._last_s: float | None = None

    def update(self, now_s: float, throttle: float) -> None:
        """Drain at the current of ``throttle`` (0..1) since the last update [s of sim time]."""
        m = self.model
        self.current_a = m.idle_current_a + min(max(throttle, 0.0), 1.0) * m.full_throttle_current_a
        if self._last_s is not None and now_s > self._last_s:
            self.consumed_mah += self.current_a * (now_s - self._last_s) / SEC_PER_HOUR * MA_PER_A
        self._last_s = now_s

    @property
    def remaining(self) -> float:
        """Fraction of the capacity left, 0..1."""
        return min(max(1.0 - self.consumed_mah / self.model.capacity_mah, 0.0), 1.0)

    @property
    def cell_v(self) -> float:
        m = self.model
        return m.cell_empty_v + self.remaining * (m.cell_full_v - m.cell_empty_v)

    @property
    def voltage_v(self) -> float:
        return self.cell_v * self.model.cells


def heartbeat(modes: ModeState, in_failsafe: bool) -> mavlink.MAVLink_message:
    return heartbeat_msg(modes.mode, modes.base_mode(), mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                         modes.system_status(in_failsafe))


def autopilot_version(uav_id: int) -> mavlink.MAVLink_message:
    major, minor, patch = software_version()
    sw = (major << 24) | (minor << 16) | (patch << 8) | mavlink.FIRMWARE_VERSION_TYPE_DEV
    return mavlink.MAVLink_autopilot_version_message(
        CAPABILITIES, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uav_id, [0] * 18)


def sys_status(battery: SimBattery, refused: int) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_sys_status_message(
        SENSORS, SENSORS, SENSORS, 0, round(battery.voltage_v * MV_PER_V), round(battery.current_a * CA_PER_A),
        round(battery.remaining * PERCENT), 0, min(refused, UINT16_MAX), 0, 0, 0, 0, 0, 0, 0)


def battery_status(battery: SimBattery) -> mavlink.MAVLink_message:
    cells = [round(battery.cell_v * MV_PER_V)] * battery.model.cells
    cells += [UINT16_MAX] * (BATTERY_CELLS_REPORTED - len(cells))
    return mavlink.MAVLink_battery_status_message(
        0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, INT16_MAX, cells,
        round(battery.current_a * CA_PER_A), round(battery.consumed_mah), -1, round(battery.remaining * PERCENT),
        0, mavlink.MAV_BATTERY_CHARGE_STATE_OK, [0] * 4, 0, 0)


def gps_raw_int(s: VehicleSample, x: AuxSample) -> mavlink.MAVLink_message:
    ground_speed = (s.v_north_m_s**2 + s.v_east_m_s**2) ** 0.5
    return mavlink.MAVLink_gps_raw_int_message(
        s.time_ms * (US_PER_S // 1000), GPS_FIX_3D, round(x.lat_deg * DEG_E7), round(x.lon_deg * DEG_E7),
        round(x.alt_msl_m * MM_PER_M), GPS_HDOP_CM, GPS_VDOP_CM, round(ground_speed * 100.0),
        round(course_deg(s) * 100.0) % 36000, GPS_SATELLITES, 0, 0, 0, 0, 0, 0)


def home_position(lat_deg: float, lon_deg: float, alt_msl_m: float, time_ms: int) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_home_position_message(
        round(lat_deg * DEG_E7), round(lon_deg * DEG_E7), round(alt_msl_m * MM_PER_M), 0.0, 0.0, 0.0,
        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, time_ms * (US_PER_S // 1000))


def extended_sys_state() -> mavlink.MAVLink_message:
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, mavlink.MAV_LANDED_STATE_IN_AIR)


def system_time(time_ms: int) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_system_time_message(round(time.time() * US_PER_S), time_ms)


def statustext(severity: int, text: str) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0)
