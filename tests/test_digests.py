"""The trajectories of the reference scenarios, bit for bit: digests of their run logs against stored ones.

A change that is meant to keep every number (a refactor, a faster path) must leave these digests as they are; a
change that is meant to alter a trajectory updates ``digests.json`` (``python tests/test_digests.py --update``)
and says why in its commit.

The runs are flown with numpy's AVX-512 code paths switched off (``NPY_DISABLE_CPU_FEATURES``): where a CPU has
AVX-512, numpy computes float64 sin, cos, exp, ... with its own vector code, whose last bits differ from those of
the C library it uses elsewhere, so the same tree gave other digests on a machine without AVX-512.  With them off,
every x86-64 machine of AVX2 or less computes the same bits.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from _mavlink_util import free_bases, port_sets, run_sitl

ROOT = Path(__file__).resolve().parent.parent
STORE = Path(__file__).with_name("digests.json")
#: The arrays a digest covers: the flown states and the commands sent.
TRAJECTORY = ("position_m", "speed_m_s", "course_rad", "a_cmd", "omega_cmd")
#: (name, scenario file, extra `sitl run` arguments); the method and law are pinned so that default changes show apart.
CASES = {
    "paper_5uav": ("scenarios/paper_5uav.toml", ("--set", 'method="robust_hocbf"')),
    "jsbsim_5uav": ("scenarios/jsbsim_5uav.toml",
                    ("--set", 'method="robust_hocbf"', "--set", 'nominal.law="lookahead"')),
}


def digest(runlog: Path) -> str:
    """SHA-256 of the trajectory arrays of a ``runlog.npz``, in a fixed order, as float64 / C order."""
    h = hashlib.sha256()
    with np.load(runlog) as data:
        for name in TRAJECTORY:
            a = np.ascontiguousarray(data[name], dtype=np.float64)
            h.update(name.encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest()


#: numpy's CPU-dispatch groups that hold its AVX-512 code paths (the names of numpy 2.4's `show_runtime`).
AVX512_FEATURES = "X86_V4 AVX512_ICL AVX512_SPR"


def fly(case: str, out: Path) -> str:
    path, extra = CASES[case]
    ports = port_sets(*free_bases()) if "jsbsim" in case else []
    env = {**os.environ, "NPY_DISABLE_CPU_FEATURES": AVX512_FEATURES}
    proc = run_sitl("run", str(ROOT / path), "--out", str(out), "--quiet", *extra, *ports, env=env)
    assert proc.returncode == 0, proc.stderr
    return digest(out / "runlog.npz")


@pytest.mark.slow
@pytest.mark.parametrize("case", [pytest.param("paper_5uav"),
                                  pytest.param("jsbsim_5uav", marks=pytest.mark.jsbsim)])
def test_trajectory_matches_its_stored_digest(case: str, tmp_path: Path) -> None:
    stored = json.loads(STORE.read_text(encoding="utf-8"))
    assert fly(case, tmp_path / case) == stored[case]


if __name__ == "__main__":  # python tests/test_digests.py --update: fly the cases and store their digests
    import tempfile

    if sys.argv[1:] != ["--update"]:
        sys.exit("usage: python tests/test_digests.py --update")
    with tempfile.TemporaryDirectory() as tmp:
        found = {case: fly(case, Path(tmp) / case) for case in CASES}
    STORE.write_text(json.dumps(found, indent=2) + "\n", encoding="utf-8")
    print(json.dumps(found, indent=2))  # noqa: T201
