"""A MAVLink run's outputs say what happened and nothing else: Ctrl-C to the whole process group, a child killed
mid-run, two runs of one scenario started at the same instant, and the plant's extras in the recording.

Every interrupted or cut run is compared with a solo run of the same scenario: what it flew must be exactly the
start of that run (lockstep is repeatable bit for bit), and its summary must count only the ticks it flew.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _mavlink_util import (
    ROOT,
    SCENARIO,
    flown_ticks,
    free_bases,
    port_free,
    port_sets,
    processes_with,
    sitl_argv,
    wait_for,
)
from test_recorder import _event_texts, _store, _verify

from sitl.safety import pairwise_separation

pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]

AUTO_PORTS = ("--set", "mavlink.plant_base_port=0", "--set", "mavlink.swarm_base_port=0")
#: Sim time of the runs started side by side [s].
PAIR_S = 15.0
#: Sim time of the solo run the interrupted runs are compared with [s]; they are cut after 60-300 ticks (1-6 s).
SOLO_S = 40.0
#: The tests that compare with the solo run share one pytest-xdist worker, so that it is flown once.
SOLO_GROUP = pytest.mark.xdist_group("honest_runs_solo")
RUN_TIMEOUT_S = 240.0
#: How long a run may take to start flying [s of wall time].
START_TIMEOUT_S = 60.0
#: Ctrl-C this soon after the start reaches ``sitl run`` while it imports its modules [s]: the interpreter starts in
#: about 0.04 s and the modules take about 0.4 s more on the 2-core machine, so these hold from half to twice its
#: speed.  (Before the entry point noted the signal, some instants in this window gave a numpy ImportError
#: traceback, and some the one line but exit -2.)
IMPORTING_S = (0.1, 0.15, 0.2)
EXIT_BAD_INPUT, EXIT_CHILD_DIED, EXIT_INTERRUPTED = 2, 3, 130
#: Plant extras a JSBSim recording must show.
EXTRAS = ("altitude_m", "roll_rad", "airspeed_m_s", "throttle", "failsafe", "wind_north_m_s", "wind_east_m_s")


def _start(out: Path, *extra: str) -> subprocess.Popen[str]:
    """``sitl run`` of the default JSBSim scenario in a process group of its own (as a terminal starts it)."""
    return subprocess.Popen(sitl_argv("run", str(SCENARIO), "--out", str(out), "--quiet", *extra), cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _finish(proc: subprocess.Popen[str]) -> tuple[int, str]:
    try:
        _, err = proc.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, err


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text(encoding="utf-8"))


def _positions(out: Path) -> np.ndarray:
    with np.load(out / "runlog.npz") as data:
        return data["position_m"]


def _assert_no_process_left(out: Path) -> None:
    assert wait_for(lambda: not processes_with(str(out)), 10.0), "a process of the run is still alive"


def _assert_nothing_left(out: Path, summary: dict) -> None:
    _assert_no_process_left(out)
    base = summary["plant_base_port"]
    assert all(port_free(base + i) for i in range(1, summary["n_uav"] + 1)), "a port of the run is still bound"


def _solo_positions(out: Path, duration_s: float) -> np.ndarray:
    """Positions (T+1, N, 2) of a run of ``duration_s`` alone on free ports, which must end with exit code 0."""
    code, err = _finish(_start(out, "--set", f"duration_s={duration_s}", *AUTO_PORTS))
    assert code == 0, err
    return _positions(out)


@pytest.fixture(scope="module")
def solo(tmp_path_factory: pytest.TempPathFactory) -> np.ndarray:
    """Positions of a solo run of ``SOLO_S``: the interrupted runs stop within its first seconds."""
    return _solo_positions(tmp_path_factory.mktemp("solo"), SOLO_S)


def _assert_start_of(out: Path, summary: dict, solo: np.ndarray) -> None:
    """What ``out`` flew is exactly the start of the solo run, and its summary counts just those ticks."""
    pos = _positions(out)
    k = pos.shape[0] - 1
    assert k > 0 and summary["sim_time_s"] == pytest.approx(k * summary["control_dt_s"], abs=1e-9)
    assert summary["flown_samples"] == k + 1
    np.testing.assert_array_equal(pos, solo[: k + 1])
    assert summary["min_separation_m"] == pytest.approx(float(pairwise_separation(solo[: k + 1]).min()), abs=1e-9)
    assert summary["collisions"] == 0
    assert _verify(out / "recording.rrd").returncode == 0


def _flown_ticks(out: Path) -> int:
    """Ticks UAV 1's plant of the run in ``out`` has flown so far."""
    return flown_ticks(out / "parts" / "progress_1.txt")


@SOLO_GROUP
@pytest.mark.parametrize("after_ticks", [60, 300])
def test_ctrl_c_to_the_process_group_keeps_the_part_flown(tmp_path: Path, solo: np.ndarray, after_ticks: int) -> None:
    proc = _start(tmp_path, *AUTO_PORTS)
    assert wait_for(lambda: _flown_ticks(tmp_path) >= after_ticks, START_TIMEOUT_S), "the run did not start flying"
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: every process of the group gets it
    code, err = _finish(proc)
    assert code == EXIT_INTERRUPTED, err
    summary = _summary(tmp_path)
    assert summary["completed"] is False
    _assert_start_of(tmp_path, summary, solo)
    _assert_nothing_left(tmp_path, summary)


