"""The HOCBF rows: the corrected bearing and disturbance term, checked against the simulated model.

Every barrier value here is recomputed by this file's own formulas from positions and headings, and every
derivative is a one-sided (forward) finite difference of the simulated unicycle, which is what the barrier
condition needs at the kinks of |D| (D = 0 and D = +-pi, both included on purpose), so a regression in
controller.hocbf shows.  Tests named ``test_check_...`` show that a check of this file has the power to see a
formula of the paper as printed, put in by the test itself; they are not evidence that the code avoids that
formula (the evidence is the mutation table, docs/mutations.md).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from controller.agent import OBSTACLE_SLACK_WEIGHT, ControllerParams, FormationController
from controller.geometry import wrap_angle
from controller.hocbf import (
    KINK_BAND_RAD,
    HocbfParams,
    barrier_geometry,
    noncooperative_rows,
    obstacle_rows,
    pair_rows,
    psi_1,
    psi_bar_1,
    rounded_abs,
    speed_row,
)
from controller.neighbours import Obstacles, sense_uavs
from controller.nominal import NominalParams
from controller.observer import ObserverParams
from controller.qp import ExactQp, QpParams, QpRows

PARAMS = HocbfParams(d_s_m=2.0, k4=1.0, k5=2.0, k6=1.0, v_min_m_s=0.5, v_max_m_s=3.0,
                     da_max_m_s2=0.5, dw_max_rad_s=0.1)
A_MAX, W_MAX = 6.0, 3.0
N_STATES = 10_000
#: States drawn for the pair worst-case check: some are infeasible or inside D_s, and at least N_STATES are used.
N_PAIR_DRAWS = 11_000
FD_EPS_S = 1e-5
#: Step of the one-sided difference [s] and the tolerance it leaves (O(step) times the second derivative).
FWD_EPS_S = 1e-7
FWD_TOL = 1e-4


def random_pairs(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    p_i = rng.uniform(-10, 10, (n, 2))
    p_j = p_i + rng.uniform(-8, 8, (n, 2))
    v_i = rng.uniform(0.5, 3.0, n)
    v_j = rng.uniform(0.5, 3.0, n)
    th_i = rng.uniform(-np.pi, np.pi, n)
    th_j = rng.uniform(-np.pi, np.pi, n)
    return p_i, v_i, th_i, p_j, v_j, th_j


def own_h(d, band=KINK_BAND_RAD):
    """H(D): |D| rounded off to a parabola over |D| < band (the value only; band 0 is |D|)."""
    a = np.abs(d)
    return a if band == 0 else np.where(a < band, d * d / (2 * band) + band / 2, a)


def own_psi_bar(p_i, th_i, v_i, p_o, th_o, v_o, d_s, k4, bearing="away", band=KINK_BAND_RAD):
    """psi_bar_1 written out independently of controller.hocbf (bearing 'away' or the paper's 'toward')."""
    d = p_i - p_o if bearing == "away" else p_o - p_i
    phi = np.arctan2(d[..., 1], d[..., 0])
    d_i = wrap_angle(th_i - phi)
    d_o = wrap_angle(th_o - phi - np.pi)
    r = np.hypot(*(p_i - p_o).T) if p_i.ndim == 2 else np.hypot(*(p_i - p_o))
    return v_i * (1 - own_h(d_i, band)) + v_o * (1 - own_h(d_o, band)) + k4 * (r - d_s)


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
    # the rounded |D| lowers psi_bar_1 only inside the band, by at most v b / 2 per body
    paper = own_psi_bar(p_i, th_i, v_i, p_j, th_j, v_j, 2.0, 1.0, band=0)
    assert np.all(bar <= paper + 1e-12)
    assert np.all(paper - bar <= 0.5 * KINK_BAND_RAD * (v_i + v_j) + 1e-12)


def test_check_sees_that_the_printed_toward_bearing_is_not_a_lower_bound():
    """The lower-bound check above has the power to see the paper's printed bearing: with it the bound fails in
    a large share of states (a check of this file's formulas; the code's bearing is checked above)."""
    rng = np.random.default_rng(1)
    p_i, v_i, th_i, p_j, v_j, th_j = random_pairs(rng, N_STATES)
    printed = own_psi_bar(p_i, th_i, v_i, p_j, th_j, v_j, 2.0, 1.0, bearing="toward", band=0)
    exact = own_psi_1(p_i, th_i, v_i, p_j, th_j, v_j, 2.0, 1.0)
    assert np.mean(printed > exact + 1e-12) > 0.2


def test_rounded_abs_is_continuously_differentiable_and_above_abs():
    d = np.concatenate([np.linspace(-np.pi, np.pi, 20001), [0.0, KINK_BAND_RAD, -KINK_BAND_RAD]])
    value, slope = rounded_abs(d)
    assert np.all(value >= np.abs(d)) and np.all(np.abs(slope) <= 1.0)
    np.testing.assert_array_equal(value[np.abs(d) >= KINK_BAND_RAD], np.abs(d[np.abs(d) >= KINK_BAND_RAD]))
    # one-sided difference quotients from both sides agree with the slope, at 0 and at the band's edges
    for x in (0.0, KINK_BAND_RAD, -KINK_BAND_RAD, 0.05):
        eps = 1e-7
        right = (rounded_abs(np.array([x + eps]))[0] - rounded_abs(np.array([x]))[0]) / eps
        left = (rounded_abs(np.array([x]))[0] - rounded_abs(np.array([x - eps]))[0]) / eps
        s = rounded_abs(np.array([x]))[1]
        np.testing.assert_allclose([right[0], left[0]], [s[0], s[0]], atol=1e-6)
    # band 0 is the paper's |D| with sgn(0) = 0
    v0, s0 = rounded_abs(np.array([-0.3, 0.0, 0.3]), 0.0)
    np.testing.assert_array_equal(v0, [0.3, 0.0, 0.3])
    np.testing.assert_array_equal(s0, [-1.0, 0.0, 1.0])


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


def test_wrap_angle_is_pi_minus_the_floored_mod_bit_for_bit():
    """wrap_angle computes pi - mod(pi - angle, 2 pi) by fmod on large arrays; its answers are np.mod's to the bit
    (signs of zero included), for large and small arrays, floats and float32, at multiples of pi, far out and
    where the angle is not finite."""
    rng = np.random.default_rng(0)
    special = [np.pi, -np.pi, 0.0, -0.0, 3 * np.pi, -3 * np.pi, 2 * np.pi, -2 * np.pi, 1e300, -1e-300, 5e-324,
               np.inf, -np.inf, np.nan]
    angles = np.concatenate([rng.normal(0.0, 3.0, 20000), rng.normal(0.0, 1e4, 20000), special])
    with np.errstate(invalid="ignore"):
        want = np.pi - np.mod(np.pi - angles, 2 * np.pi)
        got = wrap_angle(angles)
        assert np.array_equal(got, want, equal_nan=True) and np.array_equal(np.signbit(got), np.signbit(want))
        assert all(wrap_angle(float(a)) == w or np.isnan(w) for a, w in zip(angles[-14:], want[-14:], strict=True))
        small = wrap_angle(angles[-14:])  # below WRAP_IN_PLACE_MIN: np.mod itself
        assert np.array_equal(small, want[-14:], equal_nan=True) and np.array_equal(small, got[-14:], equal_nan=True)
        for size in (1000, 5000):  # below and above WRAP_IN_PLACE_MIN
            f32 = angles[:size].astype(np.float32)
            assert wrap_angle(f32).dtype == np.float32
            assert np.array_equal(wrap_angle(f32), np.float32(np.pi) - np.mod(np.float32(np.pi) - f32, 2 * np.pi))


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


CORNERS = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=float)


