"""`sitl compare` and the adversarial disturbance: the table's figures are those of the runs, the adversary stays
in its bounds and picks the candidate that minimises its predicted barrier, and the proposed method stays safe
under it."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from tomlgen import toml_dumps

from aircraft.disturbance import ADVERSARY_CANDIDATES, AdversarialDisturbance
from sitl.builders import build_controller, disturbance_model
from sitl.commands import main
from sitl.compare import COMPARE_METHODS, PAPER_TABLE1, barrier_minima, compare_methods, render_markdown, write_table
from sitl.run import run_scenario
from sitl.safety import pairwise_separation
from sitl.scenario import Scenario, load_scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
SHORT_S = 2.0


def _load(name: str) -> Scenario:
    return load_scenario(SCENARIOS / f"{name}.toml")


def _with(s: Scenario, **changes) -> Scenario:
    dist = changes.pop("disturbance", None)
    if dist is not None:
        changes["disturbance"] = dataclasses.replace(s.disturbance, model=dist)
    return dataclasses.replace(s, **changes)


@pytest.fixture(scope="module")
def short_result() -> dict:
    return compare_methods(_with(_load("paper_5uav"), duration_s=SHORT_S), disturbance="adversarial")


def test_compare_rows_are_measured(short_result, tmp_path) -> None:
    res = short_result
    assert tuple(res["methods"]) == COMPARE_METHODS
    assert res["disturbance"]["model"] == "adversarial"
    for m, row in res["methods"].items():
        assert row["controller_time_s"] > 0 and row["controller_time_per_step_us"] > 0
        assert row["min_separation_m"] > 0 and row["d_s_m"] == 2.0
        assert isinstance(row["collision_avoidance"], bool) and isinstance(row["input_constraints"], bool)
        assert row["chatter_omega_rad_s_per_step"] >= 0
        assert row["time_ratio_to_proposed"] == pytest.approx(
            row["controller_time_s"] / res["methods"]["robust_hocbf"]["controller_time_s"])
        paper = dict(res["paper"][m])
        paper.pop("time_ratio_to_proposed")
        assert paper == PAPER_TABLE1[m]
    assert res["methods"]["robust_hocbf"]["time_ratio_to_proposed"] == 1.0
    # the safety figures are those of the method's own run, recomputed here from its trajectory
    base = _with(_load("paper_5uav"), duration_s=SHORT_S, disturbance="adversarial")
    obst = base.obstacles()
    for m in ("robust_hocbf", "hocbf_nonrobust", "potential_field"):
        sm = dataclasses.replace(base, method=m)
        pos = run_scenario(sm, controller=build_controller(sm)).position_m
        d = pos[:, :, None, :] - obst.centre_m[None, None]
        row = res["methods"][m]
        assert row["min_separation_m"] == pytest.approx(float(pairwise_separation(pos).min()), abs=1e-12)
        assert row["min_obstacle_clearance_m"] == pytest.approx(
            float((np.hypot(d[..., 0], d[..., 1]) - obst.safe_radius_m).min()), abs=1e-12)
        assert row["collision_avoidance"] == (row["min_separation_m"] >= 2.0 and row["min_obstacle_clearance_m"] >= 0)
    paths = write_table(res, tmp_path, "sitl compare x")
    assert {p.name for p in paths} == {"table1.md", "table1.json"}
    stored = json.loads((tmp_path / "table1.json").read_text())
    assert stored["command"] == "sitl compare x" and set(stored["methods"]) == set(COMPARE_METHODS)
    md = (tmp_path / "table1.md").read_text()
    assert md == render_markdown(res, "sitl compare x")
    assert "paper: time [s]" in md and "paper: collision avoidance" in md
    # every measured cell comes from the row: changing a measured value changes the table
    for m, row in res["methods"].items():
        line = next(ln for ln in md.splitlines() if ln.startswith(f"| {row['label']} |"))
        assert f"{row['min_separation_m']:.3f} / 2.0" in line
        assert f"{row['controller_time_s']:.2f}" in line
        altered = json.loads(json.dumps(res))
        altered["methods"][m]["min_separation_m"] += 1.0
        assert render_markdown(altered) != render_markdown(res)


def test_cli_compare_writes_the_table(tmp_path) -> None:
    table = tomllib.loads((SCENARIOS / "paper_5uav.toml").read_text())
    table["duration_s"] = SHORT_S
    path = tmp_path / "short.toml"
    path.write_text(toml_dumps(table))
    out = tmp_path / "out"
    code = main(["compare", str(path), "--out", str(out), "--quiet", "--disturbance", "sinusoid",
                 "--methods", "robust_hocbf,potential_field"])
    assert code == 0
    stored = json.loads((out / "table1.json").read_text())
    assert list(stored["methods"]) == ["robust_hocbf", "potential_field"]
    assert stored["disturbance"]["model"] == "sinusoid"
    assert "--disturbance sinusoid" in stored["command"]
    assert main(["compare", str(path), "--out", str(out), "--quiet", "--methods", "nonsense"]) == 2


def test_adversary_stays_in_bounds_and_is_deterministic() -> None:
    s = _with(_load("paper_5uav"), disturbance="adversarial")
    rng = np.random.default_rng(11)
    a = disturbance_model(s)
    b = disturbance_model(s)
    assert isinstance(a, AdversarialDisturbance)
    hold = s.adversary.hold_s
    for k in range(40):
        state = np.column_stack([rng.uniform(-20, 80, (5, 2)), rng.uniform(0.5, 3.0, 5), rng.uniform(-3, 3, 5)])
        t = k * hold
        da, dw = a(t, state)
        assert np.all(np.abs(da) <= s.disturbance.a_amp_m_s2) and np.all(np.abs(dw) <= s.disturbance.omega_amp_rad_s)
        # held within an epoch, whatever state the plant passes (RK4 stages)
        da2, dw2 = a(t + 0.5 * hold, state + 1.0)
        np.testing.assert_array_equal(da, da2)
        np.testing.assert_array_equal(dw, dw2)
        db, dwb = b(t, state)
        np.testing.assert_array_equal(da, db)
        np.testing.assert_array_equal(dw, dwb)
    # it steers a UAV into a body straight ahead and to its left: towards it (left turn, omega < 0)
    lone = np.array([[0.0, 0.0, 1.5, 0.0], [6.0, -3.0, 1.5, 0.0]])
    obstacle_free = AdversarialDisturbance(0.5, 0.1, 2.0, np.zeros((0, 2)), np.zeros(0), 0.5, 3.0, 0.1)
    choice = obstacle_free.choose(lone)
    assert choice[0, 1] == -1.0


def _coast_margin(adv: AdversarialDisturbance, state: np.ndarray, centres: np.ndarray, safe: np.ndarray,
                  d_s: float, lookahead_s: float, fine_step_s: float) -> np.ndarray:
    """The adversary's objective written out again: the smallest barrier (C, N) of each UAV coasting under each
    candidate held constant (fine explicit steps, speed floored at 0), against still obstacles and other UAVs
    flying straight, sampled every ``adv``'s look-ahead step."""
    n = state.shape[0]
    out = np.full((ADVERSARY_CANDIDATES.shape[0], n), np.inf)
    n_fine = round(lookahead_s / fine_step_s)
    sample_every = round(LOOKAHEAD_STEP_S / fine_step_s)
    for c, (ca, cw) in enumerate(ADVERSARY_CANDIDATES):
        p, v, th = state[:, :2].copy(), state[:, 2].copy(), state[:, 3].copy()
        others = state[:, :2].copy()
        vel = np.column_stack([state[:, 2] * np.cos(state[:, 3]), state[:, 2] * np.sin(state[:, 3])])
        for k in range(n_fine + 1):
            if k % sample_every == 0:
                dist_o = np.hypot(*(p[:, None, :] - centres[None]).transpose(2, 0, 1)) - safe
                dist_u = np.hypot(*(p[:, None, :] - others[None]).transpose(2, 0, 1)) - d_s
                np.fill_diagonal(dist_u, np.inf)
                out[c] = np.minimum(out[c], np.minimum(dist_o.min(axis=1), dist_u.min(axis=1)))
            v_next = np.maximum(v + adv.a_amp * ca * fine_step_s, 0.0)
            th_next = th + adv.omega_amp * cw * fine_step_s
            p += 0.5 * fine_step_s * (np.column_stack([v * np.cos(th), v * np.sin(th)])
                                      + np.column_stack([v_next * np.cos(th_next), v_next * np.sin(th_next)]))
            v, th = v_next, th_next
            others += fine_step_s * vel
    return out


