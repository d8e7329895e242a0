"""Events found in a run's arrays, for the recording's ``/events`` log: QP-infeasible episodes, non-finite inputs,
separation, obstacle and speed violations (an episode per UAV or pair), and the run's start and end."""

from __future__ import annotations

import numpy as np

from sitl.runfile import RunContext
from sitl.runlog import Event, RunLog
from sitl.safety import safety_trace


def flag_episodes(flags: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the runs of True in a 1-D bool array."""
    padded = np.concatenate([[False], flags.astype(bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def run_events(ctx: RunContext, log: RunLog, t: np.ndarray, pos: np.ndarray) -> list[Event]:
    """Events found in the arrays: (t_s, level, text) for QP infeasibility, non-finite inputs, safety and speed
    violations (episodes per UAV or pair), and the end of the run."""
    k = log.ticks_done
    ids = ctx.uav_ids
    out: list[Event] = [(float(t[0]), "INFO", f"run start: {ctx.scenario}, {ctx.method}, "
                                          f"{ctx.plant}, {len(ids)} UAVs")]
    for i, uid in enumerate(ids):
        for a, b in flag_episodes(log.infeasible[:k, i]):
            out.append((float(t[a]), "WARN", f"uav {uid}: QP infeasible for {b - a} tick(s), collision rows relaxed, "
                        f"max slack {float(log.slack[a:b, i].max()):.3g}"))
        for a, b in flag_episodes(log.nonfinite_input[:k, i]):
            out.append((float(t[a]), "ERROR", f"uav {uid}: non-finite controller input for {b - a} tick(s)"))
        speed = log.speed_m_s[: k + 1, i]
        bad = ((speed < ctx.v_min_m_s) | (speed > ctx.v_max_m_s)) & (t >= ctx.transient_s)
        for a, b in flag_episodes(bad):
            out.append((float(t[a]), "WARN", f"uav {uid}: speed outside [{ctx.v_min_m_s}, {ctx.v_max_m_s}] m/s "
                        f"for {b - a} sample(s)"))
    safety = safety_trace(log, ctx.d_s_m, ctx.obstacle_centre_m, ctx.obstacle_safe_radius_m)
    for ep in safety.pair_episodes:
        out.append((float(t[ep.start]), "ERROR", f"uav {ids[ep.i]} - uav {ids[ep.j]}: separation "
                    f"{ep.min_m:.3f} m < D_s {ctx.d_s_m} m"))
    for ob in safety.obstacle_episodes:
        out.append((float(t[ob.start]), "ERROR", f"uav {ids[ob.i]}: inside obstacle {ob.j}'s safe radius "
                    f"(clearance {ob.min_m:.3f} m)"))
    total = ctx.n_ticks or log.infeasible.shape[0]  # a truncated log has lost the planned length
    end = "run completed" if k == total else f"run interrupted after {k} of {total} ticks"
    out.append((float(t[-1]), "INFO", f"{end} (sim time {float(t[-1]):.2f} s)"))
    return out


def flagged_uavs(ctx: RunContext, log: RunLog) -> list[int]:
    """0-based UAVs an event names: in a pair closer than D_s or inside a safe radius, with an infeasible QP, a
    non-finite input, or a speed outside its bounds after the transient."""
    k = log.ticks_done
    safety = safety_trace(log, ctx.d_s_m, ctx.obstacle_centre_m, ctx.obstacle_safe_radius_m)
    out = {i for ep in safety.pair_episodes for i in (ep.i, ep.j)} | {ob.i for ob in safety.obstacle_episodes}
    speed = log.speed_m_s[: k + 1]
    late = log.time_s[: k + 1] >= ctx.transient_s
    bad_speed = ((speed < ctx.v_min_m_s) | (speed > ctx.v_max_m_s)) & late[:, None]
    out |= set(np.flatnonzero(log.infeasible[:k].any(axis=0) | log.nonfinite_input[:k].any(axis=0)
                              | bad_speed.any(axis=0)).tolist())
    return sorted(out)
