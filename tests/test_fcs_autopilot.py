"""The inner loop run by JSBSim's flight control system (``[jsbsim] autopilot = "fcs"``,
``aircraft/fcs_autopilot.py``): the generated system, the channel's timing, and that it flies.

The flight tests hold the targets of acceptance points 2 and 3 of issue 4 (``tests/test_jsbsim_plant.py``
holds them for the Python loop) and compare the two loops on the same commands.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from aircraft.autopilot import FW110_GAINS
from aircraft.fcs_autopilot import SCALAR_FIELDS, system_xml
from aircraft.jsbsim_config import JsbsimPlantConfig
from aircraft.jsbsim_plant import JsbsimPlant
from sitl.fleet import jsbsim_config
from sitl.scenario import load_scenario
from sitl.schema import ScenarioError

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"

DT_S = 0.02
CRUISE_V = 20.0
CRUISE_H = 100.0
AP_EVERY = 4
"""Physics steps per autopilot tick at the defaults (2.5 ms, 100 Hz)."""


def one_uav(speed: float = CRUISE_V, **kw: object) -> JsbsimPlantConfig:
    return JsbsimPlantConfig(north_m=(0.0,), east_m=(0.0,), course_rad=(0.0,), speed_m_s=(speed,),
                             altitude_m=CRUISE_H, autopilot="fcs", **kw)


def fly(plant: JsbsimPlant, a: float, omega: float, duration_s: float) -> dict[str, np.ndarray]:
    """Hold (a, omega) for duration_s; per-step records of shape (steps,)."""
    keys = ("t", "speed", "alt", "beta", "roll", "da", "dw", "north", "east")
    rec: dict[str, list[float]] = {k: [] for k in keys}
    for _ in range(round(duration_s / DT_S)):
        plant.step(np.array([a]), np.array([omega]), DT_S)
        s = plant.state()
        tel = plant.telemetry()
        for key, value in (("t", plant.time_s), ("speed", s.speed_m_s[0]), ("alt", tel.extras["altitude_m"][0]),
                           ("beta", tel.extras["sideslip_rad"][0]), ("roll", tel.extras["roll_rad"][0]),
                           ("da", tel.disturbance_a_m_s2[0]), ("dw", tel.disturbance_omega_rad_s[0]),
                           ("north", s.north_m[0]), ("east", s.east_m[0])):
            rec[key].append(value)
    return {k: np.asarray(v) for k, v in rec.items()}


# ---- the generated system -------------------------------------------------------------------------
def test_system_reads_every_scalar_gain_from_a_property_and_holds_the_tables() -> None:
    text = system_xml(FW110_GAINS, AP_EVERY)
    root = ET.fromstring(text)
    assert root.tag == "system"
    declared = {p.text for p in root.iter("property") if p.get("value") is not None}
    for name in SCALAR_FIELDS:
        assert f"ap/gains/{name}" in declared
        assert f"<property>ap/gains/{name}</property>" in text, name
    channel = root.find("channel")
    assert channel is not None and channel.get("execrate") == str(AP_EVERY)
    outputs = {o.text for o in root.iter("output")}
    assert outputs == {"fcs/elevator-cmd-norm", "fcs/aileron-cmd-norm", "fcs/rudder-cmd-norm",
                       "fcs/throttle-cmd-norm"}
    for value in (*FW110_GAINS.trim_elevator, *FW110_GAINS.ff_throttle[3]):
        assert repr(float(value)) in text


def test_unknown_autopilot_kind_is_refused() -> None:
    with pytest.raises(ValueError, match="autopilot must be one of"):
        JsbsimPlantConfig(north_m=(0.0,), east_m=(0.0,), course_rad=(0.0,), speed_m_s=(CRUISE_V,),
                          autopilot="simulink")
    with pytest.raises(ScenarioError, match=r"jsbsim\.autopilot"):
        load_scenario(SCENARIOS / "jsbsim_5uav.toml", ['jsbsim.autopilot="simulink"'])


def test_scenario_key_reaches_the_plant_config() -> None:
    s = load_scenario(SCENARIOS / "jsbsim_5uav.toml", ['jsbsim.autopilot="fcs"'])
    assert jsbsim_config(s, 1).autopilot == "fcs"
    assert jsbsim_config(load_scenario(SCENARIOS / "jsbsim_5uav.toml"), 1).autopilot == "python"


# ---- timing and wiring ----------------------------------------------------------------------------
@pytest.mark.jsbsim
@pytest.mark.parametrize(("physics_dt_s", "every"), [(0.0025, AP_EVERY), (0.002, 5), (0.01, 1)])
def test_channel_runs_on_the_first_frame_then_every_autopilot_period(physics_dt_s: float, every: int) -> None:
    with JsbsimPlant(one_uav(physics_dt_s=physics_dt_s)) as plant:
        ap = plant.autopilots[0]
        assert ap.ticks == 0  # nothing ran during the spin-up or the initial condition
        flown = 0
        for frames in (1, every - 1, 1, 3 * every):
            plant.run_physics_only(frames)
            flown += frames
            # on frames 1, 1 + every, 1 + 2 every, ...: the Python loop's ticks, which come before those frames
            assert ap.ticks == (flown - 1) // every + 1


@pytest.mark.jsbsim
def test_gain_change_reaches_the_loop_and_tables_cannot_change() -> None:
    bank_limit = math.radians(10.0)
    with JsbsimPlant(one_uav()) as plant:
        ap = plant.autopilots[0]
        ap.gains = replace(ap.gains, bank_max_rad=bank_limit)
        fly(plant, 0.0, 0.3, 1.0)
        assert ap.status.bank_ref_rad == pytest.approx(bank_limit)
        with pytest.raises(ValueError, match="trim_elevator"):
            ap.gains = replace(ap.gains, trim_elevator=tuple(v + 0.01 for v in ap.gains.trim_elevator))


# ---- it flies -----------------------------------------------------------------------------------------
@pytest.mark.jsbsim
@pytest.mark.slow
@pytest.mark.parametrize("omega", [0.3, -0.3])
def test_fcs_autopilot_tracks_an_omega_step(omega: float) -> None:
    with JsbsimPlant(one_uav()) as plant:
        r = fly(plant, 0.0, omega, 12.0)
        events = plant.events()
    course_rate = r["dw"] + omega
    late = r["t"] >= 2.0
    assert np.all(np.abs(course_rate[late] - omega) <= 0.1 * abs(omega))
    assert np.abs(r["alt"] - CRUISE_H).max() < 5.0
    assert np.degrees(np.abs(r["beta"]).max()) < 3.0
    assert events == []


@pytest.mark.jsbsim
@pytest.mark.slow
def test_fcs_autopilot_tracks_acceleration_steps() -> None:
    with JsbsimPlant(one_uav(speed=16.0)) as plant:
        up = fly(plant, 1.0, 0.0, 10.0)
        down = fly(plant, -0.8, 0.0, 12.5)
    for r, t0 in ((up, 0.0), (down, 10.0)):
        after = r["t"] > t0 + 1.0
        assert abs(np.mean(r["da"][after])) < 0.2
    assert up["speed"][-1] == pytest.approx(26.0, abs=0.3)
    assert down["speed"][-1] == pytest.approx(16.0, abs=0.5)


@pytest.mark.jsbsim
@pytest.mark.slow
def test_fcs_and_python_loops_fly_the_same_path() -> None:
    """Same loops, same commands: the paths part only by the loops' reading times (JSBSim's frame against
    between frames): 5 cm, 0.11 deg of roll and 3 mm/s over a turn and a speed change. The bounds are about
    twice that; a 20 % change of one gain (roll_kd, throttle_kp) in one loop breaks them."""
    runs = {}
    for kind in ("python", "fcs"):
        with JsbsimPlant(replace(one_uav(), autopilot=kind)) as plant:
            first = fly(plant, 0.0, 0.3, 5.0)
            second = fly(plant, 0.8, -0.2, 5.0)
        runs[kind] = {k: np.concatenate([first[k], second[k]]) for k in first}
    gap = np.hypot(runs["fcs"]["north"] - runs["python"]["north"], runs["fcs"]["east"] - runs["python"]["east"])
    assert gap.max() < 0.1
    assert np.abs(runs["fcs"]["roll"] - runs["python"]["roll"]).max() < math.radians(0.25)
    assert np.abs(runs["fcs"]["speed"] - runs["python"]["speed"]).max() < 0.01


@pytest.mark.jsbsim
def test_altitude_reference_moves_the_fcs_loop() -> None:
    with JsbsimPlant(one_uav()) as plant:
        plant.autopilots[0].set_altitude_ref(CRUISE_H - 30.0)  # make it dive on purpose
        fly(plant, 0.0, 0.0, 15.0)
        kinds = [e.kind for e in plant.events()]
        assert plant.autopilots[0].status.altitude_ref_m == pytest.approx(CRUISE_H - 30.0)
    assert kinds.count("altitude_loss") == 1