#: The adversary's look-ahead and its sampling step [s] in the check below (the scenario defaults).
LOOKAHEAD_S = 3.0
LOOKAHEAD_STEP_S = 0.1


def test_adversary_picks_the_candidate_with_the_lowest_predicted_barrier() -> None:
    """What the adversary is defined to do (aircraft.disturbance): per UAV, the candidate of least predicted
    barrier over the look-ahead, checked against the objective written out again."""
    s = _with(_load("paper_5uav"), disturbance="adversarial")
    obst = s.obstacles()
    adv = AdversarialDisturbance(0.5, 0.1, 2.0, obst.centre_m, obst.safe_radius_m, 0.5, LOOKAHEAD_S,
                                 LOOKAHEAD_STEP_S)
    rng = np.random.default_rng(5)
    for _ in range(20):
        state = np.column_stack([rng.uniform(20, 70, (5, 2)), rng.uniform(0.5, 3.0, 5), rng.uniform(-3, 3, 5)])
        ours = _coast_margin(adv, state, obst.centre_m, obst.safe_radius_m, 2.0, LOOKAHEAD_S, 0.001)
        np.testing.assert_allclose(adv.predicted_margin(state), ours, atol=1e-3)
        chosen = adv.choose(state)
        idx = [int(np.flatnonzero(np.all(ch == ADVERSARY_CANDIDATES, axis=1))[0]) for ch in chosen]
        np.testing.assert_allclose(ours[idx, np.arange(5)], ours.min(axis=0), atol=2e-3)


@pytest.mark.parametrize("name", ["paper_5uav", "crossing_groups"])
def test_proposed_method_is_safe_under_the_adversary(name) -> None:
    s = _with(_load(name), method="robust_hocbf", disturbance="adversarial")
    mins = barrier_minima(s, run_scenario(s, controller=build_controller(s)))
    assert mins["h_pair_m"] >= 0.0, mins
    assert mins["h_obstacle_m"] >= 0.0, mins
