"""Strict scenario loading: one error naming the field, exit code 2, nothing written."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from tomlgen import DELETE, set_path, toml_dumps

from controller.hocbf import HocbfParams, barrier_geometry, psi_bar_1
from sitl.builders import hocbf_params
from sitl.scenario import load_scenario
from sitl.schema import ScenarioError, params_from_spec
from sitl.validation import guaranteed_sensing_radius_m

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper_5uav.toml"


def base() -> dict:
    return tomllib.loads(PAPER.read_text())


# (variant, value, text the single error line must contain)
BAD = [
    ("bogus_key", 1, "bogus_key: unknown key"),
    ("hocbf.k_typo", 1.0, "hocbf.k_typo: unknown key"),
    ("hocbf.k4", -1.0, "hocbf.k4: must be > 0"),
    ("hocbf.k4", "one", "hocbf.k4: expected a number"),
    ("seed", 1.5, "seed: expected an integer"),
    ("seed", True, "seed: expected an integer"),
    ("duration_s", 0.0, "duration_s: must be > 0"),
    ("control_dt_s", 1000.0, "control_dt_s"),
    ("bounds.v_min_m_s", 5.0, "bounds.v_min_m_s"),
    ("bounds.a_max_m_s2", -6.0, "bounds.a_max_m_s2"),
    ("safety.d_s_m", 0.0, "safety.d_s_m"),
    ("safety", DELETE, "safety: missing required key"),
    ("obstacle.0.radius_m", -3.0, "obstacle[0].radius_m"),
    ("obstacle.0.centre_ned_m", [1.0], "obstacle[0].centre_ned_m: expected an array of 2"),
    ("graph.edges", [[0, 1], [1, 2], [1, 3], [2, 4]], "graph.edges: the graph has no directed spanning tree"),
    ("graph.edges", [[0, 9]], "graph.edges"),
    ("uav.0.start_ned_m", [33.4, 21.2], "uav[0].start_ned_m: starts inside obstacle[0]"),
    ("uav.1.start_ned_m", [-7.5, -5.0], "inside safety.d_s_m"),
    ("uav.0.speed_m_s", 9.0, "uav[0].speed_m_s"),
    ("uav.0.id", 7, "uav.id"),
    ("method", "magic", "method: must be one of"),
    ("plant", "blimp", "plant: must be one of"),
    ("disturbance.model", "gale", "disturbance.model: must be one of"),
    ("leader.speed_m_s", 2.9, "leader.speed_m_s"),
    ("leader.segments.0.omega_rad_s", 9.0, "leader.segments[0].omega_rad_s"),
    ("leader.segments.0.a_m_s2", 1.0, "leader.segments[0].a_m_s2"),
    ("leader.segments", [], "leader.segments"),
    ("disturbance_bounds.da_max_m_s2", 7.0, "disturbance_bounds.da_max_m_s2"),
    ("observer.substep_s", 0.0, "observer.substep_s"),
    ("swarm_link.delay_ticks", -1, "swarm_link.delay_ticks"),
    ("hocbf.solver", "cvx", "hocbf.solver"),
    ("name", "", "name"),
]


@pytest.mark.parametrize(("path", "value", "expected"), BAD, ids=[f"{p}={v!r}"[:60] for p, v, _ in BAD])
def test_bad_scenario_is_one_error_naming_the_field(tmp_path, path, value, expected):
    f = tmp_path / "bad.toml"
    f.write_text(toml_dumps(set_path(base(), path, value)))
    with pytest.raises(ScenarioError) as exc:
        load_scenario(f)
    assert expected in str(exc.value)
    assert "\n" not in str(exc.value)


def test_round_trip_of_the_reference_scenario(tmp_path):
    f = tmp_path / "same.toml"
    f.write_text(toml_dumps(base()))
    assert load_scenario(f) == load_scenario(PAPER)


def test_not_toml_and_missing_file(tmp_path):
    f = tmp_path / "broken.toml"
    f.write_text("name = [unclosed\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(f)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "absent.toml")


@pytest.mark.integration
def test_cli_bad_scenario_exit_2_one_line_nothing_written(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text(toml_dumps(set_path(base(), "hocbf.k4", -1.0)))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "sitl.cli", "run", str(f), "--out", str(out)],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "hocbf.k4" in proc.stderr
    assert not out.exists()


def test_warning_for_initial_state_outside_the_guaranteed_set(tmp_path, caplog):
    # two UAVs 2.5 m apart on parallel headings: h > 0 but psi_bar_1 < 0 at v = 1.5 (needs r > 3.7 m)
    d = base()
    d["uav"][0]["start_ned_m"] = [-6.0, -6.0]
    d["uav"][2]["start_ned_m"] = [-8.5, -6.0]
    d["uav"][0]["speed_m_s"] = d["uav"][2]["speed_m_s"] = 1.5
    d["uav"][0]["course_deg"] = d["uav"][2]["course_deg"] = 90.0
    f = tmp_path / "close.toml"
    f.write_text(toml_dumps(d))
    with caplog.at_level("WARNING"):
        load_scenario(f)
    assert any("psi_bar_1(0)" in r.message for r in caplog.records)


def test_sensing_radius_the_guarantee_needs(tmp_path):
    """R > D_s + 2 v_max (pi - 1) / k4 (14.85 m with the paper's numbers): at that range every pair state with
    speeds in the bounds has psi_bar_1 > 0, so a row that switches on starts inside its safe set; at 10 m a
    head-on pair at v_max starts at psi_bar_1 = -4.85.  The loader rejects a smaller radius, naming the field."""
    need = 2.0 + 2.0 * 3.0 * (np.pi - 1.0) / 1.0
    assert guaranteed_sensing_radius_m(load_scenario(PAPER)) == pytest.approx(need, abs=1e-12)
    assert need == pytest.approx(14.85, abs=0.01)
    rng = np.random.default_rng(0)
    hp = HocbfParams(d_s_m=2.0, k4=1.0, k5=2.0, k6=1.0, v_min_m_s=0.5, v_max_m_s=3.0, da_max_m_s2=0.5,
                     dw_max_rad_s=0.1)

    def entry_psi(r: float, n: int = 20_000) -> np.ndarray:
        ang = rng.uniform(-np.pi, np.pi, n)
        p_j = np.column_stack([r * np.cos(ang), r * np.sin(ang)])
        v_i, v_j = rng.uniform(0.5, 3.0, n), rng.uniform(0.5, 3.0, n)
        th_i, th_j = rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi, np.pi, n)
        geo = barrier_geometry(np.zeros((n, 2)), v_i, th_i, p_j[:, None], v_j[:, None], th_j[:, None], 2.0)
        return psi_bar_1(geo, v_i, v_j[:, None], hp.k4)[:, 0]

    assert entry_psi(need + 1e-6).min() > 0.0
    # head-on at v_max, 10 m apart: i flies north at j, j flies south at i
    geo = barrier_geometry(np.zeros((1, 2)), np.array([3.0]), np.array([0.0]), np.array([[[10.0, 0.0]]]),
                           np.array([[3.0]]), np.array([[np.pi]]), 2.0)
    assert psi_bar_1(geo, np.array([3.0]), np.array([[3.0]]), hp.k4)[0, 0] == pytest.approx(-4.85, abs=0.01)
    f = tmp_path / "short_range.toml"
    f.write_text(toml_dumps(set_path(base(), "safety.sensing_radius_m", 14.8)))
    with pytest.raises(ScenarioError, match=r"^safety\.sensing_radius_m: 14\.8 m is too small.* = 14\.85 m$"):
        load_scenario(f)
    # the radius needed grows with v_max and shrinks with k4
    f.write_text(toml_dumps(set_path(set_path(base(), "safety.sensing_radius_m", 14.8), "hocbf.k4", 1.2)))
    assert load_scenario(f).safety.sensing_radius_m == 14.8


def test_params_from_spec_takes_each_field_from_the_spec_that_has_it_and_refuses_a_name_on_two() -> None:
    s = load_scenario(PAPER)
    p = hocbf_params(s)
    assert (p.d_s_m, p.k4, p.k5, p.k6, p.k4_obstacle) == (s.safety.d_s_m, s.hocbf.k4, s.hocbf.k5, s.hocbf.k6,
                                                         s.hocbf.k4_obstacle)
    assert (p.v_min_m_s, p.v_max_m_s) == (s.bounds.v_min_m_s, s.bounds.v_max_m_s)
    assert (p.da_max_m_s2, p.dw_max_rad_s) == (s.disturbance_bounds.da_max_m_s2, s.disturbance_bounds.dw_max_rad_s)
    assert (hocbf_params(s, robust=False).da_max_m_s2, hocbf_params(s, robust=False).dw_max_rad_s) == (0.0, 0.0)
    with pytest.raises(TypeError, match=r"HocbfParams\.v_min_m_s is on 2 of the specs"):
        params_from_spec(HocbfParams, s.safety, s.hocbf, s.bounds, s.bounds)
