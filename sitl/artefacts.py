"""What a run leaves beside its summary.json: ``runlog.npz`` and ``recording.rrd`` (unless ``--no-record``) and,
with ``--plots``, the PNG figures under ``figures/``."""

from __future__ import annotations

from pathlib import Path

from sitl.runfile import RECORDING_NAME, RUNLOG_NAME, RunContext, save_run_npz
from sitl.runlog import RunLog
from sitl.scenario import Scenario


def write_run_artefacts(
    out_dir: Path,
    scenario: Scenario,
    log: RunLog,
    record: bool = True,
    plots: bool = False,
    method: str | None = None,
    plant: str | None = None,
) -> list[Path]:
    """What a run leaves beside summary.json: ``recording.rrd`` and ``runlog.npz`` (unless ``record`` is False)
    and, with ``plots``, the PNG figures under ``figures/``.  Returns the paths written."""
    ctx = RunContext.from_scenario(scenario, method, plant)
    written: list[Path] = []
    if record:
        from sitl.recorder import record_run  # imports rerun (about 0.3 s): only when a recording is asked for

        written.append(save_run_npz(out_dir / RUNLOG_NAME, ctx, log))
        rrd = record_run(ctx, log, out_dir / RECORDING_NAME)
        if rrd is not None:
            written.append(rrd)
    if plots:
        from sitl.plots import write_figures  # matplotlib only when figures are asked for

        written.extend(write_figures(ctx, log, out_dir / "figures"))
    return written
