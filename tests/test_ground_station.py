"""A pymavlink ground station against one plant endpoint flying the paper's unicycle in this process.

The endpoint must look and answer like an ArduPlane: identity and health, rates, parameters (count, index,
range checks, live effect, events), modes with true COMMAND_ACK results, arming, guided goto, LOITER, RTL, and
AUTO over the mission protocol (upload, download, clear, MISSION_CURRENT, MISSION_ITEM_REACHED).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from types import SimpleNamespace

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from aircraft.geodesy import LocalTangent
from bridge import plant_endpoint
from bridge.commands import CommandLimits
from bridge.lockstep import WALL, TickClock
from bridge.mapping import AuxSample, VehicleSample
from bridge.modes import AUTO, FBWA, GUIDED, LOITER, RTL
from bridge.plant_endpoint import Home, PlantEndpoint
from bridge.wire import mavlink

M = mavlink
HOST = "127.0.0.1"
HOME = Home(47.397742, 8.545594, 488.0)
LIMITS = CommandLimits(1.0, 0.35, 14.0, 28.0)
CLOCK = TickClock(20, WALL)
DT = CLOCK.dt_s
ALT_M = 100.0
GCS_SYS, GCS_COMP = 255, M.MAV_COMP_ID_MISSIONPLANNER
HEARTBEAT_TICKS = 50
"""A ground station's HEARTBEAT period in ticks (1 Hz)."""
SLOW_TICK_S = 0.6
"""Wall time of a tick of a run slower than real time [s]."""
SLOW_TICKS = 10


class Sim:
    """Plant endpoint of UAV 1 + a unicycle under its (a, omega) + a pymavlink ground station on udpout."""

    def __init__(self, port: int) -> None:
        self.ep = PlantEndpoint(1, (HOST, port), LIMITS, CLOCK, 20.0, home=HOME, aux_every_ticks=10)
        self.tangent = LocalTangent(HOME.lat_deg, HOME.lon_deg)
        self.gcs = mavutil.mavlink_connection(f"udpout:{HOST}:{self.ep.socket.address[1]}",
                                              source_system=GCS_SYS, source_component=GCS_COMP, dialect="ardupilotmega")
        self.k = 0
        self.n, self.e, self.v, self.c = 0.0, 0.0, 20.0, 0.0
        self.track: list[tuple[float, float]] = []
        self.inbox: list[mavlink.MAVLink_message] = []
        self.gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def close(self) -> None:
        self.gcs.close()
        self.ep.close()

    def step(self, ticks: int = 1) -> None:
        for _ in range(ticks):
            lat, lon = self.tangent.to_geodetic_deg(self.n, self.e)
            vn, ve = self.v * math.cos(self.c), self.v * math.sin(self.c)
            sample = VehicleSample(CLOCK.time_ms(self.k), self.n, self.e, -ALT_M, vn, ve, 0.0)
            aux = AuxSample(0.0, 0.0, self.c, 0.0, 0.0, 0.0, self.v, 0.0, 0.3, lat, lon, ALT_M + HOME.alt_m, ALT_M)
            self.ep.publish(self.k, sample, self.v, aux)
            self.ep.poll()
            a, w = self.ep.command(DT)
            assert math.isfinite(a) and math.isfinite(w) and abs(a) <= 1.0 + 1e-9 and abs(w) <= 0.35 + 1e-9
            self.v += a * DT
            self.c += w * DT
            self.n += self.v * math.cos(self.c) * DT
            self.e += self.v * math.sin(self.c) * DT
            self.track.append((self.n, self.e))
            self.k += 1
            self._drain()

    def _drain(self) -> None:
        while (m := self.gcs.recv_match(blocking=False)) is not None:
            if m.get_type() != "BAD_DATA":
                self.inbox.append(m)

    def take(self, kind: str, ticks: int = 50, **fields: object) -> mavlink.MAVLink_message:
        """The first message of ``kind`` (with these field values) received within ``ticks``."""
        for _ in range(ticks):
            for i, m in enumerate(self.inbox):
                if m.get_type() == kind and all(getattr(m, f) == v for f, v in fields.items()):
                    del self.inbox[i]
                    return m
            self.step()
        raise AssertionError(f"no {kind} {fields} within {ticks} ticks; got {[m.get_type() for m in self.inbox]}")

    def command(self, cmd: int, *params: float, long: bool = True, frame: int = 0, x: int = 0, y: int = 0,
                z: float = 0.0) -> int:
        """Send a COMMAND_LONG (or COMMAND_INT) and return its ACK's result."""
        self.inbox.clear()
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        if long:
            self.gcs.mav.command_long_send(1, 1, cmd, 0, *p)
        else:
            self.gcs.mav.command_int_send(1, 1, frame, cmd, 0, 0, *p[:4], x, y, z)
        return int(self.take("COMMAND_ACK", command=cmd).result)

    def mode_seen(self, mode: int, ticks: int = 60) -> bool:
        """Does a HEARTBEAT with this custom_mode come within ``ticks`` (older ones dropped first)?"""
        self.inbox = [m for m in self.inbox if m.get_type() != "HEARTBEAT"]
        return self.take("HEARTBEAT", ticks=ticks).custom_mode == mode

    def set_mode(self, mode: int) -> int:
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)

    def ned_of(self, lat: float, lon: float) -> tuple[float, float]:
        return self.tangent.to_ned_m(lat, lon)

    def distance_to(self, north: float, east: float) -> float:
        return math.hypot(self.n - north, self.e - east)


