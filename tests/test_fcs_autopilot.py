"""The inner loop run by JSBSim's flight control system (``[jsbsim] autopilot = "fcs"``,
``aircraft/fcs_autopilot.py``): the generated system, the channel's timing, and that it flies.

``tests/test_jsbsim_plant.py`` holds both loops to the targets of acceptance points 2 and 3 of issue 4 (a turn
and speed steps); here the two loops are compared on the same commands.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_jsbsim_plant import CRUISE_H, CRUISE_V, fly
from test_jsbsim_plant import one_uav as plant_one_uav

from aircraft.autopilot import FW110_GAINS
from aircraft.fcs_autopilot import SCALAR_FIELDS, system_xml
from aircraft.jsbsim_config import JsbsimPlantConfig
from aircraft.jsbsim_plant import JsbsimPlant
from sitl.fleet import jsbsim_config
from sitl.scenario import load_scenario
from sitl.schema import ScenarioError

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"

AP_EVERY = 4
"""Physics steps per autopilot tick at the defaults (2.5 ms, 100 Hz)."""


def one_uav(speed: float = CRUISE_V, **kw: object) -> JsbsimPlantConfig:
    """One fw110 in cruise flown by the FCS loop."""
    return plant_one_uav(speed, autopilot="fcs", **kw)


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
