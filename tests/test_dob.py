"""Method dob_hocbf: the observer's error bound, the shifted rows at every corner of the error box, the input box.

The rows' derivatives are finite differences of the simulated unicycle (tests/test_hocbf.py's helpers), driven by
d = d_hat + e with e at each corner of the error box, so a regression in the shift or the bound shows.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_hocbf import CORNERS, FD_EPS_S, own_psi_bar, random_pairs, simulate

from controller.config import ConfigError
from controller.disturbance_observer import (
    DobParams,
    DobState,
    InputModel,
    observe,
    remember,
    shift_rows,
)
from controller.hocbf import HocbfParams, barrier_geometry, obstacle_rows, pair_rows, speed_row
from controller.qp import ExactQp, OsqpQp, QpParams, QpRows

#: The error box the rows assume and the scale of the estimates they are shifted by.
EBAR = np.array([0.3, 0.08])
D_HAT_SCALE = np.array([1.0, 0.3])
PARAMS = HocbfParams(d_s_m=2.0, k4=1.0, k5=2.0, k6=1.0, v_min_m_s=0.5, v_max_m_s=3.0,
                     da_max_m_s2=float(EBAR[0]), dw_max_rad_s=float(EBAR[1]))
A_MAX, W_MAX = 6.0, 3.0
DT = 0.02


def away_from_kinks(d: np.ndarray, margin: float = 1e-3) -> np.ndarray:
    """States whose bearing angle is off D = 0 and D = +-pi by ``margin``: a central difference of the barrier
    is its derivative there (the kink at +-pi remains; H rounds off the one at 0, but the check stays clear of it)."""
    a = np.abs(d)
    return (a > margin) & (np.pi - a > margin)


def shifted(e: np.ndarray, c: np.ndarray, se: np.ndarray, sc: np.ndarray, d_hat: np.ndarray) -> QpRows:
    return shift_rows(QpRows(e, c, se, sc), d_hat)


def solve(rows: QpRows, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random inputs that satisfy each state's rows (random u_nom projected by the exact QP)."""
    n = rows.speed_c.shape[0]
    u_nom = np.stack([rng.uniform(-A_MAX, A_MAX, n), rng.uniform(-W_MAX, W_MAX, n)], axis=1)
    sol = ExactQp(QpParams(A_MAX, W_MAX)).solve(u_nom, rows)
    return sol.u, sol.infeasible


@pytest.mark.parametrize("shift", [True, False])
def test_pair_rows_with_the_estimate_keep_the_hocbf_condition_at_every_corner_of_the_error_box(shift):
    rng = np.random.default_rng(12)
    n = 4000
    p_i, v_i, th_i, p_j, v_j, th_j = random_pairs(rng, n)
    dh_i = rng.uniform(-1, 1, (n, 2)) * D_HAT_SCALE
    dh_j = rng.uniform(-1, 1, (n, 2)) * D_HAT_SCALE
    valid = np.ones((n, 1), bool)
    rows_i = shifted(*pair_rows(p_i, v_i, th_i, p_j[:, None], v_j[:, None], th_j[:, None], valid, PARAMS),
                     *speed_row(v_i, PARAMS), dh_i if shift else np.zeros((n, 2)))
    rows_j = shifted(*pair_rows(p_j, v_j, th_j, p_i[:, None], v_i[:, None], th_i[:, None], valid, PARAMS),
                     *speed_row(v_j, PARAMS), dh_j if shift else np.zeros((n, 2)))
    u_i, inf_i = solve(rows_i, rng)
    u_j, inf_j = solve(rows_j, rng)
    geo = barrier_geometry(p_i, v_i, th_i, p_j[:, None], v_j[:, None], th_j[:, None], 2.0)
    far = np.hypot(*(p_i - p_j).T) > PARAMS.d_s_m + 0.1
    use = far & ~inf_i & ~inf_j & away_from_kinks(geo.d_i[:, 0]) & away_from_kinks(geo.d_o[:, 0])
    x_i, x_j = np.column_stack([p_i, v_i, th_i]), np.column_stack([p_j, v_j, th_j])
    psi = own_psi_bar(p_i, th_i, v_i, p_j, th_j, v_j, 2.0, 1.0)
    worst = np.full(n, np.inf)
    for ci in CORNERS:
        for cj in CORNERS:
            d_i, d_j = dh_i + ci * EBAR, dh_j + cj * EBAR  # the true residual: estimate plus an error corner
            vals = []
            for dt in (FD_EPS_S, -FD_EPS_S):
                a, b = simulate(x_i, u_i, d_i, dt), simulate(x_j, u_j, d_j, dt)
                vals.append(own_psi_bar(a[:, :2], a[:, 3], a[:, 2], b[:, :2], b[:, 3], b[:, 2], 2.0, 1.0))
            worst = np.minimum(worst, (vals[0] - vals[1]) / (2 * FD_EPS_S) + PARAMS.k5 * psi)
    assert use.sum() > n // 2
    if shift:
        assert np.min(worst[use]) >= -1e-6
    else:  # the error bound alone, without the estimate in the rows, does not cover d = d_hat + e
        assert np.min(worst[use]) < -1e-3


