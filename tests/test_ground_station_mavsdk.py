"""MAVSDK-Python 4.1 (the native binding) against a plant endpoint, as against an ArduPlane, in a wall-clock run
of one plant and in a lockstep run of the whole jsbsim_5uav stack (taking UAV 4 over).

Connection with health_all_ok true and get_version answered; get_all_params; a mission uploaded and downloaded
(MissionRaw: MAVSDK's Mission plugin does not take ArduPilot's home item 0, on a real ArduPlane either) and
started; goto_location and return_to_launch; the flight mode MAVSDK reports is the one set.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import signal
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from _gcs_session import HOME_LAT, HOME_LON, NEAR_M, RADIUS_M, RUN_S, SPEEDUP, TANGENT
from _mavlink_util import ROOT, SCENARIO, free_bases, port_sets, sitl_argv

mavsdk = pytest.importorskip("mavsdk.asyncio")
pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]

from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.info import InfoAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode  # noqa: E402

CONNECT_S = 30.0
FLY_S = 90.0
"""Wall time a leg may take [s] (the wall-clock plant flies at SPEEDUP, a lockstep run faster than real time)."""
LOITER_RAD_M = 80.0
FRAME_RELATIVE_INT = 6
NAV_WAYPOINT = 16
MODE_SETTLE_S = 1.5
"""Wall time a mode change may take to be reported [s]."""
MODE_POLL_S = 0.05


@pytest.fixture(params=["wall", "lockstep"])
def plant_port(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[int]:
    """The port of a plant endpoint: one wall-clock plant (UAV 1), or UAV 4 of a lockstep jsbsim_5uav run."""
    plant_base, swarm_base = free_bases()
    if request.param == "wall":
        argv = sitl_argv("plant", str(SCENARIO), "--uav", "1", "--clock", "wall", "--speedup", str(SPEEDUP),
                         "--duration", str(RUN_S), *port_sets(plant_base, swarm_base))
        port = plant_base + 1
    else:
        # MAVSDK-Python 4.1 does not sign: its lockstep run leaves the command links unsigned
        argv = sitl_argv("run", str(SCENARIO), "--out", str(tmp_path / "run"), "--quiet", "--no-record",
                         "--set", f"duration_s={RUN_S}", *port_sets(plant_base, swarm_base),
                         "--set", 'mavlink.signing="off"')
        port = plant_base + 4
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        yield port
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _item(seq: int, north: float, east: float) -> MissionItem:
    lat, lon = TANGENT.to_geodetic_deg(north, east) if seq else (HOME_LAT, HOME_LON)
    return MissionItem(seq=seq, frame=FRAME_RELATIVE_INT if seq else 0, command=NAV_WAYPOINT, current=int(seq == 0),
                       autocontinue=1, param1=0.0, param2=RADIUS_M if seq else 0.0, param3=0.0, param4=0.0,
                       x=round(lat * 1e7), y=round(lon * 1e7), z=100.0 if seq else 0.0, mission_type=0)


async def _position_ned(tel: TelemetryAsync) -> tuple[float, float]:
    p = await tel.position()
    return TANGENT.to_ned_m(p.latitude_deg, p.longitude_deg)


async def _wait_near(tel: TelemetryAsync, north: float, east: float, within_m: float) -> None:
    """Every position MAVSDK reports (each GLOBAL_POSITION_INT, 5 Hz of sim time) until one is within ``within_m``
    of the point: a lockstep run flies faster than real time, and a poll of the latest position every so often
    would step over the few seconds of sim time the aircraft spends at a waypoint on its way through."""
    last: tuple[float, float] | None = None
    seen = 0

    async def follow() -> None:
        nonlocal last, seen
        async with contextlib.aclosing(tel.subscribe_position()) as positions:
            async for p in positions:
                last, seen = TANGENT.to_ned_m(p.latitude_deg, p.longitude_deg), seen + 1
                if math.hypot(last[0] - north, last[1] - east) <= within_m:
                    return

    try:
        await asyncio.wait_for(follow(), timeout=FLY_S)
    except TimeoutError:
        raise AssertionError(f"not within {within_m} m of ({north:.0f}, {east:.0f}) in {FLY_S:g} s; "
                             f"{seen} positions reported, the last at {last}") from None


async def _wait_mode(tel: TelemetryAsync, mode: FlightMode) -> None:
    """The flight mode MAVSDK reports is ``mode`` within MODE_SETTLE_S (the plant tells a new mode at its next
    tick)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + MODE_SETTLE_S
    while (seen := await tel.flight_mode()) != mode:
        assert loop.time() < deadline, f"flight mode {seen}, not {mode}, {MODE_SETTLE_S:g} s after it was set"
        await asyncio.sleep(MODE_POLL_S)


async def _session(port: int) -> None:
    config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    async with mavsdk.Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpout://127.0.0.1:{port}")
        system = await sdk.first_autopilot(timeout_s=CONNECT_S)
        assert system is not None
        tel, info, param = TelemetryAsync(system), InfoAsync(system), ParamAsync(system)
        mission, action = MissionRawAsync(system), ActionAsync(system)
        loop = asyncio.get_running_loop()
        deadline = loop.time() + CONNECT_S
        while not await tel.health_all_ok():
            assert loop.time() < deadline, await tel.health()
            await asyncio.sleep(0.5)
        version = await info.get_version()
        assert (version.flight_sw_major, version.flight_sw_minor) == (0, 1)
        params = await param.get_all_params()
        names = {p.name for p in params.int_params} | {p.name for p in params.float_params}
        assert {"SYSID_THISMAV", "ARSPD_FBW_MIN", "WP_LOITER_RAD", "ROLL_LIMIT_DEG"} <= names
        assert await param.get_param_float("ARSPD_FBW_MAX") == 28.0
        # a mission ahead of where the aircraft is: upload, download (the same), fly
        n0, e0 = await _position_ned(tel)
        points = [(n0 + 200.0, e0 + 150.0), (n0 + 200.0, e0 + 400.0), (n0 - 50.0, e0 + 400.0)]
        plan = [_item(0, 0.0, 0.0)] + [_item(k, *p) for k, p in enumerate(points, start=1)]
        await mission.upload_mission(plan)
        back = await mission.download_mission()
        assert [(i.seq, i.command, i.x, i.y, i.param2) for i in back[1:]] == \
            [(i.seq, i.command, i.x, i.y, i.param2) for i in plan[1:]]
        await mission.start_mission()
        await _wait_mode(tel, FlightMode.MISSION)
        await _wait_near(tel, *points[0], RADIUS_M)
        # goto: flies there and loiters (GUIDED, which MAVSDK 4.1 reports as UNKNOWN: it has no GUIDED)
        n1, e1 = await _position_ned(tel)
        target = (n1 + 400.0, e1 - 300.0)
        lat, lon = TANGENT.to_geodetic_deg(*target)
        await action.goto_location(lat, lon, 100.0, float("nan"))
        await _wait_near(tel, *target, LOITER_RAD_M + NEAR_M)
        await action.hold()  # ArduPlane's LOITER
        await _wait_mode(tel, FlightMode.HOLD)
        await action.return_to_launch()
        await _wait_mode(tel, FlightMode.RETURN_TO_LAUNCH)
        await _wait_near(tel, 0.0, 0.0, LOITER_RAD_M + NEAR_M)
        with pytest.raises(Exception, match="FAILED"):
            await action.disarm()  # in flight


def test_mavsdk_connects_reads_and_flies_a_plant(plant_port: int) -> None:
    asyncio.run(asyncio.wait_for(_session(plant_port), timeout=6 * FLY_S))
