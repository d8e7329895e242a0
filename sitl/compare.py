"""The paper's Table 1, measured: every method flown on the same scenario, seed and disturbance.

``compare_methods`` flies each method of :data:`COMPARE_METHODS` with the kinematic plant and returns one row
of measured figures per method; ``write_table`` writes ``table1.md`` and ``table1.json``.  Method ``dob_hocbf``
(beyond the paper) joins them when the scenario has its ``[disturbance_observer]``; a ``plant = "jsbsim"``
scenario flies the methods that run over MAVLink (:data:`~sitl.scenario.MAVLINK_METHODS`) on its JSBSim plants
(``mavlink_runner``).  Each row also says whether the residual the method's rows assume bounded stayed within
the bound (``sitl.metrics.residual_report``).  Every figure is
computed from the run's log except the columns labelled as the paper's (:data:`PAPER_TABLE1`, typed from the
paper's Table 1 and section 7 so that the two can be read side by side).

The controller computation time is the wall time of the controller's whole step (observer, law, QP or MPC,
for all UAVs) measured around each call by the run loop; the plant, the leader and the wiring are not in it.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from controller.hocbf import barrier_geometry, psi_1, speed_barrier
from sitl.builders import build_controller, hocbf_params
from sitl.metrics import summarize
from sitl.outputs import write_text_atomic
from sitl.run import RunLog, run_scenario
from sitl.safety import obstacle_clearance, pairwise_separation
from sitl.scenario import Scenario, load_scenario
from sitl.tables import DISTURBANCES, DOB_METHOD, MAVLINK_METHODS

log = logging.getLogger(__name__)

COMPARE_METHODS = ("robust_hocbf", "hocbf_nonrobust", "potential_field", "dmpc")
#: Methods beyond the paper's Table 1 that a comparison may include.
EXTRA_METHODS = (DOB_METHOD,)
PROPOSED = "robust_hocbf"
LABELS = {
    DOB_METHOD: "Disturbance-observer HOCBF (beyond the paper)",
    "robust_hocbf": "Proposed robust HOCBF",
    "hocbf_nonrobust": "HOCBF without disturbance robustness",
    "potential_field": "Potential field",
    "dmpc": "Distributed MPC",
}
#: The paper's Table 1 (collision avoidance, input & velocity constraints, computation time [s]); its text
#: gives no time for the non-robust HOCBF.  These are the paper's figures, shown in their own columns.
PAPER_TABLE1: dict[str, dict[str, Any]] = {
    "robust_hocbf": {"collision_avoidance": True, "constraints": True, "time_s": 47.6},
    "hocbf_nonrobust": {"collision_avoidance": False, "constraints": True, "time_s": None},
    "potential_field": {"collision_avoidance": True, "constraints": False, "time_s": 72.1},
    "dmpc": {"collision_avoidance": True, "constraints": True, "time_s": 5219.0},
}
#: Relative tolerance of the input-bound check: solver round-off (OSQP's eps), not a margin.
INPUT_TOL_REL = 1e-3
#: Absolute tolerance of the speed-bound check [m/s]: integration round-off, not a margin.
SPEED_TOL_M_S = 1e-9


def barrier_minima(s: Scenario, run: RunLog) -> dict[str, float | None]:
    """Smallest barrier values of a run: h for UAV pairs (separation - D_s) and obstacles (clearance),
    the exact first-order barrier psi_1 = h' + k4 h for both, and the speed barrier h_v."""
    k = run.ticks_done
    pos, spd, crs = run.position_m[: k + 1], run.speed_m_s[: k + 1], run.course_rad[: k + 1]
    t1, n = pos.shape[0], pos.shape[1]
    obst = s.obstacles()
    hp = hocbf_params(s)
    out: dict[str, float | None] = {"h_pair_m": None, "h_obstacle_m": None, "psi1_pair": None,
                                    "psi1_obstacle": None}
    flat_p, flat_v, flat_th = pos.reshape(-1, 2), spd.reshape(-1), crs.reshape(-1)
    if n > 1:
        out["h_pair_m"] = float(pairwise_separation(pos).min() - s.safety.d_s_m)
        p_o = np.repeat(pos, n, axis=0)  # (T*N, N, 2): every UAV of the same sample
        v_o, th_o = np.repeat(spd, n, axis=0), np.repeat(crs, n, axis=0)
        geo = barrier_geometry(flat_p, flat_v, flat_th, p_o, v_o, th_o, s.safety.d_s_m)
        psi = psi_1(geo, flat_v, v_o, hp.k4)
        self_mask = np.tile(np.eye(n, dtype=bool), (t1, 1))
        out["psi1_pair"] = float(np.where(self_mask, np.inf, psi).min())
    if obst.m:
        out["h_obstacle_m"] = float(obstacle_clearance(pos, obst.centre_m, obst.safe_radius_m).min())
        p_o = np.broadcast_to(obst.centre_m, (t1 * n, obst.m, 2))
        zeros = np.zeros((t1 * n, obst.m))
        geo = barrier_geometry(flat_p, flat_v, flat_th, p_o, zeros, zeros, obst.safe_radius_m[None, :])
        out["psi1_obstacle"] = float(psi_1(geo, flat_v, zeros, hp.k4).min())
    out["h_speed"] = float(speed_barrier(flat_v, hp).min())
    return out


