"""The measured wind of ``input_model.measured_wind``: the controller's per-agent wind (capped, the steady wind
where a measurement is missing), WIND_COV from the plant endpoint to the agent link with the tick's fix, and a
run over MAVLink and in process whose commands stay in the box on the wind they were sent in."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from bridge.agent_link import AgentLink, ProfileSettings
from bridge.commands import CommandLimits
from bridge.lockstep import TickClock
from bridge.mapping import VehicleSample, encode_agent_heartbeat, measured_wind, wind_cov_msg
from bridge.plant_endpoint import PlantEndpoint
from bridge.streams import StreamTable
from bridge.wire import COMP_AGENT, frame, mavlink, new_codec, wait_readable
from controller.config import ConfigError
from controller.disturbance_observer import InputModel

ROOT = Path(__file__).resolve().parent.parent
TIGHT = ROOT / "scenarios" / "jsbsim_5uav_tight_weather.toml"
#: The tight-weather scenario with the measured wind on (its file keeps it off: docs/aircraft-scale.md).
MEASURED = ["input_model.measured_wind=true", "input_model.wind_max_m_s=14.0"]
STEADY = (0.0, 6.0)
MODEL = InputModel(a_max_m_s2=1.0, omega_max_rad_s=0.35, a_min_speed_m_s=(14.0, 28.0), a_min_m_s2=(-1.0, -1.0),
                   wind_ned_m_s=STEADY, air_relative=True, measured_wind=True, wind_max_m_s=14.0)
HOST = "127.0.0.1"
CLOCK = TickClock(20)
#: A MAVLink float carries a wind to float32's resolution [m/s].
FLOAT32_TOL_M_S = 1e-5
#: Sim time of the short runs [s].
SHORT_S = 6.0


def test_agent_wind_caps_a_measurement_and_falls_back_to_the_steady_wind() -> None:
    w = MODEL.agent_wind(np.array([[3.0, 4.0], [np.nan, 1.0], [0.0, 28.0], [-20.0, 0.0]]))
    np.testing.assert_array_equal(w[0], [3.0, 4.0])
    np.testing.assert_array_equal(w[1], STEADY)
    np.testing.assert_allclose(w[2:], [[0.0, 14.0], [-14.0, 0.0]])
    assert MODEL.agent_wind(None) is None
    assert dataclasses.replace(MODEL, measured_wind=False).agent_wind(w) is None


def test_coupling_in_a_measured_wind_equal_to_the_steady_one_is_the_steady_coupling() -> None:
    rng = np.random.default_rng(3)
    v, course = rng.uniform(14.0, 28.0, 50), rng.uniform(-math.pi, math.pi, 50)
    steady = MODEL.coupling(v, course)
    same = MODEL.coupling(v, course, np.tile(STEADY, (50, 1)))
    for a, b in zip((steady.k, steady.c, steady.airspeed_m_s), (same.k, same.c, same.airspeed_m_s), strict=True):
        np.testing.assert_array_equal(a, b)
    gust = MODEL.coupling(v, course, np.tile((0.0, 12.0), (50, 1)))
    # a turn into a stronger crosswind costs more ground speed: |c| grows with the wind across the course
    assert np.all(np.abs(gust.c) >= np.abs(steady.c) - 1e-12) and np.any(np.abs(gust.c) > np.abs(steady.c))


def test_the_plant_command_limit_is_sized_on_the_largest_measured_wind() -> None:
    steady_limit = dataclasses.replace(MODEL, measured_wind=False).ground_accel_limit(14.0)
    assert MODEL.ground_accel_limit(14.0) > steady_limit
    with pytest.raises(ConfigError, match="wind_max_m_s"):
        dataclasses.replace(MODEL, wind_max_m_s=5.0)
    with pytest.raises(ConfigError, match="air_relative"):
        dataclasses.replace(MODEL, air_relative=False)


def test_wind_cov_carries_the_sample_wind_and_its_time() -> None:
    sample = VehicleSample(1240, 1.0, 2.0, -100.0, 20.0, 0.0, 0.0, (-1.25, 7.5))
    codec, parser = new_codec(1, 1), mavlink.MAVLink(None)
    msg = parser.parse_char(frame(codec, wind_cov_msg(sample)))
    time_ms, wind = measured_wind(msg)
    assert time_ms == 1240 and wind == pytest.approx((-1.25, 7.5), abs=FLOAT32_TOL_M_S)
    assert wind_cov_msg(dataclasses.replace(sample, wind_ned_m_s=None)) is None


def test_the_agent_stream_has_wind_cov_every_tick_only_when_asked() -> None:
    dt = CLOCK.dt_s
    assert mavlink.MAVLINK_MSG_ID_WIND_COV not in StreamTable.for_agent(10, dt).every
    with_wind = StreamTable.for_agent(10, dt, wind=True)
    assert all(mavlink.MAVLINK_MSG_ID_WIND_COV in with_wind.due(k) for k in range(12))


@pytest.mark.integration
def test_the_agent_link_takes_each_tick_fix_with_that_tick_wind() -> None:
    limits = CommandLimits(1.0, 0.35, 14.0, 28.0)
    winds = [(0.5 * k, 6.0 - 0.25 * k) for k in range(4)]
    with PlantEndpoint(1, (HOST, 0), limits, CLOCK, 20.0, agent_wind=True) as plant, \
            AgentLink(1, plant.socket.address, CLOCK, ProfileSettings()) as link:
        link.socket.send(encode_agent_heartbeat(new_codec(1, COMP_AGENT)), plant.socket.address)
        wait_readable([plant.socket], 1.0)
        plant.poll()
        for k, wind in enumerate(winds):
            plant.publish(k, VehicleSample(CLOCK.time_ms(k), 0.0, 0.0, -100.0, 20.0, 0.0, 0.0, wind), 20.0)
        fixes = []
        for k in range(len(winds)):
            while (fix := link.take(k)) is None:
                assert wait_readable([link.socket], 1.0), f"no telemetry of tick {k}"
                link.poll()
            fixes.append(fix)
    for fix, wind in zip(fixes, winds, strict=True):
        assert fix.wind_ned_m_s == pytest.approx(wind, abs=FLOAT32_TOL_M_S)


def _check_run(summary: dict, extras: dict[str, np.ndarray]) -> None:
    """The commands' air part is inside the box on the recorded wind (with the measured wind on, the wind the
    controller took), and that wind is the one flown in: finite, not the steady wind throughout, and its
    strongest value is the summary's ``wind_max_m_s``."""
    from sitl.runlog import WIND_EXTRAS

    assert summary["completed"] and summary["input_violations"] == 0
    assert summary["max_abs_a_air_cmd"] <= summary["a_max"] + FLOAT32_TOL_M_S
    wind = np.stack([extras[name] for name in WIND_EXTRAS], axis=-1)
    assert np.all(np.isfinite(wind))
    assert np.ptp(wind[..., 1]) > 1.0  # moderate turbulence moves the crosswind by metres per second
    assert summary["wind_max_m_s"] == pytest.approx(float(np.hypot(wind[..., 0], wind[..., 1]).max()))
    from sitl.scenario import load_scenario

    j = load_scenario(TIGHT).jsbsim
    assert summary["wind_max_m_s"] > math.hypot(j.wind_north_m_s, j.wind_east_m_s)  # gusts on the steady wind


@pytest.mark.jsbsim
@pytest.mark.parametrize("sets", [MEASURED, []], ids=["measured-wind", "steady-wind"])
def test_a_run_in_process_records_the_wind_and_commands_inside_the_box(sets: list[str]) -> None:
    from sitl.timing import time_bare_fleet

    run = time_bare_fleet(TIGHT, [*sets, f"duration_s={SHORT_S}"])
    _check_run(run.summary, run.log.extras)


@pytest.mark.jsbsim
def test_a_measured_wind_run_over_mavlink_commands_inside_the_box() -> None:
    from _mavlink_util import free_bases

    from sitl.timing import time_mavlink

    # the suite's own port blocks (a block the run picked itself could land on one another test has probed)
    run = time_mavlink(TIGHT, [*MEASURED, f"duration_s={SHORT_S}"], (5, 5), free_bases())
    _check_run(run.summary, run.log.extras)
