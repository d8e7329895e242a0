"""The HOCBF rows: the corrected bearing and disturbance term, checked against the simulated model.

Every barrier value here is recomputed by this file's own formulas from positions and headings, and every
derivative is a finite difference of the simulated unicycle, so a regression in controller.hocbf shows.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.geometry import wrap_angle
from controller.hocbf import (
    HocbfParams,
    barrier_geometry,
    obstacle_rows,
    pair_rows,
    psi_1,
    psi_bar_1,
    speed_row,
)
from controller.qp import ExactQp, QpParams, QpRows

PARAMS = HocbfParams(d_s_m=2.0, k4=1.0, k5=2.0, k6=1.0, v_min_m_s=0.5, v_max_m_s=3.0,
                     da_max_m_s2=0.5, dw_max_rad_s=0.1)
A_MAX, W_MAX = 6.0, 3.0
N_STATES = 10_000
FD_EPS_S = 1e-5


def random_pairs(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    p_i = rng.uniform(-10, 10, (n, 2))
    p_j = p_i + rng.uniform(-8, 8, (n, 2))
    v_i = rng.uniform(0.5, 3.0, n)
    v_j = rng.uniform(0.5, 3.0, n)
    th_i = rng.uniform(-np.pi, np.pi, n)
    th_j = rng.uniform(-np.pi, np.pi, n)
    return p_i, v_i, th_i, p_j, v_j, th_j


def own_psi_bar(p_i, th_i, v_i, p_o, th_o, v_o, d_s, k4, bearing="away"):
    """psi_bar_1 written out independently of controller.hocbf (bearing 'away' or the paper's 'toward')."""
    d = p_i - p_o if bearing == "away" else p_o - p_i
    phi = np.arctan2(d[..., 1], d[..., 0])
    d_i = wrap_angle(th_i - phi)
    d_o = wrap_angle(th_o - phi - np.pi)
    r = np.hypot(*(p_i - p_o).T) if p_i.ndim == 2 else np.hypot(*(p_i - p_o))
    return v_i * (1 - np.abs(d_i)) + v_o * (1 - np.abs(d_o)) + k4 * (r - d_s)


def own_psi_1(p_i, th_i, v_i, p_o, th_o, v_o, d_s, k4):
    dp = p_i - p_o
    dv = v_i[:, None] * np.stack([np.cos(th_i), np.sin(th_i)], 1) - v_o[:, None] * np.stack(
        [np.cos(th_o), np.sin(th_o)], 1
    )
    r = np.hypot(*dp.T)
    return np.sum(dp * dv, axis=1) / r + k4 * (r - d_s)


def test_away_bearing_gives_a_lower_bound_on_psi_1():
    rng = np.random.default_rng(0)
    p_i, v_i, th_i, p_j, v_j, th_j = random_pairs(rng, N_STATES)
    geo = barrier_geometry(p_i, v_i, th_i, p_j[:, None], v_j[:, None], th_j[:, None], PARAMS.d_s_m)
    bar = psi_bar_1(geo, v_i, v_j[:, None], PARAMS.k4)[:, 0]
    exact = own_psi_1(p_i, th_i, v_i, p_j, th_j, v_j, PARAMS.d_s_m, PARAMS.k4)
    assert np.all(bar <= exact + 1e-12)
    # psi_1 from the library equals the one computed here, and psi_bar_1 is the away-bearing form
    np.testing.assert_allclose(psi_1(geo, v_i, v_j[:, None], PARAMS.k4)[:, 0], exact, atol=1e-9)
    np.testing.assert_allclose(bar, own_psi_bar(p_i, th_i, v_i, p_j, th_j, v_j, 2.0, 1.0), atol=1e-12)


def test_printed_toward_bearing_is_not_a_lower_bound():
    """The check above catches the paper's printed bearing: it fails in a large share of states."""
    rng = np.random.default_rng(1)
    p_i, v_i, th_i, p_j, v_j, th_j = random_pairs(rng, N_STATES)
    printed = own_psi_bar(p_i, th_i, v_i, p_j, th_j, v_j, 2.0, 1.0, bearing="toward")
    exact = own_psi_1(p_i, th_i, v_i, p_j, th_j, v_j, 2.0, 1.0)
    assert np.mean(printed > exact + 1e-12) > 0.2


def test_bearing_points_away_and_head_on_wraps_to_plus_pi():
    # i is north of j and flies north: straight away from j, D_i = 0
    geo = barrier_geometry(np.array([[10.0, 0.0]]), np.array([1.0]), np.array([0.0]),
                           np.zeros((1, 1, 2)), np.ones((1, 1)), np.zeros((1, 1)), 2.0)
    assert geo.d_i[0, 0] == 0.0
    # i flies straight at j: D_i = +pi exactly on either side of the wrap
    for heading in (np.pi, -np.pi):
        geo = barrier_geometry(np.array([[10.0, 0.0]]), np.array([1.0]), np.array([heading]),
                               np.zeros((1, 1, 2)), np.ones((1, 1)), np.zeros((1, 1)), 2.0)
        assert geo.d_i[0, 0] == np.pi
    assert wrap_angle(-np.pi) == np.pi and wrap_angle(3 * np.pi) == np.pi


def simulate(x: np.ndarray, u: np.ndarray, d: np.ndarray, dt: float) -> np.ndarray:
    """Unicycle x = (north, east, v, theta) under input u = (a, omega) plus disturbance d, RK4, one step."""

    def f(s):
        return np.stack([s[..., 2] * np.cos(s[..., 3]), s[..., 2] * np.sin(s[..., 3]),
                         u[..., 0] + d[..., 0], u[..., 1] + d[..., 1]], axis=-1)

    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def inputs_satisfying(e: np.ndarray, c: np.ndarray, speed_e: np.ndarray, speed_c: np.ndarray,
                      rng: np.random.Generator) -> np.ndarray:
    """Random inputs that satisfy each state's rows (random u_nom projected by the exact QP)."""
    n = e.shape[0]
    qp = ExactQp(QpParams(A_MAX, W_MAX))
    u_nom = np.stack([rng.uniform(-A_MAX, A_MAX, n), rng.uniform(-W_MAX, W_MAX, n)], axis=1)
    sol = qp.solve(u_nom, QpRows(e, c, speed_e, speed_c))
    return sol.u, sol.infeasible


def away_from_kinks(d: np.ndarray, margin: float = 1e-3) -> np.ndarray:
    a = np.abs(d)
    return (a > margin) & (np.pi - a > margin)


CORNERS = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=float)


