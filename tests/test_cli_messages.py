"""What the command line says in the small cases: a summary with nothing flown, a duplicated UAV id, an agent with
no plant in wall-clock mode, a plant started by hand, and a headless viewer that does not start."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from _mavlink_util import free_bases, port_sets, sitl_argv

from sitl import screenshot
from sitl.commands import _table, main
from sitl.metrics import summarize
from sitl.run import run_scenario
from sitl.runlog import RunLog
from sitl.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
JSBSIM = str(ROOT / "scenarios" / "jsbsim_5uav.toml")
PAPER = ROOT / "scenarios" / "paper_5uav.toml"


def test_a_log_with_no_flown_sample_is_summarised_as_such() -> None:
    s = load_scenario(PAPER)
    log = RunLog.allocate(s.n_ticks, s.n_uav)  # all zeros: every UAV "at the origin", which never happened
    log.states_missing = True
    summary = summarize(s, log)
    assert summary["flown_samples"] == 0 and summary["completed"] is False and summary["sim_time_s"] == 0.0
    assert summary["collisions"] is None and summary["min_separation_m"] is None
    table = _table(summary)
    assert "no tick flown" in table and "n/a" in table and "0.000 m" not in table


def test_the_table_says_never_for_an_observer_that_did_not_converge() -> None:
    s = load_scenario(PAPER, ["duration_s=0.5"])
    summary = summarize(s, run_scenario(s))
    assert summary["observer_converged_s"] is None
    line = next(ln for ln in _table(summary).splitlines() if "observer converged" in ln)
    assert line.split()[-1] == "never"


def test_a_uav_named_twice_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plant", JSBSIM, "--uav", "1,1"]) == 2
    assert capsys.readouterr().err == "error: --uav: each UAV once, got '1,1'\n"


def test_an_agent_without_its_plant_says_so_in_wall_clock_mode() -> None:
    proc = subprocess.run(sitl_argv("agent", JSBSIM, "--uav", "1", "--clock", "wall", "--quiet",
                                    "--set", "mavlink.timeout_s=1.0", "--set", "mavlink.failsafe_wait_s=0.5",
                                    *port_sets(*free_bases())),
                          cwd=ROOT, capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 3
    assert "wall-clock timeout" in proc.stderr and "lockstep" not in proc.stderr, proc.stderr


@pytest.mark.jsbsim
def test_a_plant_started_by_hand_says_where_it_listens_and_what_it_flew() -> None:
    plant_base, swarm_base = free_bases()
    proc = subprocess.run(sitl_argv("plant", JSBSIM, "--uav", "2", "--duration", "0.2", "--clock", "wall",
                                    *port_sets(plant_base, swarm_base)),
                          cwd=ROOT, capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr
    first, last = proc.stdout.splitlines()[0], proc.stdout.splitlines()[-1]
    assert f"UAV 2 on udp 127.0.0.1:{plant_base + 2}" in first and "wall clock" in first
    assert "flew 10 of 10 ticks" in last


def test_the_headless_viewer_failure_message_names_the_driver() -> None:
    import tempfile

    with tempfile.TemporaryFile() as err:
        err.write(b"Error: no suitable adapter found\n")
        text = screenshot.viewer_failed(err)
    assert "mesa-vulkan-drivers" in text and "no suitable adapter found" in text
