"""The parts of a MAVLink run merged into one :class:`~sitl.runlog.RunLog`, and the summary fields only such a run
has (link counters, link events, the measured disturbance against the assumed bounds).

A merged log holds the ticks that every part flew, and no more: a process that stopped early (interrupted,
killed) cuts the log at its last written tick; a missing plant part leaves no state row at all
(``states_missing``), a missing agent part no tick.  Nothing that was not flown is filled in.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from bridge.commands import FAILSAFE
from sitl.leader import LeaderTrajectory
from sitl.parts import EXTRA_PREFIX, read_part
from sitl.ports import groups
from sitl.runlog import BATCH_FIELDS, Event, RunLog
from sitl.scenario import Scenario

log = logging.getLogger(__name__)

#: Percentile of |v' - a_cmd| and |course' - omega_cmd| reported against the assumed bounds (as in the bench).
DISTURBANCE_PERCENTILE = 99.0


def expected_parts(s: Scenario) -> tuple[set[str], set[str]]:
    """File names of the plant parts and of the agent parts a run of ``s`` leaves."""
    m = s.mavlink
    return ({f"plant_{g[0]}.npz" for g in groups(s.n_uav, m.plants_per_process)},
            {f"agent_{g[0]}.npz" for g in groups(s.n_uav, m.agents_per_process)})


def merge_parts(s: Scenario, parts: Path, wall_time_s: float) -> RunLog:
    """One RunLog from the plant and agent parts in ``parts`` (up to the last tick all of them flew)."""
    n, n_ticks = s.n_uav, s.n_ticks
    out = RunLog.allocate(n_ticks, n)
    named = out.arrays()
    done = n_ticks
    present = {p.name for p in parts.glob("*.npz")}
    for path in sorted(parts.glob("*.npz")):
        part = read_part(path)
        col = part["uav_ids"].astype(int) - 1
        done = min(done, int(part["ticks_done"]))
        for name, value in part.items():
            if name.startswith(EXTRA_PREFIX):
                extra = name[len(EXTRA_PREFIX):]
                if extra not in out.extras:
                    fill = False if value.dtype == bool else np.nan
                    out.extras[extra] = np.full((value.shape[0], n), fill, dtype=value.dtype)
                out.extras[extra][:, col] = value
            elif name in named and value.ndim > 0:
                if name in BATCH_FIELDS:
                    named[name] += value  # the batch times of all agent processes add up
                elif name == "time_s":
                    named[name][:] = value
                else:
                    named[name][:, col] = value
    plants, agents = expected_parts(s)
    missing = sorted((plants | agents) - present)
    if missing:
        log.info("parts missing (a process stopped before it wrote any): %s", missing)
    done = 0 if missing else done
    leader = LeaderTrajectory(s.leader, s.duration_s, s.control_dt_s)
    slot = -s.offsets_d_m()
    for k in range(n_ticks + 1):
        out.leader[k] = leader.state_at_index(k)
        out.slot_m[k] = out.leader[k, None, :2] + slot
    out.time_s[:] = np.arange(n_ticks + 1) * s.control_dt_s
    out.ticks_done, out.states_missing, out.wall_time_s = done, bool(plants - present), wall_time_s
    out.events = [(t, "WARN" if kind == FAILSAFE else "INFO", f"uav {uid}: {text}")
                  for t, uid, kind, text in link_events(parts)]
    return out.truncated() if done < n_ticks else out


def link_events(parts: Path) -> list[tuple[float, int, str, str]]:
    """(sim time [s], UAV id, kind, text) of every process's events, by time: the plants' (failsafe, link
    regained, hand-overs, modes, parameters, mission) and the agents' (a UAV's cooperative flag on the swarm link)."""
    rows = []
    for path in sorted(parts.glob("*.npz")):
        part = read_part(path)
        if "event_t_s" in part:
            rows += [(float(t), int(u), str(k), str(x)) for t, u, k, x in zip(
                part["event_t_s"], part["event_uav"], part["event_kind"], part["event_text"], strict=True)]
    return sorted(rows)


def mavlink_report(s: Scenario, parts: Path) -> dict[str, Any]:
    """Link counters of a MAVLink run, for summary.json."""
    m = s.mavlink
    out: dict[str, Any] = {
        "transport": "mavlink", "clock": m.clock, "command_profile": m.command_profile,
        "plant_processes": len(groups(s.n_uav, m.plants_per_process)),
        "agent_processes": len(groups(s.n_uav, m.agents_per_process)),
        "swarm_delay_ticks": s.swarm_link.delay_ticks, "swarm_loss_prob": s.swarm_link.loss_prob,
        "plant_base_port": m.plant_base_port, "swarm_base_port": m.swarm_base_port,
    }
    totals: dict[str, Any] = {"refused_commands": 0, "stale_setpoints": 0, "future_setpoints": 0,
                              "swarm_lost_by_model": 0, "acks_refused": 0, "acks_accepted": 0}
    rejected: dict[str, int] = {}
    for path in sorted(parts.glob("*.npz")):
        part = read_part(path)
        if "rejected_reasons" in part:
            for r, n in zip(part["rejected_reasons"], part["rejected_counts"].sum(axis=0), strict=True):
                rejected[str(r)] = rejected.get(str(r), 0) + int(n)
        if "loop_wall_s" in part:
            totals["loop_wall_s"] = max(totals.get("loop_wall_s", 0.0), float(part["loop_wall_s"]))
        if "rejected_commands" in part:
            totals["refused_commands"] += int(part["rejected_commands"].sum())
            totals["stale_setpoints"] += int(part["stale_setpoints"].sum())
            totals["future_setpoints"] += int(part["future_setpoints"].sum())
        if "swarm_lost_by_model" in part:
            totals["swarm_lost_by_model"] += int(part["swarm_lost_by_model"])
            totals["acks_accepted"] += int(part["acks_accepted"].sum())
            totals["acks_refused"] += int(part["acks_refused"].sum())
    loop = totals.get("loop_wall_s", 0.0)
    totals["loop_real_time_factor"] = s.duration_s / loop if loop > 0 else None
    totals["signing"] = "off" if m.signing == "off" else ("operator key" if m.signing_key_file else "run key")
    plants, agents = expected_parts(s)
    totals["missing_parts"] = sorted((plants | agents) - {p.name for p in parts.glob("*.npz")})
    totals["rejected_packets"] = dict(sorted(rejected.items()))
    totals["rejected_packets_total"] = sum(rejected.values())
    events = link_events(parts)
    totals["failsafe_events"] = sum(1 for e in events if e[2] == FAILSAFE)
    totals["link_events"] = [{"t_s": t, "uav": u, "kind": k, "text": x} for t, u, k, x in events]
    return out | totals


def disturbance_report(s: Scenario, log_: RunLog) -> dict[str, Any]:
    """p99 of the measured disturbance against the bounds the controller assumed, said plainly."""
    k = log_.ticks_done
    da = np.abs(log_.disturbance_a[:k])
    dw = np.abs(log_.disturbance_omega[:k])
    da, dw = da[np.isfinite(da)], dw[np.isfinite(dw)]
    db = s.disturbance_bounds
    if da.size == 0:
        return {"disturbance_a_p99": None, "disturbance_omega_p99": None}
    pa = float(np.percentile(da, DISTURBANCE_PERCENTILE))
    pw = float(np.percentile(dw, DISTURBANCE_PERCENTILE))
    over = [f"{name} p99 {p:.3f} exceeds the assumed {bound}" for name, p, bound in (
        ("da", pa, db.da_max_m_s2), ("dw", pw, db.dw_max_rad_s)) if p > bound]
    note = ("measured disturbance p99 within the bounds the controller assumed" if not over
            else "EXCEEDED: " + "; ".join(over) + " (the robust rows' guarantee does not cover these samples)")
    return {
        "disturbance_a_p99": pa, "disturbance_omega_p99": pw,
        "disturbance_a_max": float(da.max()), "disturbance_omega_max": float(dw.max()),
        "disturbance_a_frac_over_bound": float(np.mean(da > db.da_max_m_s2)),
        "disturbance_omega_frac_over_bound": float(np.mean(dw > db.dw_max_rad_s)),
        "disturbance_within_bounds": not over,
        "disturbance_note": note,
    }


def death_event(t_s: float, name: str, how: str) -> Event:
    """The event of a process that died mid-run."""
    return (t_s, "ERROR", f"{name} stopped with {how}; the run was cut at the last tick every process wrote")
