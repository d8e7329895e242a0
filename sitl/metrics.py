"""Metrics of a run and the ``summary.json`` that other tools read (DESIGN section 5)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from sitl.builders import hocbf_params, input_model_params
from sitl.outputs import write_text_atomic
from sitl.run import RunLog
from sitl.runlog import WIND_EXTRAS
from sitl.safety import safety_trace
from sitl.scenario import Scenario
from sitl.tables import DOB_METHOD

#: Tolerance of the bound checks (numerical round-off, not a margin).
BOUND_TOL = 1e-9
#: Tolerance of the check of an air-relative command against its box [m/s^2]: the agent took the command through
#: the air at the state of its telemetry (float32 over MAVLink), the summary at the plant's float64 state; the two
#: differ by up to 1e-7 m/s^2 (jsbsim_5uav_tight_weather).
AIR_BOUND_TOL = 1e-6
#: Window over which the formation error is averaged at the end of a run [s].
FORMATION_WINDOW_S = 5.0


def first_below(t_s: np.ndarray, err: np.ndarray, tol: float) -> float | None:
    """First time at which every column of err (T, ...) is below tol; None if never."""
    ok = np.all(err.reshape(err.shape[0], -1) < tol, axis=1)
    return float(t_s[np.argmax(ok)]) if ok.any() else None


def settled_time(t_s: np.ndarray, err: np.ndarray, tol: float) -> float | None:
    """Earliest time after which every column of err (T, ...) stays below tol; None if never."""
    ok = np.all(err.reshape(err.shape[0], -1) < tol, axis=1)
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t_s[0] if bad.size == 0 else t_s[bad[-1] + 1])


def _observer_fields(t_s: np.ndarray, obs_err: np.ndarray, tol: float) -> dict[str, Any]:
    """Convergence of the observer errors obs_err (T, N, 3): position, speed, course."""
    first = first_below(t_s, obs_err, tol) if t_s.size else None
    after = t_s >= first if first is not None else np.zeros(t_s.shape, dtype=bool)
    peak = obs_err[after].reshape(-1, 3).max(axis=0) if after.any() else np.full(3, np.nan)
    return {
        "observer_converged_s": first,
        "observer_settled_s": settled_time(t_s, obs_err, tol) if t_s.size else None,
        "observer_tol": tol,
        "observer_error_max_after_converged": {
            "position_m": _finite_or_none(float(peak[0])),
            "speed_m_s": _finite_or_none(float(peak[1])),
            "course_rad": _finite_or_none(float(peak[2])),
        },
    }


def _finite_or_none(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


#: Summary fields computed from flown samples: None in the summary of a run that flew none.
FLOWN_FIELDS = (
    "min_separation_m", "min_obstacle_clearance_m", "collisions", "max_abs_a_cmd", "max_abs_a_air_cmd",
    "max_abs_omega_cmd", "input_violations", "speed_min_m_s", "speed_max_m_s", "speed_violations",
    "final_formation_error_m", "mean_formation_error_last_5s_m", "observer_converged_s", "observer_settled_s",
    "qp_solve_us_p50", "qp_solve_us_p99", "qp_infeasible_count", "rows_active_fraction", "rows_active_s",
    "max_slack", "nonfinite_inputs", "real_time_factor", "wind_max_m_s",
)


def _unflown(s: Scenario, log: RunLog, method: str | None, plant: str | None) -> dict[str, Any]:
    """The summary of a run that has no flown sample: what it is, and None wherever a figure would stand."""
    return {
        "scenario": s.name, "method": method or s.method, "plant": plant or s.plant, "seed": s.seed,
        "completed": False, "flown_samples": 0, "n_uav": s.n_uav, "control_dt_s": s.control_dt_s,
        "sim_time_s": 0.0, "wall_time_s": float(log.wall_time_s), "d_s_m": s.safety.d_s_m,
        "a_max": s.bounds.a_max_m_s2, "omega_max": s.bounds.omega_max_rad_s, "agent_ticks": 0,
        **dict.fromkeys(FLOWN_FIELDS),
        "note": "no sample was flown (no plant reported a state): there is nothing to summarise",
    }


def _recorded_wind(log: RunLog, rows: int) -> np.ndarray | None:
    """The wind the plant recorded over state rows 0..rows-1, (rows, N, 2) [m/s, towards north and east]
    (:data:`~sitl.runlog.WIND_EXTRAS`); None where the plant has no air."""
    if not all(name in log.extras for name in WIND_EXTRAS):
        return None
    return np.stack([log.extras[name][:rows] for name in WIND_EXTRAS], axis=-1)


def _air_relative_a(s: Scenario, log: RunLog, k: int) -> np.ndarray | None:
    """Where the input box is on the acceleration through the air (``input_model.air_relative``), the commands'
    air-relative part at the state they were sent from, (k, N) [m/s^2]
    (``controller.disturbance_observer.AirCoupling``); None where the box is on the command itself."""
    model = input_model_params(s)
    if model is None or not model.air_relative:
        return None
    # the wind each command was sent in, as the controller took it; the steady wind where none was measured
    recorded = _recorded_wind(log, k) if model.measured_wind else None
    wind = None if recorded is None else model.agent_wind(recorded.reshape(-1, 2))
    coupling = model.coupling(log.speed_m_s[:k].ravel(), log.course_rad[:k].ravel(), wind)
    u = np.stack([log.a_cmd[:k].ravel(), log.omega_cmd[:k].ravel()], axis=1)
    return coupling.to_air(u)[:, 0].reshape(log.a_cmd[:k].shape)


def _wind_max(log: RunLog, k: int) -> float | None:
    """The strongest wind [m/s] any aircraft flew in over state rows 0..k (steady plus turbulence, the plant's
    :data:`~sitl.runlog.WIND_EXTRAS`); None where the plant has no air or recorded none."""
    wind = _recorded_wind(log, k + 1)
    if wind is None:
        return None
    magnitude = np.hypot(wind[..., 0], wind[..., 1])
    finite = magnitude[np.isfinite(magnitude)]
    return float(finite.max()) if finite.size else None


def summarize(s: Scenario, log: RunLog, method: str | None = None, plant: str | None = None) -> dict[str, Any]:
    """The summary dict of DESIGN section 5, plus a few fields this stack adds.  Only flown samples count: state
    rows 0..ticks_done and tick rows 0..ticks_done - 1; a log with no state row gives :func:`_unflown`."""
    if log.states_missing:
        return _unflown(s, log, method, plant)
    k = log.ticks_done
    pos = log.position_m[: k + 1]
    t = log.time_s[: k + 1]
    n = pos.shape[1]
    obst = s.obstacles()
    safety = safety_trace(log, s.safety.d_s_m, obst.centre_m, obst.safe_radius_m)
    sep, clear = safety.min_separation_m, safety.clearance_m
    a_cmd, w_cmd = log.a_cmd[:k], log.omega_cmd[:k]
    a_air = _air_relative_a(s, log, k)
    a_box, a_tol = (a_cmd, BOUND_TOL) if a_air is None else (a_air, AIR_BOUND_TOL)
    speed = log.speed_m_s[: k + 1]
    after = t >= s.transient_s
    lo, hi = s.bounds.v_min_m_s, s.bounds.v_max_m_s
    form_err = np.hypot(*(pos - log.slot_m[: k + 1]).transpose(2, 0, 1))
    window = t >= t[-1] - FORMATION_WINDOW_S
    obs_err = np.stack([log.obs_err_pos_m[:k], log.obs_err_speed_m_s[:k], log.obs_err_course_rad[:k]], axis=-1)
    qp_us = log.qp_time_s[:k] / max(n, 1) * 1e6
    rows_active = log.active_rows[:k] > 0
    summary: dict[str, Any] = {
        "scenario": s.name,
        "method": method or s.method,
        "plant": plant or s.plant,
        "seed": s.seed,
        "completed": k == s.n_ticks,
        "flown_samples": k + 1,
        "n_uav": n,
        "control_dt_s": s.control_dt_s,
        "sim_time_s": float(t[-1]),
        "wall_time_s": float(log.wall_time_s),
        "real_time_factor": _finite_or_none(float(t[-1]) / log.wall_time_s) if log.wall_time_s > 0 else None,
        "min_separation_m": _finite_or_none(float(sep.min())),
        "d_s_m": s.safety.d_s_m,
        "min_obstacle_clearance_m": _finite_or_none(float(clear.min())),
        "collisions": safety.collisions,
        "max_abs_a_cmd": float(np.max(np.abs(a_cmd))) if k else 0.0,
        "max_abs_omega_cmd": float(np.max(np.abs(w_cmd))) if k else 0.0,
        "a_max": s.bounds.a_max_m_s2,
        "omega_max": s.bounds.omega_max_rad_s,
        "max_abs_a_air_cmd": None if a_air is None else (float(np.max(np.abs(a_air))) if k else 0.0),
        "input_violations": int(
            np.sum(np.abs(a_box) > s.bounds.a_max_m_s2 + a_tol)
            + np.sum(np.abs(w_cmd) > s.bounds.omega_max_rad_s + BOUND_TOL)
        ),
        "speed_min_m_s": float(speed.min()),
        "speed_max_m_s": float(speed.max()),
        "speed_bounds_m_s": [lo, hi],
        "transient_s": s.transient_s,
        "speed_violations": int(np.sum((speed[after] < lo - BOUND_TOL) | (speed[after] > hi + BOUND_TOL))),
        "final_formation_error_m": float(form_err[-1].mean()),
        "mean_formation_error_last_5s_m": float(form_err[window].mean()),
        **_observer_fields(t[:k], obs_err, s.observer.converged_tol),
        "qp_solve_us_p50": float(np.percentile(qp_us, 50)) if k else 0.0,
        "qp_solve_us_p99": float(np.percentile(qp_us, 99)) if k else 0.0,
        "qp_infeasible_count": int(np.sum(log.infeasible[:k])),
        "agent_ticks": int(k * n),
        "rows_active_fraction": float(rows_active.mean()) if k else 0.0,
        "rows_active_s": float(np.any(rows_active, axis=1).sum() * s.control_dt_s),
        "max_slack": float(log.slack[:k].max()) if k else 0.0,
        "nonfinite_inputs": int(np.sum(log.nonfinite_input[:k])),
        "wind_max_m_s": _wind_max(log, k),
        "disturbance_bounds_assumed": {
            "da_max_m_s2": s.disturbance_bounds.da_max_m_s2,
            "dw_max_rad_s": s.disturbance_bounds.dw_max_rad_s,
        },
        **residual_report(s, log),
    }
    return summary


#: The residual assumption holds when at most this fraction of samples is over the assumed bound ...
RESIDUAL_OVER_FRACTION = 0.001
#: ... and none is over this multiple of it.
RESIDUAL_OVER_FACTOR = 1.5
#: Percentiles of |residual| reported (p99, p99.9).
RESIDUAL_PERCENTILES = (99.0, 99.9)


def _residual_stats(ax: np.ndarray, b: np.ndarray) -> list[dict[str, Any]]:
    """Statistics of each column of |x| (S, M) (S > 0 finite samples) against its bound (S, M); ``bound`` in a
    result is the tightest bound used (an observer's steady bound), ``bound_max`` the loosest (its start-up).
    Numpy's percentile along an axis sorts and interpolates each column as it does a 1-D array, so a column gives
    the same numbers in a batch as alone."""
    p99, p999 = np.percentile(ax, RESIDUAL_PERCENTILES, axis=0)
    positive = np.all(b > 0, axis=0)  # a zero bound (non-robust rows) has no ratio
    ratio = (ax / np.where(positive, b, 1.0)).max(axis=0)
    over = np.mean(ax > b + BOUND_TOL, axis=0)
    cols = zip(p99, p999, ax.max(axis=0), b.min(axis=0), b.max(axis=0), over, positive, ratio, strict=True)
    return [{"samples": int(ax.shape[0]), "p99": float(q99), "p99_9": float(q999), "max": float(top),
             "bound": float(b_lo), "bound_max": float(b_hi), "fraction_over": float(frac),
             "max_over_bound": float(r) if pos else None}
            for q99, q999, top, b_lo, b_hi, frac, pos, r in cols]


def _residual_channel(x: np.ndarray, bound: np.ndarray) -> dict[str, Any]:
    """:func:`_residual_stats` of |x| against ``bound`` (same shape, any) over the finite samples of x."""
    ok = np.isfinite(x)
    if not ok.any():
        return {"samples": 0}
    return _residual_stats(np.abs(x[ok])[:, None], bound[ok][:, None])[0]


def _residual_columns(x: np.ndarray, bound: np.ndarray) -> list[dict[str, Any]]:
    """:func:`_residual_channel` of each column of x (T, N) against bound (T, N): the columns without a
    non-finite sample in one batch, the others one by one."""
    whole = np.all(np.isfinite(x), axis=0) & (x.shape[0] > 0)
    out: list[dict[str, Any]] = [{} for _ in range(x.shape[1])]
    if whole.any():
        for i, stats in zip(np.flatnonzero(whole), _residual_stats(np.abs(x[:, whole]), bound[:, whole]),
                            strict=True):
            out[i] = stats
    for i in np.flatnonzero(~whole):
        out[i] = _residual_channel(x[:, i], bound[:, i])
    return out


def residual_report(s: Scenario, log: RunLog) -> dict[str, Any]:
    """The residual the method's rows assume bounded, measured per UAV against that bound.

    For the paper's methods the residual is the plant's tracking residual d = (v' - a_cmd, course' - omega_cmd)
    against ``[disturbance_bounds]``; for ``dob_hocbf`` it is the observer's estimation error e = d - d_hat against
    the error bound the rows used at each tick.  The assumption holds when at most RESIDUAL_OVER_FRACTION of the
    samples is over the bound and none over RESIDUAL_OVER_FACTOR times it; with no sample at all (nothing flown)
    ``residual_holds`` is None: there is nothing to say it holds on."""
    k = log.ticks_done
    d = np.stack([log.disturbance_a[:k], log.disturbance_omega[:k]], axis=-1)  # (T, N, 2)
    observer = s.method == DOB_METHOD and log.d_hat_a is not None and log.e_bound_a is not None
    if observer:
        d = d - np.stack([log.d_hat_a[:k], log.d_hat_omega[:k]], axis=-1)
        bound = np.stack([log.e_bound_a[:k], log.e_bound_omega[:k]], axis=-1)
    else:  # the non-robust rows assume no residual at all
        hp = hocbf_params(s, robust=s.method != "hocbf_nonrobust")
        bound = np.broadcast_to(np.array([hp.da_max_m_s2, hp.dw_max_rad_s]), d.shape)
    names = ("a_m_s2", "omega_rad_s")
    columns = [_residual_columns(d[..., c], bound[..., c]) for c in (0, 1)]
    per_uav = [{"uav": i + 1, **{names[c]: columns[c][i] for c in (0, 1)}} for i in range(d.shape[1])]
    overall = {names[c]: _residual_channel(d[..., c], bound[..., c]) for c in (0, 1)}
    failed = []
    for row in per_uav:
        for c in names:
            st = row[c]
            ratio = st.get("max_over_bound")
            if st.get("samples", 0) and (st["fraction_over"] > RESIDUAL_OVER_FRACTION or ratio is None
                                         or ratio > RESIDUAL_OVER_FACTOR):
                times = "" if ratio is None else f" ({ratio:.2f}x)"
                failed.append(f"uav {row['uav']} {c}: {100 * st['fraction_over']:.2f} % of samples over "
                              f"{st['bound']:.3g}, max {st['max']:.3g}{times}")
    kind = "observer error e = d - d_hat" if observer else "tracking residual d = (v' - a_cmd, course' - omega_cmd)"
    holds: bool | None = not failed
    if failed:
        note = "EXCEEDED: " + "; ".join(failed) + " (the rows' guarantee does not cover these samples)"
    elif not any(st.get("samples", 0) for st in overall.values()):
        holds, note = None, "no samples: no tick was flown to check it on"
    else:
        note = (f"holds: <= {100 * RESIDUAL_OVER_FRACTION:g} % of samples over the bound, none over "
                f"{RESIDUAL_OVER_FACTOR:g}x")
    return {"residual": kind, "residual_holds": holds, "residual_note": note, "residual_all": overall,
            "residual_per_uav": per_uav}


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    """Write JSON to ``path`` via a temporary file in the same folder, so no half-written file is left."""
    write_text_atomic(path, json.dumps(data, indent=2, sort_keys=False) + "\n")