def method_row(s: Scenario, run: RunLog, method: str) -> dict[str, Any]:
    """The measured figures of one method's run (see the module docstring)."""
    summ = summarize(s, run, method=method)
    k, n = run.ticks_done, s.n_uav
    b = s.bounds
    a_raw = run.a_raw[:k] if run.a_raw is not None else run.a_cmd[:k]
    w_raw = run.omega_raw[:k] if run.omega_raw is not None else run.omega_cmd[:k]
    peak_a, peak_w = float(np.abs(a_raw).max()), float(np.abs(w_raw).max())
    input_bad = int(np.sum(np.abs(a_raw) > b.a_max_m_s2 * (1 + INPUT_TOL_REL))
                    + np.sum(np.abs(w_raw) > b.omega_max_rad_s * (1 + INPUT_TOL_REL)))
    t = run.time_s[: k + 1]
    after = t >= s.transient_s
    if not after.any():  # a run shorter than the transient: check the whole of it
        after[:] = True
    speed_after = run.speed_m_s[: k + 1][after]
    speed_bad = int(np.sum((speed_after < b.v_min_m_s - SPEED_TOL_M_S) | (speed_after > b.v_max_m_s + SPEED_TOL_M_S)))
    step_time = run.step_time_s[:k] if run.step_time_s is not None else np.zeros(k)
    min_sep, min_clear = summ["min_separation_m"], summ["min_obstacle_clearance_m"]
    collision_free = (min_sep is None or min_sep >= s.safety.d_s_m) and (min_clear is None or min_clear >= 0.0)
    return {
        "method": method,
        "label": LABELS[method],
        "collision_avoidance": bool(collision_free),
        "min_separation_m": min_sep,
        "d_s_m": s.safety.d_s_m,
        "min_obstacle_clearance_m": min_clear,
        "collision_episodes": summ["collisions"],
        "input_constraints": input_bad == 0,
        "input_violation_samples": input_bad,
        "peak_abs_a_over_a_max": peak_a / b.a_max_m_s2,
        "peak_abs_omega_over_omega_max": peak_w / b.omega_max_rad_s,
        "peak_abs_a_sent_over_a_max": float(np.abs(run.a_cmd[:k]).max()) / b.a_max_m_s2,
        "peak_abs_omega_sent_over_omega_max": float(np.abs(run.omega_cmd[:k]).max()) / b.omega_max_rad_s,
        "speed_constraints": speed_bad == 0,
        "speed_violation_samples": speed_bad,
        "speed_range_after_transient_m_s": [float(speed_after.min()), float(speed_after.max())],
        "speed_range_m_s": [summ["speed_min_m_s"], summ["speed_max_m_s"]],
        "speed_bounds_m_s": [b.v_min_m_s, b.v_max_m_s],
        "speed_checked_from_s": float(t[after][0]),
        "chatter_omega_rad_s_per_step": float(np.abs(np.diff(w_raw, axis=0)).mean()) if k > 1 else 0.0,
        "chatter_a_m_s2_per_step": float(np.abs(np.diff(a_raw, axis=0)).mean()) if k > 1 else 0.0,
        "controller_time_s": float(step_time.sum()),
        "controller_time_per_step_us": float(step_time.mean() * 1e6) if k else 0.0,
        "controller_time_per_agent_step_us": float(step_time.mean() * 1e6 / n) if k else 0.0,
        "run_wall_time_s": float(run.wall_time_s),
        "safety_terms_active_s": summ["rows_active_s"],
        "safety_terms_active_fraction": summ["rows_active_fraction"],
        "relaxed_agent_ticks": summ["qp_infeasible_count"],
        "agent_ticks": summ["agent_ticks"],
        "final_formation_error_m": summ["final_formation_error_m"],
        "min_barrier": barrier_minima(s, run),
        "residual": summ["residual"],
        "residual_holds": summ["residual_holds"],
        "residual_note": summ["residual_note"],
        "residual_all": summ["residual_all"],
    }


ProgressFn = Callable[[int, int], None] | None
#: Flies one method of a scenario: (scenario with that method, method, progress) -> its log.
Runner = Callable[[Scenario, str, ProgressFn], RunLog]


