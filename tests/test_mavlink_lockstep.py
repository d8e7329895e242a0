"""Lockstep over MAVLink: repeatable bit for bit, the same under any process grouping, both command profiles."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _mavlink_util import SCENARIO, free_bases, load_parts, port_sets, run_sitl

pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]

#: Sim time of each test run [s]: long enough for the observer to converge (6 s) is not needed here.
SHORT_S = 3.0


def _fly(out: Path, *extra: str) -> dict:
    plant_base, swarm_base = free_bases()
    proc = run_sitl("run", str(SCENARIO), "--out", str(out), "--quiet", "--no-record",
                    "--set", f"duration_s={SHORT_S}", *port_sets(plant_base, swarm_base), *extra)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] and summary["transport"] == "mavlink"
    return summary


def _trajectory(out: Path) -> tuple[np.ndarray, np.ndarray]:
    """Positions (T+1, N, 2) from the plant parts and commands (T, N, 2) from the agent parts, by UAV id."""
    parts = load_parts(out)
    pos = np.concatenate([p["position_m"] for k, p in parts.items() if k.startswith("plant")], axis=1)
    u = np.concatenate([np.stack([p["a_cmd"], p["omega_cmd"]], -1) for k, p in parts.items()
                        if k.startswith("agent")], axis=1)
    return pos, u


def test_same_seed_same_trajectory_bit_for_bit_whatever_the_grouping(tmp_path: Path) -> None:
    _fly(tmp_path / "a")
    _fly(tmp_path / "b", "--set", "mavlink.busy_wait_s=0")  # waits that sleep at once instead of polling
    _fly(tmp_path / "c", "--plants-per-process", "2", "--agents-per-process", "3")
    pos_a, u_a = _trajectory(tmp_path / "a")
    for other in ("b", "c"):
        pos, u = _trajectory(tmp_path / other)
        assert np.array_equal(pos, pos_a), other
        assert np.array_equal(u, u_a), other
    assert np.ptp(pos_a[:, :, 0]) > 50.0  # it did fly


def test_another_seed_changes_the_swarm_link_losses(tmp_path: Path) -> None:
    s1 = _fly(tmp_path / "a")
    s2 = _fly(tmp_path / "b", "--set", "seed=2")
    assert s1["swarm_lost_by_model"] > 0 and s1["swarm_lost_by_model"] != s2["swarm_lost_by_model"]


@pytest.mark.parametrize("profile", ["native", "guided"])
def test_the_agent_flies_the_plant_through_each_command_profile(tmp_path: Path, profile: str) -> None:
    summary = _fly(tmp_path / profile, "--set", f'mavlink.command_profile="{profile}"')
    ticks = round(SHORT_S / 0.02)
    assert summary["refused_commands"] == 0 and summary["stale_setpoints"] == 0
    assert summary["acks_accepted"] == (5 * ticks if profile == "guided" else 0)
    assert summary["acks_refused"] == 0
    _, u = _trajectory(tmp_path / profile)
    parts = load_parts(tmp_path / profile)
    applied = np.concatenate([np.stack([p["extra__a_applied"], p["extra__omega_applied"]], -1) for k, p in parts.items()
                              if k.startswith("plant")], axis=1)
    # what the plant applied is what the agent commanded, through either profile's mapping
    np.testing.assert_allclose(applied, u, atol=2e-5)
    assert summary["min_separation_m"] > summary["d_s_m"]
    assert np.abs(u[..., 1]).max() > 0.05  # the controller did turn the aircraft