def test_obstacle_and_speed_rows_with_the_estimate_keep_their_conditions_at_every_corner():
    rng = np.random.default_rng(13)
    n = 4000
    centre, radius = np.array([[0.0, 0.0]]), np.array([3.0])
    p_i = rng.uniform(-12, 12, (n, 2))
    v_i = rng.uniform(0.5, 3.0, n)
    th_i = rng.uniform(-np.pi, np.pi, n)
    d_hat = rng.uniform(-1, 1, (n, 2)) * D_HAT_SCALE
    rows = shifted(*obstacle_rows(p_i, v_i, th_i, centre, radius, np.ones((n, 1), bool), PARAMS),
                   *speed_row(v_i, PARAMS), d_hat)
    u, inf = solve(rows, rng)
    geo = barrier_geometry(p_i, v_i, th_i, np.zeros((n, 1, 2)), np.zeros((n, 1)), np.zeros((n, 1)), 3.0)
    use = (np.hypot(*p_i.T) > 3.1) & ~inf & away_from_kinks(geo.d_i[:, 0])
    x = np.column_stack([p_i, v_i, th_i])
    zeros = np.zeros(n)
    vc, half = PARAMS.v_centre_m_s, PARAMS.v_half_range_m_s

    def h_v(s: np.ndarray) -> np.ndarray:
        return half**2 - (s[:, 2] - vc) ** 2

    worst, worst_speed = np.full(n, np.inf), np.full(n, np.inf)
    psi = own_psi_bar(p_i, th_i, v_i, np.zeros((n, 2)), zeros, zeros, 3.0, 1.0)
    for corner in CORNERS:
        d = d_hat + corner * EBAR
        a, b = simulate(x, u, d, FD_EPS_S), simulate(x, u, d, -FD_EPS_S)
        psi_a = own_psi_bar(a[:, :2], a[:, 3], a[:, 2], np.zeros((n, 2)), zeros, zeros, 3.0, 1.0)
        psi_b = own_psi_bar(b[:, :2], b[:, 3], b[:, 2], np.zeros((n, 2)), zeros, zeros, 3.0, 1.0)
        worst = np.minimum(worst, (psi_a - psi_b) / (2 * FD_EPS_S) + PARAMS.k5 * psi)
        worst_speed = np.minimum(worst_speed, (h_v(a) - h_v(b)) / (2 * FD_EPS_S) + PARAMS.k6 * h_v(x))
    assert use.sum() > n // 2
    assert np.min(worst[use]) >= -1e-6
    assert np.min(worst_speed[~inf]) >= -1e-6