def default_methods(s: Scenario) -> tuple[str, ...]:
    """The methods a comparison of ``s`` flies: the paper's four (on JSBSim those that run over MAVLink), and
    ``dob_hocbf`` when the scenario has its observer table."""
    base = MAVLINK_METHODS if s.plant == "jsbsim" else COMPARE_METHODS + EXTRA_METHODS
    return tuple(m for m in base if m != DOB_METHOD or s.disturbance_observer is not None)


def _in_process(sm: Scenario, method: str, progress: ProgressFn) -> RunLog:
    return run_scenario(sm, controller=build_controller(sm), progress=progress)


def mavlink_runner(path: Path, sets: Sequence[str], out_dir: Path) -> Runner:
    """A runner that flies each method with the JSBSim plants over MAVLink (the scenario file ``path`` with
    ``sets`` and ``method=...``), its parts in ``out_dir/<method>/``."""
    from sitl import mavlink_run

    def fly(sm: Scenario, method: str, progress: ProgressFn) -> RunLog:
        method_sets = [*sets, f"method={method}"]
        s_m = load_scenario(path, method_sets)
        flight = mavlink_run.run_mavlink(s_m, path, method_sets, out_dir / method, progress)
        if flight.interrupted:
            raise KeyboardInterrupt
        if flight.failure is not None:
            raise flight.failure
        return flight.log

    return fly


def compare_methods(
    s: Scenario,
    disturbance: str | None = None,
    methods: tuple[str, ...] | None = None,
    progress: Callable[[str], Callable[[int, int], None] | None] | None = None,
    runner: Runner | None = None,
) -> dict[str, Any]:
    """Fly every method on ``s`` (its seed; ``disturbance`` overrides the scenario's model) and collect rows.

    ``methods`` defaults to :func:`default_methods`; ``runner`` to the in-process loop (kinematic plant)."""
    methods = default_methods(s) if methods is None else methods
    runner = _in_process if runner is None else runner
    if disturbance is not None:
        if disturbance not in DISTURBANCES:
            raise ValueError(f"disturbance must be one of {DISTURBANCES}, got {disturbance!r}")
        s = replace(s, disturbance=replace(s.disturbance, model=disturbance))
    rows: dict[str, dict[str, Any]] = {}
    for method in methods:
        sm = replace(s, method=method)
        log.info("compare: flying %s on %s (%s disturbance)", method, s.name, s.disturbance.model)
        run = runner(sm, method, progress(method) if progress else None)
        rows[method] = method_row(sm, run, method)
    ref = rows.get(PROPOSED)
    for row in rows.values():
        row["time_ratio_to_proposed"] = (row["controller_time_s"] / ref["controller_time_s"]
                                         if ref and ref["controller_time_s"] > 0 else None)
    paper_ref = PAPER_TABLE1[PROPOSED]["time_s"]
    paper = {m: {**v, "time_ratio_to_proposed": (v["time_s"] / paper_ref if v["time_s"] else None)}
             for m, v in PAPER_TABLE1.items() if m in rows}
    return {
        "scenario": s.name,
        "seed": s.seed,
        "disturbance": {"model": s.disturbance.model, "a_amp_m_s2": s.disturbance.a_amp_m_s2,
                        "omega_amp_rad_s": s.disturbance.omega_amp_rad_s},
        "disturbance_bounds_assumed": {"da_max_m_s2": s.disturbance_bounds.da_max_m_s2,
                                       "dw_max_rad_s": s.disturbance_bounds.dw_max_rad_s},
        "duration_s": s.duration_s,
        "control_dt_s": s.control_dt_s,
        "n_uav": s.n_uav,
        "dmpc": {"horizon_steps": s.dmpc.horizon_steps, "step_s": s.dmpc.step_s,
                 "sqp_iterations": s.dmpc.sqp_iterations, "margin_m": s.dmpc.margin_m,
                 "speed_margin_m_s": s.dmpc.speed_margin_m_s},
        "methods": rows,
        "paper": paper,
    }


def _yes(flag: bool | None) -> str:
    return "—" if flag is None else ("yes" if flag else "no")


def _num(x: float | None, fmt: str) -> str:
    return "—" if x is None else format(x, fmt)


