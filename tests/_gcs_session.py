"""Helpers of the ground-station acceptance tests: a scripted MAVProxy session (no GUI) and a mission file."""

from __future__ import annotations

import hashlib
import math
import queue
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from aircraft.geodesy import LocalTangent

HOME_LAT, HOME_LON, HOME_ALT_M = 47.397742, 8.545594, 0.0
"""jsbsim_5uav's home point (the scenario's defaults)."""
TANGENT = LocalTangent(HOME_LAT, HOME_LON)
MAVPROXY_MODULES = "cmdlong,mode,arm,param,wp,link,signing"
#: The operator's passphrase of the tests: MAVProxy's ``signing key`` turns it into the key (SHA-256 of it).
OPERATOR_PASSPHRASE = "formation-sitl-operator"
#: A session's plant would fly this long [s of sim time]; the test stops it when done.
RUN_S = 900.0
#: A wall-clock plant of a session flies this many sim seconds per wall second (``--speedup``, as ArduPilot SITL's).
SPEEDUP = 3.0
#: Acceptance radius of every waypoint of a session's mission [m] (param2 of the mission items).
RADIUS_M = 30.0
#: How far off a loiter or home circle the aircraft may be while it loiters [m].
NEAR_M = 20.0


def mavproxy_path() -> Path:
    path = Path(sys.executable).parent / "mavproxy.py"
    if not path.is_file():
        pytest.skip("mavproxy.py is not installed in this environment")
    return path


def operator_key_file(folder: Path, passphrase: str = OPERATOR_PASSPHRASE) -> tuple[Path, bytes]:
    """A run's operator key as ``mavlink.signing_key_file`` wants it (64 hex digits), from a MAVProxy passphrase;
    the file and the 32-byte key."""
    key = hashlib.sha256(passphrase.encode("ascii")).digest()
    path = folder / "operator.key"
    path.write_text(key.hex() + "\n", encoding="ascii")
    return path, key


def write_mission(path: Path, points_ned: list[tuple[float, float]], radius_m: float, alt_m: float) -> Path:
    """A QGC WPL 110 file: home, then a NAV_WAYPOINT per local NED point with acceptance radius ``radius_m``."""
    lines = ["QGC WPL 110", f"0\t1\t0\t16\t0\t0\t0\t0\t{HOME_LAT:.7f}\t{HOME_LON:.7f}\t{HOME_ALT_M:.2f}\t1"]
    for seq, (n, e) in enumerate(points_ned, start=1):
        lat, lon = TANGENT.to_geodetic_deg(n, e)
        lines.append(f"{seq}\t0\t3\t16\t0\t{radius_m:g}\t0\t0\t{lat:.7f}\t{lon:.7f}\t{alt_m:.2f}\t1")
    path.write_text("\n".join(lines) + "\n", encoding="ascii")
    return path


class MavproxySession:
    """MAVProxy with stdin piped, connected to a plant endpoint on ``port`` (or run as ``argv``) with its
    ``modules``; its output is read as it comes."""

    def __init__(self, port: int, cwd: Path, argv: list[str] | None = None, modules: str = MAVPROXY_MODULES) -> None:
        self.proc = subprocess.Popen(
            argv or [sys.executable, str(mavproxy_path()), f"--master=udpout:127.0.0.1:{port}", "--no-state",
                     f"--default-modules={modules}", "--mav20"],
            cwd=cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def send(self, line: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout_s: float) -> re.Match[str]:
        """Wait for an output line matching ``pattern``; fail with the output seen so far."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                tail = "\n".join(self.seen[-40:])
                raise AssertionError(f"no {pattern!r} within {timeout_s} s; last output:\n{tail}")
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                continue
            self.seen.append(line)
            if m := rx.search(line):
                return m

    def command(self, line: str, pattern: str, timeout_s: float = 10.0) -> re.Match[str]:
        self.send(line)
        return self.expect(pattern, timeout_s)

    def poll(self, line: str, pattern: str, timeout_s: float = 10.0, period_s: float = 0.5) -> re.Match[str]:
        """Send ``line`` every ``period_s`` until an output line matches ``pattern``: a ``status`` query prints
        nothing until MAVProxy has received the message once, so one query right after the link is up can miss."""
        deadline = time.monotonic() + timeout_s
        while True:
            self.send(line)
            try:
                return self.expect(pattern, min(period_s, max(deadline - time.monotonic(), 0.0)))
            except AssertionError:
                if time.monotonic() >= deadline:
                    raise AssertionError(f"no {pattern!r} for {line!r} within {timeout_s} s; last output:\n"
                                         + "\n".join(self.seen[-40:])) from None

    def position_sample(self) -> tuple[float, float, float]:
        """The vehicle's sim time [s] and position from GLOBAL_POSITION_INT, in jsbsim_5uav's local frame [m]."""
        m = self.poll("status GLOBAL_POSITION_INT", r"GLOBAL_POSITION_INT \{time_boot_ms : (\d+), lat : (-?\d+), "
                      r"lon : (-?\d+)")
        return (int(m.group(1)) / 1000.0, *TANGENT.to_ned_m(int(m.group(2)) / 1e7, int(m.group(3)) / 1e7))

    def position_ned(self) -> tuple[float, float]:
        """The vehicle's position from GLOBAL_POSITION_INT, in jsbsim_5uav's local frame [m]."""
        return self.position_sample()[1:]

    def wait_near(self, north: float, east: float, within_m: float, timeout_s: float,
                  hold_s: float = 0.0) -> None:
        """Poll the position until it stays within ``within_m`` of the point for ``hold_s`` [s of the vehicle's
        sim time, so that a lockstep run, faster than real time, holds as long as a wall-clock one]; give up
        after ``timeout_s`` [s of wall time]."""
        deadline = time.monotonic() + timeout_s
        since: float | None = None
        while time.monotonic() < deadline:
            t_s, n, e = self.position_sample()
            if math.hypot(n - north, e - east) <= within_m:
                since = since if since is not None else t_s
                if t_s - since >= hold_s:
                    return
            else:
                since = None
            time.sleep(0.5)
        raise AssertionError(f"not within {within_m} m of ({north:.0f}, {east:.0f}) for {hold_s} s in {timeout_s} s; "
                             f"at {self.position_ned()}")

    def close(self) -> str:
        if self.proc.poll() is None:
            try:
                self.send("exit")
                self.proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        self._reader.join(timeout=5)
        while not self.lines.empty():
            self.seen.append(self.lines.get())
        return "\n".join(self.seen)