def fly_observer(params: DobParams, d: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The observer on the telemetry of a point-mass plant v' = a + d_a, theta' = omega + d_w under random
    commands; returns the errors d - d_hat (T, 2) the rows of each tick faced and their bounds (T, 2)."""
    n = d.shape[0]
    st = DobState.start(1)
    v, th = np.array([20.0]), np.array([3.0])
    err, bound = np.zeros((n, 2)), np.zeros((n, 2))
    for k in range(n):
        st = observe(st, params, v, th, DT)
        err[k], bound[k] = d[k] - st.d_hat[0], params.bound(st.n_measured, DT)[0]
        u = rng.uniform(-1, 1, (1, 2))
        st = remember(st, v, th, u)
        v = v + DT * (u[:, 0] + d[k, 0])
        th = np.angle(np.exp(1j * (th + DT * (u[:, 1] + d[k, 1]))))  # wrapped, as a plant reports it
    return err, bound


@pytest.mark.parametrize("tau_s", [0.0, 0.04, 0.2])
def test_observer_error_stays_within_the_bound_derived_from_the_residual_rate(tau_s):
    rng = np.random.default_rng(14)
    rate = np.array([3.0, 1.0])
    params = DobParams(tau_s, tau_s, float(rate[0]), float(rate[1]), initial_a_m_s2=0.8, initial_w_rad_s=0.3)
    steps = rng.uniform(-1, 1, (3000, 2)) * rate * DT  # a residual whose change per tick is bounded by R dt ...
    d = np.clip(np.cumsum(steps, axis=0), [-0.8, -0.3], [0.8, 0.3])  # ... and which starts inside ebar_0
    err, bound = fly_observer(params, d, rng)
    assert np.all(np.abs(err) <= bound + 1e-9)
    assert np.max(np.abs(err[-1000:]) / bound[-1000:]) > 0.3  # the bound is not vacuous
    np.testing.assert_allclose(bound[-1], rate * DT / params.gains(DT))


def test_observer_error_exceeds_the_bound_when_the_residual_jumps():
    rng = np.random.default_rng(15)
    params = DobParams(0.0, 0.0, 3.0, 1.0, initial_a_m_s2=0.8, initial_w_rad_s=0.3)
    d = np.zeros((200, 2))
    d[100:] = [0.5, 0.0]  # a step: a change of 0.5 in one tick, far above R dt = 0.06
    err, bound = fly_observer(params, d, rng)
    assert np.abs(err[100, 0]) > bound[100, 0]
    assert np.all(np.abs(err[101:]) <= bound[101:] + 1e-9)  # one tick later the estimate has it


def test_input_model_box_is_speed_dependent_rate_limited_and_never_empty():
    model = InputModel(1.0, 0.35, (15.0, 18.0, 28.0), (-0.6, -0.9, -1.0), a_rate_m_s3=2.5, omega_rate_rad_s2=1.0)
    np.testing.assert_allclose(model.a_min(np.array([10.0, 15.0, 16.5, 23.0, 40.0])), [-0.6, -0.6, -0.75, -0.95, -1.0])
    lo, hi = model.box(np.array([16.5, 20.0]), None, DT)
    np.testing.assert_allclose(lo, [[-0.75, -0.35], [-0.92, -0.35]])
    np.testing.assert_allclose(hi, [[1.0, 0.35], [1.0, 0.35]])
    # around the last command, at most rate * dt away; a last command outside the reachable box is clipped first
    lo, hi = model.box(np.array([20.0, 15.0, 20.0]), np.array([[0.2, 0.1], [-1.0, 0.35], [np.nan, np.nan]]), DT)
    np.testing.assert_allclose(lo, [[0.15, 0.08], [-0.6, 0.33], [-0.92, -0.35]])
    np.testing.assert_allclose(hi, [[0.25, 0.12], [-0.55, 0.35], [1.0, 0.35]])
    assert np.all(lo <= hi)


@pytest.mark.parametrize("field, value, fragment", [
    ("a_min_m_s2", (-0.5, 0.1), "a_min_m_s2[1]"),
    ("a_min_m_s2", (-0.5, -1.5), "a_min_m_s2[1]"),
    ("a_min_speed_m_s", (20.0, 15.0), "increasing"),
    ("a_min_m_s2", (-0.5,), "one value per"),
    ("a_rate_m_s3", -1.0, "a_rate_m_s3"),
    ("wind_ned_m_s", (float("nan"), 0.0), "wind_ned_m_s"),
])
def test_input_model_refuses_a_model_that_does_not_fit(field, value, fragment):
    good = InputModel(1.0, 0.35, (15.0, 28.0), (-0.6, -1.0))
    with pytest.raises(ConfigError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
        dataclasses.replace(good, **{field: value})


def random_turns_in_wind(rng: np.random.Generator, n: int) -> tuple[InputModel, np.ndarray, np.ndarray, np.ndarray]:
    """An air-relative input model in a 7 m/s wind from the south-west, and n random ground speeds, courses and
    air-relative inputs [a_air, omega] inside its box."""
    model = InputModel(1.0, 0.35, (14.0, 28.0), (-0.3, -1.0), wind_ned_m_s=(5.0, 5.0), air_relative=True)
    speed = rng.uniform(14.0, 28.0, n)
    course = rng.uniform(-np.pi, np.pi, n)
    u_air = np.stack([rng.uniform(-1.0, 1.0, n), rng.uniform(-0.35, 0.35, n)], axis=1)
    return model, speed, course, u_air


def test_air_relative_input_gives_the_airspeed_rate_of_the_turn_in_steady_wind():
    """a = k a_air + c omega: flying the ground speed's rate a and the course rate omega in the steady wind W,
    the airspeed |v e(theta) - W| changes at a_air.  The check is a central difference of that airspeed, written
    from the velocity vectors, not from k and c."""
    rng = np.random.default_rng(21)
    model, speed, course, u_air = random_turns_in_wind(rng, 500)
    coupling = model.coupling(speed, course)
    u = coupling.to_ground(u_air)
    wind = np.array(model.wind_ned_m_s)

    def airspeed(dt_s: float) -> np.ndarray:
        v, th = speed + u[:, 0] * dt_s, course + u[:, 1] * dt_s
        return np.hypot(v * np.cos(th) - wind[0], v * np.sin(th) - wind[1])

    h = 1e-5
    np.testing.assert_allclose(airspeed(0.0), coupling.airspeed_m_s, rtol=1e-12)
    np.testing.assert_allclose((airspeed(h) - airspeed(-h)) / (2 * h), u_air[:, 0], atol=1e-6)
    np.testing.assert_allclose(coupling.to_air(u), u_air, atol=1e-12)
    # a turn downwind speeds the ground speed up at a held airspeed, a turn into the wind slows it
    across = -wind[0] * np.sin(course) + wind[1] * np.cos(course)
    assert np.all(np.sign(coupling.c) == np.sign(across))
    # the plant's command limit covers every ground acceleration the box can ask for
    assert np.abs(u[:, 0]).max() <= model.ground_accel_limit(14.0)
    assert np.abs(u[:, 0]).max() > model.a_max_m_s2 + 1.0


def test_air_relative_rows_in_calm_air_are_the_same_bits():
    rng = np.random.default_rng(22)
    model = InputModel(1.0, 0.35, (14.0, 28.0), (-0.3, -1.0), air_relative=True)
    speed, course = rng.uniform(14.0, 28.0, 50), rng.uniform(-np.pi, np.pi, 50)
    rows = QpRows(rng.normal(size=(50, 3, 2)), rng.normal(size=(50, 3)),
                  np.column_stack([rng.normal(size=50), np.zeros(50)]), rng.normal(size=50))
    coupling = model.coupling(speed, course)
    sheared = coupling.rows(rows)
    assert np.array_equal(sheared.collision_e, rows.collision_e) and np.array_equal(sheared.speed_e, rows.speed_e)
    assert np.array_equal(coupling.airspeed_m_s, speed)
    u = rng.normal(size=(50, 2))
    assert np.array_equal(coupling.to_air(u), u) and np.array_equal(coupling.to_ground(u), u)
    assert model.ground_accel_limit(14.0) == model.a_max_m_s2  # no wind: the ground acceleration is a_air


def test_rows_on_the_air_relative_input_exact_solver_matches_osqp():
    """Rows sheared onto [a_air, omega] (the speed row then involves omega): the exact solver's projection and
    its relaxation (the speed row kept by SPEED_SLACK_WEIGHT, not by the rectangle) against OSQP's, whose speed
    row is hard."""
    rng = np.random.default_rng(23)
    params = QpParams(1.0, 0.35, slack_penalty=50.0)
    model, speed, course, _ = random_turns_in_wind(rng, 1500)
    coupling = model.coupling(speed, course)
    n = 1500
    lo = np.stack([rng.uniform(-1.0, 0.5, n), rng.uniform(-0.35, 0.2, n)], axis=1)
    hi = np.minimum(lo + rng.uniform(0.05, 2.0, (n, 2)), [1.0, 0.35])
    rows = coupling.rows(QpRows(rng.normal(size=(n, 3, 2)), rng.normal(size=(n, 3)) + 1.0,
                                np.column_stack([rng.normal(size=n), np.zeros(n)]), rng.uniform(0.5, 3.0, n),
                                box_lo=lo, box_hi=hi))
    u_nom = np.stack([rng.uniform(-2.0, 2.0, n), rng.uniform(-0.7, 0.7, n)], axis=1)
    assert np.all(rows.speed_e[:, 1] != 0.0)
    exact, ref = ExactQp(params).solve(u_nom, rows), OsqpQp(params).solve(u_nom, rows)
    assert np.array_equal(exact.infeasible, ref.infeasible)
    assert (~exact.infeasible).sum() > 300 and exact.infeasible.sum() > 100
    np.testing.assert_allclose(exact.u, ref.u, atol=1e-4)
    assert np.all(exact.u >= rows.box_lo - 1e-12) and np.all(exact.u <= rows.box_hi + 1e-12)
    from controller.qp import speed_lhs, tighten_speed_row

    speed_c, _ = tighten_speed_row(rows, params)
    over = speed_lhs(rows, exact.u) - speed_c
    assert np.all(over[~exact.infeasible] <= 1e-9 * (1.0 + np.abs(speed_c[~exact.infeasible])))  # hard
    # relaxed: kept by the penalty rho = slack_penalty * SPEED_SLACK_WEIGHT = 5e5 here (1e8 in the scenarios), to
    # about |u - u_nom| / rho
    assert np.all(over <= 1e-4)


def test_speed_row_with_an_omega_term_is_tightened_to_the_best_corner_of_the_box():
    from controller.qp import tighten_speed_row

    params = QpParams(1.0, 0.35)
    lo, hi = np.array([[-0.3, -0.35]]), np.array([[1.0, 0.2]])
    rows = QpRows(np.zeros((1, 0, 2)), np.zeros((1, 0)), np.array([[-2.0, 3.0]]), np.array([-10.0]),
                  box_lo=lo, box_hi=hi)
    speed_c, tightened = tighten_speed_row(rows, params)
    corners = np.array([[a, w] for a in (lo[0, 0], hi[0, 0]) for w in (lo[0, 1], hi[0, 1])])
    assert tightened[0] and speed_c[0] == pytest.approx((corners @ rows.speed_e[0]).min(), abs=1e-15)


def random_box_problems(rng: np.random.Generator, n: int, k: int, params: QpParams) -> tuple[np.ndarray, QpRows]:
    lo = np.stack([rng.uniform(-params.a_max_m_s2, 0.5, n), rng.uniform(-params.omega_max_rad_s, 0.5, n)], axis=1)
    hi = np.minimum(lo + rng.uniform(0.05, 4.0, (n, 2)), [params.a_max_m_s2, params.omega_max_rad_s])
    rows = QpRows(rng.normal(size=(n, k, 2)), rng.normal(size=(n, k)) + 1.0,
                  np.column_stack([rng.normal(size=n), np.zeros(n)]), rng.uniform(0.5, 3.0, n), box_lo=lo, box_hi=hi)
    return rng.uniform(-2 * params.a_max_m_s2, 2 * params.a_max_m_s2, (n, 2)), rows


def test_asymmetric_box_exact_solver_matches_osqp():
    rng = np.random.default_rng(16)
    params = QpParams(A_MAX, W_MAX)
    u_nom, rows = random_box_problems(rng, 2000, 3, params)
    lo, hi = rows.box_lo, rows.box_hi
    exact, ref = ExactQp(params).solve(u_nom, rows), OsqpQp(params).solve(u_nom, rows)
    assert np.all(exact.u >= lo - 1e-9) and np.all(exact.u <= hi + 1e-9)
    assert np.all(ref.u >= lo - 1e-6) and np.all(ref.u <= hi + 1e-6)  # OSQP: to its tolerance
    both = ~exact.infeasible & ~ref.infeasible
    assert both.sum() > 500 and exact.infeasible.sum() > 50  # both kinds are in the sample
    np.testing.assert_allclose(exact.u[both], ref.u[both], atol=1e-5)


def test_asymmetric_box_exact_slack_matches_osqp_slack():
    from controller.qp import SlackSolver, relax_exact, tighten_speed_row

    rng = np.random.default_rng(17)
    params = QpParams(A_MAX, W_MAX, slack_penalty=50.0)  # OSQP converges at this penalty
    u_nom, rows = random_box_problems(rng, 300, 4, params)
    speed_c, _ = tighten_speed_row(rows, params)
    weight = np.ones(rows.collision_c.shape)
    u, _ = relax_exact(u_nom, dataclasses.replace(rows, speed_c=speed_c, collision_weight=weight), params)
    ref = SlackSolver(params)
    for i in range(u.shape[0]):
        u_ref, _ = ref.solve(u_nom[i], rows.collision_e[i], rows.collision_c[i], rows.speed_e[i], float(speed_c[i]),
                             weight[i], rows.box_lo[i], rows.box_hi[i])
        np.testing.assert_allclose(u[i], u_ref, atol=1e-4)
    assert np.all(u >= rows.box_lo - 1e-12) and np.all(u <= rows.box_hi + 1e-12)


def test_dob_hocbf_flies_the_paper_case_with_its_residual_inside_the_bound():
    from pathlib import Path

    from sitl.metrics import summarize
    from sitl.run import run_scenario
    from sitl.scenario import load_scenario
    from sitl.tables import DisturbanceObserverSpec, InputModelSpec
    from sitl.validation import validate

    base = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "paper_5uav.toml")
    d = base.disturbance  # sinusoid: |d'| <= amplitude * rate; twice that covers the plant's start-of-tick log
    s = dataclasses.replace(
        base, method="dob_hocbf", duration_s=20.0,
        disturbance_observer=DisturbanceObserverSpec(rate_a_m_s3=2 * d.a_amp_m_s2 * d.rate_rad_s,
                                                     rate_w_rad_s2=2 * d.omega_amp_rad_s * d.rate_rad_s),
        input_model=InputModelSpec((0.5, 3.0), (-4.0, -6.0), a_rate_m_s3=40.0, omega_rate_rad_s2=20.0))
    validate(s)
    log = run_scenario(s)
    summary = summarize(s, log)
    assert summary["method"] == "dob_hocbf" and summary["collisions"] == 0
    assert summary["residual"].startswith("observer error")
    assert summary["residual_holds"], summary["residual_note"]
    bound = summary["residual_all"]["a_m_s2"]["bound"]
    assert bound == pytest.approx(2 * d.a_amp_m_s2 * d.rate_rad_s * s.control_dt_s)
    assert bound < s.disturbance_bounds.da_max_m_s2 / 5  # far tighter than the paper's bound
    # the box: never below a_min(v), never a step larger than the rate limit
    a = log.a_cmd[: log.ticks_done]
    assert np.all(a >= np.interp(log.speed_m_s[: log.ticks_done], (0.5, 3.0), (-4.0, -6.0)) - 1e-9)
    assert np.max(np.abs(np.diff(a, axis=0))) <= 40.0 * s.control_dt_s + 1e-9


def test_residual_report_says_exceeded_when_the_assumed_bound_fails():
    from pathlib import Path

    from sitl.commands import residual_rows
    from sitl.metrics import residual_report
    from sitl.run import run_scenario
    from sitl.scenario import load_scenario

    s = dataclasses.replace(load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "paper_5uav.toml"),
                            duration_s=2.0)
    log = run_scenario(s)
    held = residual_report(s, log)  # the sinusoid's amplitude is the assumed bound: holds, just
    assert held["residual_holds"] and held["residual_note"].startswith("holds")
    assert held["residual_all"]["a_m_s2"]["max"] <= s.disturbance_bounds.da_max_m_s2 + 1e-12
    log.disturbance_a[:, 2] *= 1.6  # UAV 3's residual 1.6 times over the bound
    failed = residual_report(s, log)
    assert not failed["residual_holds"]
    assert failed["residual_note"].startswith("EXCEEDED: uav 3 a_m_s2")
    assert failed["residual_per_uav"][2]["a_m_s2"]["max_over_bound"] == pytest.approx(1.6, rel=1e-3)
    lines = dict(residual_rows(failed))
    assert lines["residual assumption"].startswith("EXCEEDED")
    log.ticks_done = 0  # nothing flown (a child that died at its start): no verdict either way
    unflown = residual_report(s, log)
    assert unflown["residual_holds"] is None and unflown["residual_note"].startswith("no samples")
    assert "uav 3 p99 / p99.9 / max" in " ".join(k.strip() for k in lines)


def test_a_non_finite_own_state_neither_reaches_the_command_nor_poisons_the_observer():
    from pathlib import Path

    from controller.agent import Measurement
    from controller.neighbours import sense_uavs
    from sitl.builders import build_controller
    from sitl.scenario import load_scenario
    from sitl.tables import DisturbanceObserverSpec

    base = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "paper_5uav.toml")
    s = dataclasses.replace(base, method="dob_hocbf", disturbance_observer=DisturbanceObserverSpec(1.0, 0.2))
    ctrl = build_controller(s)
    x0 = s.initial_state()
    pos, spd, crs = x0[:, :2].copy(), x0[:, 2].copy(), x0[:, 3].copy()
    state = ctrl.initial_state(pos, spd, crs, 0.0)
    for k in range(6):
        spd_k = spd.copy()
        if k == 3:
            spd_k[1] = np.nan  # one bad fix of UAV 2
        meas = Measurement(pos, spd_k, crs, sense_uavs(pos, spd, crs, 50.0), s.obstacles())
        state, out = ctrl.act(state, meas, s.control_dt_s)
        assert np.all(np.isfinite(out.u)) and np.all(np.isfinite(out.d_hat)) and np.all(np.isfinite(out.e_bound))
        spd = spd + s.control_dt_s * out.u[:, 0]  # a plant that follows the command exactly: no residual
        pos = pos + s.control_dt_s * spd[:, None] * np.stack([np.cos(crs), np.sin(crs)], axis=1)
        crs = crs + s.control_dt_s * out.u[:, 1]
    assert out.nonfinite_input.sum() == 0
    np.testing.assert_allclose(out.d_hat, 0.0, atol=1e-9)  # the bad fix left no estimate behind


def test_obstacle_rows_with_their_own_k4_keep_their_condition_and_leave_pair_rows_alone():
    rng = np.random.default_rng(18)
    n, k4_o = 4000, 0.4
    params = dataclasses.replace(PARAMS, k4_obstacle=k4_o)
    centre, radius = np.array([[0.0, 0.0]]), np.array([3.0])
    p_i = rng.uniform(-12, 12, (n, 2))
    v_i = rng.uniform(0.5, 3.0, n)
    th_i = rng.uniform(-np.pi, np.pi, n)
    e, c = obstacle_rows(p_i, v_i, th_i, centre, radius, np.ones((n, 1), bool), params)
    _, c_1 = obstacle_rows(p_i, v_i, th_i, centre, radius, np.ones((n, 1), bool), PARAMS)
    assert not np.allclose(c, c_1)  # the gain is used
    u, inf = solve(QpRows(e, c, *speed_row(v_i, params)), rng)
    geo = barrier_geometry(p_i, v_i, th_i, np.zeros((n, 1, 2)), np.zeros((n, 1)), np.zeros((n, 1)), 3.0)
    use = (np.hypot(*p_i.T) > 3.1) & ~inf & away_from_kinks(geo.d_i[:, 0])
    x, zeros = np.column_stack([p_i, v_i, th_i]), np.zeros(n)
    psi = own_psi_bar(p_i, th_i, v_i, np.zeros((n, 2)), zeros, zeros, 3.0, k4_o)
    worst = np.full(n, np.inf)
    for corner in CORNERS:
        d = np.broadcast_to(corner * EBAR, (n, 2))
        a, b = simulate(x, u, d, FD_EPS_S), simulate(x, u, d, -FD_EPS_S)
        deriv = (own_psi_bar(a[:, :2], a[:, 3], a[:, 2], np.zeros((n, 2)), zeros, zeros, 3.0, k4_o)
                 - own_psi_bar(b[:, :2], b[:, 3], b[:, 2], np.zeros((n, 2)), zeros, zeros, 3.0, k4_o)) / (2 * FD_EPS_S)
        worst = np.minimum(worst, deriv + params.k5 * psi)
    assert use.sum() > n // 2 and np.min(worst[use]) >= -1e-6
    p_j, v_j, th_j = p_i + rng.uniform(-8, 8, (n, 2)), rng.uniform(0.5, 3.0, n), rng.uniform(-np.pi, np.pi, n)
    valid = np.ones((n, 1), bool)
    for a_, b_ in zip(pair_rows(p_i, v_i, th_i, p_j[:, None], v_j[:, None], th_j[:, None], valid, params),
                      pair_rows(p_i, v_i, th_i, p_j[:, None], v_j[:, None], th_j[:, None], valid, PARAMS), strict=True):
        np.testing.assert_array_equal(a_, b_)


def fly_tight_weather(air_relative: bool, wind_east_m_s: float, ticks: int) -> tuple[list[tuple], object]:
    """``ticks`` control steps of jsbsim_5uav_tight_weather's controllers on a plant that follows each command
    exactly: per tick the commands sent (N, 2) with the speeds and courses (N,) they were sent at, and the
    scenario flown."""
    from pathlib import Path

    from controller.agent import Measurement
    from controller.neighbours import sense_uavs
    from sitl.builders import build_controller
    from sitl.scenario import load_scenario

    s = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "jsbsim_5uav_tight_weather.toml",
                      sets=(f"input_model.air_relative={str(air_relative).lower()}",
                            f"jsbsim.wind_east_m_s={wind_east_m_s}"))
    ctrl = build_controller(s)
    x0 = s.initial_state()
    pos, spd, crs = x0[:, :2].copy(), x0[:, 2].copy(), x0[:, 3].copy()
    state = ctrl.initial_state(pos, spd, crs, 0.0)
    sent = []
    for _ in range(ticks):
        meas = Measurement(pos, spd, crs, sense_uavs(pos, spd, crs, s.safety.sensing_radius_m), s.obstacles())
        state, out = ctrl.act(state, meas, s.control_dt_s)
        sent.append((out.u, spd, crs))
        spd = spd + s.control_dt_s * out.u[:, 0]
        pos = pos + s.control_dt_s * spd[:, None] * np.stack([np.cos(crs), np.sin(crs)], axis=1)
        crs = crs + s.control_dt_s * out.u[:, 1]
    return sent, s


def test_air_relative_controller_in_calm_air_sends_the_same_bits():
    plain, _ = fly_tight_weather(False, 0.0, 60)
    air, _ = fly_tight_weather(True, 0.0, 60)
    assert all(np.array_equal(a[0], b[0]) for a, b in zip(plain, air, strict=True))


def test_air_relative_controller_in_wind_sends_ground_rates_whose_air_part_is_in_the_box():
    from sitl.builders import command_limits, input_model_params

    sent, s = fly_tight_weather(True, 6.0, 60)
    plain, _ = fly_tight_weather(False, 6.0, 60)
    model, limits = input_model_params(s), command_limits(s)
    assert model.air_relative and model.wind_ned_m_s == (0.0, 6.0)
    for u, spd, crs in sent:
        coupling = model.coupling(spd, crs)
        a_air = coupling.to_air(u)[:, 0]
        assert np.all(a_air >= model.a_min(coupling.airspeed_m_s) - 1e-9) and np.all(a_air <= model.a_max_m_s2 + 1e-9)
        assert np.all(np.abs(u[:, 0]) <= limits.a_max_m_s2) and np.all(np.abs(u[:, 1]) <= s.bounds.omega_max_rad_s)
    assert not all(np.array_equal(a[0], b[0]) for a, b in zip(plain, sent, strict=True))  # the wind is seen
