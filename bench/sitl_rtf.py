"""Bench: real-time factor of a JSBSim scenario over MAVLink in lockstep, and of the same fleet stepped bare.

Run from the repository root (one run measures both, alternating, so a busy machine slows both alike):

    .venv/bin/python bench/sitl_rtf.py                                   # jsbsim_5uav, full length
    .venv/bin/python bench/sitl_rtf.py --duration 30 --repeats 3
    .venv/bin/python bench/sitl_rtf.py --groupings 1x1,5x5,3x5           # plants x agents per process
    .venv/bin/python bench/sitl_rtf.py --variant mavlink.busy_wait_s=0   # and a run with waits that sleep at once

*bare*: JSBSim + autopilot + controller in one loop, no MAVLink (``sitl.run.run_scenario`` on a ``FleetPlant``).
*mavlink*: ``sitl run`` with separate plant and agent processes in lockstep.  Two figures per MAVLink run:
``total`` (sim time / supervisor wall time, process start-up and JSBSim init included) and ``loop`` (sim time /
wall time of the plants' tick loop).  Targets: mavlink >= 10x real time and >= 60% of the bare speed (issue 5);
the scale targets, mavlink >= 40x real time and >= 30% of the JSBSim-only limit (issue 17).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
from rtf_args import parse_groupings, rtf_parser

from sitl.scenario import load_scenario
from sitl.timing import median_rtf, time_bare_fleet, time_jsbsim_only, time_mavlink, time_plant_only

ROOT = Path(__file__).resolve().parent.parent

TARGET_RTF = 10.0
TARGET_FRACTION = 0.6
#: The scale targets of the MAVLink run: real-time factor, and share of the JSBSim-only limit (both must hold).
SCALE_TARGET_RTF = 40.0
SCALE_TARGET_SHARE = 0.3
#: Port bases of the bench (away from the scenario's defaults, so a bench can run beside a `make run`).
BENCH_PLANT_PORT = 16600
BENCH_SWARM_PORT = 16700


def bare(scenario: Path, sets: list[str]) -> tuple[float, np.ndarray, dict]:
    run = time_bare_fleet(scenario, sets)
    return run.rtf_total, run.log.position_m, run.summary


def mavlink(scenario: Path, sets: list[str], grouping: tuple[int, int]) -> tuple[float, float, np.ndarray, dict]:
    run = time_mavlink(scenario, sets, grouping, (BENCH_PLANT_PORT, BENCH_SWARM_PORT))
    return run.rtf_total, run.rtf_loop, run.log.position_m, run.summary


def main() -> int:
    parser = rtf_parser(__doc__.splitlines()[0], str(ROOT / "scenarios" / "jsbsim_5uav.toml"), "1x1,5x5")
    parser.add_argument("--variant", action="append", default=[], metavar="KEY=VALUE",
                        help="one more MAVLink row per use, with this --set (first grouping); repeatable")
    args = parser.parse_args()
    sets = [f"duration_s={args.duration}"] if args.duration else []
    scenario = Path(args.scenario)
    s = load_scenario(scenario, sets)
    groupings = parse_groupings(args.groupings, s)
    # a row: label, grouping, extra --set items
    rows = [(f"{g[0]}x{g[1]}", g, []) for g in groupings]
    rows += [(f"{groupings[0][0]}x{groupings[0][1]} {v}", groupings[0], [v]) for v in args.variant]
    print(f"# {s.name}: {s.n_uav} UAVs, {s.duration_s:.0f} s sim, control {1 / s.control_dt_s:.0f} Hz, "
          f"JSBSim dt {s.jsbsim.physics_dt_s * 1e3:.1f} ms, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f} at start")
    bare_rtf: list[float] = []
    limit_rtf: list[float] = []
    plant_rtf: list[float] = []
    mav: dict[str, list[tuple[float, float]]] = {label: [] for label, _, _ in rows}
    for r in range(args.repeats):
        limit_rtf.append(time_jsbsim_only(scenario, sets))
        plant_rtf.append(time_plant_only(scenario, sets))
        print(f"run {r}: JSBSim only     {limit_rtf[-1]:6.1f}x, plants only (JSBSim + autopilot) {plant_rtf[-1]:6.1f}x")
        rtf, pos_bare, sum_bare = bare(scenario, sets)
        bare_rtf.append(rtf)
        print(f"run {r}: bare            {rtf:6.1f}x  (min sep {sum_bare['min_separation_m']:.1f} m)")
        for label, g, extra in rows:
            total, loop, pos_mav, sum_mav = mavlink(scenario, [*sets, *extra], g)
            mav[label].append((total, loop))
            diff = float(np.max(np.hypot(*(pos_mav - pos_bare[: pos_mav.shape[0]]).transpose(2, 0, 1))))
            print(f"run {r}: mavlink {label} total {total:6.1f}x, loop {loop:6.1f}x  "
                  f"(min sep {sum_mav['min_separation_m']:.1f} m, max |p_mavlink - p_bare| {diff:.2f} m)")
    b = float(np.median(bare_rtf))
    limit, plants = float(np.median(limit_rtf)), float(np.median(plant_rtf))
    print(f"\nmedian over {args.repeats} run(s); targets: mavlink >= {TARGET_RTF:.0f}x and >= "
          f"{TARGET_FRACTION:.0%} of bare; scale targets: mavlink >= {SCALE_TARGET_RTF:.0f}x and >= "
          f"{SCALE_TARGET_SHARE:.0%} of the JSBSim-only limit; each figure also as a share of that limit")
    print(f"  JSBSim only (the limit)   {limit:6.1f}x real time")
    print(f"  plants only               {plants:6.1f}x real time ({plants / limit:.0%} of the limit)")
    print(f"  bare loop                 {b:6.1f}x real time ({b / limit:.0%} of the limit)")
    width = max(len(label) for label in mav)
    for label, runs in mav.items():
        total, loop = median_rtf(runs)
        ok = "meets" if total >= TARGET_RTF and total >= TARGET_FRACTION * b else "MISSES"
        scale_ok = "meets" if total >= SCALE_TARGET_RTF and total >= SCALE_TARGET_SHARE * limit else "MISSES"
        print(f"  mavlink lockstep {label:<{width}s} {total:6.1f}x total ({total / b:.0%} of bare, {total / limit:.0%} "
              f"of the limit), {loop:6.1f}x loop ({loop / b:.0%}) -> {ok} the targets, {scale_ok} the scale "
              "targets (total)")
    print(f"load average {os.getloadavg()[0]:.2f} at end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
