"""JSBSim plant (fw110 + inner-loop autopilot): acceptance points 1-4 of issue 4, and the plant's contract.

Every test needs the JSBSim model (marker ``jsbsim``); the long flights also carry ``slow``.
The commands are given at the controller's 50 Hz; disturbances are what the plant measures per step.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from aircraft.base import PlantError
from aircraft.jsbsim_config import JsbsimPlantConfig
from aircraft.jsbsim_plant import PROJECT_ROOT, JsbsimModelError, JsbsimPlant

DT_S = 0.02
CRUISE_V = 20.0
CRUISE_H = 100.0
V_MIN, V_MAX, A_MAX, OMEGA_MAX = 14.0, 28.0, 1.0, 0.35
RANDOM_SEQUENCE_S = 60.0
"""Length of each random command sequence (acceptance point 4); the plant runs > 100x real time."""


def one_uav(speed: float = CRUISE_V, **kw: object) -> JsbsimPlantConfig:
    return JsbsimPlantConfig(
        north_m=(0.0,), east_m=(0.0,), course_rad=(0.0,), speed_m_s=(speed,), altitude_m=CRUISE_H, **kw
    )


def fly(plant: JsbsimPlant, a: float, omega: float, duration_s: float) -> dict[str, np.ndarray]:
    """Hold (a, omega) for duration_s; returns per-step records of shape (steps,)."""
    keys = ("t", "speed", "course", "alt", "beta", "roll", "da", "dw", "north", "east")
    rec: dict[str, list[float]] = {k: [] for k in keys}
    for _ in range(round(duration_s / DT_S)):
        plant.step(np.array([a]), np.array([omega]), DT_S)
        s = plant.state()
        tel = plant.telemetry()
        rec["t"].append(plant.time_s)
        rec["speed"].append(s.speed_m_s[0])
        rec["course"].append(s.course_rad[0])
        rec["alt"].append(tel.extras["altitude_m"][0])
        rec["beta"].append(tel.extras["sideslip_rad"][0])
        rec["roll"].append(tel.extras["roll_rad"][0])
        rec["da"].append(tel.disturbance_a_m_s2[0])
        rec["dw"].append(tel.disturbance_omega_rad_s[0])
        rec["north"].append(s.north_m[0])
        rec["east"].append(s.east_m[0])
    return {k: np.asarray(v) for k, v in rec.items()}


# ---- acceptance 1: hands-off cruise -------------------------------------------------------------
@pytest.mark.jsbsim
def test_cruise_hands_off_60s() -> None:
    with JsbsimPlant(one_uav()) as plant:
        r = fly(plant, 0.0, 0.0, 60.0)
        events = plant.events()
    assert np.abs(r["alt"] - CRUISE_H).max() < 2.0
    assert np.abs(r["speed"] - CRUISE_V).max() < 0.5
    assert np.degrees(np.abs(r["course"]).max()) < 2.0
    assert events == []


@pytest.mark.jsbsim
def test_start_in_trim_without_kick() -> None:
    with JsbsimPlant(one_uav()) as plant:
        r = fly(plant, 0.0, 0.0, 1.0)
    assert np.degrees(np.abs(r["roll"]).max()) < 0.5
    assert np.abs(r["speed"] - CRUISE_V).max() < 0.05
    assert np.abs(r["alt"] - CRUISE_H).max() < 0.05


# ---- acceptance 2: coordinated turn -------------------------------------------------------------
#: The inner loops a plant can fly (``[jsbsim] autopilot``): each must meet acceptance points 2 and 3.
AUTOPILOTS = ("python", "fcs")


@pytest.mark.jsbsim
@pytest.mark.parametrize("autopilot", AUTOPILOTS)
@pytest.mark.parametrize("omega", [0.3, -0.3])
def test_turn_rate_tracking(omega: float, autopilot: str) -> None:
    with JsbsimPlant(one_uav(autopilot=autopilot)) as plant:
        r = fly(plant, 0.0, omega, 12.0)
        events = plant.events()
    course_rate = r["dw"] + omega
    late = r["t"] >= 2.0
    assert np.all(np.abs(course_rate[late] - omega) <= 0.1 * abs(omega))
    assert np.abs(r["alt"] - CRUISE_H).max() < 5.0
    assert np.degrees(np.abs(r["beta"]).max()) < 3.0
    assert events == []


# ---- acceptance 3: longitudinal acceleration ----------------------------------------------------
@pytest.mark.jsbsim
@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_acceleration_tracking_between_16_and_26(autopilot: str) -> None:
    with JsbsimPlant(one_uav(speed=16.0, autopilot=autopilot)) as plant:
        up = fly(plant, 1.0, 0.0, 10.0)
        down = fly(plant, -0.8, 0.0, 12.5)
    for r, t0 in ((up, 0.0), (down, 10.0)):
        after = r["t"] > t0 + 1.0
        assert abs(np.mean(r["da"][after])) < 0.2
    assert up["speed"][-1] == pytest.approx(26.0, abs=0.3)
    assert down["speed"][-1] == pytest.approx(16.0, abs=0.5)


# ---- acceptance 4: random command sequences -----------------------------------------------------
def random_commands(seed: int, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Piecewise-constant (a, omega) within the bounds, held 1-5 s; shape (n_steps,) each."""
    rng = np.random.default_rng(seed)
    a = np.empty(n_steps)
    om = np.empty(n_steps)
    k = 0
    while k < n_steps:
        hold = round(rng.uniform(1.0, 5.0) / DT_S)
        a[k : k + hold] = rng.uniform(-A_MAX, A_MAX)
        om[k : k + hold] = rng.uniform(-OMEGA_MAX, OMEGA_MAX)
        k += hold
    return a, om


