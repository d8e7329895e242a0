"""docs/ground-station.md works as written: its commands and scripts are run against a wall-clock plant.

The page's blocks marked ``<!-- test: NAME -->`` are taken as they are; only the port is moved to a free one
(the page uses the scenario's 14601) and ``.venv/bin/`` is this environment's.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from _gcs_session import TANGENT, MavproxySession, mavproxy_path
from _mavlink_util import ROOT, free_bases

pytest.importorskip("MAVProxy")
pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]

PAGE = ROOT / "docs" / "ground-station.md"
DOC_PORT = 14601
DOC_BASE = 14600
BLOCK = re.compile(r"<!-- test: (?P<name>[\w.-]+) -->\n```\w*\n(?P<body>.*?)```", re.S)
#: What the session must print after some of the page's MAVProxy lines (and how long it may take [s]).
AFTER = {
    "param fetch": (r"Received (\d+) parameters", 60.0),
    "wp load mission.txt": (r"Sent all 5 waypoints", 30.0),
    "mode AUTO": (r"Mission complete, changing mode to RTL", 240.0),
    "link": (r"\(\d+ packets, .*?0 lost, 0.0% loss", 10.0),
    "arm throttle": (r"COMPONENT_ARM_DISARM: ACCEPTED", 10.0),
    "disarm": (r"COMPONENT_ARM_DISARM: FAILED", 10.0),
}
GUIDED_NEAR_M = 140.0
"""The guided loiter (WP_LOITER_RAD 120 set on the page) plus a margin [m]."""


def _blocks() -> dict[str, str]:
    return {m["name"]: m["body"] for m in BLOCK.finditer(PAGE.read_text(encoding="utf-8"))}


def _local(text: str, base: int) -> str:
    return text.replace(str(DOC_PORT), str(base + 1))


def _argv(line: str, base: int) -> list[str]:
    """A command line of the page, run with this environment's programs on a free port."""
    words = _local(line, base).split()
    if words[0] == ".venv/bin/sitl":
        return [sys.executable, "-m", "sitl.cli", *words[1:], "--set", f"mavlink.plant_base_port={base}",
                "--set", f"mavlink.swarm_base_port={base + 10}"]
    if words[0] == ".venv/bin/mavproxy.py":
        return [sys.executable, str(mavproxy_path()), *words[1:]]
    raise AssertionError(f"unexpected command on the page: {line}")


def test_the_page_has_what_the_test_runs() -> None:
    blocks = _blocks()
    assert {"plant", "mavproxy", "mission.txt", "mavproxy-session", "mavsdk", "pymavlink"} <= set(blocks)
    assert all(line in blocks["mavproxy-session"].splitlines() for line in AFTER)
    assert str(DOC_BASE + 1) in blocks["mavproxy"] and str(DOC_PORT) in blocks["mavsdk"]


def test_the_commands_of_the_page_work_as_written(tmp_path: Path) -> None:
    blocks = _blocks()
    base, _ = free_bases()
    plant = subprocess.Popen(_argv(blocks["plant"].strip(), base), cwd=ROOT, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    try:
        (tmp_path / "mission.txt").write_text(blocks["mission.txt"], encoding="ascii")
        mavproxy = _argv(blocks["mavproxy"].strip(), base)
        gcs = MavproxySession(base + 1, tmp_path, argv=mavproxy)
        try:
            gcs.expect(r"Detected vehicle 1:1", 60.0)
            for line in blocks["mavproxy-session"].splitlines():
                gcs.send(line)
                if line in AFTER:
                    gcs.expect(*AFTER[line])
                if line.startswith("guided "):
                    _, lat, lon, _alt = line.split()
                    gcs.wait_near(*TANGENT.to_ned_m(float(lat), float(lon)), GUIDED_NEAR_M, 240.0, hold_s=5.0)
        finally:
            out = gcs.close()
        assert "Traceback" not in out
        for name, expected in (("pymavlink", [r"vehicle 1 mode LOITER|vehicle 1 mode RTL", r"ARSPD_FBW_MAX",
                                             r"COMMAND_ACK \{command : 176, result : 0"]),
                               ("mavsdk", [r"health ok, version 0 1 0", r"parameters \d+",
                                           r"mission items on the vehicle 3", r"flight mode MISSION",
                                           r"flight mode RETURN_TO_LAUNCH"])):
            script = tmp_path / f"gcs_{name}.py"  # the names the page gives them
            script.write_text(_local(blocks[name], base), encoding="utf-8")
            done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True,
                                  timeout=120, check=False)
            assert done.returncode == 0, done.stdout + done.stderr
            for pattern in expected:
                assert re.search(pattern, done.stdout), (name, pattern, done.stdout)
    finally:
        plant.send_signal(signal.SIGINT)
        plant.wait(timeout=30)
