"""Controller step time per UAV, exact batched QP against the OSQP path, and the paper run's real-time factor.

    .venv/bin/python bench/controller_step.py [--repeats 3] [--duration 20]

For N = 5 (scenarios/paper_5uav.toml) and N = 50 (a 10-column grid built from it), the same closed-loop run is
flown with each QP path; the controller's ``step`` is timed around every call (observer, nominal law, rows and
QP), and the QP alone by the solver's own timer.  The runs alternate exact / OSQP so both see the same machine
load; the fastest repeat of each is reported.  Targets: exact at least 5x faster than OSQP per step; the whole
paper run at least 300x faster than real time.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from controller.agent import FormationController
from sitl.builders import controller_params
from sitl.generate import grid_formation, scenario_from_dict
from sitl.run import run_scenario
from sitl.scenario import Scenario, load_scenario
from sitl.timing import TimedController

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper_5uav.toml"
GRID_COLUMNS = 10
GRID_SPACING_M = 6.0


def timed_run(s: Scenario, solver: str) -> tuple[float, float, float]:
    """(controller step per UAV [us], QP per UAV [us], wall time of the run [s])."""
    params = dataclasses.replace(controller_params(s), solver=solver)
    ctrl = TimedController(FormationController(params, s.offsets_d_m()))
    log = run_scenario(s, controller=ctrl)
    per = ctrl.calls * s.n_uav
    return ctrl.step_s / per * 1e6, float(log.qp_time_s.sum()) / per * 1e6, log.wall_time_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=20.0, help="seconds flown per timing run")
    args = ap.parse_args()
    paper = load_scenario(PAPER)
    cases = {
        5: dataclasses.replace(paper, duration_s=args.duration),
        50: dataclasses.replace(
            scenario_from_dict(grid_formation(PAPER, 50, GRID_COLUMNS, GRID_SPACING_M, jitter_m=1.0, seed=1)),
            duration_s=args.duration,
        ),
    }
    print(f"{'N':>4} {'path':>6} {'step us/UAV':>12} {'QP us/UAV':>10}   "
          f"(best of {args.repeats}, {args.duration} s flown; step = observer + nominal + rows + QP)")
    for n, s in cases.items():
        best = {"exact": (np.inf, np.inf), "osqp": (np.inf, np.inf)}
        for _ in range(args.repeats):
            for solver in ("exact", "osqp"):
                step_us, qp_us, _ = timed_run(s, solver)
                best[solver] = (min(best[solver][0], step_us), min(best[solver][1], qp_us))
        for solver, (step_us, qp_us) in best.items():
            print(f"{n:>4} {solver:>6} {step_us:12.1f} {qp_us:10.1f}")
        print(f"{n:>4} ratio  {best['osqp'][0] / best['exact'][0]:11.1f}x {best['osqp'][1] / best['exact'][1]:9.1f}x"
              "   (OSQP / exact; target >= 5x on the QP)")
    walls = [run_scenario(paper).wall_time_s for _ in range(args.repeats)]
    rtf = paper.duration_s / min(walls)
    print(f"paper_5uav: {paper.duration_s:.0f} s flown in {min(walls):.2f} s wall (best of {args.repeats}): "
          f"{rtf:.0f}x real time (target >= 300x)")


if __name__ == "__main__":
    main()
