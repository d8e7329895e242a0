"""Monte Carlo evidence in CI (issue 7): a few seeds of each bench campaign; the full counts are
``bench/monte_carlo.py``."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from sitl.sweep import plan, run_sweep

ROOT = Path(__file__).resolve().parent.parent
CI_SEEDS = 3
#: A JSBSim run of a sweep shortened to this [s]: enough to check the MAVLink dispatch, not the formation.
JSBSIM_CI_DURATION_S = 2.0


def _bench():
    spec = importlib.util.spec_from_file_location("monte_carlo", ROOT / "bench" / "monte_carlo.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up while the class is built
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
@pytest.mark.parametrize("campaign", ["paper_random", "paper_adversarial_faults"])
def test_paper_campaign_few_seeds(tmp_path: Path, campaign: str) -> None:
    bench = _bench()
    c = next(c for c in bench.CAMPAIGNS if c.name == campaign)
    settings = [f"method={bench.METHODS}", *c.settings]
    specs = plan(ROOT / c.scenario, CI_SEEDS, settings)
    summaries = run_sweep(specs, tmp_path / c.name, workers=2)
    robust = [s for s in summaries if s["method"] == "robust_hocbf"]
    assert len(robust) == CI_SEEDS
    for s in robust:
        assert s["completed"]
        assert s["collisions"] == 0
        assert s["input_violations"] == 0 and s["speed_violations"] == 0
        assert s["min_separation_m"] >= s["d_s_m"] and s["min_obstacle_clearance_m"] >= 0.0
    rows = bench.table_rows(c, tmp_path / c.name / "results.csv")
    assert len(rows) == 2 and rows[0].startswith(f"| {campaign} | robust_hocbf | {CI_SEEDS} | 0 | 0 |")


@pytest.mark.slow
def test_sweep_flies_jsbsim_over_mavlink(tmp_path: Path) -> None:
    specs = plan(ROOT / "scenarios" / "jsbsim_5uav.toml", 1,
                 [f"duration_s={JSBSIM_CI_DURATION_S}", "jsbsim.turbulence=milspec"])
    (summary,) = run_sweep(specs, tmp_path / "jsbsim", workers=1)
    assert summary["completed"] and summary["transport"] == "mavlink"
    assert summary["sim_time_s"] == pytest.approx(JSBSIM_CI_DURATION_S)
    assert summary["disturbance_a_p99"] is not None