@pytest.mark.jsbsim
@pytest.mark.slow
@pytest.mark.parametrize("seed", range(10))
def test_random_command_sequences_stay_safe(seed: int) -> None:
    n = round(RANDOM_SEQUENCE_S / DT_S)
    a_seq, om_seq = random_commands(seed, n)
    cfg = one_uav(turbulence="milspec", turbulence_severity=2, seed=seed)
    with JsbsimPlant(cfg) as plant:
        min_alt = math.inf
        for k in range(n):
            v = plant.state().speed_m_s[0]
            a = a_seq[k]
            if (v < V_MIN + 1.0 and a < 0.0) or (v > V_MAX - 1.0 and a > 0.0):
                a = 0.0  # the controller's speed barrier keeps v inside [v_min, v_max]
            plant.step(np.array([a]), np.array([om_seq[k]]), DT_S)
            s = plant.state()
            assert np.all(np.isfinite(s.as_array()))
            min_alt = min(min_alt, plant.telemetry().extras["altitude_m"][0])
        kinds = {e.kind for e in plant.events()}
    assert "stall" not in kinds
    assert "nan" not in kinds
    assert "altitude_loss" not in kinds
    assert min_alt > CRUISE_H - 10.0


# ---- model files ----------------------------------------------------------------------------------
def copy_model(tmp_path: Path) -> Path:
    shutil.copytree(PROJECT_ROOT / "aircraft" / "fw110", tmp_path / "aircraft" / "fw110")
    return tmp_path


@pytest.mark.jsbsim
def test_missing_model_file_is_one_clear_error(tmp_path: Path) -> None:
    root = copy_model(tmp_path)
    (root / "aircraft" / "fw110" / "fw110.xml").unlink()
    with pytest.raises(JsbsimModelError, match=r"not found: .*fw110\.xml"):
        JsbsimPlant(one_uav(), root_dir=root)
    with pytest.raises(JsbsimModelError, match=r"not found: .*nosuch\.xml"):
        JsbsimPlant(one_uav(aircraft="nosuch"))


@pytest.mark.jsbsim
def test_broken_model_file_is_one_clear_error(tmp_path: Path) -> None:
    root = copy_model(tmp_path)
    model = root / "aircraft" / "fw110" / "fw110.xml"
    model.write_text(model.read_text()[:500])
    with pytest.raises(JsbsimModelError, match=r"fw110\.xml"):
        JsbsimPlant(one_uav(), root_dir=root)


