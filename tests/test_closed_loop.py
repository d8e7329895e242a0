"""Closed loop on the paper scenario: safety, bounds, formation, observer, determinism."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from controller.neighbours import sense_uavs
from sitl.builders import build_controller
from sitl.metrics import summarize
from sitl.run import run_scenario
from sitl.safety import obstacle_clearance, pairwise_separation

OBSERVER_DEADLINE_S = 5.0
FORMATION_TOL_M = 0.1
#: Relative round-off allowed when a row is re-checked at a logged command (the QP's own FEAS_TOL is 1e-9).
ROW_TOL = 1e-7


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


def test_observer_settles_within_5_s_of_every_leader_manoeuvre(paper_scenario, paper_run):
    """After the start and after every change of the leader's input (its segments), every follower's position,
    speed and course errors fall below the tolerance within 5 s and stay below it until the next change.

    The leader's turns do raise the errors again (to about 0.03 rad in course): the paper's "converges within
    about 5 seconds" holds per manoeuvre, not once for the whole run.
    """
    graph = paper_scenario.comm_graph()
    assert np.any(graph.leader_gain == 0), "the scenario must have followers that do not hear the leader"
    tol = paper_scenario.observer.converged_tol
    t = paper_run.time_s[:-1]
    errs = np.stack([paper_run.obs_err_pos_m, paper_run.obs_err_speed_m_s, paper_run.obs_err_course_rad], -1)
    below = np.all(errs.reshape(t.size, -1) < tol, axis=1)
    starts = np.concatenate([[0.0], np.cumsum([seg.duration_s for seg in paper_scenario.leader.segments])])
    for lo, hi in itertools.pairwise(starts):
        settled = (t >= lo + OBSERVER_DEADLINE_S) & (t < hi)
        assert settled.any() and below[settled].all(), f"segment {lo:.2f}-{hi:.2f} s: errors above {tol}"
    # the errors really were large at the start (the estimate starts at the follower's own state), and the
    # turns raise them again: the check above is not vacuous
    assert errs[0, :, 0].max() > 0.5
    assert not below[(t >= starts[1]) & (t < starts[2])].all()


def _polygon_nonempty(g: np.ndarray, h: np.ndarray, tol: float) -> bool:
    """Whether {u : g u <= h} (g (M, 2), h (M,), bounded by a box among its rows) has a point: a bounded
    non-empty polygon has a vertex, and every vertex is the meeting point of two of its lines."""
    for a, b in zip(*np.triu_indices(len(h), 1), strict=True):
        det = g[a, 0] * g[b, 1] - g[a, 1] * g[b, 0]
        if abs(det) < 1e-12:
            continue
        u = np.array([h[a] * g[b, 1] - h[b] * g[a, 1], g[a, 0] * h[b] - g[b, 0] * h[a]]) / det
        if np.all(g @ u <= h + tol * (1.0 + np.abs(h))):
            return True
    return False


def test_commands_meet_the_rows_and_every_relaxation_is_counted(paper_scenario, paper_run):
    """Rebuilt from the logged states, the rows hold at every command the QP reports feasible; every agent-tick
    it reports relaxed has rows that no input inside the box meets; the summary counts exactly those."""
    s = paper_scenario
    ctrl = build_controller(s)
    obst = s.obstacles()
    b = s.bounds
    box_g = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    box_h = np.array([b.a_max_m_s2, b.a_max_m_s2, b.omega_max_rad_s, b.omega_max_rad_s])
    k_ticks = paper_run.ticks_done
    binding = 0
    for k in range(k_ticks):
        pos, spd, crs = paper_run.position_m[k], paper_run.speed_m_s[k], paper_run.course_rad[k]
        rows = ctrl.rows(pos, spd, crs, sense_uavs(pos, spd, crs, s.safety.sensing_radius_m), obst)
        u = np.column_stack([paper_run.a_cmd[k], paper_run.omega_cmd[k]])
        lhs = np.einsum("nkd,nd->nk", rows.collision_e, u)
        ok = ~paper_run.infeasible[k]
        tol = ROW_TOL * (1.0 + np.abs(rows.collision_c))
        assert np.all((lhs <= rows.collision_c + tol)[ok]), f"tick {k}: a row is broken at a feasible command"
        assert np.all((rows.speed_e[:, 0] * u[:, 0] <= rows.speed_c + ROW_TOL * (1 + np.abs(rows.speed_c)))[ok])
        binding += int(np.sum(np.any(lhs >= rows.collision_c - 1e-6, axis=1) & ok))
        for i in np.flatnonzero(~ok):
            g = np.vstack([rows.collision_e[i], rows.speed_e[i][None], box_g])
            h = np.concatenate([rows.collision_c[i], [rows.speed_c[i]], box_h])
            assert not _polygon_nonempty(g, h, ROW_TOL), f"tick {k}, uav {i}: counted as relaxed, yet feasible"
    assert np.all(np.abs(paper_run.a_cmd) <= b.a_max_m_s2) and np.all(np.abs(paper_run.omega_cmd) <= b.omega_max_rad_s)
    assert binding > 0, "no row ever bound the command: the check above would hold for any law"
    summary = summarize(s, paper_run)
    assert summary["qp_infeasible_count"] == int(paper_run.infeasible.sum())
    assert summary["agent_ticks"] == paper_run.infeasible.size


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
