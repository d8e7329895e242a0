"""Robust HOCBF rows (corrected forms of the paper's section 5) and the speed CBF of section 6.

Frame: x north, y east, course theta clockwise from north; all angle differences wrapped to (-pi, pi].

For agent i and another body o (UAV j, or a static obstacle with v_o = 0), with dp = p_i - p_o, r = |dp|,
h = r - D_s:

* phi = atan2(dp_y, dp_x), the bearing pointing from o to i (away from o).  The paper prints the bearing
  towards o; with that choice psi_bar_1 is not a lower bound of psi_1.
* D_i = wrap(theta_i - phi), D_o = wrap(theta_o - phi - pi).
* psi_1 = h' + k4 h = v_i cos D_i + v_o cos D_o + k4 h (exact).
* psi_bar_1 = v_i (1 - H(D_i)) + v_o (1 - H(D_o)) + k4 h <= psi_1, because cos D >= 1 - |D| >= 1 - H(D).
* phi' = (dp_x dv_y - dp_y dv_x) / r^2 with dv = p_i' - p_o'.

H is |D| with its kink at D = 0 rounded off over the band |D| < b (``kink_band_rad``):

    H(D) = |D|                      for |D| >= b,     H'(D) = sgn(D)
    H(D) = D^2 / (2 b) + b / 2      for |D| <  b,     H'(D) = D / b

H >= |D| everywhere, H is continuously differentiable through D = 0, and equals the paper's |D| outside the
band.  With the paper's |D| and sgn(0) = 0, a row puts no limit on omega exactly when a UAV flies straight
away from the other body (D = 0), while the one-sided derivative of |D| there is |D'| > 0: the HOCBF condition
can then fail (docs/mathematics-checks.md).  With H the derivative is H'(D) D' on both sides, so the rows below
hold through D = 0.  The kink of |D| at D = +-pi (flying straight at o) is a maximum of H: moving off it in either
direction lowers H, so the one-sided derivative of -H there is |D'| and either sign's row is sufficient (b = 0
gives the paper's |D|, kink included).

Requiring psi_bar_1' + k5 psi_bar_1 >= 0 for every disturbance |delta_a| <= da_max, |delta_w| <= dw_max
gives one row per agent, E u_i <= c with u_i = [a_i, omega_i]:

    E = [H(D_i) - 1,  v_i H'(D_i)]
    c = v_i H'(D_i) phi' - da_max |1 - H(D_i)| - dw_max v_i |H'(D_i)| + k4 v_i cos D_i
        + share * k5 [v_i (1 - H(D_i)) + v_o (1 - H(D_o)) + k4 h]

with share = 1/2 for a UAV pair (each agent carries half of the pair's k5 term, so the two rows add up to the
pair condition) and share = 1 for an obstacle.  The paper prints -da_max (1 - |D_i|), which adds slack instead
of removing it when |D_i| > 1; the worst case needs the absolute value.

A UAV o that is not flying the formation (an operator or a failsafe flies it: *non-cooperative*) carries no
half.  Written out, psi_bar_1' = [a_i (1 - H(D_i)) - v_i H'(D_i) (omega_i - phi') + k4 v_i cos D_i]
+ [a_o (1 - H(D_o)) - v_o H'(D_o) (omega_o - phi') + k4 v_o cos D_o], with D_i' = omega_i - phi',
D_o' = omega_o - phi' and h' = v_i cos D_i + v_o cos D_o; a cooperative UAV o keeps the second bracket plus the
other half of the k5 term >= 0 with its own row.  A non-cooperative o keeps nothing, so agent i takes the whole
k5 term (share = 1) and the second bracket at o's worst total input |a_o| <= A_o, |omega_o| <= W_o (``A_o`` =
a_max + da_max and ``W_o`` = omega_max + dw_max: the input box plus the disturbance bounds):

    c_nc = c(share = 1) + v_o H'(D_o) phi' - A_o |1 - H(D_o)| - W_o v_o |H'(D_o)| + k4 v_o cos D_o

(E unchanged: the row still holds only agent i's input).  At the kink D_o = +-pi the one-sided derivative of
-v_o H(D_o) is +v_o |D_o'|, above the -v_o H'(D_o) D_o' the row assumes, so the row is sufficient there too.

Head-on geometry (flying straight at o) is D_i = +-pi; the wrap puts it at +pi, so H'(D_i) = +1 there and the
row asks for a left turn (omega < 0) or braking, deterministically.

Speed CBF, v_c = (v_max + v_min) / 2, h_v = ((v_max - v_min) / 2)^2 - (v - v_c)^2:

    [v - v_c, 0] u <= -|v - v_c| da_max + (k6 / 2) h_v

Shapes: a leading agent axis N and, for rows against other bodies, a second axis K (one row per body).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.config import ConfigError, check_fields, check_finite
from controller.geometry import wrap_angle

#: Distances below this [m] are treated as this, so the bearing stays defined at contact.
MIN_RANGE_M = 1e-9
#: Right-hand side given to a row slot that holds no body (always satisfied).
INACTIVE_RHS = 1e30
#: Half-width b [rad] of the band around D = 0 over which |D| is rounded off (module docstring): wide enough that
#: the rows' omega coefficient v H'(D) changes smoothly; it lowers psi_bar_1 by at most v b / 2, and only while a
#: UAV flies nearly straight away from the other body.
KINK_BAND_RAD = 0.2


@dataclass(frozen=True)
class HocbfParams:
    """Barrier gains and the bounds the rows assume.

    ``da_max_m_s2`` and ``dw_max_rad_s`` are the disturbance bounds built into the rows (zero gives the
    non-robust HOCBF); ``d_s_m`` is the UAV-UAV safety distance.
    """

    d_s_m: float
    k4: float
    k5: float
    k6: float
    v_min_m_s: float
    v_max_m_s: float
    da_max_m_s2: float
    dw_max_rad_s: float
    kink_band_rad: float = KINK_BAND_RAD
    #: k4 of the obstacle rows (None: ``k4``); each row is its own barrier, so each may have its own gain.
    k4_obstacle: float | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.kink_band_rad) and 0 <= self.kink_band_rad < 1):
            raise ConfigError(f"kink_band_rad must be in [0, 1), got {self.kink_band_rad}")
        if self.k4_obstacle is not None:
            check_finite("k4_obstacle", self.k4_obstacle)
        check_fields(self, ("d_s_m", "k4", "k5", "k6", "v_min_m_s", "v_max_m_s"))
        check_fields(self, ("da_max_m_s2", "dw_max_rad_s"), zero_ok=True)
        if self.v_min_m_s >= self.v_max_m_s:
            raise ConfigError(f"v_min_m_s ({self.v_min_m_s}) must be below v_max_m_s ({self.v_max_m_s})")

    @property
    def v_centre_m_s(self) -> float:
        return 0.5 * (self.v_max_m_s + self.v_min_m_s)

    @property
    def v_half_range_m_s(self) -> float:
        return 0.5 * (self.v_max_m_s - self.v_min_m_s)


@dataclass(frozen=True)
class BarrierGeometry:
    """Relative geometry of agents and bodies, each field shaped like the row axes (N, K)."""

    h: np.ndarray  #: r - D_s [m]
    d_i: np.ndarray  #: wrap(theta_i - phi) [rad]
    d_o: np.ndarray  #: wrap(theta_o - phi - pi) [rad]
    phi_dot: np.ndarray  #: bearing rate [rad/s]


def barrier_geometry(
    p_i: np.ndarray,
    v_i: np.ndarray,
    theta_i: np.ndarray,
    p_o: np.ndarray,
    v_o: np.ndarray,
    theta_o: np.ndarray,
    safe_distance_m: np.ndarray | float,
) -> BarrierGeometry:
    """Geometry of agents i (p_i (N, 2), v_i (N,), theta_i (N,)) against bodies o (p_o (N, K, 2), v_o (N, K),
    theta_o (N, K)); ``safe_distance_m`` broadcasts to (N, K)."""
    dx = p_i[:, None, 0] - p_o[..., 0]  # north and east components, each contiguous
    dy = p_i[:, None, 1] - p_o[..., 1]
    r = np.maximum(np.hypot(dx, dy), MIN_RANGE_M)
    phi = np.arctan2(dy, dx)
    th_i = theta_i[:, None]
    d_i = wrap_angle(th_i - phi)
    d_o = wrap_angle(theta_o - phi - np.pi)
    dvx = v_i[:, None] * np.cos(th_i) - v_o * np.cos(theta_o)
    dvy = v_i[:, None] * np.sin(th_i) - v_o * np.sin(theta_o)
    phi_dot = (dx * dvy - dy * dvx) / (r * r)
    return BarrierGeometry(h=r - safe_distance_m, d_i=d_i, d_o=d_o, phi_dot=phi_dot)


def rounded_abs(d: np.ndarray, band_rad: float = KINK_BAND_RAD) -> tuple[np.ndarray, np.ndarray]:
    """H(D) and H'(D) of the module docstring: |D| rounded off over |D| < band_rad (band 0: |D|, sgn(D))."""
    abs_d = np.abs(d)
    if band_rad <= 0:
        return abs_d, np.sign(d)
    inside = abs_d < band_rad
    value = np.where(inside, d * d / (2.0 * band_rad) + 0.5 * band_rad, abs_d)
    slope = np.where(inside, d / band_rad, np.sign(d))
    return value, slope


