"""Which telemetry a plant endpoint sends on each link, and how often: one :class:`StreamTable` per peer.

Rates are kept in control ticks (a message goes out at tick k when k % every == 0), so every rate is a whole
number of ticks at most the control rate.  Two defaults:

* the UAV's agent (a peer whose first frames came from system = UAV id, MAV_COMP_ID_ONBOARD_COMPUTER) gets
  what it always got: LOCAL_POSITION_NED every tick (and WIND_COV, where its controller takes the measured
  wind), ATTITUDE, VFR_HUD, GLOBAL_POSITION_INT every ``aux_every_ticks``, HEARTBEAT at 1 Hz (its lockstep
  telemetry; nothing else is added to it but one HEARTBEAT in the first tick after the operator or the failsafe
  took the UAV or gave it back, :meth:`bridge.plant_endpoint.PlantEndpoint.publish`);
* a ground station (any other peer, and every peer given at start) gets :data:`GCS_DEFAULT_HZ`, and a
  HEARTBEAT besides at the next tick after what it says changed (mode, who flies, failsafe) and whenever its
  period has gone by in wall time (a lockstep run slower than real time still looks alive to a ground station,
  which times a vehicle out by wall time; :meth:`bridge.plant_endpoint.PlantEndpoint.publish`).

A ground station changes its own link's rates (ArduPilot's per-channel rates):

* MAV_CMD_SET_MESSAGE_INTERVAL (511): param1 message id, param2 interval [us] (-1 off, 0 the default);
  ACCEPTED for a message listed in :data:`STREAMABLE`, DENIED otherwise.  MAV_CMD_GET_MESSAGE_INTERVAL (510)
  answers MESSAGE_INTERVAL.
* REQUEST_DATA_STREAM (a message, which MAVLink does not ACK): ArduPilot's groups :data:`DATA_STREAMS` at
  req_message_rate [Hz], start_stop = 0 stops the group.  MAV_DATA_STREAM_ALL sets every group.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from bridge.wire import mavlink

M = mavlink
#: Messages whose content needs the plant's extras (attitude, airspeed, throttle, latitude and longitude).
NEEDS_AUX = frozenset({M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_VFR_HUD, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                       M.MAVLINK_MSG_ID_GPS_RAW_INT})
#: Every message a plant can stream.
STREAMABLE = frozenset({
    M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_SYSTEM_TIME,
    M.MAVLINK_MSG_ID_GPS_RAW_INT, M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_VFR_HUD, M.MAVLINK_MSG_ID_MISSION_CURRENT,
    M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_BATTERY_STATUS,
})
POSITION_HZ = 5.0
STATUS_HZ = 1.0
HOME_HZ = 0.5
GCS_DEFAULT_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: STATUS_HZ, M.MAVLINK_MSG_ID_SYS_STATUS: STATUS_HZ,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: STATUS_HZ, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: STATUS_HZ,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: STATUS_HZ, M.MAVLINK_MSG_ID_MISSION_CURRENT: STATUS_HZ,
    M.MAVLINK_MSG_ID_HOME_POSITION: HOME_HZ, M.MAVLINK_MSG_ID_GPS_RAW_INT: POSITION_HZ,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: POSITION_HZ, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: POSITION_HZ,
    M.MAVLINK_MSG_ID_ATTITUDE: POSITION_HZ, M.MAVLINK_MSG_ID_VFR_HUD: POSITION_HZ,
}
#: ArduPilot's REQUEST_DATA_STREAM groups, restricted to what a plant sends.
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_MISSION_CURRENT,
                                        M.MAVLINK_MSG_ID_GPS_RAW_INT),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_BATTERY_STATUS,
                               M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
}
INTERVAL_DEFAULT = 0
INTERVAL_OFF = -1
US_PER_S = 1_000_000


def every_ticks(rate_hz: float, dt_s: float) -> int:
    """A rate [Hz] as a period in ticks (at least one tick)."""
    return max(1, round(1.0 / (rate_hz * dt_s)))


class StreamTable:
    """Message id -> period [ticks] of one link; ``defaults`` is what interval 0 restores."""

    def __init__(self, defaults: dict[int, int], dt_s: float) -> None:
        self.defaults = dict(defaults)
        self.every = dict(defaults)
        self.dt_s = dt_s

    @staticmethod
    def for_agent(aux_every_ticks: int, dt_s: float, wind: bool = False) -> StreamTable:
        """The agent's link; ``wind``: WIND_COV every tick too (the aircraft's measured wind)."""
        aux = max(1, aux_every_ticks)
        return StreamTable({
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1, **({M.MAVLINK_MSG_ID_WIND_COV: 1} if wind else {}),
            M.MAVLINK_MSG_ID_ATTITUDE: aux, M.MAVLINK_MSG_ID_VFR_HUD: aux,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: aux, M.MAVLINK_MSG_ID_HEARTBEAT: every_ticks(STATUS_HZ, dt_s),
        }, dt_s)

    @staticmethod
    def for_ground_station(dt_s: float) -> StreamTable:
        return StreamTable({m: every_ticks(hz, dt_s) for m, hz in GCS_DEFAULT_HZ.items()}, dt_s)

    def due(self, tick: int) -> list[int]:
        """The message ids to send at tick k, in a fixed order."""
        return [m for m, n in self.every.items() if tick % n == 0]

    def wants(self, tick: int, ids: Iterable[int]) -> bool:
        return any(m in self.every and tick % self.every[m] == 0 for m in ids)

    def set_interval(self, msg_id: float, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL; the MAV_RESULT."""
        if not (math.isfinite(msg_id) and msg_id == int(msg_id) and int(msg_id) in STREAMABLE
                and math.isfinite(interval_us)):
            return M.MAV_RESULT_DENIED
        m = int(msg_id)
        if interval_us == INTERVAL_OFF:
            self.every.pop(m, None)
        elif interval_us == INTERVAL_DEFAULT:
            self.every.pop(m, None)
            if m in self.defaults:
                self.every[m] = self.defaults[m]
        elif interval_us > 0:
            self.every[m] = max(1, round(interval_us / (self.dt_s * US_PER_S)))
        else:
            return M.MAV_RESULT_DENIED
        return M.MAV_RESULT_ACCEPTED

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL's value: the period [us], -1 when off."""
        n = self.every.get(msg_id)
        return INTERVAL_OFF if n is None else round(n * self.dt_s * US_PER_S)

    def request_stream(self, stream_id: int, rate_hz: int, start: bool) -> bool:
        """REQUEST_DATA_STREAM; False (nothing changed) for a group a plant does not have."""
        groups = list(DATA_STREAMS) if stream_id == M.MAV_DATA_STREAM_ALL else [stream_id]
        if not all(g in DATA_STREAMS for g in groups):
            return False
        for g in groups:
            for m in DATA_STREAMS[g]:
                if start and rate_hz > 0:
                    self.every[m] = every_ticks(rate_hz, self.dt_s)
                else:
                    self.every.pop(m, None)
        return True
