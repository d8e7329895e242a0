"""The exact 2-D QP against OSQP, and the slack path for infeasible rows."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controller.qp import ExactQp, OsqpQp, QpParams, QpRows, project_polygon

PARAMS = QpParams(a_max_m_s2=6.0, omega_max_rad_s=3.0)
N_PROBLEMS = 10_000
N_SPARE = 100
K_ROWS = 6


def random_feasible_problems(rng: np.random.Generator, n: int, k: int) -> tuple[np.ndarray, QpRows]:
    """Feasible problems of every kind: rows through a random interior point, some duplicated, some
    parallel, some loose (u_nom feasible), some empty slots; u_nom inside and outside the box."""
    u0 = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-2.5, 2.5, n)])
    e = rng.normal(size=(n, k, 2))
    c = np.einsum("nkd,nd->nk", e, u0) + rng.exponential(1.0, (n, k)) * (rng.random((n, k)) < 0.7)
    dup = rng.random(n) < 0.15
    e[dup, 1], c[dup, 1] = e[dup, 0], c[dup, 0]
    par = rng.random(n) < 0.15
    e[par, 2] = 2.5 * e[par, 3]
    c[par, 2] = 2.5 * c[par, 3] + rng.exponential(0.5, par.sum())
    empty = rng.random((n, k)) < 0.1
    e[empty], c[empty] = 0.0, 1e30
    speed_e = np.column_stack([rng.uniform(-1.25, 1.25, n), np.zeros(n)])
    speed_c = speed_e[:, 0] * u0[:, 0] + rng.exponential(1.0, n)
    scale = rng.choice([0.3, 3.0, 10.0], n)
    u_nom = u0 + scale[:, None] * rng.normal(size=(n, 2))
    return u_nom, QpRows(e, c, speed_e, speed_c)


@pytest.mark.integration  # 10^4 OSQP solves: 5 s on an idle machine, 20 s under load
def test_exact_matches_osqp_on_random_problems():
    rng = np.random.default_rng(0)
    u_nom, rows = random_feasible_problems(rng, N_PROBLEMS + N_SPARE, K_ROWS)
    exact = ExactQp(PARAMS).solve(u_nom, rows)
    ref = OsqpQp(PARAMS).solve(u_nom, rows)
    assert not exact.infeasible.any()
    # OSQP (ADMM) fails to converge on a few slivers between nearly parallel rows; those are left out of
    # the comparison (and checked by brute force below), at least N_PROBLEMS are compared
    solved = ~ref.infeasible
    assert solved.sum() >= N_PROBLEMS
    np.testing.assert_allclose(exact.u[solved], ref.u[solved], atol=1e-6)
    # the sample covers each kind of solution: interior (u = u_nom), one active row, a vertex
    n_active = exact.active_rows + (np.abs(np.abs(exact.u) - [6.0, 3.0]) < 1e-9).sum(axis=1)
    assert np.mean(np.all(exact.u == u_nom, axis=1)) > 0.05
    assert np.mean(n_active == 1) > 0.1
    assert np.mean(n_active >= 2) > 0.1


def test_exact_solution_is_feasible_and_no_feasible_point_is_nearer():
    rng = np.random.default_rng(1)
    u_nom, rows = random_feasible_problems(rng, 500, 4)
    sol = ExactQp(PARAMS).solve(u_nom, rows)
    lhs = np.einsum("nkd,nd->nk", rows.collision_e, sol.u)
    assert np.all(lhs <= rows.collision_c + 1e-7)
    assert np.all(rows.speed_e[:, 0] * sol.u[:, 0] + rows.speed_e[:, 1] * sol.u[:, 1] <= rows.speed_c + 1e-7)
    assert np.all(np.abs(sol.u[:, 0]) <= 6.0 + 1e-12) and np.all(np.abs(sol.u[:, 1]) <= 3.0 + 1e-12)
    # the speed row binds in a share of these problems: the check above can fail
    assert np.mean(np.abs(rows.speed_e[:, 0] * sol.u[:, 0] - rows.speed_c) < 1e-9) > 0.05
    # brute force: feasible grid points are never nearer to u_nom than the solution
    a, w = np.meshgrid(np.linspace(-6, 6, 121), np.linspace(-3, 3, 61))
    grid = np.column_stack([a.ravel(), w.ravel()])
    for i in range(50):
        feas = np.all(grid @ rows.collision_e[i].T <= rows.collision_c[i], axis=1)
        feas &= grid @ rows.speed_e[i] <= rows.speed_c[i]
        if feas.any():
            best = np.min(np.sum((grid[feas] - u_nom[i]) ** 2, axis=1))
            assert np.sum((sol.u[i] - u_nom[i]) ** 2) <= best + 1e-9


def test_batching_changes_nothing():
    rng = np.random.default_rng(2)
    u_nom, rows = random_feasible_problems(rng, 64, K_ROWS)
    qp = ExactQp(PARAMS)
    batch = qp.solve(u_nom, rows).u
    for i in range(64):
        one = QpRows(rows.collision_e[i:i + 1], rows.collision_c[i:i + 1], rows.speed_e[i:i + 1], rows.speed_c[i:i + 1])
        np.testing.assert_array_equal(qp.solve(u_nom[i:i + 1], one).u[0], batch[i])


@pytest.mark.parametrize("solver_cls", [ExactQp, OsqpQp])
def test_infeasible_rows_take_the_slack_path(solver_cls):
    # a >= 2 and a <= -2 at once: no input satisfies both collision rows
    e = np.array([[[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]])
    c = np.array([[-2.0, -2.0, 1.0]])
    rows = QpRows(e, c, np.array([[0.5, 0.0]]), np.array([5.0]))
    sol = solver_cls(PARAMS).solve(np.array([[0.3, 2.0]]), rows)
    assert sol.infeasible.tolist() == [True]
    assert np.all(np.isfinite(sol.u))
    np.testing.assert_allclose(sol.u[0, 0], 0.0, atol=1e-4)  # the two relaxations balance
    assert sol.u[0, 1] <= 1.0 + 2.0 / PARAMS.slack_penalty  # the satisfiable row is met to within 1/rho
    assert sol.slack_max[0] == pytest.approx(2.0, abs=1e-3)
    # the box stays hard
    assert abs(sol.u[0, 0]) <= 6.0 and abs(sol.u[0, 1]) <= 3.0


def test_speed_row_stays_hard_and_is_tightened_to_the_box():
    # speed far above the centre: the row asks for a <= -8, beyond the box; a = -a_max is the answer
    rows = QpRows(np.zeros((1, 1, 2)), np.array([[1e30]]), np.array([[2.0, 0.0]]), np.array([-16.0]))
    sol = ExactQp(PARAMS).solve(np.array([[1.0, 0.5]]), rows)
    assert sol.speed_row_tightened.tolist() == [True]
    np.testing.assert_allclose(sol.u[0], [-6.0, 0.5], atol=1e-12)
    # a collision row that conflicts with the speed row is the one relaxed
    rows = QpRows(np.array([[[-1.0, 0.0]]]), np.array([[-1.0]]), np.array([[1.0, 0.0]]), np.array([-1.0]))
    sol = ExactQp(PARAMS).solve(np.array([[0.0, 0.0]]), rows)
    assert sol.infeasible.tolist() == [True]
    assert sol.u[0, 0] <= -1.0 + 1e-6


def test_empty_polygon_gives_nan_and_flag_from_projection():
    g = np.array([[[1.0, 0.0], [-1.0, 0.0]]])
    h = np.array([[-1.0, -1.0]])
    u, ok = project_polygon(np.zeros((1, 2)), g, h)
    assert not ok[0] and np.all(np.isnan(u))


def test_heavier_rows_are_relaxed_last():
    # row 0 (weight 1, a UAV pair) asks omega >= 1, row 1 (weight 100, an obstacle) asks omega <= -1
    e = np.array([[[0.0, -1.0], [0.0, 1.0]]])
    c = np.array([[-1.0, -1.0]])
    speed = (np.array([[0.1, 0.0]]), np.array([5.0]))
    equal = ExactQp(PARAMS).solve(np.zeros((1, 2)), QpRows(e, c, *speed))
    np.testing.assert_allclose(equal.u[0, 1], 0.0, atol=1e-4)  # equal weights split the violation
    weighted = ExactQp(PARAMS).solve(np.zeros((1, 2)), QpRows(e, c, *speed, collision_weight=np.array([[1.0, 100.0]])))
    assert weighted.infeasible[0]
    assert weighted.u[0, 1] <= -1.0 + 0.05  # the obstacle row is (almost) kept, the pair row gives way


def test_exact_slack_matches_osqp_slack_on_random_infeasible_problems():
    from controller.qp import SlackSolver, relax_exact, tighten_speed_row

    rng = np.random.default_rng(7)
    params = QpParams(a_max_m_s2=6.0, omega_max_rad_s=3.0, slack_penalty=50.0)  # OSQP converges at this penalty
    n, k = 300, 5
    e = rng.normal(size=(n, k, 2))
    c = rng.normal(-2.0, 2.0, (n, k))
    speed_e = np.column_stack([rng.uniform(-1.25, 1.25, n), np.zeros(n)])
    rows = QpRows(e, c, speed_e, rng.normal(0.0, 2.0, n))
    speed_c, _ = tighten_speed_row(rows, params)
    weight = rng.choice([1.0, 10.0], (n, k))
    u_nom = rng.normal(0.0, 3.0, (n, 2))
    u, viol = relax_exact(u_nom, QpRows(e, c, speed_e, speed_c, weight), params)
    ref = SlackSolver(params)
    agree = 0
    for i in range(n):
        u_ref, _ = ref.solve(u_nom[i], e[i], c[i], speed_e[i], float(speed_c[i]), weight[i])
        np.testing.assert_allclose(u[i], u_ref, atol=1e-4)
        agree += 1
    assert agree == n and np.all(np.isfinite(viol))
    assert np.all(np.abs(u[:, 0]) <= 6.0) and np.all(np.abs(u[:, 1]) <= 3.0)


def random_relaxed_problems(rng: np.random.Generator, n: int, k: int) -> tuple[np.ndarray, QpRows, QpParams]:
    """Problems whose collision rows are mostly jointly infeasible, with the degenerate kinds: empty slots (zero
    rows), violated zero rows, parallel and opposite-parallel rows (a >= x and a <= x - gap), duplicated rows,
    right-hand sides of exactly 0, rows of very different norms, a speed row that is absent or tightened to the
    box, asymmetric and pinned boxes, weights and penalties of several sizes."""
    params = QpParams(a_max_m_s2=6.0, omega_max_rad_s=3.0, slack_penalty=float(rng.choice([1.0, 50.0, 1e4, 1e8])))
    e = rng.normal(size=(n, k, 2)) * 10.0 ** rng.uniform(-3, 3, (n, k, 1))
    c = rng.normal(-2.0, 3.0, (n, k))
    slot = rng.random((n, k))
    e[slot < 0.15], c[slot < 0.15] = 0.0, 1e30  # empty slots
    e[slot > 0.97], c[slot > 0.97] = 0.0, -1.0  # a zero row no input meets
    c[rng.random((n, k)) < 0.05] = 0.0
    if k >= 2:
        par = rng.random(n) < 0.3
        e[par, 1], c[par, 1] = -2.0 * e[par, 0], -2.0 * c[par, 0] - rng.exponential(1.0, par.sum())
        dup = rng.random(n) < 0.2
        e[dup, -1], c[dup, -1] = e[dup, 0], c[dup, 0]
    speed_e = np.column_stack([rng.uniform(-1.25, 1.25, n) * (rng.random(n) > 0.1), np.zeros(n)])
    speed_c = rng.normal(0.0, 5.0, n)
    weight = rng.choice([0.5, 1.0, 100.0], (n, k))
    if rng.random() < 0.5:
        lo = np.column_stack([rng.uniform(-6, 0, n), rng.uniform(-3, 0, n)])
        hi = np.column_stack([rng.uniform(0, 6, n), rng.uniform(0, 3, n)])
        pin = rng.random(n) < 0.1
        hi[pin] = lo[pin]
        rows = QpRows(e, c, speed_e, speed_c, weight, box_lo=lo, box_hi=hi)
    else:
        rows = QpRows(e, c, speed_e, speed_c, weight)
    u_nom = rng.normal(0.0, 4.0, (n, 2)) * (rng.random((n, 1)) > 0.1)
    return u_nom, rows, params


def assert_same_bits(a, b) -> None:
    for field in ("u", "infeasible", "slack_max", "speed_row_tightened", "active_rows"):
        assert np.asarray(getattr(a, field)).tobytes() == np.asarray(getattr(b, field)).tobytes(), field


@pytest.mark.filterwarnings("ignore:divide by zero:RuntimeWarning", "ignore:invalid value:RuntimeWarning")
def test_per_agent_path_gives_the_batched_bits(monkeypatch):
    # the batched path has no per-agent shortcut: with it forbidden, a call of few agents must still be solved
    import controller.qp as qp_mod

    rng = np.random.default_rng(3)
    problems = [random_relaxed_problems(rng, int(rng.integers(1, 9)), int(rng.choice([1, 2, 3, 5, 8, 9, 17, 130])))
                for _ in range(150)]
    problems += [(u, r, PARAMS) for u, r in (random_feasible_problems(rng, 8, K_ROWS) for _ in range(40))]
    batched = [ExactQp(params, scalar_max_agents=0).solve(u_nom, rows) for u_nom, rows, params in problems]

    def forbidden(*args, **kwargs):
        raise AssertionError("the batched path ran for a call of few agents")

    monkeypatch.setattr(qp_mod, "relax_batched", forbidden)
    monkeypatch.setattr(qp_mod, "_enumerate", forbidden)
    relaxed = infeasible_all = enumerated = 0
    for (u_nom, rows, params), ref in zip(problems, batched, strict=True):
        sol = ExactQp(params).solve(u_nom, rows)
        assert_same_bits(sol, ref)
        relaxed += int(sol.infeasible.sum())
        enumerated += int(np.sum(~sol.infeasible & np.any(sol.u != u_nom, axis=1)))
        infeasible_all += int(sol.infeasible.all())
    # the sample reaches every path: relaxed agents, whole calls relaxed, agents projected without relaxation
    assert relaxed > 250 and infeasible_all > 25 and enumerated > 120


def test_relaxation_per_agent_and_batched_agree_to_the_bit():
    from controller.qp import relax_exact, tighten_speed_row

    rng = np.random.default_rng(4)
    n_checked = 0
    for _ in range(40):
        u_nom, rows, params = random_relaxed_problems(rng, 20, int(rng.choice([3, 8, 12])))
        speed_c, _ = tighten_speed_row(rows, params)
        args = (u_nom, dataclasses.replace(rows, speed_c=speed_c), params)
        u_b, s_b = relax_exact(*args, scalar_max_agents=0)
        u_s, s_s = relax_exact(*args, scalar_max_agents=20)
        assert u_b.tobytes() == u_s.tobytes() and s_b.tobytes() == s_s.tobytes()
        n_checked += u_nom.shape[0]
    # more agents than SCALAR_MAX_AGENTS take the batched path by default: also the same bits
    sol = ExactQp(params).solve(u_nom, rows)
    assert_same_bits(sol, ExactQp(params, scalar_max_agents=0).solve(u_nom, rows))
    assert n_checked == 800 and sol.infeasible.sum() > 8


@pytest.mark.integration  # flies two whole scenarios and solves every call twice (15 s each at a load of 6)
@pytest.mark.parametrize(("scenario", "sets", "min_relaxed"), [
    ("paper_5uav.toml", ['method="robust_hocbf"'], 5),
    # denser than the committed crossing: group B's lines 3 m beside group A's, under the adversary
    ("crossing_groups.toml", ['disturbance.model="adversarial"', "uav.3.start_ned_m=[7.0, 20.0]",
                              "uav.3.slot_ned_m=[7.0, -8.0]", "uav.4.start_ned_m=[-3.0, 20.0]",
                              "uav.4.slot_ned_m=[-3.0, -8.0]", "uav.5.start_ned_m=[-13.0, 20.0]",
                              "uav.5.slot_ned_m=[-13.0, -8.0]"], 40),
])
def test_recorded_calls_give_the_same_bits_on_both_paths(scenario, sets, min_relaxed):
    from pathlib import Path

    from sitl.builders import controller_params
    from sitl.scenario import load_scenario
    from sitl.timing import record_qp_calls

    path = Path(__file__).resolve().parent.parent / "scenarios" / scenario
    calls = record_qp_calls(path, sets)
    params = controller_params(load_scenario(path, sets)).qp
    batched, per_agent = ExactQp(params, scalar_max_agents=0), ExactQp(params)
    for call in calls:
        assert_same_bits(per_agent.solve(call.u_nom, call.rows), batched.solve(call.u_nom, call.rows))
    assert sum(int(c.relaxed.sum()) for c in calls) >= min_relaxed
