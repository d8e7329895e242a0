"""The nominal formation laws at aircraft scale: inner-loop identification, linearised loops, run figures.

    .venv/bin/python bench/formation_law.py identify [--scenario scenarios/jsbsim_5uav.toml]
    .venv/bin/python bench/formation_law.py analyse [--scenario scenarios/jsbsim_5uav.toml]
    .venv/bin/python bench/formation_law.py report RUN_DIR [--scenario FILE] [--set KEY=VALUE ...] [--at 60,110]

``identify`` flies one fw110 plant (JSBSim, the scenario's autopilot) through a step of omega_cmd and one of
a_cmd and prints the time to 10 / 50 / 63 / 90 % of the final rate: the first-order lag and delay that
``controller.formation_law.InnerLoop`` models.  ``analyse`` prints, for the paper's law (linearised inside its
boundary layers) and the lookahead law at the scenario's gains, the least damping ratio of the closed lateral and
longitudinal loops with that inner loop, the gain factor and the added delay at which each loop goes unstable, and
the observer's start-up bound.  ``report`` prints the settled-flight and recovery figures (``sitl.settling``) of a
finished ``sitl run`` folder (the summary's ``parts/`` are enough: ``--no-record`` runs work).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from controller.formation_law import InnerLoop, damping, lateral_loop, longitudinal_loop  # noqa: E402
from sitl.scenario import Scenario  # noqa: E402

#: Step amplitudes of the identification (rad/s, m/s^2), the time before the step and after it [s].
OMEGA_STEP_RAD_S = 0.1
A_STEP_M_S2 = 0.3
LEAD_S = 5.0
HOLD_S = 10.0
A_HOLD_S = 4.0
FRACTIONS = (0.1, 0.5, 0.632, 0.9)
#: The inner loop measured by ``identify`` on the fw110 (63 % of an omega step at 0.42-0.48 s, of an a step at
#: 0.12-0.16 s; a 10 % point at 0.12 s of the omega step is the pure delay).
FW110_INNER = InnerLoop(tau_omega_s=0.35, tau_a_s=0.15, delay_s=0.06, tick_s=0.02)
#: Scan limits of the margins: gain factors and added delays [s].
GAIN_SCAN = np.round(np.arange(1.0, 20.0, 0.05), 3)
DELAY_SCAN_S = np.round(np.arange(0.0, 2.0, 0.01), 3)


def _step_times(t: np.ndarray, rate: np.ndarray, t0: float) -> tuple[float, list[float]]:
    m = t > t0
    final = float(rate[m][-round(len(rate[m]) / 4):].mean())
    return final, [float(t[m][np.argmax(rate[m] / final >= f)] - t0) for f in FRACTIONS]


def identify(s: Scenario) -> None:
    from sitl.fleet import build_plants

    dt = s.control_dt_s
    for name, a_amp, w_amp, hold in (("omega", 0.0, OMEGA_STEP_RAD_S, HOLD_S), ("a", A_STEP_M_S2, 0.0, A_HOLD_S)):
        plant = build_plants(s, [1])[0]
        try:
            t, course, speed = [], [], []
            for k in range(round((LEAD_S + hold) / dt)):
                on = k * dt >= LEAD_S
                plant.step(np.array([a_amp if on else 0.0]), np.array([w_amp if on else 0.0]), dt)
                st = plant.state()
                t.append(plant.time_s)
                course.append(float(st.course_rad[0]))
                speed.append(float(st.speed_m_s[0]))
        finally:
            plant.close()
        t_arr = np.array(t)
        signal = np.unwrap(np.array(course)) if name == "omega" else np.array(speed)
        final, times = _step_times(t_arr, np.gradient(signal, t_arr), LEAD_S)
        cmd = w_amp if name == "omega" else a_amp
        print(f"{name} step {cmd:g}: final rate {final:.4f}; time to " +
              ", ".join(f"{f:.0%} {x:.2f} s" for f, x in zip(FRACTIONS, times, strict=True)))


def law_gains(s: Scenario) -> dict[str, tuple[dict[str, float], dict[str, float]]]:
    """Linear gains of both laws at a scenario's values (the paper's inside its boundary layers)."""
    n, db, la = s.nominal, s.disturbance_bounds, s.lookahead
    layer_t, layer_s = max(n.layer_theta, 1e-9), max(n.layer_s_m_s, 1e-9)
    return {
        "paper": ({"k3": n.k3, "k_theta": (db.dw_max_rad_s + n.eps_w_rad_s) / (2 * layer_t)},
                  {"alpha1": n.alpha1_m_s, "k_s": (db.da_max_m_s2 + n.eps_a_m_s2) / layer_s}),
        "lookahead": ({"lookahead_s": la.lookahead_s, "k_course": la.k_course_1_s},
                      {"k_along": la.k_along_1_s, "k_speed": la.k_speed_1_s}),
    }


def _scaled(gains: dict[str, float], f: float) -> dict[str, float]:
    return {k: (v / f if k == "lookahead_s" else v * f) for k, v in gains.items()}


LoopBuilder = Callable[[dict[str, float], InnerLoop], np.ndarray]


def margins(build: LoopBuilder, gains: dict[str, float], inner: InnerLoop) -> tuple[float, float, float, float]:
    """(least damping, its frequency, gain factor and added delay [s] at which the loop first goes unstable;
    inf when the scan finds none, 1 / 0 when already unstable)."""
    zeta, wn = damping(build(gains, inner))
    if zeta <= 0:
        return zeta, wn, 1.0, 0.0
    gain = next((float(f) for f in GAIN_SCAN if damping(build(_scaled(gains, f), inner))[0] <= 0), math.inf)
    delay = next((float(d) for d in DELAY_SCAN_S
                  if damping(build(gains, dataclasses.replace(inner, delay_s=inner.delay_s + d)))[0] <= 0), math.inf)
    return zeta, wn, gain, delay


def observer_bound(s: Scenario) -> tuple[float, float, int]:
    """(largest initial position-estimate error [m], the time it takes at the consensus gain, graph depth)."""
    x0 = s.initial_state()
    est0 = x0[:, :2] + s.offsets_d_m()
    lead = np.array(s.leader.start_ned_m)
    e0 = float(np.max(np.abs(est0 - lead)))  # the consensus acts per axis
    return e0, e0 / s.observer.alpha_m_s, _depth(s)


def _depth(s: Scenario) -> int:
    """Hops from the leader to the farthest follower along the graph's edges."""
    hops = {0: 0}
    edges = [tuple(e) for e in s.graph.edges]
    frontier = [0]
    while frontier:
        nxt = []
        for node in frontier:
            for a, b in edges:
                for u, v in ((a, b), (b, a)) if s.graph.undirected or a == 0 else ((a, b),):
                    if u == node and v not in hops:
                        hops[v] = hops[node] + 1
                        nxt.append(v)
        frontier = nxt
    return max(hops.values())