@pytest.fixture
def sim() -> Iterator[Sim]:
    s = Sim(0)
    s.step(5)
    yield s
    s.close()


def test_identity_health_and_rates(sim: Sim) -> None:
    hb = sim.take("HEARTBEAT")
    assert (hb.type, hb.autopilot, hb.custom_mode) == (M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_ARDUPILOTMEGA, GUIDED)
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.base_mode & M.MAV_MODE_FLAG_GUIDED_ENABLED and hb.system_status == M.MAV_STATE_ACTIVE
    st = sim.take("SYS_STATUS")
    need = M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG \
        | M.MAV_SYS_STATUS_SENSOR_GPS
    assert st.onboard_control_sensors_health & need == need and 0 < st.battery_remaining <= 100
    gps = sim.take("GPS_RAW_INT")
    assert gps.fix_type == M.GPS_FIX_TYPE_3D_FIX and abs(gps.lat / 1e7 - HOME.lat_deg) < 0.01
    home = sim.take("HOME_POSITION")
    assert (home.latitude, home.longitude) == (round(HOME.lat_deg * 1e7), round(HOME.lon_deg * 1e7))
    assert sim.take("EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_IN_AIR
    assert sim.take("SYSTEM_TIME").time_unix_usec > 0
    assert sim.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
    ver = sim.take("AUTOPILOT_VERSION")
    assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT and ver.uid == 1
    assert not ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_FTP
    assert sim.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == M.MAV_RESULT_ACCEPTED
    sim.take("AUTOPILOT_VERSION")
    assert sim.command(M.MAV_CMD_REQUEST_MESSAGE, 99999) == M.MAV_RESULT_DENIED
    # SET_MESSAGE_INTERVAL: ATTITUDE at 25 Hz = every 2 ticks, then off
    assert sim.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 40_000) == M.MAV_RESULT_ACCEPTED
    sim.step(20)
    assert sum(m.get_type() == "ATTITUDE" for m in sim.inbox) >= 9
    assert sim.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1) == M.MAV_RESULT_ACCEPTED
    sim.step(30)
    assert not any(m.get_type() == "ATTITUDE" for m in sim.inbox)
    assert sim.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE) == M.MAV_RESULT_ACCEPTED
    assert sim.take("MESSAGE_INTERVAL").interval_us == -1
    sim.gcs.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_EXTRA1, 10, 1)  # ATTITUDE at 10 Hz again
    sim.step(5)
    sim.inbox.clear()
    sim.step(50)
    assert 8 <= sum(m.get_type() == "ATTITUDE" for m in sim.inbox) <= 11
    assert sim.command(M.MAV_CMD_DO_SET_HOME, 1) == M.MAV_RESULT_UNSUPPORTED


