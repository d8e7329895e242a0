"""Bench (issue 8): real-time factor of 20 JSBSim UAVs over MAVLink in lockstep on this machine.

Run from the repository root:

    .venv/bin/python bench/jsbsim_scale.py                                # jsbsim_20uav, the scenario's grouping
    .venv/bin/python bench/jsbsim_scale.py --duration 30 --groupings 20x20,10x20,20x10
    .venv/bin/python bench/jsbsim_scale.py --bare                         # + the bare in-process loop

Each grouping ``PxA`` runs ``sitl run``'s MAVLink path with ``P`` plants and ``A`` agents per process (one UDP
endpoint per UAV either way) and prints two real-time factors: ``total`` (sim time / supervisor wall time,
process start-up and JSBSim initialisation included) and ``loop`` (sim time / wall time of the plants' tick loop),
with the run's safety figures (min separation against D_s, obstacle clearance), and each repeat measures the
JSBSim-only limit (every flight model stepped alone).  Targets: total >= 1x (issue 8); the scale target, total
>= 12x or >= 30% of the JSBSim-only limit (issue 17).  ``--bare`` adds JSBSim + autopilot + controller in one loop
with no MAVLink, for reference.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
from rtf_args import parse_groupings, rtf_parser

from sitl.scenario import load_scenario
from sitl.timing import median_rtf, time_bare_fleet, time_jsbsim_only, time_mavlink

ROOT = Path(__file__).resolve().parent.parent

TARGET_RTF = 1.0
#: The scale target: this real-time factor, or this share of the JSBSim-only limit (either is enough).
SCALE_TARGET_RTF = 12.0
SCALE_TARGET_SHARE = 0.3
#: Port bases of this bench (away from the scenario's and bench/sitl_rtf.py's).
BENCH_PLANT_PORT = 16100
BENCH_SWARM_PORT = 16200


def run_grouping(scenario: Path, sets: list[str], grouping: tuple[int, int]) -> tuple[float, float, dict]:
    """(total RTF, loop RTF, summary) of one MAVLink lockstep run with ``grouping`` = (plants, agents) per process."""
    run = time_mavlink(scenario, sets, grouping, (BENCH_PLANT_PORT, BENCH_SWARM_PORT))
    return run.rtf_total, run.rtf_loop, run.summary


def run_bare(scenario: Path, sets: list[str]) -> tuple[float, dict]:
    run = time_bare_fleet(scenario, sets)
    return run.rtf_total, run.summary


def _safety(summary: dict, d_s_m: float) -> str:
    sep = summary["min_separation_m"]
    clear = summary.get("min_obstacle_clearance_m")
    ok = sep >= d_s_m and (clear is None or clear >= 0.0)
    clear_text = "none" if clear is None else f"{clear:.1f} m"
    return (f"min sep {sep:.1f} m (D_s {d_s_m:.0f}), clearance {clear_text}, "
            f"formation error {summary['final_formation_error_m']:.1f} m -> {'safe' if ok else 'NOT SAFE'}")


def main() -> int:
    parser = rtf_parser(__doc__.splitlines()[0], str(ROOT / "scenarios" / "jsbsim_20uav.toml"), "20x20,10x20")
    parser.add_argument("--bare", action="store_true", help="also run the bare in-process loop")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scenario field, e.g. --set control_dt_s=0.04")
    args = parser.parse_args()
    sets = [*args.set, *([f"duration_s={args.duration}"] if args.duration else [])]
    scenario = Path(args.scenario)
    s = load_scenario(scenario, sets)
    groupings = parse_groupings(args.groupings, s)
    print(f"# {s.name}: {s.n_uav} UAVs, {s.duration_s:.0f} s sim, control {1 / s.control_dt_s:.0f} Hz, "
          f"JSBSim dt {s.jsbsim.physics_dt_s * 1e3:.1f} ms, autopilot {s.jsbsim.autopilot_rate_hz:.0f} Hz, "
          f"aux telemetry every {s.mavlink.aux_every_ticks} ticks, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f} at start")
    runs: dict[tuple[int, int], list[tuple[float, float]]] = {g: [] for g in groupings}
    bare_rtf: list[float] = []
    limit_rtf: list[float] = []
    for r in range(args.repeats):
        limit_rtf.append(time_jsbsim_only(scenario, sets))
        print(f"run {r}: JSBSim only      {limit_rtf[-1]:6.2f}x")
        if args.bare:
            rtf, summary = run_bare(scenario, sets)
            bare_rtf.append(rtf)
            print(f"run {r}: bare             {rtf:6.2f}x  ({_safety(summary, s.safety.d_s_m)})")
        for g in groupings:
            total, loop, summary = run_grouping(scenario, sets, g)
            runs[g].append((total, loop))
            print(f"run {r}: mavlink {g[0]}x{g[1]:<3d} total {total:6.2f}x, loop {loop:6.2f}x  "
                  f"({_safety(summary, s.safety.d_s_m)})")
    limit = float(np.median(limit_rtf))
    print(f"\nmedian over {args.repeats} run(s); target: {s.n_uav} UAVs over MAVLink lockstep >= {TARGET_RTF:.0f}x "
          f"real time (total); scale target: >= {SCALE_TARGET_RTF:.0f}x or >= {SCALE_TARGET_SHARE:.0%} of the "
          "JSBSim-only limit")
    print(f"  JSBSim only (the limit)   {limit:6.2f}x real time")
    if bare_rtf:
        print(f"  bare loop                 {float(np.median(bare_rtf)):6.2f}x real time")
    for g, values in runs.items():
        total, loop = median_rtf(values)
        n_proc = -(-s.n_uav // g[0]) + -(-s.n_uav // g[1])
        ok = "meets" if total >= TARGET_RTF else "MISSES"
        scale_ok = "meets" if total >= SCALE_TARGET_RTF or total >= SCALE_TARGET_SHARE * limit else "MISSES"
        print(f"  mavlink lockstep {g[0]}x{g[1]:<3d} ({n_proc} processes) {total:6.2f}x total ({total / limit:.0%} of "
              f"the limit), {loop:6.2f}x loop -> {ok} the target, {scale_ok} the scale target")
    print(f"load average {os.getloadavg()[0]:.2f} at end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
