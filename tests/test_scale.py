"""Large swarms: the grid neighbour search equals the all-pairs one, large scenarios stay safe, and their safety
traces and run logs are those of the direct computation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import SCENARIOS

import controller.neighbours as nb
from sitl.metrics import summarize
from sitl.run import RunLog, run_scenario
from sitl.safety import (
    TREE_MIN_OBSTACLES,
    obstacle_clearance,
    obstacle_trace,
    pairwise_separation,
    separation_events,
    separation_stats,
)
from sitl.scenario import load_scenario


@pytest.mark.parametrize("n", [80, 400])
def test_grid_search_finds_the_same_neighbours_as_all_pairs(monkeypatch, n):
    rng = np.random.default_rng(n)
    pos = rng.uniform(0, np.sqrt(n) * 6.0, (n, 2))
    pos[3] = np.nan  # a UAV with no valid position is never sensed
    speed, course = rng.uniform(1, 3, n), rng.uniform(-3, 3, n)
    grid = nb.sense_uavs(pos, speed, course, 10.0)
    monkeypatch.setattr(nb, "GRID_MIN_UAVS", 10**9)
    brute = nb.sense_uavs(pos, speed, course, 10.0)
    assert grid.ids.shape == brute.ids.shape
    for a, b in zip(grid.ids, brute.ids, strict=True):
        assert set(a[a >= 0]) == set(b[b >= 0])
    assert 3 not in set(grid.ids[grid.ids >= 0].tolist())


def test_separation_stats_match_all_pairs():
    rng = np.random.default_rng(0)
    pos = np.cumsum(rng.normal(0, 0.3, (200, 30, 2)), axis=0) + rng.uniform(0, 25, (1, 30, 2))
    min_sep, episodes = separation_stats(pos, 2.0, 10.0)
    sep = pairwise_separation(pos)
    np.testing.assert_allclose(min_sep, sep.min(axis=1))
    bad = sep < 2.0
    assert episodes == int(bad[0].sum() + np.sum(bad[1:] & ~bad[:-1]))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["grid_100.toml", "grid_1000.toml"])
def test_large_scenarios_stay_safe(name):
    s = load_scenario(SCENARIOS / name)
    summary = summarize(s, run_scenario(s))
    assert summary["min_separation_m"] >= s.safety.d_s_m
    assert summary["min_obstacle_clearance_m"] >= 0.0
    assert summary["input_violations"] == 0 and summary["speed_violations"] == 0
    # the obstacles are met: some rows were active and some QPs relaxed
    assert summary["rows_active_s"] > 0


def test_a_sparse_swarm_finds_its_nearest_pair_beyond_the_probe_radius():
    """A grid 12 m apart has no pair within a 8 m probe: the search widens until it finds one (exact)."""
    rng = np.random.default_rng(3)
    grid = np.stack(np.meshgrid(np.arange(10), np.arange(10)), -1).reshape(-1, 2) * 12.0
    pos = grid[None] + rng.uniform(-0.5, 0.5, (4, 100, 2))
    min_sep, episodes = separation_events(pos, 2.0, 8.0)
    np.testing.assert_array_equal(min_sep, pairwise_separation(pos).min(axis=1))
    assert episodes == []


@pytest.mark.parametrize("radii", ["equal", "varied"])
def test_obstacle_trace_of_many_obstacles_takes_the_tree_and_gives_the_same_numbers(radii: str):
    """Above TREE_MIN_OBSTACLES the trace asks a k-d tree for each sample's nearest centres; nearest clearance and
    episodes are those of every obstacle's clearance (UAVs that cross safe radii, and ties between centres)."""
    rng = np.random.default_rng(5)
    m = 3 * TREE_MIN_OBSTACLES
    centres = rng.uniform(-30, 30, (m, 2))
    centres[1] = -centres[0]  # the origin is equally far from these two
    safe = np.full(m, 3.0) if radii == "equal" else rng.uniform(1.0, 6.0, m)
    pos = np.cumsum(rng.normal(0.0, 1.5, (200, 9, 2)), axis=0)
    pos[50, 0] = 0.0
    nearest, episodes = obstacle_trace(pos, centres, safe)
    full = obstacle_clearance(pos, centres, safe)
    np.testing.assert_array_equal(nearest, full.min(axis=2))
    bad = full < 0
    assert len(episodes) == bad[0].sum() + np.sum(bad[1:] & ~bad[:-1]) > 0
    for ep in episodes:
        assert bad[ep.start:ep.stop, ep.i, ep.j].all() and ep.min_m == full[ep.start:ep.stop, ep.i, ep.j].min()


def test_obstacle_episodes_match_a_sample_by_sample_count():
    rng = np.random.default_rng(4)
    pos = np.cumsum(rng.normal(0.0, 0.6, (300, 7, 2)), axis=0)
    centres, safe = rng.uniform(-8, 8, (5, 2)), rng.uniform(1.0, 4.0, 5)
    nearest, episodes = obstacle_trace(pos, centres, safe)
    full = obstacle_clearance(pos, centres, safe)
    np.testing.assert_array_equal(nearest, full.min(axis=2))
    bad = full < 0
    entries = bad[0].sum() + np.sum(bad[1:] & ~bad[:-1])
    assert len(episodes) == entries > 0
    for ep in episodes:
        assert bad[ep.start:ep.stop, ep.i, ep.j].all()
        assert ep.min_m == full[ep.start:ep.stop, ep.i, ep.j].min()
        assert ep.stop == pos.shape[0] or not bad[ep.stop, ep.i, ep.j]


def test_a_bulk_runlog_stores_float_noise_deflates_the_rest_and_reads_back(tmp_path: Path) -> None:
    import zipfile

    from sitl.runfile import RunContext, load_run_npz, save_run_npz

    s = load_scenario(SCENARIOS / "grid_100.toml")
    rng = np.random.default_rng(6)
    log = RunLog.allocate(1000, len(s.uav))  # course: 400 kB of float32, more than the probe
    log.ticks_done = 1000
    log.position_m[:] = rng.normal(0.0, 500.0, log.position_m.shape)  # exact and incompressible
    log.course_rad[:] = rng.uniform(-np.pi, np.pi, log.course_rad.shape)  # float32 noise
    path = save_run_npz(tmp_path / "runlog.npz", RunContext.from_scenario(s), log)
    with zipfile.ZipFile(path) as z:
        kinds = {i.filename: i.compress_type for i in z.infolist()}
    assert kinds["position_m.npy"] == kinds["course_rad.npy"] == zipfile.ZIP_STORED
    assert kinds["slack.npy"] == kinds["speed_m_s.npy"] == zipfile.ZIP_DEFLATED  # zeros
    _, back = load_run_npz(path)
    np.testing.assert_array_equal(back.position_m, log.position_m)
    np.testing.assert_array_equal(back.course_rad, log.course_rad.astype(np.float32))
    np.testing.assert_array_equal(back.slack, log.slack)