def psi_bar_1(geo: BarrierGeometry, v_i: np.ndarray, v_o: np.ndarray, k4: float | np.ndarray,
              band_rad: float = KINK_BAND_RAD) -> np.ndarray:
    """The sufficient first-order barrier v_i (1 - H(D_i)) + v_o (1 - H(D_o)) + k4 h, shape (N, K)."""
    return _psi_bar_1(geo, v_i, v_o, k4, band_rad, rounded_abs(geo.d_i, band_rad)[0])


def _psi_bar_1(geo: BarrierGeometry, v_i: np.ndarray, v_o: np.ndarray, k4: float | np.ndarray, band_rad: float,
               h_i: np.ndarray) -> np.ndarray:
    """:func:`psi_bar_1` with H(D_i) (N, K) already taken."""
    h_o, _ = rounded_abs(geo.d_o, band_rad)
    return v_i[:, None] * (1.0 - h_i) + v_o * (1.0 - h_o) + k4 * geo.h


def psi_1(geo: BarrierGeometry, v_i: np.ndarray, v_o: np.ndarray, k4: float) -> np.ndarray:
    """The exact first-order barrier h' + k4 h = v_i cos D_i + v_o cos D_o + k4 h, shape (N, K)."""
    return v_i[:, None] * np.cos(geo.d_i) + v_o * np.cos(geo.d_o) + k4 * geo.h


