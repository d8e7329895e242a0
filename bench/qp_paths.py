"""The exact QP per call, feasible and relaxed, on rows recorded in real runs: the batched numpy path against the
per-agent path in Python floats, side by side.

    .venv/bin/python bench/qp_paths.py [--repeats 5] [--cases NAME ...] [--list]

Each case is flown once in one process (``sitl.timing.record_qp_calls``; JSBSim cases fly their fleet in the
loop), and every QP call of the run is kept: the nominal commands and rows of all N agents of that tick.  The
calls are then solved again, each with ``ExactQp(params, scalar_max_agents=0)`` (every agent in numpy batches:
the solver as it was) and with the default ``ExactQp`` (up to ``SCALAR_MAX_AGENTS`` agents of a call one by one
in Python floats), one after the other, ``--repeats`` times; a call's time is the fastest of its repeats, which
leaves out the moments another job held the core.  Printed per agent (a call's time / N, as the run summary's
``qp_solve_us_p50`` / ``p99``), over all calls, the calls where every agent was feasible, and those where at least
one agent's rows had to be relaxed.  Both paths must give the same bits; the script says how many calls did not.
Target: p99 per agent <= 100 us, the relaxed calls included.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.qp import ExactQp, QpParams, QpSolution
from sitl.builders import controller_params
from sitl.scenario import load_scenario
from sitl.timing import RecordedQp, record_qp_calls

ROOT = Path(__file__).resolve().parent.parent
#: What the script reports against, per agent [us].
TARGET_P99_US = 100.0
US_PER_S = 1e6
PERCENTILES = (50, 99)
_CROSSING = ROOT / "scenarios" / "crossing_groups.toml"
_ADVERSARIAL = 'disturbance.model="adversarial"'


def _group_b_lines(north_m: tuple[float, float, float]) -> list[str]:
    """``--set`` items that fly crossing_groups' group B (UAVs 4-6) on other north lines (start and slot)."""
    sets = []
    for item, north in zip((3, 4, 5), north_m, strict=True):
        sets += [f"uav.{item}.start_ned_m=[{north}, 20.0]", f"uav.{item}.slot_ned_m=[{north}, -8.0]"]
    return sets


@dataclass(frozen=True)
class Case:
    """A recorded run: scenario file and ``--set`` overrides."""

    scenario: Path
    sets: tuple[str, ...] = ()
    what: str = ""


CASES = {
    "paper_5uav": Case(ROOT / "scenarios" / "paper_5uav.toml", ('method="robust_hocbf"',),
                       "the paper's run, as the digest test flies it"),
    "crossing": Case(_CROSSING, (), "crossing_groups as committed (sinusoid)"),
    "crossing_adv": Case(_CROSSING, (_ADVERSARIAL,), "crossing_groups, adversarial disturbance"),
    "crossing_3m_adv": Case(_CROSSING, (_ADVERSARIAL, *_group_b_lines((7.0, -3.0, -13.0))),
                            "denser crossing: group B's lines 3 m beside group A's, adversarial"),
    "head_on_adv": Case(_CROSSING, (_ADVERSARIAL, *_group_b_lines((10.0, 0.0, -10.0))),
                        "head-on: group B on group A's lines, adversarial"),
    "jsbsim_5uav": Case(ROOT / "scenarios" / "jsbsim_5uav.toml", (),
                        "jsbsim_5uav as committed (dob_hocbf), JSBSim fleet in the loop"),
    "jsbsim_5uav_robust": Case(ROOT / "scenarios" / "jsbsim_5uav.toml",
                               ('method="robust_hocbf"', 'nominal.law="lookahead"'),
                               "jsbsim_5uav as the digest test flies it, JSBSim fleet in the loop"),
}


def same(a: QpSolution, b: QpSolution) -> bool:
    """The two solutions hold the same bits."""
    return all(np.asarray(getattr(a, f)).tobytes() == np.asarray(getattr(b, f)).tobytes()
               for f in ("u", "infeasible", "slack_max", "speed_row_tightened", "active_rows"))


def replay(calls: list[RecordedQp], params: QpParams, repeats: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Fastest time [s] of each call over ``repeats`` for the batched (old) and the default (new) solver, the two
    alternating call by call; and how many calls' solutions differed."""
    old, new = ExactQp(params, scalar_max_agents=0), ExactQp(params)
    t_old = np.full(len(calls), np.inf)
    t_new = np.full(len(calls), np.inf)
    differ = 0
    for r in range(repeats):
        for j, call in enumerate(calls):
            t0 = time.perf_counter()
            a = old.solve(call.u_nom, call.rows)
            t1 = time.perf_counter()
            b = new.solve(call.u_nom, call.rows)
            t2 = time.perf_counter()
            t_old[j] = min(t_old[j], t1 - t0)
            t_new[j] = min(t_new[j], t2 - t1)
            if r == 0 and not same(a, b):
                differ += 1
    return t_old, t_new, differ


def _stats(us: np.ndarray) -> str:
    if us.size == 0:
        return f"{'-':>7} {'-':>7} {'-':>7}"
    p50, p99 = np.percentile(us, PERCENTILES)
    return f"{p50:7.1f} {p99:7.1f} {us.max():7.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="solves of each call per path (the fastest counts)")
    ap.add_argument("--cases", nargs="+", choices=list(CASES), default=list(CASES))
    ap.add_argument("--list", action="store_true", help="list the cases and exit")
    args = ap.parse_args()
    if args.list:
        for name, case in CASES.items():
            print(f"{name:20s} {case.what}")
        return
    print(f"QP time per agent [us] = call time / N, fastest of {args.repeats} per call; p50 p99 max")
    print(f"{'case':20s} {'N':>3} {'calls':>6} {'relaxed':>7} {'path':>4}   {'all calls':^23}   "
          f"{'feasible calls':^23}   {'relaxed calls':^23}  differ")
    over = []
    for name in args.cases:
        case = CASES[name]
        calls = record_qp_calls(case.scenario, list(case.sets))
        params = controller_params(load_scenario(case.scenario, list(case.sets))).qp
        t_old, t_new, differ = replay(calls, params, args.repeats)
        n = calls[0].u_nom.shape[0]
        relaxed = np.array([c.relaxed.any() for c in calls])
        for path, t in (("old", t_old), ("new", t_new)):
            us = t / n * US_PER_S
            print(f"{name:20s} {n:3d} {len(calls):6d} {int(relaxed.sum()):7d} {path:>4}   {_stats(us)}   "
                  f"{_stats(us[~relaxed])}   {_stats(us[relaxed])}  {differ if path == 'new' else ''}")
        if np.percentile(t_new / n * US_PER_S, PERCENTILES[-1]) > TARGET_P99_US or (
                relaxed.any() and np.percentile(t_new[relaxed] / n * US_PER_S, PERCENTILES[-1]) > TARGET_P99_US):
            over.append(name)
    print(f"target p99 <= {TARGET_P99_US:.0f} us per agent (new path, all and relaxed calls): "
          + (f"over in {', '.join(over)}" if over else "met in every case"))


if __name__ == "__main__":
    main()