@pytest.mark.parametrize("after_s", IMPORTING_S)
def test_ctrl_c_while_importing_is_one_line_and_writes_nothing(tmp_path: Path, after_s: float) -> None:
    """Ctrl-C while ``sitl run`` imports its modules: exit 130 with one line, no traceback, nothing written."""
    proc = _start(tmp_path, *AUTO_PORTS)
    time.sleep(after_s)
    os.killpg(proc.pid, signal.SIGINT)
    code, err = _finish(proc)
    assert code == EXIT_INTERRUPTED and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "summary.json").exists()
    _assert_no_process_left(tmp_path)


def _child(out: Path, kind: str) -> int:
    pids = [p for p in processes_with(str(out)) if f"sitl.cli {kind} " in Path(f"/proc/{p}/cmdline").read_bytes()
            .replace(b"\0", b" ").decode()]
    assert len(pids) == 1, pids
    return pids[0]


@SOLO_GROUP
@pytest.mark.parametrize("kind", ["agent", "plant"])
def test_a_child_killed_mid_run_leaves_a_summary_that_names_it(tmp_path: Path, solo: np.ndarray, kind: str) -> None:
    proc = _start(tmp_path, *AUTO_PORTS)
    assert wait_for(lambda: _flown_ticks(tmp_path) > 200, START_TIMEOUT_S), "the run did not start flying"
    os.kill(_child(tmp_path, kind), signal.SIGKILL)
    code, err = _finish(proc)
    assert code == EXIT_CHILD_DIED, err
    assert f"{kind}[1,2,3,4,5]" in err and "SIGKILL" in err
    summary = _summary(tmp_path)
    assert summary["completed"] is False
    died = summary["process_died"]
    assert died["name"] == f"{kind}[1,2,3,4,5]" and "SIGKILL" in died["how"]
    assert died["flown_until_s"] == pytest.approx(summary["sim_time_s"])
    _assert_start_of(tmp_path, summary, solo)
    texts = _event_texts(tmp_path / "recording.rrd")
    assert any(f"{kind}[1,2,3,4,5] stopped with signal 9" in x for x in texts)
    if kind == "agent":  # its plants flew on alone: each one's link-loss failsafe is in the summary and recording
        assert summary["failsafe_events"] == summary["n_uav"]
        assert sum("link-loss failsafe" in x for x in texts) == summary["n_uav"]
        _assert_extras_recorded(tmp_path / "recording.rrd")
    _assert_nothing_left(tmp_path, summary)


def _assert_extras_recorded(rrd: Path) -> None:
    """altitude, roll, airspeed, throttle, the failsafe flag and the wind, read back from the recording."""
    store = _store(rrd)
    paths = store.schema().entity_paths()
    for name in EXTRAS:
        assert f"/plots/extra/{name}" in paths, name
    path = "/plots/extra/airspeed_m_s"
    rows = [row for c in store.stream().filter(content=path) if not c.is_static and c.entity_path == path
            for row in c.to_record_batch().column("Scalars:scalars").to_pylist()]
    airspeed = np.array([x for row in rows for x in row], dtype=float)
    assert airspeed.size > 0 and airspeed.min() > 12.0 and airspeed.max() < 30.0


def _pair(tmp_path: Path, *extra: str) -> list[tuple[int, str, Path]]:
    """Two runs of the scenario started at the same instant; (exit code, stderr, folder) of each."""
    outs = [tmp_path / "a", tmp_path / "b"]
    procs = [_start(out, "--set", f"duration_s={PAIR_S}", *extra) for out in outs]
    return [(*_finish(p), out) for p, out in zip(procs, outs, strict=True)]


@pytest.fixture(scope="module")
def solo_short(tmp_path_factory: pytest.TempPathFactory) -> np.ndarray:
    """Positions of a solo run of ``PAIR_S``, the length of the runs started in pairs."""
    return _solo_positions(tmp_path_factory.mktemp("solo_short"), PAIR_S)


def test_a_second_run_on_the_same_ports_fails_at_once_and_the_first_flies_as_alone(
        tmp_path: Path, solo_short: np.ndarray) -> None:
    runs = _pair(tmp_path, *port_sets(*free_bases()))
    codes = sorted(code for code, _, _ in runs)
    assert codes == [0, EXIT_BAD_INPUT], runs
    for code, err, out in runs:
        if code == EXIT_BAD_INPUT:
            assert len(err.splitlines()) == 1 and "already in use" in err, err
            assert not (out / "summary.json").exists()
        else:
            np.testing.assert_array_equal(_positions(out), solo_short)


def test_two_runs_on_free_blocks_fly_side_by_side_as_alone(tmp_path: Path, solo_short: np.ndarray) -> None:
    runs = _pair(tmp_path, *AUTO_PORTS)
    for code, err, out in runs:
        assert code == 0, err
        np.testing.assert_array_equal(_positions(out), solo_short)
        assert _summary(out)["rejected_packets_total"] == 0
    assert _summary(runs[0][2])["plant_base_port"] != _summary(runs[1][2])["plant_base_port"]


def test_ctrl_c_after_the_command_returned_is_ignored(tmp_path: Path) -> None:
    """A SIGINT once the command has returned (the interpreter shutting down after a completed run) changes
    neither the exit code nor stderr: it is sent here right after ``main`` returns, deterministically."""
    out = tmp_path / "grid.toml"
    script = ("import os, signal, sys\nfrom sitl.cli import main\n"
              f"code = main(['generate', 'scenarios/paper_5uav.toml', '--uavs', '9', '--out', {str(out)!r}])\n"
              "os.kill(os.getpid(), signal.SIGINT)\nsys.exit(code)\n")
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert out.is_file()
