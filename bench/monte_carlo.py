"""Monte Carlo evidence (issue 7): collisions and bound violations per method over many seeds, via ``sitl sweep``.

Campaigns (each a ``sitl sweep`` over seeds and methods; resumable, so a second call only prints):

* ``paper_random``: paper_5uav, random bounded disturbance (|da| <= 0.5, |dw| <= 0.1, held 0.5 s, seeded), ideal
  link;
* ``paper_adversarial_faults``: paper_5uav, the adversarial disturbance, with 100 ms delay and 20% seeded loss on
  the swarm link;
* ``jsbsim_turbulence``: jsbsim_5uav over MAVLink, MIL-F-8785C turbulence (severity 2, seeded per UAV) and the
  scenario's 2% seeded swarm-link loss;
* ``jsbsim_dispersed``: jsbsim_5uav_dispersed over MAVLink, each seed its own draw of the ``[dispersion]`` table
  (start jitter, wind 0-8 m/s from any direction, MIL-F-8785C severity 1-4: light to moderate), the robust rows
  with the paper's nominal law and with the lookahead law (``nominal.law``), one row each;
* ``jsbsim_dispersed_dob``: the same seeds and draws flown by method ``dob_hocbf`` (the scenario's lookahead law and
  its ``[input_model]`` / ``[disturbance_observer]``, measured for the worst draw), beside the paper's method above.

    .venv/bin/python bench/monte_carlo.py [--out DIR] [--paper-seeds 200] [--jsbsim-seeds 20] [--workers 2]
                                          [--only paper_random,...]

Prints one markdown table: per campaign and method, runs, runs with a collision, collision episodes, runs with an
input or speed bound violation, the smallest separation and clearance, and the QP's infeasible agent-ticks.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
METHODS = "robust_hocbf,hocbf_nonrobust"


@dataclass(frozen=True)
class Campaign:
    name: str
    scenario: str
    seeds_arg: str  # which --*-seeds option sets its seed count
    settings: tuple[str, ...]
    methods: str = METHODS
    laws: str = ""  # nominal.law values swept beside the methods ("" = the scenario's)


CAMPAIGNS = (
    Campaign("paper_random", "scenarios/paper_5uav.toml", "paper", ("disturbance.model=random",)),
    Campaign("paper_adversarial_faults", "scenarios/paper_5uav.toml", "paper",
             ("disturbance.model=adversarial", "swarm_link.delay_ticks=2", "swarm_link.loss_prob=0.2")),
    Campaign("jsbsim_turbulence", "scenarios/jsbsim_5uav.toml", "jsbsim",
             ("jsbsim.turbulence=milspec", "nominal.law=paper")),
    Campaign("jsbsim_dispersed", "scenarios/jsbsim_5uav_dispersed.toml", "jsbsim", (), methods="robust_hocbf",
             laws="paper,lookahead"),
    Campaign("jsbsim_dispersed_dob", "scenarios/jsbsim_5uav_dispersed.toml", "jsbsim", (), methods="dob_hocbf"),
)


def sweep_command(c: Campaign, seeds: int, workers: int, out: Path) -> list[str]:
    """The ``sitl sweep`` command line of a campaign."""
    cmd = [sys.executable, "-m", "sitl.cli", "sweep", c.scenario, "--seeds", str(seeds), "--set",
           f"method={c.methods}"]
    if c.laws:
        cmd += ["--set", f"nominal.law={c.laws}"]
    for s in c.settings:
        cmd += ["--set", s]
    return [*cmd, "--backend", "local", "--workers", str(workers), "--out", str(out / c.name), "--quiet"]


def _num(row: dict[str, str], key: str) -> float:
    try:
        return float(row.get(key) or "nan")
    except ValueError:
        return float("nan")


def table_rows(c: Campaign, results_csv: Path) -> list[str]:
    """Markdown rows of one campaign's results.csv, one per method (and nominal law, when the campaign sweeps it)."""
    with results_csv.open(encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    out = []
    for method, law in [(m, law) for m in c.methods.split(",") for law in (c.laws.split(",") if c.laws else [""])]:
        rs = [r for r in rows if r.get("method") == method and (not law or r.get("sweep.nominal.law") == law)]
        if not rs:
            continue
        label = f"{method} + {law} law" if law else method
        coll = [_num(r, "collisions") for r in rs]
        bound = [_num(r, "input_violations") + _num(r, "speed_violations") for r in rs]
        sep = min(_num(r, "min_separation_m") for r in rs)
        clear = min(_num(r, "min_obstacle_clearance_m") for r in rs)
        infeasible = sum(_num(r, "qp_infeasible_count") for r in rs)
        d_s = _num(rs[0], "d_s_m")
        out.append(f"| {c.name} | {label} | {len(rs)} | {sum(x > 0 for x in coll)} | {sum(coll):g} | "
                   f"{sum(x > 0 for x in bound)} | {sep:.3f} (D_s {d_s:g}) | {clear:.3f} | {infeasible:g} |")
    return out


HEADER = ("| campaign | method | runs | runs with collision | collision episodes | runs with bound violation | "
          "min separation [m] | min clearance [m] | QP infeasible agent-ticks |\n|---|---|---|---|---|---|---|---|---|")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="runs/monte_carlo", help="folder of the sweeps (default runs/monte_carlo)")
    parser.add_argument("--paper-seeds", type=int, default=200)
    parser.add_argument("--jsbsim-seeds", type=int, default=20)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--only", help="comma-separated campaign names (default: all)")
    args = parser.parse_args()
    out = Path(args.out).resolve()
    chosen = [c for c in CAMPAIGNS if not args.only or c.name in args.only.split(",")]
    lines = [HEADER]
    for c in chosen:
        seeds = args.paper_seeds if c.seeds_arg == "paper" else args.jsbsim_seeds
        cmd = sweep_command(c, seeds, args.workers, out)
        print("$", " ".join(["sitl", *cmd[3:]]), flush=True)
        subprocess.run(cmd, check=True, cwd=ROOT)
        lines += table_rows(c, out / c.name / "results.csv")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
