"""Helpers of the MAVLink integration tests: free port ranges, child processes of a run, bound ports."""

from __future__ import annotations

import os
import random
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from bridge.lockstep import TickClock
from bridge.plant_endpoint import PlantEndpoint, wait_ready
from sitl.ports import AUTO_PORT_RANGE

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "jsbsim_5uav.toml"
#: Port bases are drawn from here, in steps of PORT_STRIDE (each test takes two ranges of N + 1 ports): above the
#: blocks a run picks itself (base port 0, ``sitl.ports.AUTO_PORT_RANGE``), so that such a run beside a test never
#: binds the ports the test has just found free, and below the kernel's ephemeral range (32768-60999).
PORT_RANGE = (AUTO_PORT_RANGE[1], 32700)
PORT_STRIDE = 20
N_UAV = 5


def wait_released(endpoints: Sequence[PlantEndpoint], clock: TickClock,
                  failsafe_wait_s: float | None = None) -> None:
    """Block until every endpoint's open tick can be flown, by the rules of :func:`bridge.plant_endpoint.wait_ready`
    (the tests fly their UAVs together; a plant process flies each one as soon as it is ready)."""
    pending = list(endpoints)
    while pending:
        ready = set(wait_ready(pending, clock, failsafe_wait_s))
        pending = [ep for i, ep in enumerate(pending) if i not in ready]


def port_free(port: int, host: str = "127.0.0.1") -> bool:
    """Can a UDP socket bind ``port`` (without SO_REUSEADDR)?"""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def free_bases(n_uav: int = N_UAV) -> tuple[int, int]:
    """A plant and a swarm port base whose ports base + 1 .. base + n_uav are all free right now."""
    rng = random.Random(os.getpid() ^ time.monotonic_ns())
    for _ in range(200):
        base = rng.randrange(*PORT_RANGE, PORT_STRIDE)
        ports = [base + k for k in range(1, n_uav + 1)] + [base + 10 + k for k in range(1, n_uav + 1)]
        if all(port_free(p) for p in ports):
            return base, base + 10
    raise RuntimeError("no free UDP port range found")


def port_sets(plant_base: int, swarm_base: int) -> list[str]:
    return ["--set", f"mavlink.plant_base_port={plant_base}", "--set", f"mavlink.swarm_base_port={swarm_base}"]


def sitl_argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "sitl.cli", *args]


def run_sitl(*args: str, timeout_s: float = 180.0,
             env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(sitl_argv(*args), cwd=ROOT, capture_output=True, text=True, timeout=timeout_s, check=False,
                          env=env)


def processes_with(token: str) -> list[int]:
    """Pids of live (non-zombie) processes whose command line contains ``token``."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if token in cmd and state != "Z":
            pids.append(int(entry.name))
    return pids


def children_of(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        if ppid == pid:
            out.append(int(entry.name))
    return out


@contextmanager
def reaped(proc: subprocess.Popen[str]) -> Iterator[subprocess.Popen[str]]:
    """``proc`` for the block; killed and waited for if it still runs when the block ends (a timeout, a failed
    assertion), so that no test leaves a run behind."""
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def wait_for(cond: Callable[[], bool], timeout_s: float, period_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(period_s)
    return cond()


def flown_ticks(progress: Path) -> int:
    """Ticks a plant has flown so far, from its progress file (``parts/progress_<uav>.txt``; 0 before it is
    written, or when it is caught while being replaced)."""
    try:
        return int(progress.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 0


def load_parts(out: Path) -> dict[str, dict[str, np.ndarray]]:
    parts = {}
    for path in sorted((out / "parts").glob("*.npz")):
        with np.load(path) as data:
            parts[path.stem] = {k: data[k] for k in data.files}
    return parts