def analyse(s: Scenario, inner: InnerLoop) -> None:
    v0 = s.leader.speed_m_s
    print(f"{s.name}: leader {v0:g} m/s; inner loop tau_omega {inner.tau_omega_s} s, tau_a {inner.tau_a_s} s, "
          f"delay {inner.delay_s} s + half a {inner.tick_s} s tick")
    print("| law | loop | least damping | at [rad/s] (period [s]) | gain margin [x] | delay margin [s] |")
    print("|---|---|---|---|---|---|")
    for law, (lat, lon) in law_gains(s).items():
        for loop, build, gains in (
            ("lateral", lambda g, i, law=law: lateral_loop(law, g, v0, i), lat),
            ("longitudinal", lambda g, i, law=law: longitudinal_loop(law, g, i), lon),
        ):
            zeta, wn, gm, dm = margins(build, gains, inner)
            period = 2 * math.pi / wn if wn > 0 else math.inf
            print(f"| {law} | {loop} | {zeta:.3f} | {wn:.3f} ({period:.1f}) | {gm:.2f} | {dm:.2f} |")
    e0, t_level, depth = observer_bound(s)
    print(f"observer: largest initial error {e0:.0f} m per axis, alpha {s.observer.alpha_m_s:g} m/s: "
          f"{t_level:.1f} s per level, graph depth {depth}: bound {t_level * depth:.1f} s")


def report(run_dir: Path, s: Scenario, at_s: tuple[float, ...]) -> None:
    from sitl.merge import merge_parts
    from sitl.settling import settling_report

    log_ = merge_parts(s, run_dir / "parts", 1.0)
    rep = settling_report(s, log_, log_.extras.get("roll_rad"), at_s=at_s)
    summary_path = run_dir / "summary.json"
    if summary_path.exists():
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
        rep |= {k: summary.get(k) for k in ("collisions", "speed_violations", "observer_converged_s",
                                            "final_formation_error_m", "qp_infeasible_count")}
    print(json.dumps(rep, indent=1))


def main() -> int:
    from sitl.scenario import load_scenario

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("what", choices=("identify", "analyse", "report"))
    parser.add_argument("run_dir", nargs="?", help="report: the folder of a finished `sitl run`")
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "jsbsim_5uav.toml"))
    parser.add_argument("--set", action="append", default=[], help="the run's --set overrides (report)")
    parser.add_argument("--at", default="", help="report: comma-separated times [s] of formation error")
    args = parser.parse_args()
    s = load_scenario(args.scenario, args.set)
    if args.what == "identify":
        identify(s)
    elif args.what == "analyse":
        analyse(s, dataclasses.replace(FW110_INNER, tick_s=s.control_dt_s))
    else:
        if not args.run_dir:
            parser.error("report needs RUN_DIR")
        report(Path(args.run_dir), s, tuple(float(x) for x in args.at.split(",") if x))
    return 0


if __name__ == "__main__":
    sys.exit(main())