@pytest.mark.parametrize("printed_da_term", [False, True])
def test_pair_rows_keep_the_hocbf_condition_at_every_disturbance_corner(printed_da_term):
    rng = np.random.default_rng(2)
    n = 4000
    p_i, v_i, th_i, p_j, v_j, th_j = random_pairs(rng, n)
    # stay outside the safe distance, where the rows are what keeps h > 0
    far = np.hypot(*(p_i - p_j).T) > PARAMS.d_s_m + 0.1
    e_i, c_i = pair_rows(p_i, v_i, th_i, p_j[:, None], v_j[:, None], th_j[:, None], np.ones((n, 1), bool), PARAMS)
    e_j, c_j = pair_rows(p_j, v_j, th_j, p_i[:, None], v_i[:, None], th_i[:, None], np.ones((n, 1), bool), PARAMS)
    if printed_da_term:  # the paper's -da (1 - |D|) in place of -da |1 - |D||
        geo_i = barrier_geometry(p_i, v_i, th_i, p_j[:, None], v_j[:, None], th_j[:, None], 2.0)
        geo_j = barrier_geometry(p_j, v_j, th_j, p_i[:, None], v_i[:, None], th_i[:, None], 2.0)
        for c, geo in ((c_i, geo_i), (c_j, geo_j)):
            ad = np.abs(geo.d_i)
            c += PARAMS.da_max_m_s2 * (np.abs(1 - ad) - (1 - ad))
    se_i, sc_i = speed_row(v_i, PARAMS)
    se_j, sc_j = speed_row(v_j, PARAMS)
    u_i, inf_i = inputs_satisfying(e_i, c_i, se_i, sc_i, rng)
    u_j, inf_j = inputs_satisfying(e_j, c_j, se_j, sc_j, rng)
    geo = barrier_geometry(p_i, v_i, th_i, p_j[:, None], v_j[:, None], th_j[:, None], 2.0)
    use = far & ~inf_i & ~inf_j & away_from_kinks(geo.d_i[:, 0]) & away_from_kinks(geo.d_o[:, 0])
    x_i = np.column_stack([p_i, v_i, th_i])
    x_j = np.column_stack([p_j, v_j, th_j])
    worst = np.full(n, np.inf)
    for ci in CORNERS:
        for cj in CORNERS:
            d_i = np.broadcast_to(ci * [PARAMS.da_max_m_s2, PARAMS.dw_max_rad_s], (n, 2))
            d_j = np.broadcast_to(cj * [PARAMS.da_max_m_s2, PARAMS.dw_max_rad_s], (n, 2))
            vals = []
            for dt in (FD_EPS_S, -FD_EPS_S):
                a = simulate(x_i, u_i, d_i, dt)
                b = simulate(x_j, u_j, d_j, dt)
                vals.append(own_psi_bar(a[:, :2], a[:, 3], a[:, 2], b[:, :2], b[:, 3], b[:, 2], 2.0, 1.0))
            deriv = (vals[0] - vals[1]) / (2 * FD_EPS_S)
            psi = own_psi_bar(p_i, th_i, v_i, p_j, th_j, v_j, 2.0, 1.0)
            worst = np.minimum(worst, deriv + PARAMS.k5 * psi)
    assert use.sum() > n // 2
    if printed_da_term:
        # the printed term is not the worst case: some admissible input and disturbance break the condition
        assert np.min(worst[use]) < -1e-3
    else:
        assert np.min(worst[use]) >= -1e-6


