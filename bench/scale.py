"""Controller cost per UAV-step as the swarm grows (kinematic path, one process, one core).

    .venv/bin/python bench/scale.py [--sizes 10 100 1000] [--duration 5] [--repeats 2]

Each N flies a grid formation built from scenarios/paper_5uav.toml (10 m sensing radius, 12 m spacing, one
obstacle per 50 UAVs on their tracks) for ``--duration`` seconds at the scenario's 20 Hz control rate.
Printed per N: controller time per UAV-step (observer, nominal law, rows, QP; best of the repeats), the growth
against the smallest N, the whole loop's time per tick (controller, neighbour search, plant, logging) and the
real-time factors of the controller alone and of the whole loop.  Targets: growth from 10 to 1000 at most 2x
per UAV-step; N = 1000 at 20 Hz at least real time.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
from pathlib import Path

from controller.agent import FormationController
from sitl.builders import controller_params
from sitl.generate import grid_formation, scenario_from_dict
from sitl.metrics import summarize
from sitl.run import run_scenario
from sitl.timing import TimedController

ROOT = Path(__file__).resolve().parent.parent
TEMPLATE = ROOT / "scenarios" / "paper_5uav.toml"
SPACING_M = 12.0
UAVS_PER_OBSTACLE = 25


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 1000])
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    print(f"one process (pid {os.getpid()}), {args.duration} s flown per run, best of {args.repeats}")
    print(f"{'N':>6} {'us/UAV-step':>12} {'growth':>7} {'loop ms/tick':>13} {'RTF ctrl':>9} {'RTF loop':>9}"
          f" {'min sep m':>10} {'clearance m':>12}")
    base = None
    for n in args.sizes:
        columns = max(1, round(math.sqrt(n)))
        data = grid_formation(TEMPLATE, n, columns, SPACING_M, jitter_m=1.0,
                              n_obstacles=n // UAVS_PER_OBSTACLE, seed=1)
        s = dataclasses.replace(scenario_from_dict(data), duration_s=args.duration)
        best_ctrl = best_wall = math.inf
        summary = None
        for _ in range(args.repeats):
            ctrl = TimedController(FormationController(controller_params(s), s.offsets_d_m()))
            log = run_scenario(s, controller=ctrl)
            best_ctrl = min(best_ctrl, ctrl.step_s / ctrl.calls)
            best_wall = min(best_wall, log.wall_time_s / s.n_ticks)
            summary = summarize(s, log)
        per_uav_us = best_ctrl / n * 1e6
        base = per_uav_us if base is None else base
        print(f"{n:>6} {per_uav_us:12.1f} {per_uav_us / base:6.2f}x {best_wall * 1e3:13.2f} "
              f"{s.control_dt_s / best_ctrl:8.1f}x {s.control_dt_s / best_wall:8.1f}x "
              f"{_fmt(summary['min_separation_m']):>10} {_fmt(summary['min_obstacle_clearance_m']):>12}")


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


if __name__ == "__main__":
    main()