def with_kinks(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    """Random pair states of which a share sits exactly on a kink: D_i = 0 (i flies straight away from j),
    D_j = 0, both, D_i = +-pi (head-on), or inside the band around 0."""
    p_i, v_i, th_i, p_j, v_j, th_j = random_pairs(rng, n)
    away_i = np.arctan2(*(p_i - p_j).T[::-1])  # the bearing from j to i, computed as controller.hocbf does
    away_j = np.arctan2(*(p_j - p_i).T[::-1])
    kind = rng.integers(0, 6, n)
    th_i = np.where((kind == 1) | (kind == 3), away_i, th_i)  # D_i = 0 exactly
    th_j = np.where((kind == 2) | (kind == 3), away_j, th_j)  # D_j = 0 exactly
    th_i = np.where(kind == 4, wrap_angle(away_i + np.pi), th_i)  # D_i = pi: straight at j
    th_i = np.where(kind == 5, wrap_angle(away_i + rng.uniform(-KINK_BAND_RAD, KINK_BAND_RAD, n)), th_i)
    return p_i, v_i, th_i, p_j, v_j, th_j, kind


def pair_condition_worst(params: HocbfParams, rng: np.random.Generator, n: int = N_PAIR_DRAWS,
                         printed_da_term: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """min over the 16 disturbance corners of psi_bar_1' + k5 psi_bar_1 (one-sided derivative, the simulated
    pair under inputs that meet both agents' rows), per state; the states used; the kind of each state."""
    p_i, v_i, th_i, p_j, v_j, th_j, kind = with_kinks(rng, n)
    far = np.hypot(*(p_i - p_j).T) > params.d_s_m + 0.1
    one = np.ones((n, 1), bool)
    e_i, c_i = pair_rows(p_i, v_i, th_i, p_j[:, None], v_j[:, None], th_j[:, None], one, params)
    e_j, c_j = pair_rows(p_j, v_j, th_j, p_i[:, None], v_i[:, None], th_i[:, None], one, params)
    if printed_da_term:  # the paper's -da (1 - |D|) in place of -da |1 - |D||
        for c, (pa, ta, pb) in ((c_i, (p_i, th_i, p_j)), (c_j, (p_j, th_j, p_i))):
            ad = own_h(wrap_angle(ta - np.arctan2(*(pa - pb).T[::-1])), params.kink_band_rad)
            c += params.da_max_m_s2 * (np.abs(1 - ad) - (1 - ad))[:, None]
    se_i, sc_i = speed_row(v_i, params)
    se_j, sc_j = speed_row(v_j, params)
    u_i, inf_i = inputs_satisfying(e_i, c_i, se_i, sc_i, rng)
    u_j, inf_j = inputs_satisfying(e_j, c_j, se_j, sc_j, rng)
    use = far & ~inf_i & ~inf_j
    x_i = np.column_stack([p_i, v_i, th_i])
    x_j = np.column_stack([p_j, v_j, th_j])
    band = params.kink_band_rad
    psi = own_psi_bar(p_i, th_i, v_i, p_j, th_j, v_j, params.d_s_m, params.k4, band=band)
    worst = np.full(n, np.inf)
    for ci in CORNERS:
        for cj in CORNERS:
            d_i = np.broadcast_to(ci * [params.da_max_m_s2, params.dw_max_rad_s], (n, 2))
            d_j = np.broadcast_to(cj * [params.da_max_m_s2, params.dw_max_rad_s], (n, 2))
            a = simulate(x_i, u_i, d_i, FWD_EPS_S)
            b = simulate(x_j, u_j, d_j, FWD_EPS_S)
            later = own_psi_bar(a[:, :2], a[:, 3], a[:, 2], b[:, :2], b[:, 3], b[:, 2], params.d_s_m, params.k4,
                                band=band)
            worst = np.minimum(worst, (later - psi) / FWD_EPS_S + params.k5 * psi)
    return worst, use, kind


def test_pair_rows_keep_the_hocbf_condition_at_every_disturbance_corner_and_kink():
    """At least 10^4 random pair states, a sixth of them each with D_i = 0, D_j = 0, both, D_i = pi, D_i in the
    band, and free."""
    worst, use, kind = pair_condition_worst(PARAMS, np.random.default_rng(2))
    assert use.sum() >= N_STATES
    for k in range(6):
        assert (use & (kind == k)).sum() > N_STATES // 20, k
    assert np.min(worst[use]) >= -FWD_TOL, np.min(worst[use])


def test_check_sees_the_gap_of_the_paper_abs_at_d_zero():
    """With the paper's |D| and sgn(0) = 0 (band 0) the one-sided condition breaks in some D_i = 0 states (7 %
    of them here, for inputs the QP picks from random nominal commands): the check above has the power to see
    the kink, and the code's band is what closes it."""
    paper = HocbfParams(**{**PARAMS.__dict__, "kink_band_rad": 0.0})
    worst, use, kind = pair_condition_worst(paper, np.random.default_rng(2))
    at_zero = use & (kind == 1)
    assert np.mean(worst[at_zero] < -FWD_TOL) > 0.05
    # away from D = 0 the paper's |D| is fine
    assert np.min(worst[use & (kind == 0)]) >= -FWD_TOL


def test_check_sees_that_the_printed_da_term_is_not_the_worst_case():
    """The printed -da (1 - |D|) lets some admissible input and disturbance break the condition."""
    worst, use, _ = pair_condition_worst(PARAMS, np.random.default_rng(2), printed_da_term=True)
    assert np.min(worst[use]) < -1e-3


def test_obstacle_rows_keep_the_hocbf_condition_at_every_disturbance_corner_and_kink():
    rng = np.random.default_rng(3)
    n = N_PAIR_DRAWS
    centre = np.array([[0.0, 0.0]])
    radius = np.array([3.0])
    p_i = rng.uniform(-12, 12, (n, 2))
    v_i = rng.uniform(0.5, 3.0, n)
    away = np.arctan2(p_i[:, 1], p_i[:, 0])
    kind = rng.integers(0, 4, n)
    th_i = np.select([kind == 1, kind == 2, kind == 3],
                     [away, wrap_angle(away + np.pi), wrap_angle(away + rng.uniform(-0.2, 0.2, n))],
                     rng.uniform(-np.pi, np.pi, n))
    e, c = obstacle_rows(p_i, v_i, th_i, centre, radius, np.ones((n, 1), bool), PARAMS)
    se, sc = speed_row(v_i, PARAMS)
    u, inf = inputs_satisfying(e, c, se, sc, rng)
    use = (np.hypot(*p_i.T) > 3.1) & ~inf
    x = np.column_stack([p_i, v_i, th_i])
    zeros = np.zeros(n)
    psi = own_psi_bar(p_i, th_i, v_i, np.zeros((n, 2)), zeros, zeros, 3.0, 1.0)
    worst = np.full(n, np.inf)
    for corner in CORNERS:
        d = np.broadcast_to(corner * [PARAMS.da_max_m_s2, PARAMS.dw_max_rad_s], (n, 2))
        a = simulate(x, u, d, FWD_EPS_S)
        later = own_psi_bar(a[:, :2], a[:, 3], a[:, 2], np.zeros((n, 2)), zeros, zeros, 3.0, 1.0)
        worst = np.minimum(worst, (later - psi) / FWD_EPS_S + PARAMS.k5 * psi)
    assert use.sum() >= N_STATES and (use & (kind == 1)).sum() > n // 10
    assert np.min(worst[use]) >= -FWD_TOL, np.min(worst[use])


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
    abs_d = own_h(geo.d_i)
    slope = np.where(np.abs(geo.d_i) < KINK_BAND_RAD, geo.d_i / KINK_BAND_RAD, np.sign(geo.d_i))
    robust_margin = 0.5 * np.abs(1 - abs_d) + 0.1 * v_i[:, None] * np.abs(slope)
    np.testing.assert_allclose(c_n - c_r, robust_margin, atol=1e-12)


#: The other UAV's worst total input in the non-cooperative checks: the input box plus the disturbance bounds.
A_O, W_O = A_MAX + PARAMS.da_max_m_s2, W_MAX + PARAMS.dw_max_rad_s
#: Draws of the non-cooperative check: about a third are infeasible (the worst case asks much) or inside D_s.
N_NONCOOP_DRAWS = 15_000
#: Pieces a wrong non-cooperative row could miss or flip, written out by this file (``noncoop_condition_worst``).
NONCOOP_MUTANTS = ("pair_row", "half_k5", "no_a_o", "no_omega_o", "phi_dot_sign", "no_k4_v_o")


def noncoop_condition_worst(params: HocbfParams, rng: np.random.Generator, n: int = N_NONCOOP_DRAWS,
                            mutant: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """min over agent i's 4 disturbance corners and the other UAV's 4 input corners (|a_o| = A_O, |omega_o| =
    W_O: it flies whatever it likes) of psi_bar_1' + k5 psi_bar_1, agent i under an input that meets its
    non-cooperative row (``mutant``: the row with one piece wrong, put in by this test); per state, the states
    used and their kinds (D_o = 0 and D_o = pi for o, besides those of :func:`with_kinks`)."""
    p_i, v_i, th_i, p_o, v_o, th_o, kind = with_kinks(rng, n)
    away_o = np.arctan2(*(p_o - p_i).T[::-1])
    th_o = np.where(kind == 0, np.where(rng.random(n) < 0.5, wrap_angle(away_o + np.pi), th_o), th_o)  # D_o = pi
    far = np.hypot(*(p_i - p_o).T) > params.d_s_m + 0.1
    one = np.ones((n, 1), bool)
    e, c = noncooperative_rows(p_i, v_i, th_i, p_o[:, None], v_o[:, None], th_o[:, None], one, params, A_O, W_O)
    if mutant is not None:
        geo = barrier_geometry(p_i, v_i, th_i, p_o[:, None], v_o[:, None], th_o[:, None], params.d_s_m)
        d_o = geo.d_o[:, 0]
        h_o = own_h(d_o, params.kink_band_rad)
        s_o = np.where(np.abs(d_o) < params.kink_band_rad, d_o / params.kink_band_rad, np.sign(d_o))
        psi = own_psi_bar(p_i, th_i, v_i, p_o, th_o, v_o, params.d_s_m, params.k4, band=params.kink_band_rad)
        _, c_pair = pair_rows(p_i, v_i, th_i, p_o[:, None], v_o[:, None], th_o[:, None], one, params)
        c[:, 0] += {"pair_row": c_pair[:, 0] - c[:, 0],
                    "half_k5": -0.5 * params.k5 * psi,
                    "no_a_o": A_O * np.abs(1 - h_o),
                    "no_omega_o": W_O * v_o * np.abs(s_o),
                    "phi_dot_sign": -2 * v_o * s_o * geo.phi_dot[:, 0],
                    "no_k4_v_o": -params.k4 * v_o * np.cos(d_o)}[mutant]
    se, sc = speed_row(v_i, params)
    u_i, inf_i = inputs_satisfying(e, c, se, sc, rng)
    use = far & ~inf_i
    x_i = np.column_stack([p_i, v_i, th_i])
    x_o = np.column_stack([p_o, v_o, th_o])
    band = params.kink_band_rad
    psi = own_psi_bar(p_i, th_i, v_i, p_o, th_o, v_o, params.d_s_m, params.k4, band=band)
    worst = np.full(n, np.inf)
    no_input = np.zeros((n, 2))
    for ci in CORNERS:
        d_i = np.broadcast_to(ci * [params.da_max_m_s2, params.dw_max_rad_s], (n, 2))
        a = simulate(x_i, u_i, d_i, FWD_EPS_S)
        for co in CORNERS:
            b = simulate(x_o, no_input, np.broadcast_to(co * [A_O, W_O], (n, 2)), FWD_EPS_S)
            later = own_psi_bar(a[:, :2], a[:, 3], a[:, 2], b[:, :2], b[:, 3], b[:, 2], params.d_s_m, params.k4,
                                band=band)
            worst = np.minimum(worst, (later - psi) / FWD_EPS_S + params.k5 * psi)
    return worst, use, kind


def test_noncooperative_rows_keep_the_hocbf_condition_whatever_the_other_uav_flies():
    """At least 10^4 states, with the kinks of D_i and of D_o; the other UAV at each corner of its input box."""
    worst, use, kind = noncoop_condition_worst(PARAMS, np.random.default_rng(6))
    assert use.sum() >= N_STATES, use.sum()
    for k in range(6):
        assert (use & (kind == k)).sum() > N_STATES // 20, k
    assert np.min(worst[use]) >= -FWD_TOL, np.min(worst[use])


def test_check_sees_every_missing_or_flipped_piece_of_the_noncooperative_row():
    """Each mutant of the row (the cooperative pair row itself, half the k5 term, no a_o or omega_o worst case,
    phi' term of the wrong sign, no k4 v_o cos D_o) lets the other UAV break the condition in some states: the
    check above has the power to see each."""
    for mutant in NONCOOP_MUTANTS:
        worst, use, _ = noncoop_condition_worst(PARAMS, np.random.default_rng(6), mutant=mutant)
        assert np.min(worst[use]) < -1e-3, mutant



def test_the_controller_gives_a_uav_that_is_not_cooperative_its_whole_row_and_leaves_the_others_alone():
    """FormationController.rows: all-cooperative flags change no bit; a slot flagged non-cooperative gets the row
    of :func:`noncooperative_rows` with the controller's worst-input bounds and an obstacle's slack weight."""
    ctrl = FormationController(ControllerParams(ObserverParams(), NominalParams(), PARAMS, QpParams(A_MAX, W_MAX),
                                                30.0), np.zeros((6, 2)))
    rng = np.random.default_rng(8)
    pos, spd, crs = rng.uniform(-8, 8, (6, 2)), rng.uniform(0.6, 2.9, 6), rng.uniform(-3, 3, 6)
    sensed = sense_uavs(pos, spd, crs, 30.0)
    none = Obstacles(np.zeros((0, 2)), np.zeros(0))
    base = ctrl.rows(pos, spd, crs, sensed, none)
    same = ctrl.rows(pos, spd, crs, replace(sensed, cooperative=np.ones_like(sensed.valid)), none)
    for name in ("collision_e", "collision_c", "collision_weight"):
        np.testing.assert_array_equal(getattr(same, name), getattr(base, name))
    flagged = sensed.ids == 2  # UAV 3 (0-based 2), wherever it sits in each agent's slots
    got = ctrl.rows(pos, spd, crs, replace(sensed, cooperative=~flagged), none)
    assert ctrl.noncooperative_bounds() == (A_O, W_O)
    e_n, c_n = noncooperative_rows(pos, spd, crs, sensed.position_m, sensed.speed_m_s, sensed.course_rad,
                                   sensed.valid, PARAMS, A_O, W_O)
    np.testing.assert_allclose(got.collision_c[flagged], c_n[flagged], rtol=1e-12)
    np.testing.assert_array_equal(got.collision_e[flagged], e_n[flagged])
    np.testing.assert_array_equal(got.collision_c[~flagged], base.collision_c[~flagged])
    assert flagged.sum() == 5 and np.all(got.collision_weight[flagged] == OBSTACLE_SLACK_WEIGHT)
    assert np.all(got.collision_weight[~flagged] == base.collision_weight[~flagged])
