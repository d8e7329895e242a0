"""What recording costs: the same scenario flown with and without writing recording.rrd (+ runlog.npz), in one process.

    .venv/bin/python bench/recording_overhead.py [SCENARIO] [--repeats N]
    .venv/bin/python bench/recording_overhead.py scenarios/grid_1000.toml --repeats 1

Prints the wall time of the run alone, of the recording alone (rrd + npz, timed directly), their ratio (target:
at most 10 %), all outputs (summary + rrd + npz) against the flight (target at scale: at most 50 %, under 100 MB),
and the one-off cost a process pays on its first recording: importing rerun (measured in a fresh interpreter) and
the first call.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sitl.metrics import summarize
from sitl.recorder import record_run
from sitl.run import RunLog, run_scenario
from sitl.runfile import RECORDING_NAME, RUNLOG_NAME, RunContext, save_run_npz
from sitl.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parent.parent

DEFAULT_SCENARIO = ROOT / "scenarios" / "paper_5uav.toml"
DEFAULT_REPEATS = 3
#: Targets: recording costs at most this fraction of the run's time; all outputs (summary included) at most this
#: fraction, in at most this many MB (the large-swarm target).
TARGET_FRACTION = 0.10
OUTPUTS_TARGET_FRACTION = 0.5
OUTPUTS_TARGET_MB = 100.0
IMPORT_PROBE = (
    "import time, numpy; t = time.perf_counter(); import rerun, rerun.blueprint; "
    "print(time.perf_counter() - t)"
)


def _record(scenario: Scenario, log: RunLog, folder: Path) -> float:
    t0 = time.perf_counter()
    record_run(scenario, log, folder / RECORDING_NAME)
    save_run_npz(folder / RUNLOG_NAME, RunContext.from_scenario(scenario), log)
    return time.perf_counter() - t0


def _summary(scenario: Scenario, log: RunLog) -> float:
    t0 = time.perf_counter()
    summarize(scenario, log)
    return time.perf_counter() - t0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default=str(DEFAULT_SCENARIO))
    parser.add_argument("--repeats", type=int, default=DEFAULT_REPEATS)
    args = parser.parse_args()
    s = load_scenario(args.scenario)
    import_s = float(subprocess.run([sys.executable, "-c", IMPORT_PROBE], capture_output=True, text=True,
                                    check=True).stdout)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        first_log = run_scenario(s)
        first_call_s = _record(s, first_log, folder)
        run_s, run_rec_s, rec_s, sum_s = [], [], [], []
        for _ in range(args.repeats):
            log = run_scenario(s)  # without recording
            run_s.append(log.wall_time_s)
            t0 = time.perf_counter()
            log = run_scenario(s)  # with recording
            sum_s.append(_summary(s, log))
            rec_s.append(_record(s, log, folder))
            run_rec_s.append(time.perf_counter() - t0)
        size_mb = (folder / RECORDING_NAME).stat().st_size / 1e6
        npz_mb = (folder / RUNLOG_NAME).stat().st_size / 1e6
    run_med, rec_med, both_med = (statistics.median(x) for x in (run_s, rec_s, run_rec_s))
    ticks, n = s.n_ticks, s.n_uav
    print(f"scenario {s.name}: {ticks} ticks x {n} UAVs ({s.duration_s:g} s sim), {args.repeats} repeats, medians")
    print(f"  run without recording        {run_med:8.3f} s   (runs: {', '.join(f'{x:.3f}' for x in run_s)})")
    print(f"  run with recording           {both_med:8.3f} s   (runs: {', '.join(f'{x:.3f}' for x in run_rec_s)})")
    print(f"  recording alone (rrd + npz)  {rec_med:8.3f} s   ({rec_med / (ticks * n) * 1e6:.2f} us per agent-tick;"
          f" {size_mb:.1f} MB rrd)")
    ratio = rec_med / run_med
    verdict = "OK" if ratio <= TARGET_FRACTION else "OVER TARGET"
    print(f"  recording / run              {100 * ratio:8.1f} %   (target <= {100 * TARGET_FRACTION:.0f} %: {verdict})")
    out_ratio, out_mb = (rec_med + statistics.median(sum_s)) / run_med, size_mb + npz_mb
    verdict = "OK" if out_ratio <= OUTPUTS_TARGET_FRACTION and out_mb <= OUTPUTS_TARGET_MB else "OVER TARGET"
    print(f"  all outputs / run            {100 * out_ratio:8.1f} %   (summary {statistics.median(sum_s):.3f} s; "
          f"{size_mb:.1f} MB rrd + {npz_mb:.1f} MB npz; at scale: <= {100 * OUTPUTS_TARGET_FRACTION:.0f} % and "
          f"<= {OUTPUTS_TARGET_MB:g} MB: {verdict})")
    print(f"  once per process: import rerun {import_s:.3f} s, first recording {first_call_s:.3f} s"
          f" -> a single `sitl run` pays {100 * (import_s + first_call_s) / run_med:.1f} % of this run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