def render_markdown(result: dict[str, Any], command: str | None = None) -> str:
    """Table 1 as markdown: the measured columns, then the paper's own columns."""
    d = result["disturbance"]
    lines = [
        f"Scenario `{result['scenario']}`, seed {result['seed']}, disturbance `{d['model']}` "
        f"(|delta_a| <= {d['a_amp_m_s2']} m/s^2, |delta_omega| <= {d['omega_amp_rad_s']} rad/s), "
        f"{result['duration_s']} s at {result['control_dt_s']} s, {result['n_uav']} UAVs; MPC horizon "
        f"{result['dmpc']['horizon_steps']} x {result['dmpc']['step_s']} s, "
        f"{result['dmpc']['sqp_iterations']} sequential-convex rounds.",
    ]
    if command:
        lines.append(f"Produced by `{command}`.")
    lines += [
        "",
        "| method | collision avoidance | min separation / D_s [m] | min obstacle clearance [m] "
        "| input & speed constraints | peak \\|a\\|/a_m | peak \\|omega\\|/omega_m | speed range after transient [m/s] "
        "| chatter mean \\|d omega\\| per step [rad/s] | controller time [s] | per step [ms] | ratio to proposed "
        "| safety terms active [s] | relaxed agent-ticks | paper: collision avoidance | paper: constraints "
        "| paper: time [s] | paper: ratio |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m, r in result["methods"].items():
        pp = result["paper"].get(m, {})
        lo, hi = r["speed_range_after_transient_m_s"]
        lines.append(
            f"| {r['label']} | {_yes(r['collision_avoidance'])} "
            f"| {_num(r['min_separation_m'], '.3f')} / {r['d_s_m']} | {_num(r['min_obstacle_clearance_m'], '.3f')} "
            f"| {_yes(r['input_constraints'] and r['speed_constraints'])} "
            f"(input {_yes(r['input_constraints'])}, speed {_yes(r['speed_constraints'])}) "
            f"| {r['peak_abs_a_over_a_max']:.3f} | {r['peak_abs_omega_over_omega_max']:.3f} "
            f"| {lo:.3f} .. {hi:.3f} | {r['chatter_omega_rad_s_per_step']:.4f} "
            f"| {r['controller_time_s']:.2f} | {r['controller_time_per_step_us'] / 1e3:.3f} "
            f"| {_num(r['time_ratio_to_proposed'], '.1f')} | {r['safety_terms_active_s']:.1f} "
            f"| {r['relaxed_agent_ticks']} of {r['agent_ticks']} "
            f"| {_yes(pp.get('collision_avoidance'))} | {_yes(pp.get('constraints'))} "
            f"| {_num(pp.get('time_s'), '.1f')} | {_num(pp.get('time_ratio_to_proposed'), '.1f')} |"
        )
    lines += [
        "",
        "Smallest barrier values (h: separation - D_s and obstacle clearance [m]; psi_1 = h' + k4 h [m/s]; "
        "h_v the speed barrier [m^2/s^2]):",
        "",
        "| method | h pair | h obstacle | psi_1 pair | psi_1 obstacle | h_v speed | chatter mean \\|d a\\| per step "
        "[m/s^2] | final formation error [m] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in result["methods"].values():
        mb = r["min_barrier"]
        lines.append(
            f"| {r['label']} | {_num(mb['h_pair_m'], '.3f')} | {_num(mb['h_obstacle_m'], '.3f')} "
            f"| {_num(mb['psi1_pair'], '.3f')} | {_num(mb['psi1_obstacle'], '.3f')} | {_num(mb['h_speed'], '.3f')} "
            f"| {r['chatter_a_m_s2_per_step']:.4f} | {r['final_formation_error_m']:.3f} |"
        )
    lines += [
        "",
        "The residual each method's rows assume bounded (the tracking residual d, or for the observer method its "
        "estimation error e), over all UAVs: p99 / p99.9 / max against the bound:",
        "",
        "| method | residual | a [m/s^2] | omega [rad/s] | assumption |",
        "|---|---|---|---|---|",
    ]
    for r in result["methods"].values():
        cells = []
        for name in ("a_m_s2", "omega_rad_s"):
            st = r["residual_all"][name]
            cells.append("—" if not st.get("samples") else
                         f"{st['p99']:.3f} / {st['p99_9']:.3f} / {st['max']:.3f} vs {st['bound']:.3f} "
                         f"({100 * st['fraction_over']:.2f} % over)")
        verdict = {True: "holds", False: "EXCEEDED", None: "no samples"}[r["residual_holds"]]
        lines.append(f"| {r['label']} | {r['residual']} | {cells[0]} | {cells[1]} | {verdict} |")
    lines += [
        "",
        "Peaks are of the command each law asked for, before any actuator limit (the potential field's sent "
        "command is clipped to the box; the others are inside it by construction). Speed range and speed check "
        "after the scenario's transient. The columns headed `paper:` are the paper's Table 1, not measured here.",
    ]
    return "\n".join(lines) + "\n"


def write_table(result: dict[str, Any], out_dir: Path, command: str | None = None) -> list[Path]:
    """Write ``table1.md`` and ``table1.json`` into ``out_dir`` (each via a temporary file)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    payload = {**result, "command": command}
    for name, text in (("table1.md", render_markdown(result, command)),
                       ("table1.json", json.dumps(payload, indent=2) + "\n")):
        paths.append(write_text_atomic(out_dir / name, text))
    return paths