@pytest.mark.jsbsim
def test_model_jsbsim_rejects_is_one_clear_error(tmp_path: Path) -> None:
    root = copy_model(tmp_path)
    model = root / "aircraft" / "fw110" / "fw110.xml"
    model.write_text(
        '<?xml version="1.0"?>\n<fdm_config name="fw110" version="2.0"><metrics/></fdm_config>\n'
    )
    with pytest.raises(JsbsimModelError, match=r"fw110\.xml.*load_model returned False"):
        JsbsimPlant(one_uav(), root_dir=root)


@pytest.mark.jsbsim
def test_missing_engine_file_is_one_clear_error(tmp_path: Path) -> None:
    root = copy_model(tmp_path)
    (root / "aircraft" / "fw110" / "Engines" / "fw110_prop.xml").unlink()
    with pytest.raises(JsbsimModelError, match=r"fw110_prop\.xml"):
        JsbsimPlant(one_uav(), root_dir=root)


@pytest.mark.jsbsim
def test_model_errors_are_plant_errors() -> None:
    assert issubclass(JsbsimModelError, PlantError)


# ---- determinism and turbulence -----------------------------------------------------------------
def two_uavs(seed: int) -> JsbsimPlantConfig:
    return JsbsimPlantConfig(
        north_m=(0.0, 0.0),
        east_m=(0.0, 300.0),
        course_rad=(0.0, 0.0),
        speed_m_s=(CRUISE_V, CRUISE_V),
        turbulence="tustin",
        turbulence_severity=2,
        seed=seed,
    )