def test_parameters_count_index_range_and_live_effect(sim: Sim) -> None:
    sim.gcs.mav.param_request_list_send(1, 1)
    values = {}
    for _ in range(200):
        m = sim.take("PARAM_VALUE")
        values[m.param_index] = m
        if len(values) == m.param_count:
            break
    count = next(iter(values.values())).param_count
    assert count > 10 and sorted(values) == list(range(count))
    names = {m.param_id: m.param_value for m in values.values()}
    assert names["SYSID_THISMAV"] == 1 and names["ARSPD_FBW_MIN"] == 14.0 and names["ARSPD_FBW_MAX"] == 28.0
    sim.gcs.mav.param_request_read_send(1, 1, b"WP_LOITER_RAD", -1)
    assert sim.take("PARAM_VALUE", param_id="WP_LOITER_RAD").param_value == 80.0
    sim.gcs.mav.param_set_send(1, 1, b"WP_LOITER_RAD", 150.0, M.MAV_PARAM_TYPE_INT32)
    assert sim.take("PARAM_VALUE", param_id="WP_LOITER_RAD").param_value == 150.0
    for bad in (5.0, float("nan"), 1e9):
        sim.gcs.mav.param_set_send(1, 1, b"WP_LOITER_RAD", bad, M.MAV_PARAM_TYPE_INT32)
        assert sim.take("PARAM_VALUE", param_id="WP_LOITER_RAD").param_value == 150.0  # unchanged
    sim.gcs.mav.param_set_send(1, 1, b"ARSPD_FBW_MIN", 30.0, M.MAV_PARAM_TYPE_REAL32)  # above the maximum
    assert sim.take("PARAM_VALUE", param_id="ARSPD_FBW_MIN").param_value == 14.0
    sim.gcs.mav.param_set_send(1, 1, b"SYSID_THISMAV", 7.0, M.MAV_PARAM_TYPE_INT32)  # read only
    assert sim.take("PARAM_VALUE", param_id="SYSID_THISMAV").param_value == 1.0
    sim.gcs.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32)
    sim.step(10)
    assert not [m for m in sim.inbox if m.get_type() == "PARAM_VALUE" and m.param_id == "NO_SUCH_PARAM"]
    assert sim.ep.rejected_packets["param.unknown"] == 1
    # live: the loiter radius flown is the new one
    assert sim.set_mode(LOITER) == M.MAV_RESULT_ACCEPTED
    centre = (sim.n, sim.e)
    sim.step(round(120 / DT))
    r = [math.hypot(n - centre[0], e - centre[1]) for n, e in sim.track[-round(30 / DT):]]
    assert abs(min(r) - 150.0) < 5.0 and abs(max(r) - 150.0) < 5.0
    assert any(kind == "param" and "WP_LOITER_RAD 80 -> 150" in text for _, kind, text in sim.ep.events)


def test_modes_arming_and_true_acks(sim: Sim) -> None:
    assert sim.set_mode(14) == M.MAV_RESULT_DENIED  # AVOID_ADSB: not simulated
    assert sim.set_mode(AUTO) == M.MAV_RESULT_DENIED  # no mission
    assert sim.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED  # already armed
    assert sim.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_FAILED  # disarm in flight
    assert sim.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == M.MAV_RESULT_DENIED
    assert sim.take("HEARTBEAT").base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    for mode in (FBWA, LOITER, RTL, GUIDED):
        assert sim.set_mode(mode) == M.MAV_RESULT_ACCEPTED
        assert sim.mode_seen(mode)
    sim.gcs.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LOITER)
    assert sim.take("COMMAND_ACK", command=M.MAVLINK_MSG_ID_SET_MODE).result == M.MAV_RESULT_ACCEPTED
    assert sim.command(M.MAV_CMD_DO_CHANGE_SPEED, 0, 24, -1) == M.MAV_RESULT_ACCEPTED
    sim.step(round(20 / DT))
    assert sim.v == pytest.approx(24.0, abs=0.1)
    assert sim.command(M.MAV_CMD_DO_CHANGE_SPEED, 0, 99, -1) == M.MAV_RESULT_DENIED
    assert sim.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
    assert sim.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, 0) == M.MAV_RESULT_UNSUPPORTED  # COMMAND_LONG
    assert sim.command(12345) == M.MAV_RESULT_UNSUPPORTED
    kinds = [text for _, kind, text in sim.ep.events if kind == "operator"]
    assert kinds[0].startswith("mode GUIDED -> FBWA") and any("-> GUIDED" in t and "agent flies" in t for t in kinds)


