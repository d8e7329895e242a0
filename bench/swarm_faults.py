"""Effect of swarm-link faults on the margins (issue 7): ideal link vs delay and loss on agent-to-agent messages.

    .venv/bin/python bench/swarm_faults.py [--jsbsim] [--out DIR]

paper_5uav (20 Hz, in-process) with the ideal link, 100 ms delay, 20% loss, and both; with ``--jsbsim`` also
jsbsim_5uav over MAVLink (50 Hz: 100 ms = 5 ticks) with no fault and with both faults (each run about half a
minute).  Prints a markdown table of min separation, obstacle clearance, observer convergence, the largest
observer error after it, and the formation error over the last 5 s.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from sitl.metrics import summarize
from sitl.run import run_scenario
from sitl.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent

PAPER_CASES = (
    ("ideal", ()),
    ("100 ms delay", ("swarm_link.delay_ticks=2",)),
    ("20% loss", ("swarm_link.delay_ticks=0", "swarm_link.loss_prob=0.2")),
    ("100 ms delay + 20% loss", ("swarm_link.delay_ticks=2", "swarm_link.loss_prob=0.2")),
)
JSBSIM_PORTS = ("mavlink.plant_base_port=17900", "mavlink.swarm_base_port=17950")
JSBSIM_CASES = (
    ("ideal", ("swarm_link.delay_ticks=0", "swarm_link.loss_prob=0.0")),
    ("100 ms delay + 20% loss", ("swarm_link.delay_ticks=5", "swarm_link.loss_prob=0.2")),
)
HEADER = ("| scenario | link | min separation [m] | min clearance [m] | collisions | observer converged [s] | "
          "observer settled [s] | max observer position error after convergence [m] | "
          "formation error, last 5 s [m] |\n|---|---|---|---|---|---|---|---|---|")


def _secs(x: float | None) -> str:
    return "never" if x is None else f"{x:.2f}"


def row(name: str, case: str, s: dict) -> str:
    peak = (s.get("observer_error_max_after_converged") or {}).get("position_m")
    cells = [name, case, f"{s['min_separation_m']:.3f}", f"{s['min_obstacle_clearance_m']:.3f}", str(s["collisions"]),
             _secs(s["observer_converged_s"]), _secs(s["observer_settled_s"]),
             "-" if peak is None else f"{peak:.4f}", f"{s['mean_formation_error_last_5s_m']:.4f}"]
    return "| " + " | ".join(cells) + " |"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--jsbsim", action="store_true", help="also fly jsbsim_5uav over MAVLink")
    parser.add_argument("--out", default="runs/swarm_faults", help="run folders of the JSBSim cases")
    args = parser.parse_args()
    lines = [HEADER]
    for case, sets in PAPER_CASES:
        s = load_scenario(ROOT / "scenarios" / "paper_5uav.toml", sets)
        lines.append(row("paper_5uav", case, summarize(s, run_scenario(s))))
        print(lines[-1], flush=True)
    if args.jsbsim:
        for k, (case, sets) in enumerate(JSBSIM_CASES):
            out = Path(args.out) / f"jsbsim_{k}"
            cmd = [sys.executable, "-m", "sitl.cli", "run", str(ROOT / "scenarios" / "jsbsim_5uav.toml"), "--out",
                   str(out), "--quiet", "--no-record", *[a for x in (*sets, *JSBSIM_PORTS) for a in ("--set", x)]]
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            lines.append(row("jsbsim_5uav", case, json.loads((out / "summary.json").read_text())))
            print(lines[-1], flush=True)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
