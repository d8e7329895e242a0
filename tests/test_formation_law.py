"""The lookahead formation law: its linearised loops are damped where the paper's are not, it is continuous, it
holds a UAV on its slot, catches up to the speed bounds, and selecting it leaves the paper's law untouched."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from controller.formation_law import (
    ConfigError,
    InnerLoop,
    LookaheadParams,
    damping,
    lateral_loop,
    longitudinal_loop,
    lookahead_step,
)
from controller.neighbours import SensedUavs
from controller.observer import LeaderEstimate
from sitl.builders import controller_params
from sitl.scenario import load_scenario, scenario_from_table
from sitl.schema import ScenarioError

ROOT = Path(__file__).resolve().parent.parent
JSBSIM = ROOT / "scenarios" / "jsbsim_5uav.toml"
#: The inner loop of fw110 + autopilot measured by ``bench/formation_law.py identify`` (omega and a steps).
INNER = InnerLoop(tau_omega_s=0.35, tau_a_s=0.15, delay_s=0.06, tick_s=0.02)
V0 = 20.0


def paper_gains() -> tuple[dict[str, float], dict[str, float]]:
    """The paper's law at the JSBSim scenario's gains, linearised inside its boundary layers."""
    s = dataclasses.replace(load_scenario(JSBSIM))
    n, db = s.nominal, s.disturbance_bounds
    lat = {"k3": n.k3, "k_theta": (db.dw_max_rad_s + n.eps_w_rad_s) / (2 * n.layer_theta)}
    lon = {"alpha1": n.alpha1_m_s, "k_s": (db.da_max_m_s2 + n.eps_a_m_s2) / n.layer_s_m_s}
    return lat, lon


def lookahead_gains() -> tuple[dict[str, float], dict[str, float]]:
    la = load_scenario(JSBSIM).lookahead
    return ({"lookahead_s": la.lookahead_s, "k_course": la.k_course_1_s},
            {"k_along": la.k_along_1_s, "k_speed": la.k_speed_1_s})


def test_paper_law_lateral_loop_is_unstable_with_the_inner_loop() -> None:
    """The evidence for the wing rocking: with the measured lag the paper's lateral loop has a pole pair in the
    right half plane near 1.4 rad/s (period 4.4 s, as logged); without the lag it is stable but under-damped."""
    lat, _ = paper_gains()
    zeta, wn = damping(lateral_loop("paper", lat, V0, INNER))
    assert zeta < 0 and 2 * math.pi / wn == pytest.approx(4.4, abs=0.3)
    ideal = InnerLoop(tau_omega_s=1e-3, tau_a_s=1e-3, delay_s=0.0, tick_s=0.0)
    zeta_ideal, _ = damping(lateral_loop("paper", lat, V0, ideal))
    assert 0 < zeta_ideal < 0.3


def test_lookahead_loops_are_well_damped_with_margin() -> None:
    lat, lon = lookahead_gains()
    for v0 in (14.0, 20.0, 26.0):  # gain scheduling on the leader speed keeps the loop the same
        assert damping(lateral_loop("lookahead", lat, v0, INNER))[0] > 0.7
    assert damping(longitudinal_loop("lookahead", lon, INNER))[0] > 0.7
    # twice the gains, or 0.3 s more delay in the inner loop, still leave a damped loop
    fast = {k: (2 * v if k != "lookahead_s" else v / 2) for k, v in lat.items()}
    assert damping(lateral_loop("lookahead", fast, V0, INNER))[0] > 0.3
    assert damping(longitudinal_loop("lookahead", {k: 2 * v for k, v in lon.items()}, INNER))[0] > 0.3
    late = dataclasses.replace(INNER, delay_s=INNER.delay_s + 0.3)
    assert damping(lateral_loop("lookahead", lat, V0, late))[0] > 0.3
    assert damping(longitudinal_loop("lookahead", lon, late))[0] > 0.3


def test_ideal_lookahead_poles_are_the_designed_ones() -> None:
    lat, lon = lookahead_gains()
    ideal = InnerLoop(tau_omega_s=1e-4, tau_a_s=1e-4, delay_s=0.0, tick_s=0.0)
    eig = np.sort(np.linalg.eigvals(lateral_loop("lookahead", lat, V0, ideal)).real)[-2:]
    assert eig == pytest.approx(sorted([-lat["k_course"], -1.0 / lat["lookahead_s"]]), rel=1e-2)
    eig = np.sort(np.linalg.eigvals(longitudinal_loop("lookahead", lon, ideal)).real)[-2:]
    assert eig == pytest.approx(sorted([-lon["k_speed"], -lon["k_along"]]), rel=1e-2)


def leader(n: int, course: float = 0.3, omega: float = 0.0) -> LeaderEstimate:
    z = np.zeros(n)
    return LeaderEstimate(np.zeros((n, 2)), z + V0, z, z + course, z + omega, z)


PARAMS = LookaheadParams(v_min_m_s=14.0, v_max_m_s=28.0)


def test_on_slot_at_leader_speed_commands_the_leader_rates() -> None:
    d = np.array([[60.0, -60.0], [120.0, 120.0]])
    est = leader(2, omega=0.05)
    out = lookahead_step(-d, np.full(2, V0), np.full(2, 0.3), d, est, np.zeros(2), PARAMS)
    # on the slot the frame turns with the leader: the along/cross rates are -w0 e = 0, so only w0 is left
    assert out.u_nom[:, 1] == pytest.approx([0.05, 0.05])
    assert out.u_nom[:, 0] == pytest.approx([0.0, 0.0], abs=1e-12)


def test_catch_up_reaches_the_speed_bound_not_alpha1() -> None:
    """A UAV 300 m behind its slot is asked to close at the room to v_max less the margin (8 - 2 m/s here)."""
    d = np.zeros((1, 2))
    est = leader(1, course=0.0)
    p = dataclasses.replace(PARAMS, pass_m=0.0)
    behind = lookahead_step(np.array([[-300.0, 0.0]]), np.array([26.0]), np.zeros(1), d, est, np.zeros(1), p)
    assert behind.u_nom[0, 0] == pytest.approx(0.0, abs=0.02)  # 26 m/s is what it wants: no more acceleration
    ahead = lookahead_step(np.array([[300.0, 0.0]]), np.array([16.0]), np.zeros(1), d, est, np.zeros(1), p)
    assert ahead.u_nom[0, 0] == pytest.approx(0.0, abs=0.02)  # and 16 m/s when 300 m ahead


def test_commands_are_continuous_across_the_slot() -> None:
    """No sign function: a millimetre across the slot (or across the leader's course) moves u_nom by little."""
    d = np.zeros((2, 2))
    est = leader(2)
    pos = np.array([[1e-3, 0.0], [-1e-3, 0.0]]) @ np.array([[0.0, 1.0], [1.0, 0.0]])
    out = lookahead_step(pos, np.full(2, V0), np.array([0.3 + 1e-4, 0.3 - 1e-4]), d, est, np.zeros(2), PARAMS)
    assert np.all(np.abs(out.u_nom[0] - out.u_nom[1]) < 1e-3)


def test_lateral_error_turns_towards_the_slot_and_passes_by_side() -> None:
    d = np.zeros((2, 2))
    est = leader(2, course=0.0)
    pos = np.array([[0.0, -50.0], [0.0, 50.0]])  # slot to the right (east) of UAV 0, to the left of UAV 1
    out = lookahead_step(pos, np.full(2, V0), np.zeros(2), d, est, np.zeros(2), PARAMS)
    assert out.u_nom[0, 1] > 0 > out.u_nom[1, 1]
    # the passing rule: the one crossing to the right speeds up, the one crossing to the left slows down
    assert out.u_nom[0, 0] > 0 > out.u_nom[1, 0]


def test_bad_params_name_the_field() -> None:
    with pytest.raises(ConfigError, match="k_course_1_s"):
        LookaheadParams(v_min_m_s=14.0, v_max_m_s=28.0, k_course_1_s=0.0)
    with pytest.raises(ConfigError, match="speed_margin_m_s"):
        LookaheadParams(v_min_m_s=14.0, v_max_m_s=28.0, speed_margin_m_s=7.5)
    t = tomllib.loads(JSBSIM.read_text())
    t["nominal"]["law"] = "sliding"
    with pytest.raises(ScenarioError, match=r"nominal\.law"):
        scenario_from_table(t)
    t = tomllib.loads(JSBSIM.read_text())
    t["lookahead"]["approach_deg"] = 95.0
    with pytest.raises(ScenarioError, match=r"lookahead\.approach_deg"):
        scenario_from_table(t)


def test_the_method_alone_picks_the_law_unless_the_file_names_one() -> None:
    """``law = "auto"`` (the default): the lookahead law for dob_hocbf on the aircraft, the paper's otherwise."""
    t = tomllib.loads(JSBSIM.read_text())
    t["nominal"].pop("law", None)
    s = scenario_from_table(t)
    assert s.nominal.law == "auto" and s.method == "dob_hocbf"
    assert controller_params(s).law == "lookahead" and controller_params(s).lookahead is not None
    paper = scenario_from_table({**t, "method": "robust_hocbf"})
    assert controller_params(paper).law == "paper" and controller_params(paper).lookahead is None
    assert controller_params(scenario_from_table({**t, "plant": "kinematic"})).law == "paper"
    assert controller_params(load_scenario(ROOT / "scenarios" / "paper_5uav.toml")).law == "paper"
    t["nominal"]["law"] = "paper"
    assert controller_params(scenario_from_table(t)).law == "paper"


def test_settling_report_measures_rocking_and_recovery() -> None:
    """A synthetic run: UAV 0 rocks (omega 0.02 sin), UAV 1 does not; the error is 10 m until t = 50 s, then 1 m;
    the UAVs pass the obstacle at t = 40 s."""
    from sitl.run import RunLog
    from sitl.settling import settling_report

    s = load_scenario(JSBSIM)
    n_ticks, dt = 5000, 0.02
    log = RunLog.allocate(n_ticks, 2)
    log.ticks_done = n_ticks
    log.time_s[:] = np.arange(n_ticks + 1) * dt
    t = log.time_s
    log.omega_cmd[:, 0] = 0.02 * np.sin(t[:-1])
    centre = s.obstacles().centre_m[-1]
    log.position_m[:] = centre + np.stack([(t - 40.0) * 20.0, np.zeros_like(t)], axis=1)[:, None, :]
    log.slot_m[:] = log.position_m + np.where(t < 50.0, 10.0, 1.0)[:, None, None] * np.array([0.0, 1.0])
    roll = np.full((n_ticks + 1, 2), np.nan)
    roll[::10, 0] = np.radians(3.0) * np.sin(t[::10])
    roll[::10, 1] = 0.0
    rep = settling_report(s, log, roll, at_s=(45.0, 60.0))
    assert rep["omega_cmd_p2p_rad_s"][0] == pytest.approx(0.04, rel=0.01) and rep["omega_cmd_p2p_rad_s"][1] == 0
    assert rep["roll_p2p_deg"][0] == pytest.approx(6.0, rel=0.01) and rep["roll_p2p_deg"][1] == 0
    assert rep["last_obstacle_passed_s"] == pytest.approx(40.0, abs=dt)
    assert rep["recovered_s"] == pytest.approx(50.0, abs=dt)
    assert rep["formation_error_at_m"] == {"45": pytest.approx(10.0), "60": pytest.approx(1.0)}


def test_obstacle_on_the_slot_track_is_bypassed_on_one_side() -> None:
    """Flying at an obstacle dead ahead the law turns right (deterministic side) to the edge of its cone; an
    obstacle off to the left is passed on its right; none in range changes nothing."""
    from controller.neighbours import Obstacles

    d = np.zeros((1, 2))
    est = leader(1, course=0.0)
    est = dataclasses.replace(est, position_m=np.array([[1000.0, 0.0]]))
    pos, v, crs = np.array([[1000.0, 0.0]]), np.array([V0]), np.zeros(1)
    ahead = Obstacles(np.array([[1100.0, 0.0]]), np.array([35.0]))
    out = lookahead_step(pos, v, crs, d, est, np.zeros(1), PARAMS, ahead)
    half = math.asin((35.0 + PARAMS.bypass_margin_m) / 100.0)
    assert out.u_nom[0, 1] == pytest.approx(PARAMS.k_course_1_s * half)
    left = Obstacles(np.array([[1100.0, -10.0]]), np.array([35.0]))
    assert lookahead_step(pos, v, crs, d, est, np.zeros(1), PARAMS, left).u_nom[0, 1] > 0
    right = Obstacles(np.array([[1100.0, 10.0]]), np.array([35.0]))
    assert lookahead_step(pos, v, crs, d, est, np.zeros(1), PARAMS, right).u_nom[0, 1] < 0
    far = Obstacles(np.array([[1400.0, 0.0]]), np.array([35.0]))
    free = lookahead_step(pos, v, crs, d, est, np.zeros(1), PARAMS, None).u_nom
    assert np.array_equal(lookahead_step(pos, v, crs, d, est, np.zeros(1), PARAMS, far).u_nom, free)
    assert np.array_equal(free, np.zeros((1, 2)))



def _sensed(position: list[tuple[float, float]], course: float = 0.0) -> SensedUavs:
    """One agent's sensed UAVs at ``position`` [m], all flying at V0 on ``course`` [rad]."""
    k = len(position)
    return SensedUavs(np.array([position], dtype=float), np.full((1, k), V0), np.full((1, k), course),
                      np.ones((1, k), dtype=bool), np.arange(k)[None])


def test_obstacle_dead_ahead_is_passed_on_the_side_clear_of_the_sensed_uavs() -> None:
    """Dead ahead, the bypass takes the side whose leg keeps farther from the sensed UAVs: a neighbour abeam on the
    left sends the UAV right, one abeam on the right sends it left; jsbsim_5uav's follower 5 on the north-east leg
    (follower 1 abeam on the left, follower 2 on the same track 85 m ahead) goes right, its leader 2 (follower 4
    abeam on the right, follower 1 85 m behind on the left) goes left.  Beyond the dead-ahead band the own course
    decides as before, whatever the neighbours."""
    from controller.formation_law import DEAD_AHEAD_RAD
    from controller.neighbours import Obstacles

    d = np.zeros((1, 2))
    est = dataclasses.replace(leader(1, course=0.0), position_m=np.array([[1000.0, 0.0]]))
    pos, v, crs = np.array([[1000.0, 0.0]]), np.array([V0]), np.zeros(1)
    ahead = Obstacles(np.array([[1150.0, 0.0]]), np.array([35.0]))

    def omega(obst: Obstacles, sensed: SensedUavs | None) -> float:
        return float(lookahead_step(pos, v, crs, d, est, np.zeros(1), PARAMS, obst, sensed).u_nom[0, 1])

    assert omega(ahead, None) > 0  # none sensed: the right, as before
    assert omega(ahead, _sensed([(1000.0, -85.0)])) > 0
    assert omega(ahead, _sensed([(1000.0, 85.0)])) < 0
    assert omega(ahead, _sensed([(1000.0, -85.0), (1085.0, 0.0)])) > 0  # follower 5
    assert omega(ahead, _sensed([(1000.0, 85.0), (915.0, -85.0)])) < 0  # follower 2
    # the obstacle a little left of the own course, beyond the band: the lean says the right, a neighbour there
    # does not change it
    beside = Obstacles(np.array([[1150.0, -150.0 * math.tan(3.0 * DEAD_AHEAD_RAD)]]), np.array([35.0]))
    assert omega(beside, _sensed([(1000.0, 85.0)])) > 0
    assert omega(beside, None) == omega(beside, _sensed([(1000.0, 85.0)]))


def test_no_speed_up_into_the_turn_round_an_obstacle() -> None:
    """Off the leader's course the law speeds up by 1/cos(psi) to keep its along-track progress, but not while it
    bypasses an obstacle: there the desired speed is the leader's."""
    from controller.neighbours import Obstacles

    d, psi = np.zeros((1, 2)), 0.8
    est = leader(1, course=0.0)
    pos, v, crs = np.zeros((1, 2)), np.array([V0]), np.array([psi])
    free = lookahead_step(pos, v, crs, d, est, np.zeros(1), PARAMS).u_nom[0, 0]
    assert free == pytest.approx(PARAMS.k_speed_1_s * (PARAMS.v_high_m_s - V0))  # 1/cos(0.8): clipped at v_high
    ahead = Obstacles(np.array([[100.0 * math.cos(psi), 100.0 * math.sin(psi)]]), np.array([35.0]))
    bypass = lookahead_step(pos, v, crs, d, est, np.zeros(1), PARAMS, ahead).u_nom[0, 0]
    assert bypass == pytest.approx(PARAMS.k_along_1_s * (V0 - V0 * math.cos(psi)))  # v_d = v0: only g' e_al'
