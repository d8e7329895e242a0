"""The malformed-scenario corpus (issue 7): every file in tests/bad_scenarios/ makes ``sitl run FILE --out DIR``
exit with code 2 and exactly one stderr line naming the problem, starts no child process and creates no DIR.

Each file's first line is ``# expect: <fragment of the error line>``.  ``port_in_use.toml`` is a valid
JSBSim scenario whose first plant port the test binds before running it.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest

CORPUS = Path(__file__).resolve().parent / "bad_scenarios"
FILES = sorted(CORPUS.glob("*.toml"))
EXPECT_PREFIX = b"# expect: "
#: The UDP port port_in_use.toml's UAV 1 would bind (its mavlink.plant_base_port + 1).
BUSY_PORT = ("127.0.0.1", 18801)
#: Generous: a bad file fails in well under a second; a file that wrongly starts a run is stopped here.
RUN_TIMEOUT_S = 60.0
WORKERS = 4
MIN_CORPUS = 30


@dataclass(frozen=True)
class Outcome:
    returncode: int
    stderr: str
    out_exists: bool
    children: tuple[str, ...]


def _expected(path: Path) -> str:
    first = path.read_bytes().splitlines()[0]
    assert first.startswith(EXPECT_PREFIX), f"{path.name}: first line must be '# expect: ...'"
    return first[len(EXPECT_PREFIX):].decode("utf-8")


def _processes_mentioning(marker: str) -> tuple[str, ...]:
    """Command lines of live processes that contain ``marker`` (the run's out dir is in every child's)."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if marker in cmd and "pytest" not in cmd:
            found.append(cmd)
    return tuple(found)


def _run(path: Path, tmp: Path) -> Outcome:
    out = tmp / path.stem / "out"
    cmd = [sys.executable, "-m", "sitl.cli", "run", str(path), "--out", str(out), "--quiet", "--no-record"]
    busy = None
    if path.stem == "port_in_use":
        busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        busy.bind(BUSY_PORT)
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
                              cwd=tmp, env={**os.environ, "PYTHONPATH": str(CORPUS.parent.parent)})
    finally:
        if busy is not None:
            busy.close()
    return Outcome(proc.returncode, proc.stderr, out.exists(), _processes_mentioning(str(out)))


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Outcome]:
    tmp = tmp_path_factory.mktemp("bad_scenarios")
    with ThreadPoolExecutor(WORKERS) as pool:
        return dict(zip((p.stem for p in FILES), pool.map(lambda p: _run(p, tmp), FILES), strict=True))


def test_corpus_is_large_enough() -> None:
    assert len(FILES) >= MIN_CORPUS


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_bad_scenario_exits_2_with_one_line(path: Path, outcomes: dict[str, Outcome]) -> None:
    got = outcomes[path.stem]
    lines = got.stderr.splitlines()
    assert got.returncode == 2, got.stderr
    assert len(lines) == 1, got.stderr
    assert lines[0].startswith("error: ")
    assert _expected(path) in lines[0]
    assert "Traceback" not in got.stderr
    assert not got.out_exists
    assert got.children == ()
