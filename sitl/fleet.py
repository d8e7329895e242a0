"""JSBSim plants from a scenario (wiring only): one single-UAV :class:`JsbsimPlant` per UAV, stacked if asked.

Each UAV gets its own plant and its own random seed, derived from the scenario seed and the UAV id alone, so
a UAV flies the same whether it is stepped alone in a plant process, with others, or in the bare in-process
loop (:class:`FleetPlant`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from aircraft.autopilot import AutopilotGains
from aircraft.base import PlanarState, Plant, PlantEvent, PlantTelemetry
from aircraft.jsbsim_config import AUTOPILOT_GAINS, JsbsimPlantConfig
from aircraft.jsbsim_plant import JsbsimPlant
from sitl.scenario import Scenario
from sitl.schema import params_from_spec


def uav_seed(s: Scenario, uav_id: int) -> int:
    """The JSBSim seed of UAV ``uav_id`` (1-based) in scenario ``s``."""
    return int(np.random.SeedSequence([s.seed, uav_id]).generate_state(1, dtype=np.uint32)[0])


def autopilot_gains(s: Scenario) -> AutopilotGains | None:
    """The inner loop's gains: the aircraft's, with ``[jsbsim] autopilot_airspeed_min_m_s`` as its airspeed floor
    when the scenario gives one (None for an aircraft without gains: the plant then says so)."""
    gains, floor = AUTOPILOT_GAINS.get(s.jsbsim.aircraft), s.jsbsim.autopilot_airspeed_min_m_s
    return gains if gains is None or floor is None else replace(gains, airspeed_ref_min_m_s=floor)


def jsbsim_config(s: Scenario, uav_id: int) -> JsbsimPlantConfig:
    """The single-UAV plant configuration of UAV ``uav_id`` (1-based)."""
    u = s.uav[uav_id - 1]
    return params_from_spec(
        JsbsimPlantConfig,
        s.jsbsim,
        north_m=(u.start_ned_m[0],),
        east_m=(u.start_ned_m[1],),
        course_rad=(math.radians(u.course_deg),),
        speed_m_s=(u.speed_m_s,),
        seed=uav_seed(s, uav_id),
        gains=autopilot_gains(s),
    )


def build_plants(s: Scenario, uav_ids: Sequence[int]) -> list[JsbsimPlant]:
    """One plant per UAV id; all closed again if one fails to build."""
    plants: list[JsbsimPlant] = []
    try:
        for i in uav_ids:
            plants.append(JsbsimPlant(jsbsim_config(s, i)))
    except BaseException:
        for p in plants:
            p.close()
        raise
    return plants


class FleetPlant(Plant):
    """Several single-UAV plants behind one :class:`Plant` (the bare in-process loop of a JSBSim fleet)."""

    def __init__(self, plants: Sequence[JsbsimPlant]) -> None:
        self.plants = list(plants)

    @property
    def n_uav(self) -> int:
        return len(self.plants)

    @property
    def time_s(self) -> float:
        return self.plants[0].time_s

    def state(self) -> PlanarState:
        return PlanarState.from_array(np.concatenate([p.state().as_array() for p in self.plants]))

    def step(self, a_cmd_m_s2: np.ndarray, omega_cmd_rad_s: np.ndarray, dt_s: float) -> None:
        for k, p in enumerate(self.plants):
            p.step(a_cmd_m_s2[k:k + 1], omega_cmd_rad_s[k:k + 1], dt_s)

    def telemetry(self) -> PlantTelemetry:
        parts = [p.telemetry() for p in self.plants]
        return PlantTelemetry(
            np.concatenate([t.disturbance_a_m_s2 for t in parts]),
            np.concatenate([t.disturbance_omega_rad_s for t in parts]),
            {key: np.concatenate([t.extras[key] for t in parts]) for key in parts[0].extras},
        )

    def wind_ned(self) -> np.ndarray:
        return np.concatenate([p.wind_ned() for p in self.plants])

    def events(self) -> list[PlantEvent]:
        out = []
        for k, p in enumerate(self.plants):
            out += [PlantEvent(e.time_s, k, e.kind, e.detail) for e in p.events()]
        return out

    def close(self) -> None:
        for p in self.plants:
            p.close()
