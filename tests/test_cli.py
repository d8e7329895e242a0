"""`sitl run` end to end: progress, table, summary.json with the fields other tools rely on."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

from tomlgen import toml_dumps

ROOT = Path(__file__).resolve().parent.parent
DESIGN_FIELDS = (
    "scenario", "method", "plant", "seed", "sim_time_s", "wall_time_s", "min_separation_m", "d_s_m",
    "min_obstacle_clearance_m", "collisions", "max_abs_a_cmd", "max_abs_omega_cmd", "a_max", "omega_max",
    "speed_min_m_s", "speed_max_m_s", "input_violations", "speed_violations", "final_formation_error_m",
    "observer_converged_s", "qp_solve_us_p50", "qp_solve_us_p99", "qp_infeasible_count",
)


def test_run_writes_summary_with_design_fields(tmp_path):
    data = tomllib.loads((ROOT / "scenarios" / "paper_5uav.toml").read_text())
    data["duration_s"] = 8.0
    f = tmp_path / "short.toml"
    f.write_text(toml_dumps(data))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "sitl.cli", "run", str(f), "--out", str(out)],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "min separation" in proc.stdout and "100%" in proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    missing = [k for k in DESIGN_FIELDS if k not in summary]
    assert not missing
    assert summary["scenario"] == "paper_5uav" and summary["sim_time_s"] == 8.0
    assert summary["completed"] is True
    assert not list(out.glob("*.tmp"))
