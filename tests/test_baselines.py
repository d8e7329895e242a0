"""The three baselines of the paper's Table 1: non-robust HOCBF rows, the potential field's reported inputs, and
the distributed MPC's plans (constraints at every solve, one-tick-old neighbour plans, solver built once)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from controller.agent import FormationController
from controller.dmpc import SLACK_TOL_M, DmpcController, predict_positions, rk4_linearised, rk4_step
from controller.geometry import wrap_angle
from controller.neighbours import sense_uavs
from controller.potential_field import PotentialFieldController
from sitl.builders import build_controller
from sitl.compare import method_row
from sitl.run import run_scenario
from sitl.scenario import Scenario, load_scenario
from sitl.tables import UavSpec

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
N_RANDOM_STATES = 200
#: OSQP's stated accuracy on this problem: eps_abs + eps_rel * max |A x| (positions up to ~100 m), not a margin.
OSQP_TOL = 2e-3
FD_EPS = 1e-6
#: A collision row within this of its bound counts as (nearly) active, to show the test met real constraints.
NEAR_ACTIVE_M = 0.5


def _paper() -> Scenario:
    return load_scenario(SCENARIOS / "paper_5uav.toml")


def _short_crossing(duration_s: float, same_lines: bool = False) -> Scenario:
    """crossing_groups with the groups started 13 m apart instead of 34, so they meet within a few seconds;
    ``same_lines`` puts group B on group A's north lines (exact head-on pairs)."""
    s = load_scenario(SCENARIOS / "crossing_groups.toml")
    east = [u for u in s.uav if u.course_deg > 0]
    uavs = []
    for k, u in enumerate(s.uav):
        north = east[k % len(east)].start_ned_m[0] if same_lines else u.start_ned_m[0]
        start = (north, -5.0 if u.course_deg > 0 else 8.0)
        uavs.append(dataclasses.replace(u, start_ned_m=start, slot_ned_m=(north, u.slot_ned_m[1])))
    return dataclasses.replace(s, uav=tuple(uavs), duration_s=duration_s)