def test_a_ground_station_hears_a_new_mode_at_once_and_a_heartbeat_every_period_of_wall_time(
        sim: Sim, monkeypatch: pytest.MonkeyPatch) -> None:
    """A mode change is told in the next tick's HEARTBEAT (not at the next 1 Hz one, tick 50); a run slower than
    real time still sends one every second of wall time; a link that switched HEARTBEAT off gets none."""
    assert sim.set_mode(LOITER) == M.MAV_RESULT_ACCEPTED
    assert sim.take("HEARTBEAT", ticks=2, custom_mode=LOITER) and sim.k < HEARTBEAT_TICKS
    wall = [time.monotonic()]
    monkeypatch.setattr(plant_endpoint, "time", SimpleNamespace(monotonic=lambda: wall[0]))
    sim.inbox.clear()
    for _ in range(SLOW_TICKS):  # each tick takes 0.6 s of wall time: a HEARTBEAT every second tick
        wall[0] += SLOW_TICK_S
        sim.step()
    assert sim.k < HEARTBEAT_TICKS
    assert sum(m.get_type() == "HEARTBEAT" for m in sim.inbox) == SLOW_TICKS // 2
    assert sim.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT, -1) == M.MAV_RESULT_ACCEPTED
    assert sim.set_mode(RTL) == M.MAV_RESULT_ACCEPTED
    for _ in range(SLOW_TICKS):
        wall[0] += SLOW_TICK_S
        sim.step()
    assert not any(m.get_type() == "HEARTBEAT" for m in sim.inbox)


def test_guided_goto_flies_there_and_loiters_and_rtl_returns_home(sim: Sim) -> None:
    lat, lon = sim.tangent.to_geodetic_deg(1500.0, -800.0)
    result = sim.command(M.MAV_CMD_DO_REPOSITION, -1, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, 0, long=False,
                         frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x=round(lat * 1e7), y=round(lon * 1e7), z=100)
    assert result == M.MAV_RESULT_ACCEPTED
    sim.step(round(150 / DT))
    r = [math.hypot(n - 1500.0, e + 800.0) for n, e in sim.track[-round(40 / DT):]]
    assert max(r) < 80.0 + 5.0 and min(r) > 80.0 - 5.0  # on the WP_LOITER_RAD circle about the point
    assert sim.mode_seen(GUIDED)
    assert not sim.ep.modes.agent_flies
    # the antipode, and a frame a plane does not take: refused, nothing changes
    before = sim.ep.navigator.target
    assert sim.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, 0, long=False, frame=M.MAV_FRAME_GLOBAL_INT,
                       x=round(-HOME.lat_deg * 1e7), y=round((HOME.lon_deg - 180) * 1e7), z=100) == M.MAV_RESULT_DENIED
    assert sim.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, 0, long=False, frame=M.MAV_FRAME_LOCAL_NED,
                       x=0, y=0, z=100) == M.MAV_RESULT_DENIED
    assert sim.ep.navigator.target == before
    assert sim.set_mode(RTL) == M.MAV_RESULT_ACCEPTED
    sim.step(round(150 / DT))
    r = [math.hypot(n, e) for n, e in sim.track[-round(40 / DT):]]
    assert max(r) < 85.0