def test_obstacle_rows_keep_the_hocbf_condition_at_every_disturbance_corner():
    rng = np.random.default_rng(3)
    n = 4000
    centre = np.array([[0.0, 0.0]])
    radius = np.array([3.0])
    p_i = rng.uniform(-12, 12, (n, 2))
    v_i = rng.uniform(0.5, 3.0, n)
    th_i = rng.uniform(-np.pi, np.pi, n)
    e, c = obstacle_rows(p_i, v_i, th_i, centre, radius, np.ones((n, 1), bool), PARAMS)
    se, sc = speed_row(v_i, PARAMS)
    u, inf = inputs_satisfying(e, c, se, sc, rng)
    geo = barrier_geometry(p_i, v_i, th_i, np.zeros((n, 1, 2)), np.zeros((n, 1)), np.zeros((n, 1)), 3.0)
    use = (np.hypot(*p_i.T) > 3.1) & ~inf & away_from_kinks(geo.d_i[:, 0])
    x = np.column_stack([p_i, v_i, th_i])
    zeros = np.zeros(n)
    worst = np.full(n, np.inf)
    for corner in CORNERS:
        d = np.broadcast_to(corner * [PARAMS.da_max_m_s2, PARAMS.dw_max_rad_s], (n, 2))
        a = simulate(x, u, d, FD_EPS_S)
        b = simulate(x, u, d, -FD_EPS_S)
        psi_a = own_psi_bar(a[:, :2], a[:, 3], a[:, 2], np.zeros((n, 2)), zeros, zeros, 3.0, 1.0)
        psi_b = own_psi_bar(b[:, :2], b[:, 3], b[:, 2], np.zeros((n, 2)), zeros, zeros, 3.0, 1.0)
        psi = own_psi_bar(p_i, th_i, v_i, np.zeros((n, 2)), zeros, zeros, 3.0, 1.0)
        worst = np.minimum(worst, (psi_a - psi_b) / (2 * FD_EPS_S) + PARAMS.k5 * psi)
    assert use.sum() > n // 2
    assert np.min(worst[use]) >= -1e-6


def test_speed_row_keeps_the_speed_cbf_condition():
    rng = np.random.default_rng(4)
    n = 10_000
    v = rng.uniform(PARAMS.v_min_m_s, PARAMS.v_max_m_s, n)
    x = np.column_stack([np.zeros(n), np.zeros(n), v, np.zeros(n)])
    se, sc = speed_row(v, PARAMS)
    u, _ = inputs_satisfying(np.zeros((n, 0, 2)), np.zeros((n, 0)), se, sc, rng)
    vc = 0.5 * (PARAMS.v_min_m_s + PARAMS.v_max_m_s)
    half = 0.5 * (PARAMS.v_max_m_s - PARAMS.v_min_m_s)

    def h_v(s):
        return half**2 - (s[:, 2] - vc) ** 2

    for sign in (1.0, -1.0):
        d = np.column_stack([np.full(n, sign * PARAMS.da_max_m_s2), np.zeros(n)])
        deriv = (h_v(simulate(x, u, d, FD_EPS_S)) - h_v(simulate(x, u, d, -FD_EPS_S))) / (2 * FD_EPS_S)
        assert np.min(deriv + PARAMS.k6 * h_v(x)) >= -1e-6


def test_non_robust_rows_equal_robust_rows_with_zero_bounds():
    rng = np.random.default_rng(5)
    p_i, v_i, th_i, p_j, v_j, th_j = random_pairs(rng, 100)
    zero = HocbfParams(**{**PARAMS.__dict__, "da_max_m_s2": 0.0, "dw_max_rad_s": 0.0})
    valid = np.ones((100, 1), bool)
    e_r, c_r = pair_rows(p_i, v_i, th_i, p_j[:, None], v_j[:, None], th_j[:, None], valid, PARAMS)
    e_n, c_n = pair_rows(p_i, v_i, th_i, p_j[:, None], v_j[:, None], th_j[:, None], valid, zero)
    np.testing.assert_array_equal(e_r, e_n)
    geo = barrier_geometry(p_i, v_i, th_i, p_j[:, None], v_j[:, None], th_j[:, None], 2.0)
    robust_margin = 0.5 * np.abs(1 - np.abs(geo.d_i)) + 0.1 * v_i[:, None]
    np.testing.assert_allclose(c_n - c_r, robust_margin, atol=1e-12)
