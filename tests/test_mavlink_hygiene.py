"""Process hygiene of `sitl run` over MAVLink: Ctrl-C, a child killed, the supervisor killed.

After each, no process of the run is left and every UDP port it bound is free again.
"""

from __future__ import annotations

import json
import signal
import subprocess
from pathlib import Path

import pytest
from _mavlink_util import (
    N_UAV,
    ROOT,
    SCENARIO,
    children_of,
    free_bases,
    load_parts,
    port_free,
    port_sets,
    processes_with,
    sitl_argv,
    wait_for,
)

pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]

#: Long enough never to finish during a test [s of sim time].
LONG_S = 600.0
START_TIMEOUT_S = 60.0
#: Ticks the first plant process must have flown before the test interrupts (the others may be a tick behind).
MIN_TICKS = 25
EXIT_TIMEOUT_S = 30.0
#: Several processes of each kind, so a teardown has more than one child to stop.
GROUPING = ("--plants-per-process", "2", "--agents-per-process", "2")


def _start(out: Path) -> tuple[subprocess.Popen[str], list[int]]:
    plant_base, swarm_base = free_bases()
    ports = [b + k for b in (plant_base, swarm_base) for k in range(1, N_UAV + 1)]
    proc = subprocess.Popen(
        sitl_argv("run", str(SCENARIO), "--out", str(out), "--quiet", "--no-record", "--set", f"duration_s={LONG_S}",
                  *port_sets(plant_base, swarm_base), *GROUPING),
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    progress = out / "parts" / "progress_1.txt"
    def flying() -> bool:
        return progress.is_file() and int(progress.read_text().split()[0]) >= MIN_TICKS

    assert wait_for(flying, START_TIMEOUT_S), "the run did not start flying"
    return proc, ports


def _assert_clean(out: Path, ports: list[int]) -> None:
    assert wait_for(lambda: not processes_with(str(out)), EXIT_TIMEOUT_S), processes_with(str(out))
    busy = [p for p in ports if not port_free(p)]
    assert not busy, f"ports still bound: {busy}"


def test_sigint_to_sitl_run_stops_everything_and_summarises(tmp_path: Path) -> None:
    proc, ports = _start(tmp_path)
    n_children = len(children_of(proc.pid))
    assert n_children == 6
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=EXIT_TIMEOUT_S)
    assert proc.returncode == 130, err
    summary = json.loads((tmp_path / "summary.json").read_text())
    flown = {k: int(v["ticks_done"]) for k, v in load_parts(tmp_path).items()}
    assert not summary["completed"] and summary["sim_time_s"] > 0, (flown, err)
    _assert_clean(tmp_path, ports)


def test_sigkill_of_one_child_tears_the_run_down(tmp_path: Path) -> None:
    proc, ports = _start(tmp_path)
    agents = [pid for pid in children_of(proc.pid) if " agent " in Path(f"/proc/{pid}/cmdline").read_bytes()
              .replace(b"\0", b" ").decode()]
    assert agents
    subprocess.run(["kill", "-KILL", str(agents[0])], check=True)
    _, err = proc.communicate(timeout=EXIT_TIMEOUT_S)
    assert proc.returncode == 3
    assert "stopped with signal 9 (SIGKILL)" in err and err.count("\n") == 1, err
    _assert_clean(tmp_path, ports)


def test_sigkill_of_the_supervisor_leaves_no_orphan(tmp_path: Path) -> None:
    proc, ports = _start(tmp_path)
    proc.kill()
    proc.communicate(timeout=EXIT_TIMEOUT_S)
    _assert_clean(tmp_path, ports)