def _upload(sim: Sim, points: list[tuple[float, float]], radius_m: float) -> list[int]:
    """Upload home + waypoints with MISSION_ITEM_INT; returns the sequence numbers the plant asked for."""
    items = [(0.0, 0.0), *points]
    sim.inbox.clear()
    sim.gcs.mav.mission_count_send(1, 1, len(items), M.MAV_MISSION_TYPE_MISSION)
    asked = []
    for _ in items:
        req = sim.take("MISSION_REQUEST_INT")
        asked.append(req.seq)
        lat, lon = sim.tangent.to_geodetic_deg(*items[req.seq])
        sim.gcs.mav.mission_item_int_send(1, 1, req.seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
                                          0, 1, 0, radius_m, 0, 0, round(lat * 1e7), round(lon * 1e7), 100.0)
    assert sim.take("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    return asked


def test_mission_upload_download_auto_and_clear(sim: Sim) -> None:
    points = [(800.0, 0.0), (800.0, 800.0), (0.0, 800.0), (-200.0, 200.0)]
    assert _upload(sim, points, 30.0) == [0, 1, 2, 3, 4]
    sim.gcs.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    assert sim.take("MISSION_COUNT").count == 5
    for seq in range(5):
        sim.gcs.mav.mission_request_int_send(1, 1, seq, M.MAV_MISSION_TYPE_MISSION)
        it = sim.take("MISSION_ITEM_INT", seq=seq)
        if seq > 0:
            north, east = sim.ned_of(it.x / 1e7, it.y / 1e7)
            assert math.hypot(north - points[seq - 1][0], east - points[seq - 1][1]) < 0.05
            assert it.param2 == 30.0
    sim.gcs.mav.mission_ack_send(1, 1, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION)
    assert sim.set_mode(AUTO) == M.MAV_RESULT_ACCEPTED
    reached = []
    closest = []
    for seq, p in enumerate(points, start=1):
        got = sim.take("MISSION_ITEM_REACHED", ticks=round(120 / DT))
        reached.append(got.seq)
        closest.append(sim.distance_to(*p))
        assert seq == got.seq
    assert reached == [1, 2, 3, 4] and max(closest) <= 30.0 + 20.0 * DT
    assert sim.mode_seen(RTL)  # the end of the mission: home, as ArduPlane
    assert sim.set_mode(AUTO) == M.MAV_RESULT_ACCEPTED  # a mission flown to its end starts again
    assert sim.take("MISSION_ITEM_REACHED", ticks=round(120 / DT)).seq == 1
    sim.gcs.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    assert sim.take("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    sim.gcs.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    assert sim.take("MISSION_COUNT").count == 1  # home only


def test_mission_refusals_leave_the_stored_mission_alone(sim: Sim) -> None:
    _upload(sim, [(500.0, 0.0)], 0.0)
    sim.gcs.mav.mission_count_send(1, 1, 65535, M.MAV_MISSION_TYPE_MISSION)  # the most MISSION_COUNT can say
    assert sim.take("MISSION_ACK").type == M.MAV_MISSION_NO_SPACE
    sim.gcs.mav.mission_count_send(1, 1, 2, M.MAV_MISSION_TYPE_FENCE)
    assert sim.take("MISSION_ACK").type == M.MAV_MISSION_UNSUPPORTED
    sim.gcs.mav.mission_count_send(1, 1, 2, M.MAV_MISSION_TYPE_MISSION)
    sim.take("MISSION_REQUEST_INT", seq=0)
    sim.gcs.mav.mission_item_int_send(1, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0.0)
    sim.take("MISSION_REQUEST_INT", seq=1)
    antipode = (round(-HOME.lat_deg * 1e7), round((HOME.lon_deg - 180.0) * 1e7))
    sim.gcs.mav.mission_item_int_send(1, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, 0, 1, 0, 0, 0, 0,
                                      *antipode, 100.0)
    assert sim.take("MISSION_ACK").type == M.MAV_MISSION_INVALID_PARAM6_Y
    assert len(sim.ep.mission.items) == 2  # the earlier mission stays
    assert sim.ep.mission.items[1].x != antipode[0]