# ---- non-robust HOCBF --------------------------------------------------------------------------------------
def test_nonrobust_rows_equal_robust_rows_with_bounds_zero() -> None:
    s = _paper()
    robust = build_controller(s, "robust_hocbf")
    nonrobust = build_controller(s, "hocbf_nonrobust")
    assert isinstance(robust, FormationController) and isinstance(nonrobust, FormationController)
    hp = robust.params.hocbf
    zeroed = FormationController(dataclasses.replace(robust.params, hocbf=dataclasses.replace(
        hp, da_max_m_s2=0.0, dw_max_rad_s=0.0)), s.offsets_d_m())
    # only the rows change: the nominal law keeps compensating the disturbance bounds
    assert nonrobust.params.nominal == robust.params.nominal
    assert nonrobust.params.hocbf.da_max_m_s2 == 0.0 and nonrobust.params.hocbf.dw_max_rad_s == 0.0
    rng = np.random.default_rng(3)
    n, obst = s.n_uav, s.obstacles()
    checked = 0
    for _ in range(N_RANDOM_STATES // 10):
        pos = rng.uniform(-12.0, 12.0, (n, 2)) + obst.centre_m[0]
        spd = rng.uniform(s.bounds.v_min_m_s, s.bounds.v_max_m_s, n)
        crs = rng.uniform(-np.pi, np.pi, n)
        sensed = sense_uavs(pos, spd, crs, s.safety.sensing_radius_m)
        r_non = nonrobust.rows(pos, spd, crs, sensed, obst)
        r_zero = zeroed.rows(pos, spd, crs, sensed, obst)
        r_rob = robust.rows(pos, spd, crs, sensed, obst)
        for a, b in ((r_non.collision_e, r_zero.collision_e), (r_non.collision_c, r_zero.collision_c),
                     (r_non.speed_e, r_zero.speed_e), (r_non.speed_c, r_zero.speed_c)):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(r_non.collision_e, r_rob.collision_e)
        # the robust rows remove exactly da_max |1 - H(D_i)| + dw_max v_i |H'(D_i)| from each right-hand side
        live = r_rob.collision_c < 1e29
        abs_d = 1.0 + r_rob.collision_e[..., 0]  # E = [H(D_i) - 1, v_i H'(D_i)]
        removed = hp.da_max_m_s2 * np.abs(1.0 - abs_d) + hp.dw_max_rad_s * np.abs(r_rob.collision_e[..., 1])
        np.testing.assert_allclose((r_non.collision_c - r_rob.collision_c)[live], removed[live], atol=1e-9)
        dv = np.abs(spd - hp.v_centre_m_s)
        np.testing.assert_allclose(r_non.speed_c - r_rob.speed_c, dv * hp.da_max_m_s2, atol=1e-12)
        checked += int(live.sum())
    assert checked > 0


# ---- potential field -----------------------------------------------------------------------------------------
class _Recording:
    """Wraps a controller and keeps every StepOutput it returns."""

    def __init__(self, inner: PotentialFieldController) -> None:
        self.inner, self.outputs = inner, []

    def initial_state(self, *args):
        return self.inner.initial_state(*args)

    def step(self, *args, **kwargs):
        state, out = self.inner.step(*args, **kwargs)
        self.outputs.append(out)
        return state, out


def test_potential_field_reports_what_it_commanded() -> None:
    s = dataclasses.replace(_short_crossing(6.0), method="potential_field")
    ctrl = _Recording(build_controller(s))
    run = run_scenario(s, controller=ctrl)
    raw = np.stack([o.u_raw for o in ctrl.outputs])
    sent = np.stack([o.u for o in ctrl.outputs])
    b = s.bounds
    # the law asked for more than the box somewhere, so clipping matters in this run
    assert np.abs(raw[..., 1]).max() > b.omega_max_rad_s
    np.testing.assert_array_equal(run.a_raw, raw[..., 0])
    np.testing.assert_array_equal(run.omega_raw, raw[..., 1])
    np.testing.assert_array_equal(sent, np.clip(raw, [-b.a_max_m_s2, -b.omega_max_rad_s],
                                                [b.a_max_m_s2, b.omega_max_rad_s]))
    row = method_row(s, run, "potential_field")
    assert row["peak_abs_a_over_a_max"] * b.a_max_m_s2 == pytest.approx(np.abs(raw[..., 0]).max(), rel=1e-12)
    assert row["peak_abs_omega_over_omega_max"] * b.omega_max_rad_s == pytest.approx(
        np.abs(raw[..., 1]).max(), rel=1e-12)
    assert row["input_constraints"] is False
    assert row["peak_abs_omega_sent_over_omega_max"] <= 1.0


def test_potential_field_repels_inside_influence_only() -> None:
    s = _paper()
    ctrl = build_controller(s, "potential_field")
    assert isinstance(ctrl, PotentialFieldController)
    p = ctrl.params
    from controller.potential_field import repulsion

    d_inside = p.d_s_m + 0.5 * p.influence_m
    d_outside = p.d_s_m + 1.1 * p.influence_m
    pos = np.zeros((2, 2))
    bodies = np.array([[[d_inside, 0.0]], [[d_outside, 0.0]]])
    vel, count = repulsion(pos, bodies, np.full((2, 1), p.d_s_m), np.ones((2, 1), dtype=bool), p)
    assert count.tolist() == [1, 0]
    assert vel[0, 0] < 0.0 and vel[0, 1] == 0.0  # pushed away from the body (which is to the north)
    np.testing.assert_array_equal(vel[1], 0.0)


# ---- distributed MPC ---------------------------------------------------------------------------------------
def test_rk4_jacobians_match_finite_differences() -> None:
    rng = np.random.default_rng(7)
    z = np.column_stack([rng.uniform(-5, 5, (6, 2)), rng.uniform(0.5, 3.0, 6), rng.uniform(-np.pi, np.pi, 6)])
    u = np.column_stack([rng.uniform(-6, 6, 6), rng.uniform(-3, 3, 6)])
    h = 0.1
    f, a_mat, b_mat = rk4_linearised(z, u, h)
    np.testing.assert_allclose(f, rk4_step(z, u, h), atol=1e-14)
    for c in range(4):
        dz = np.zeros(4)
        dz[c] = FD_EPS
        fd = (rk4_step(z + dz, u, h) - rk4_step(z - dz, u, h)) / (2 * FD_EPS)
        np.testing.assert_allclose(a_mat[:, :, c], fd, atol=1e-7)
    for c in range(2):
        du = np.zeros(2)
        du[c] = FD_EPS
        fd = (rk4_step(z, u + du, h) - rk4_step(z, u - du, h)) / (2 * FD_EPS)
        np.testing.assert_allclose(b_mat[:, :, c], fd, atol=1e-7)


@pytest.fixture(scope="module")
def mpc_crossing() -> tuple[Scenario, DmpcController, object]:
    s = dataclasses.replace(_short_crossing(7.0, same_lines=True), method="dmpc")
    ctrl = build_controller(s, record=True)
    assert isinstance(ctrl, DmpcController)
    solvers_before: list[int] = []

    class _Probe:
        """Notes the OSQP instances after the first step, to check that none is built again."""

        def initial_state(self, *args):
            return ctrl.initial_state(*args)

        def step(self, *args, **kwargs):
            out = ctrl.step(*args, **kwargs)
            if not solvers_before:
                solvers_before.extend(id(x) for x in ctrl._solvers)
            return out

    run = run_scenario(s, controller=_Probe())
    assert [id(x) for x in ctrl._solvers] == solvers_before and len(solvers_before) == s.n_uav
    return s, ctrl, run


def test_mpc_horizon_meets_the_issue(mpc_crossing) -> None:
    _, ctrl, _ = mpc_crossing
    assert ctrl.params.horizon_steps >= 20 and ctrl.params.horizon_s >= 2.0 - 1e-12
    assert ctrl.params.sqp_iterations >= 1


def test_mpc_plan_satisfies_its_constraints_at_every_solve(mpc_crossing) -> None:
    s, ctrl, run = mpc_crossing
    b = s.bounds
    records = ctrl.records
    assert len(records) == s.n_ticks * s.n_uav
    near_active = 0
    for r in records:
        assert r.solved
        # the plan follows its own (linearised RK4) model from the measured state
        pred = np.einsum("hij,hj->hi", r.a_mat, r.z[:-1]) + np.einsum("hij,hj->hi", r.b_mat, r.u) + r.c_vec
        np.testing.assert_allclose(pred, r.z[1:], atol=OSQP_TOL)
        assert np.abs(r.u[:, 0]).max() <= b.a_max_m_s2 + OSQP_TOL
        assert np.abs(r.u[:, 1]).max() <= b.omega_max_rad_s + OSQP_TOL
        assert r.z[1:, 2].min() >= b.v_min_m_s - OSQP_TOL and r.z[1:, 2].max() <= b.v_max_m_s + OSQP_TOL
        # true distance from every predicted body (neighbours' shared plans, obstacles) at every step
        d = np.hypot(*(r.z[1:, None, :2] - r.body_pos_m).transpose(2, 0, 1)) - r.body_safe_m[None, :]
        d = np.where(r.body_valid[None, :], d, np.inf)
        assert d.min() >= -OSQP_TOL, (r.t_s, r.uav, d.min())
        assert r.slack.max() <= SLACK_TOL_M
        near_active += int(d.min() < NEAR_ACTIVE_M)
    assert near_active > 0, "no collision constraint came near its bound: the test scenario is too easy"
    # the run's commands are the plans' first inputs (clipped to the box only for round-off)
    assert np.all(np.abs(run.a_cmd) <= b.a_max_m_s2) and np.all(np.abs(run.omega_cmd) <= b.omega_max_rad_s)


def test_mpc_uses_neighbour_plans_one_tick_old(mpc_crossing) -> None:
    s, ctrl, _ = mpc_crossing
    dt, h = s.control_dt_s, ctrl.params.step_s
    age_ticks = s.swarm_link.delay_ticks + 1
    by_key = {(round(r.t_s / dt), r.uav): r for r in ctrl.records}
    compared = 0
    for (k, i), r in by_key.items():
        older = k - age_ticks
        if older < 0:
            continue
        times = r.t_s + h * np.arange(1, ctrl.params.horizon_steps + 1)
        for j in range(s.n_uav):
            if j == i:
                continue
            slot = j - int(j > i)
            if not r.body_valid[slot]:
                continue
            src = by_key[(older, j)]
            expected = predict_positions(src.t_s, src.z[None], h, times)[0]
            np.testing.assert_allclose(r.body_pos_m[:, slot], expected, atol=1e-12)
            compared += 1
    assert compared > 0


def test_scenario_rejects_a_short_mpc_horizon() -> None:
    from sitl.schema import ScenarioError
    from sitl.validation import validate

    s = _paper()
    with pytest.raises(ScenarioError, match=r"dmpc\.horizon_steps"):
        validate(dataclasses.replace(s, dmpc=dataclasses.replace(s.dmpc, horizon_steps=10)))
    with pytest.raises(ScenarioError, match=r"dmpc\.horizon_steps"):
        validate(dataclasses.replace(s, dmpc=dataclasses.replace(s.dmpc, step_s=0.05)))


def test_crossing_scenario_is_head_on() -> None:
    s = load_scenario(SCENARIOS / "crossing_groups.toml")
    east = [u for u in s.uav if u.course_deg == 90.0]
    west = [u for u in s.uav if u.course_deg == -90.0]
    assert len(east) >= 2 and len(west) >= 2 and len(east) + len(west) == s.n_uav
    # the groups start on each other's side of their slots and fly straight at each other
    assert max(u.start_ned_m[1] for u in east) < min(u.start_ned_m[1] for u in west)
    assert all(isinstance(u, UavSpec) and u.slot_ned_m[1] > 0 for u in east)
    assert all(u.slot_ned_m[1] < 0 for u in west)
    assert float(wrap_angle(np.radians(90.0) - np.radians(-90.0))) == pytest.approx(np.pi)