def barrier_rows(
    geo: BarrierGeometry,
    v_i: np.ndarray,
    v_o: np.ndarray,
    params: HocbfParams,
    k5_share: float | np.ndarray,
    k4: float | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Rows E (N, K, 2) and right-hand sides c (N, K) of E u_i <= c; ``k5_share`` is 1/2 (pairs) or 1,
    a scalar or one value per body (K,); ``k4`` likewise (None: ``params.k4``)."""
    k4 = params.k4 if k4 is None else k4
    vi = v_i[:, None]
    abs_d, slope = rounded_abs(geo.d_i, params.kink_band_rad)
    e = np.empty((*geo.d_i.shape, 2))
    e[..., 0] = abs_d - 1.0
    e[..., 1] = vi * slope
    c = (
        vi * slope * geo.phi_dot
        - params.da_max_m_s2 * np.abs(1.0 - abs_d)
        - params.dw_max_rad_s * vi * np.abs(slope)
        + k4 * vi * np.cos(geo.d_i)
        + k5_share * params.k5 * _psi_bar_1(geo, v_i, v_o, k4, params.kink_band_rad, abs_d)
    )
    return e, c


def other_input_term(geo: BarrierGeometry, v_o: np.ndarray, a_o_max_m_s2: float, omega_o_max_rad_s: float,
                     k4: float | np.ndarray, band_rad: float = KINK_BAND_RAD) -> np.ndarray:
    """A non-cooperative body's part of psi_bar_1' at its worst input (module docstring), shape (N, K):
    v_o H'(D_o) phi' - A_o |1 - H(D_o)| - W_o v_o |H'(D_o)| + k4 v_o cos D_o, for v_o (N, K)."""
    abs_o, slope_o = rounded_abs(geo.d_o, band_rad)
    return (v_o * slope_o * geo.phi_dot - a_o_max_m_s2 * np.abs(1.0 - abs_o)
            - omega_o_max_rad_s * v_o * np.abs(slope_o) + k4 * v_o * np.cos(geo.d_o))


def noncooperative_rows(
    p_i: np.ndarray,
    v_i: np.ndarray,
    theta_i: np.ndarray,
    p_o: np.ndarray,
    v_o: np.ndarray,
    theta_o: np.ndarray,
    valid: np.ndarray,
    params: HocbfParams,
    a_o_max_m_s2: float,
    omega_o_max_rad_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Agent i's whole rows against non-cooperative UAVs o whose total input is bounded by |a_o| <=
    ``a_o_max_m_s2``, |omega_o| <= ``omega_o_max_rad_s``; shapes as :func:`pair_rows`."""
    geo = barrier_geometry(p_i, v_i, theta_i, p_o, v_o, theta_o, params.d_s_m)
    e, c = barrier_rows(geo, v_i, v_o, params, 1.0)
    c = c + other_input_term(geo, v_o, a_o_max_m_s2, omega_o_max_rad_s, params.k4, params.kink_band_rad)
    return _mask(e, c, valid)


def pair_rows(
    p_i: np.ndarray,
    v_i: np.ndarray,
    theta_i: np.ndarray,
    p_j: np.ndarray,
    v_j: np.ndarray,
    theta_j: np.ndarray,
    valid: np.ndarray,
    params: HocbfParams,
) -> tuple[np.ndarray, np.ndarray]:
    """Agent i's halves of the UAV-pair rows against the sensed UAVs j.

    p_i (N, 2), v_i (N,), theta_i (N,); p_j (N, K, 2), v_j (N, K), theta_j (N, K); ``valid`` (N, K) marks the
    slots that hold a UAV.  Returns E (N, K, 2), c (N, K); an invalid slot gets E = 0, c = INACTIVE_RHS.
    """
    geo = barrier_geometry(p_i, v_i, theta_i, p_j, v_j, theta_j, params.d_s_m)
    e, c = barrier_rows(geo, v_i, v_j, params, 0.5)
    return _mask(e, c, valid)


def obstacle_rows(
    p_i: np.ndarray,
    v_i: np.ndarray,
    theta_i: np.ndarray,
    centres_m: np.ndarray,
    safe_radius_m: np.ndarray,
    valid: np.ndarray,
    params: HocbfParams,
) -> tuple[np.ndarray, np.ndarray]:
    """Rows against static obstacles: centres (M, 2), D_sO = radius + margin (M,), ``valid`` (N, M)."""
    n, m = p_i.shape[0], centres_m.shape[0]
    p_o = np.broadcast_to(centres_m[None, :, :], (n, m, 2))
    zeros = np.zeros((n, m))
    geo = barrier_geometry(p_i, v_i, theta_i, p_o, zeros, zeros, safe_radius_m[None, :])
    e, c = barrier_rows(geo, v_i, zeros, params, 1.0, params.k4 if params.k4_obstacle is None else params.k4_obstacle)
    return _mask(e, c, valid)


def speed_row(v_i: np.ndarray, params: HocbfParams) -> tuple[np.ndarray, np.ndarray]:
    """Speed-CBF row per agent: E (N, 2), c (N,)."""
    dv = v_i - params.v_centre_m_s
    h_v = params.v_half_range_m_s**2 - dv * dv
    e = np.zeros((v_i.shape[0], 2))
    e[:, 0] = dv
    c = -np.abs(dv) * params.da_max_m_s2 + 0.5 * params.k6 * h_v
    return e, c


def speed_barrier(v_i: np.ndarray, params: HocbfParams) -> np.ndarray:
    """h_v = ((v_max - v_min)/2)^2 - (v - v_c)^2, shape (N,); >= 0 inside the speed bounds."""
    dv = v_i - params.v_centre_m_s
    return params.v_half_range_m_s**2 - dv * dv


def _mask(e: np.ndarray, c: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e = np.where(valid[..., None], e, 0.0)
    c = np.where(valid, c, INACTIVE_RHS)
    return e, c


def intersample_dip_bound_m(dt_s: float, params: HocbfParams, a_max_m_s2: float, omega_max_rad_s: float,
                            r_floor_m: float, moving_bodies: int) -> float:
    """How far [m] h = r - D can fall between two samples dt_s apart below the smaller of its two sampled values.

    Over a tick the commands are held and |a| <= a_max, |omega| <= omega_max, the disturbances are within the
    bounds of ``params`` and speeds stay within [v_min, v_max].  h is then continuously differentiable with
    h'' = (|dv|^2 - h'^2) / r + (dp / r) . (acc_i - acc_o) almost everywhere, each unicycle's acceleration
    vector (a + delta_a, v (omega + delta_omega)) in the body frame, so

        |h''| <= M = (n v_max)^2 / r_floor + n sqrt((a_max + da_max)^2 + v_max^2 (omega_max + dw_max)^2)

    with n = ``moving_bodies`` (2 for a UAV pair, 1 for a UAV and a static obstacle) and r_floor a lower bound
    of r over the tick (for instance the smaller sampled distance minus n v_max dt / 2).  A function with
    |f''| <= M lies at most M t (dt - t) / 2 <= M dt^2 / 8 below the chord between its end values, so

        min over the tick of h >= min(h(t_k), h(t_k + dt)) - M dt^2 / 8.
    """
    if not (dt_s > 0 and r_floor_m > 0 and moving_bodies in (1, 2)):
        raise ConfigError("dt_s and r_floor_m must be > 0 and moving_bodies 1 or 2")
    n = float(moving_bodies)
    accel = float(np.hypot(a_max_m_s2 + params.da_max_m_s2,
                           params.v_max_m_s * (omega_max_rad_s + params.dw_max_rad_s)))
    curvature = (n * params.v_max_m_s) ** 2 / r_floor_m + n * accel
    return curvature * dt_s * dt_s / 8.0
