"""Scenario generators for large formations, built on a template scenario file.

``grid_formation`` keeps the template's bounds, gains, leader and disturbance and replaces the followers by an
``n``-UAV grid behind the leader (rows of ``columns``), a chain-and-rows graph in which only follower 1 hears the
leader, and optionally obstacles ahead of the formation, each in line with a follower's slot.  The result is a
plain dict that :func:`sitl.schema.load_table` and :func:`sitl.scenario.validate` accept like a file.
"""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from sitl.scenario import Scenario, scenario_from_table


def grid_formation(
    template: Path | str,
    n: int,
    columns: int,
    spacing_m: float,
    jitter_m: float = 0.0,
    n_obstacles: int = 0,
    seed: int = 0,
    straight: bool = True,
    duration_s: float | None = None,
) -> dict[str, Any]:
    """A template scenario with ``n`` followers on a grid of ``columns`` per row, ``spacing_m`` apart.

    With ``straight`` the leader flies straight at its start speed for the whole run, so the obstacles lie on
    the followers' tracks; ``duration_s`` replaces the template's run length (obstacles are placed for it)."""
    data = tomllib.loads(Path(template).read_text(encoding="utf-8"))
    if duration_s is not None:
        data["duration_s"] = float(duration_s)
    out = copy.deepcopy(data)
    if straight:
        out["leader"]["segments"] = [{"duration_s": float(data["duration_s"])}]
    rng = np.random.default_rng(seed)
    lead = data["leader"]
    course = math.radians(lead.get("course_deg", 0.0))
    fwd = np.array([math.cos(course), math.sin(course)])
    right = np.array([-fwd[1], fwd[0]])
    start = np.array(lead["start_ned_m"], dtype=float)
    uavs = []
    for k in range(n):
        row, col = divmod(k, columns)
        slot = -(row + 1) * spacing_m * fwd + (col - (columns - 1) / 2) * spacing_m * right
        pos = start + slot + rng.uniform(-jitter_m, jitter_m, 2)
        uavs.append({
            "id": k + 1,
            "slot_ned_m": [float(slot[0]), float(slot[1])],
            "start_ned_m": [float(pos[0]), float(pos[1])],
            "speed_m_s": float(lead["speed_m_s"]),
            "course_deg": float(lead.get("course_deg", 0.0)),
        })
    out["uav"] = uavs
    # follower 1 hears the leader; each row is a chain; each row's first UAV hears the one ahead of it
    edges = [[0, 1]]
    for k in range(1, n):
        row, col = divmod(k, columns)
        edges.append([k, k + 1] if col else [k - columns + 1, k + 1])
    out["graph"] = {"edges": edges, "undirected": True}
    duration = float(data["duration_s"])
    obstacles = []
    radius = float(data["obstacle"][0]["radius_m"]) if data.get("obstacle") else spacing_m / 3
    for _ in range(n_obstacles):
        # ahead of the leader's start, in line with a random follower's slot (on its track, not on its start)
        lateral = float(np.dot(uavs[int(rng.integers(n))]["slot_ned_m"], right))
        along = rng.uniform(0.3, 0.6) * duration * float(lead["speed_m_s"])
        centre = start + along * fwd + lateral * right
        obstacles.append({"centre_ned_m": [float(centre[0]), float(centre[1])], "radius_m": radius})
    out["obstacle"] = obstacles
    out["name"] = f"{data['name']}_grid{n}"
    out["description"] = (
        f"{n} followers on a grid ({columns} per row, {spacing_m:g} m apart) behind a {'straight ' if straight else ''}"
        f"leader, {n_obstacles} obstacles ahead; built from {data['name']}"
    )
    return out


def scenario_from_dict(data: dict[str, Any]) -> Scenario:
    """Type-check and validate a scenario held in memory."""
    return scenario_from_table(data)
