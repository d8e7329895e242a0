"""Bench: do a run's outputs tell the truth when it is interrupted, cut by a dead process, or flown beside another?

Run from the repository root:

    .venv/bin/python bench/honest_runs.py                  # 10 pairs each way, SIGINT at 3 s and 6 s, SIGKILLs
    .venv/bin/python bench/honest_runs.py --pairs 3

Cases (``jsbsim_5uav`` over MAVLink in lockstep; every one is compared with a solo run of the same length):

* *pair, fixed ports*: two ``sitl run`` of the scenario's own ports started at the same instant.  Expected: one
  exits 2 with one line, the other flies the solo trajectory bit for bit.
* *pair, free blocks*: the same with ``plant_base_port = swarm_base_port = 0``.  Expected: both fly the solo
  trajectory bit for bit.
* *SIGINT to the process group* at 3 s and 6 s (a terminal's Ctrl-C), and *SIGKILL* of the agent process and of
  the plant process.  Expected: a summary that says ``completed false``, counts only the ticks flown (its
  positions are the start of the solo run's), names the dead process, and no process left.

Prints one row per case: runs, how many behaved as expected, and what the others did.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "jsbsim_5uav.toml"
AUTO = ["--set", "mavlink.plant_base_port=0", "--set", "mavlink.swarm_base_port=0"]
#: Sim time of the runs flown side by side [s].
PAIR_S = 15.0
TIMEOUT_S = 300.0


def start(out: Path, *extra: str) -> subprocess.Popen[str]:
    argv = [sys.executable, "-m", "sitl.cli", "run", str(SCENARIO), "--out", str(out), "--quiet", *extra]
    return subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def finish(proc: subprocess.Popen[str]) -> tuple[int, str]:
    _, err = proc.communicate(timeout=TIMEOUT_S)
    return proc.returncode, err


def positions(out: Path) -> np.ndarray | None:
    path = out / "runlog.npz"
    if not path.is_file():
        return None
    with np.load(path) as data:
        return data["position_m"]


def leftovers(out: Path) -> int:
    """Live processes whose command line names ``out``."""
    n = 0
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                n += str(out) in (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
    return n


def pair(tmp: Path, extra: list[str], solo: np.ndarray, fixed: bool) -> str | None:
    """None when the pair behaved as expected, else what went wrong."""
    outs = [tmp / "a", tmp / "b"]
    procs = [start(o, "--set", f"duration_s={PAIR_S}", *extra) for o in outs]
    got = [(*finish(p), positions(o)) for p, o in zip(procs, outs, strict=True)]
    codes = sorted(c for c, _, _ in got)
    if fixed:
        if codes != [0, 2]:
            return f"exit codes {codes}"
        loser = next(e for c, e, _ in got if c == 2)
        if len(loser.splitlines()) != 1:
            return f"the second run said {len(loser.splitlines())} lines"
        winner = next(p for c, _, p in got if c == 0)
        return None if winner is not None and np.array_equal(winner, solo) else "the first run's trajectory differs"
    if codes != [0, 0]:
        return f"exit codes {codes}"
    return None if all(p is not None and np.array_equal(p, solo) for _, _, p in got) else "a trajectory differs"


def cut(tmp: Path, how: str, solo: np.ndarray) -> str | None:
    """A run stopped by ``how`` (``sigint3``, ``sigint6``, ``kill-agent``, ``kill-plant``); None when honest."""
    proc = start(tmp, *AUTO)
    if how.startswith("sigint"):
        time.sleep(float(how[len("sigint"):]))
        os.killpg(proc.pid, signal.SIGINT)
        want = 130
    else:
        time.sleep(4.0)
        kind = how.split("-")[1]
        for entry in Path("/proc").iterdir():
            if entry.name.isdigit():
                try:
                    cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                except OSError:
                    continue
                if f"sitl.cli {kind} " in cmd and str(tmp) in cmd:
                    os.kill(int(entry.name), signal.SIGKILL)
        want = 3
    code, err = finish(proc)
    if not (tmp / "summary.json").is_file():
        return f"exit {code}, no summary: {err.strip().splitlines()[-1] if err.strip() else ''}"
    summary = json.loads((tmp / "summary.json").read_text())
    pos = positions(tmp)
    problems = []
    if code != want:
        problems.append(f"exit {code}")
    if summary["completed"] or not summary["sim_time_s"] > 0 or pos is None:
        problems.append("not a partial run")
    elif not np.array_equal(pos, solo[: pos.shape[0]]) or summary["collisions"] != 0:
        problems.append("what it flew is not the start of the solo run")
    if want == 3 and "process_died" not in summary:
        problems.append("the dead process is not named")
    time.sleep(1.0)
    if leftovers(tmp):
        problems.append("a process was left")
    return "; ".join(problems) or None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pairs", type=int, default=10, help="repetitions of each pair case")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        for name, extra in (("solo_short", ["--set", f"duration_s={PAIR_S}", *AUTO]), ("solo", AUTO)):
            code, err = finish(start(tmp / name, *extra))
            assert code == 0, err
        solo_short, solo = positions(tmp / "solo_short"), positions(tmp / "solo")
        assert solo_short is not None and solo is not None
        rows = []
        for label, fixed in (("pair, fixed ports", True), ("pair, free blocks", False)):
            bad = []
            for k in range(args.pairs):
                extra = AUTO if not fixed else ["--set", f"mavlink.plant_base_port={18000 + 40 * k}",
                                                "--set", f"mavlink.swarm_base_port={18020 + 40 * k}"]
                bad.append(pair(tmp / f"{label[:4]}{fixed}{k}", extra, solo_short, fixed))
            rows.append((label, args.pairs, [b for b in bad if b]))
        for how in ("sigint3", "sigint6", "kill-agent", "kill-plant"):
            problem = cut(tmp / how, how, solo)
            rows.append((how, 1, [problem] if problem else []))
    print(f"{'case':<20} {'runs':>5} {'as expected':>12}  otherwise")
    for label, n, bad in rows:
        print(f"{label:<20} {n:>5} {n - len(bad):>12}  {'; '.join(bad)}")


if __name__ == "__main__":
    main()