def turbulent_run(seed: int, duration_s: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """States (steps, N, 4) and north gusts (steps, N) of two UAVs flying the same commands."""
    states, gusts = [], []
    with JsbsimPlant(two_uavs(seed)) as plant:
        for k in range(round(duration_s / DT_S)):
            plant.step(np.full(2, 0.3), np.full(2, 0.2 * math.sin(k * DT_S)), DT_S)
            states.append(plant.state().as_array())
            gusts.append(plant.telemetry().extras["gust_north_m_s"])
    return np.asarray(states), np.asarray(gusts)


@pytest.mark.jsbsim
def test_same_seed_same_trajectory() -> None:
    s1, g1 = turbulent_run(seed=7)
    s2, g2 = turbulent_run(seed=7)
    assert np.array_equal(s1, s2)
    assert np.array_equal(g1, g2)
    assert np.all(np.isfinite(s1))


@pytest.mark.jsbsim
def test_instances_and_seeds_get_different_turbulence() -> None:
    _, g = turbulent_run(seed=7)
    assert np.std(g[:, 0]) > 0.05  # there is turbulence at all
    assert not np.allclose(g[:, 0], g[:, 1])  # the two instances of one plant differ
    _, g_other = turbulent_run(seed=8)
    assert not np.allclose(g[:, 0], g_other[:, 0])  # another seed differs


# ---- interface details --------------------------------------------------------------------------
@pytest.mark.jsbsim
def test_steady_wind_ground_speed_and_course_held() -> None:
    cfg = one_uav(wind_north_m_s=0.0, wind_east_m_s=-5.0)  # 5 m/s from the east, a crosswind
    with JsbsimPlant(cfg) as plant:
        r = fly(plant, 0.0, 0.0, 20.0)
        airspeed = plant.telemetry().extras["airspeed_m_s"][0]
    assert np.abs(r["speed"] - CRUISE_V).max() < 0.5
    assert np.degrees(np.abs(r["course"]).max()) < 2.0
    assert np.abs(r["alt"] - CRUISE_H).max() < 2.0
    assert airspeed == pytest.approx(math.hypot(CRUISE_V, 5.0), abs=0.3)


#: How far the speed loop's airspeed floor may droop under a held braking command [m/s] (its PI, measured 0.7).
FLOOR_DROOP_M_S = 0.8


@pytest.mark.jsbsim
@pytest.mark.parametrize("floor_m_s", [None, 15.0])
def test_the_scenario_airspeed_floor_holds_when_a_tailwind_asks_for_less(floor_m_s: float | None) -> None:
    """In a 6 m/s tailwind at 23 m/s ground speed, a = -1 held for 10 s asks for 13 m/s ground speed, 7 m/s
    through the air: the speed loop stops at its floor (``[jsbsim] autopilot_airspeed_min_m_s``, or the aircraft's
    13 m/s), and the ground speed with it."""
    from dataclasses import replace

    from aircraft.jsbsim_config import AUTOPILOT_GAINS
    from sitl.fleet import jsbsim_config
    from sitl.scenario import load_scenario

    tailwind_m_s = 6.0
    sets = [f"jsbsim.wind_north_m_s={tailwind_m_s}"]
    if floor_m_s is not None:
        sets.append(f"jsbsim.autopilot_airspeed_min_m_s={floor_m_s}")
    s = load_scenario(PROJECT_ROOT / "scenarios" / "jsbsim_5uav.toml", sets)
    floor = AUTOPILOT_GAINS["fw110"].airspeed_ref_min_m_s if floor_m_s is None else floor_m_s
    cfg = replace(jsbsim_config(s, 1), north_m=(0.0,), east_m=(0.0,), course_rad=(0.0,), speed_m_s=(23.0,))
    airspeed, ground = [], []
    with JsbsimPlant(cfg) as plant:
        for _ in range(round(10.0 / DT_S)):
            plant.step(np.array([-A_MAX]), np.array([0.0]), DT_S)
            airspeed.append(plant.telemetry().extras["airspeed_m_s"][0])
            ground.append(plant.state().speed_m_s[0])
    assert min(airspeed) >= floor - FLOOR_DROOP_M_S
    assert min(ground) >= floor + tailwind_m_s - FLOOR_DROOP_M_S
    assert max(airspeed[-50:]) <= floor + FLOOR_DROOP_M_S  # it did brake down to the floor


@pytest.mark.jsbsim
def test_state_shapes_positions_and_telemetry() -> None:
    cfg = JsbsimPlantConfig(
        north_m=(0.0, 50.0, -40.0),
        east_m=(10.0, 0.0, 80.0),
        course_rad=(0.0, math.pi / 2, -2.0),
        speed_m_s=(20.0, 18.0, 24.0),
        altitude_m=(100.0, 110.0, 90.0),
    )
    with JsbsimPlant(cfg) as plant:
        s0 = plant.state()
        assert s0.n == plant.n_uav == 3
        np.testing.assert_allclose(s0.north_m, cfg.north_m, atol=0.01)
        np.testing.assert_allclose(s0.east_m, cfg.east_m, atol=0.01)
        np.testing.assert_allclose(s0.speed_m_s, cfg.speed_m_s, atol=0.01)
        np.testing.assert_allclose(s0.course_rad, cfg.course_rad, atol=1e-4)
        plant.step(np.zeros(3), np.zeros(3), 1.0)
        assert plant.time_s == pytest.approx(1.0)
        s1 = plant.state()
        expected_north = np.asarray(cfg.north_m) + np.asarray(cfg.speed_m_s) * np.cos(cfg.course_rad)
        np.testing.assert_allclose(s1.north_m, expected_north, atol=0.3)
        tel = plant.telemetry()
        assert tel.disturbance_a_m_s2.shape == (3,)
        for key in (
            "altitude_m",
            "airspeed_m_s",
            "roll_rad",
            "pitch_rad",
            "yaw_rad",
            "p_rad_s",
            "q_rad_s",
            "r_rad_s",
            "sideslip_rad",
            "throttle",
        ):
            assert tel.extras[key].shape == (3,)
        np.testing.assert_allclose(tel.extras["altitude_m"], cfg.altitude_m, atol=0.5)
        with pytest.raises(PlantError, match="whole number"):
            plant.step(np.zeros(3), np.zeros(3), 0.0031)
    plant.close()  # idempotent


@pytest.mark.jsbsim
def test_altitude_loss_event_is_reported() -> None:
    cfg = one_uav()
    with JsbsimPlant(cfg) as plant:
        plant.autopilots[0].set_altitude_ref(CRUISE_H - 30.0)  # make it dive on purpose
        fly(plant, 0.0, 0.0, 15.0)
        kinds = [e.kind for e in plant.events()]
    assert kinds.count("altitude_loss") == 1
