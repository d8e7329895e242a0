"""Closed loop on the paper scenario: safety, bounds, formation, observer, determinism."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sitl.metrics import obstacle_clearance, pairwise_separation, summarize
from sitl.run import run_scenario

OBSERVER_DEADLINE_S = 5.0
FORMATION_TOL_M = 0.1


def test_paper_run_is_safe(paper_scenario, paper_run):
    sep = pairwise_separation(paper_run.position_m)
    obst = paper_scenario.obstacles()
    clear = obstacle_clearance(paper_run.position_m, obst.centre_m, obst.safe_radius_m)
    assert sep.min() >= paper_scenario.safety.d_s_m
    assert clear.min() >= 0.0
    # the obstacles are in the way: the formation has to bend around them (rows active, clearance small)
    assert clear.min() < 1.5
    summary = summarize(paper_scenario, paper_run)
    assert summary["collisions"] == 0
    assert summary["rows_active_s"] > 5.0


def test_paper_run_keeps_input_and_speed_bounds(paper_scenario, paper_run):
    b = paper_scenario.bounds
    assert np.all(np.abs(paper_run.a_cmd) <= b.a_max_m_s2)
    assert np.all(np.abs(paper_run.omega_cmd) <= b.omega_max_rad_s)
    after = paper_run.time_s >= paper_scenario.transient_s
    speed = paper_run.speed_m_s[after]
    assert speed.min() >= b.v_min_m_s and speed.max() <= b.v_max_m_s
    # the speed row is hard: the speed never leaves the bounds, not even in the transient
    assert paper_run.speed_m_s.min() >= b.v_min_m_s


def test_formation_converges_after_the_obstacles(paper_scenario, paper_run):
    err = np.hypot(*(paper_run.position_m - paper_run.slot_m).transpose(2, 0, 1))
    last = paper_run.time_s >= paper_run.time_s[-1] - 5.0
    assert err[last].mean() < FORMATION_TOL_M
    # and it was not converged all along: the start and the obstacles displace the UAVs
    assert err.max() > 1.0


def test_observer_converges_within_5_s_for_every_follower(paper_scenario, paper_run):
    graph = paper_scenario.comm_graph()
    assert np.any(graph.leader_gain == 0), "the scenario must have followers that do not hear the leader"
    t = paper_run.time_s[:-1]
    errs = np.stack([paper_run.obs_err_pos_m, paper_run.obs_err_speed_m_s, paper_run.obs_err_course_rad], -1)
    k = int(np.argmax(t >= OBSERVER_DEADLINE_S))
    assert np.all(errs[k] < 1e-2), f"errors at {OBSERVER_DEADLINE_S} s: {errs[k]}"
    # the errors really were large at the start (the estimate starts at the follower's own state)
    assert errs[0, :, 0].max() > 0.5


def test_infeasible_qps_are_counted_per_agent_tick(paper_scenario, paper_run):
    summary = summarize(paper_scenario, paper_run)
    assert summary["qp_infeasible_count"] == int(paper_run.infeasible.sum())
    assert summary["agent_ticks"] == paper_run.infeasible.size
    assert np.all(np.isfinite(paper_run.a_cmd)) and np.all(np.isfinite(paper_run.omega_cmd))


def test_same_seed_same_trajectory(paper_scenario, paper_run):
    again = run_scenario(paper_scenario)
    np.testing.assert_array_equal(again.position_m, paper_run.position_m)
    np.testing.assert_array_equal(again.a_cmd, paper_run.a_cmd)


@pytest.mark.parametrize("model", ["random", "none"])
def test_other_disturbances_stay_safe(paper_scenario, model):
    s = dataclasses.replace(
        paper_scenario, duration_s=60.0, disturbance=dataclasses.replace(paper_scenario.disturbance, model=model)
    )
    log = run_scenario(s)
    summary = summarize(s, log)
    assert summary["min_separation_m"] >= s.safety.d_s_m
    assert summary["min_obstacle_clearance_m"] >= 0.0
    assert summary["input_violations"] == 0 and summary["speed_violations"] == 0


def test_random_disturbance_depends_on_the_seed(paper_scenario):
    runs = []
    for seed in (1, 2, 2):
        s = dataclasses.replace(
            paper_scenario, seed=seed, duration_s=10.0,
            disturbance=dataclasses.replace(paper_scenario.disturbance, model="random"),
        )
        runs.append(run_scenario(s).position_m)
    assert not np.array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[1], runs[2])
