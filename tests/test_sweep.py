"""Sweeps: planning, the local pool and Ray give the same results, resumable, strict settings."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from tomlgen import toml_dumps

from sitl.schema import ScenarioError
from sitl.sweep import TIMING_FIELDS, SweepError, parse_setting, plan, run_sweep

ROOT = Path(__file__).resolve().parent.parent
SHORT_S = 3.0


@pytest.fixture()
def short_scenario(tmp_path: Path) -> Path:
    data = tomllib.loads((ROOT / "scenarios" / "paper_5uav.toml").read_text())
    data["duration_s"] = SHORT_S
    data["disturbance"]["model"] = "random"
    f = tmp_path / "short.toml"
    f.write_text(toml_dumps(data))
    return f


def comparable(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in TIMING_FIELDS}


def test_parse_settings_and_plan(short_scenario):
    assert parse_setting("hocbf.k4=1,2.5") == ("hocbf.k4", [1, 2.5])
    assert parse_setting("disturbance.model=sinusoid,random") == ("disturbance.model", ["sinusoid", "random"])
    specs = plan(short_scenario, 3, ["hocbf.k5=2,3"])
    assert len(specs) == 6
    assert [s.table["seed"] for s in specs[:3]] == [1, 2, 3]
    assert specs[0].run_id == "hocbf.k5=2,seed=1"
    with pytest.raises(SweepError, match="key=v1"):
        parse_setting("hocbf.k4")
    with pytest.raises(ScenarioError, match=r"hocbf\.k_typo: unknown key"):
        plan(short_scenario, 1, ["hocbf.k_typo=1"])
    with pytest.raises(ScenarioError, match=r"hocbf\.k4: must be > 0"):
        plan(short_scenario, 1, ["hocbf.k4=1,-1"])


@pytest.mark.slow
def test_local_sweep_results_and_resume(short_scenario, tmp_path):
    specs = plan(short_scenario, 2, ["hocbf.k5=2,3"])
    local = run_sweep(specs, tmp_path / "local", backend="local", workers=2)
    # the seeds differ (random disturbance) and so do the runs
    assert local[0]["min_separation_m"] != local[1]["min_separation_m"]
    with (tmp_path / "local" / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["sweep.run_id"] for r in rows] == [s.run_id for s in specs]
    assert "| hocbf.k5=3 | 2 |" in (tmp_path / "local" / "sweep.md").read_text()
    # resumable: completed runs are not flown again
    stamp = {p: p.stat().st_mtime_ns for p in (tmp_path / "local" / "runs").glob("*/summary.json")}
    again = run_sweep(specs, tmp_path / "local", backend="local", workers=2)
    assert [comparable(a) for a in again] == [comparable(b) for b in local]
    assert stamp == {p: p.stat().st_mtime_ns for p in stamp}


@pytest.mark.slow
def test_local_and_ray_give_the_same_results(short_scenario, tmp_path):
    pytest.importorskip("ray", reason="Ray is optional: `make ray` installs it")
    specs = plan(short_scenario, 2, ["hocbf.k5=2,3"])
    local = run_sweep(specs, tmp_path / "local", backend="local", workers=2)
    ray_out = run_sweep(specs, tmp_path / "ray", backend="ray", workers=2)
    assert [comparable(a) for a in local] == [comparable(b) for b in ray_out]


def test_ray_backend_without_ray_is_one_clear_error(short_scenario, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(SweepError, match=r"make ray"):
        run_sweep(plan(short_scenario, 1, []), tmp_path / "ray", backend="ray", workers=1)


def test_cli_sweep(short_scenario, tmp_path):
    out = tmp_path / "sw"
    proc = subprocess.run(
        [sys.executable, "-m", "sitl.cli", "sweep", str(short_scenario), "--seeds", "2", "--set",
         "nominal.k3=2,3", "--out", str(out), "--workers", "2"],
        capture_output=True, text=True, cwd=ROOT, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "4 runs" in proc.stdout
    assert len(list((out / "runs").glob("*/summary.json"))) == 4
    summary = json.loads(next((out / "runs").glob("*/summary.json")).read_text())
    assert summary["sweep"]["nominal.k3"] in (2, 3)
    bad = subprocess.run(
        [sys.executable, "-m", "sitl.cli", "sweep", str(short_scenario), "--set", "nominal.k3=-1"],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )
    assert bad.returncode == 2 and "nominal.k3" in bad.stderr and bad.stderr.count("\n") == 1
