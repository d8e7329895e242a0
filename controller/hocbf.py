"""Robust HOCBF rows (corrected forms of the paper's section 5) and the speed CBF of section 6.

Frame: x north, y east, course theta clockwise from north; all angle differences wrapped to (-pi, pi].

For agent i and another body o (UAV j, or a static obstacle with v_o = 0), with dp = p_i - p_o, r = |dp|,
h = r - D_s:

* phi = atan2(dp_y, dp_x), the bearing pointing from o to i (away from o).  The paper prints the bearing
  towards o; with that choice psi_bar_1 is not a lower bound of psi_1.
* D_i = wrap(theta_i - phi), D_o = wrap(theta_o - phi - pi).
* psi_1 = h' + k4 h = v_i cos D_i + v_o cos D_o + k4 h (exact).
* psi_bar_1 = v_i (1 - |D_i|) + v_o (1 - |D_o|) + k4 h <= psi_1, because cos D >= 1 - |D|.
* phi' = (dp_x dv_y - dp_y dv_x) / r^2 with dv = p_i' - p_o'.

Requiring psi_bar_1' + k5 psi_bar_1 >= 0 for every disturbance |delta_a| <= da_max, |delta_w| <= dw_max
gives one row per agent, E u_i <= c with u_i = [a_i, omega_i]:

    E = [|D_i| - 1,  v_i sgn(D_i)]
    c = v_i sgn(D_i) phi' - da_max |1 - |D_i|| - dw_max v_i + k4 v_i cos D_i
        + share * k5 [v_i (1 - |D_i|) + v_o (1 - |D_o|) + k4 h]

with share = 1/2 for a UAV pair (each agent carries half of the pair's k5 term, so the two rows add up to the
pair condition) and share = 1 for an obstacle.  The paper prints -da_max (1 - |D_i|), which adds slack instead
of removing it when |D_i| > 1; the worst case needs the absolute value.

Head-on geometry (flying straight at o) is D_i = +-pi; the wrap puts it at +pi, so sgn(D_i) = +1 there and the
row asks for a left turn (omega < 0) or braking, deterministically.

Speed CBF, v_c = (v_max + v_min) / 2, h_v = ((v_max - v_min) / 2)^2 - (v - v_c)^2:

    [v - v_c, 0] u <= -|v - v_c| da_max + (k6 / 2) h_v

Shapes: a leading agent axis N and, for rows against other bodies, a second axis K (one row per body).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.geometry import wrap_angle

#: Distances below this [m] are treated as this, so the bearing stays defined at contact.
MIN_RANGE_M = 1e-9
#: Right-hand side given to a row slot that holds no body (always satisfied).
INACTIVE_RHS = 1e30


class HocbfConfigError(ValueError):
    """HOCBF parameters are out of range; the message names the field."""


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
    #: k4 of the obstacle rows (None: ``k4``); each row is its own barrier, so each may have its own gain.
    k4_obstacle: float | None = None

    def __post_init__(self) -> None:
        if self.k4_obstacle is not None and not (np.isfinite(self.k4_obstacle) and self.k4_obstacle > 0):
            raise HocbfConfigError(f"k4_obstacle must be a finite number > 0, got {self.k4_obstacle}")
        for name in ("d_s_m", "k4", "k5", "k6", "v_min_m_s", "v_max_m_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise HocbfConfigError(f"{name} must be a finite number > 0, got {value}")
        for name in ("da_max_m_s2", "dw_max_rad_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise HocbfConfigError(f"{name} must be a finite number >= 0, got {value}")
        if self.v_min_m_s >= self.v_max_m_s:
            raise HocbfConfigError(f"v_min_m_s ({self.v_min_m_s}) must be below v_max_m_s ({self.v_max_m_s})")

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
    dp = p_i[:, None, :] - p_o
    r = np.maximum(np.hypot(dp[..., 0], dp[..., 1]), MIN_RANGE_M)
    phi = np.arctan2(dp[..., 1], dp[..., 0])
    th_i = theta_i[:, None]
    d_i = wrap_angle(th_i - phi)
    d_o = wrap_angle(theta_o - phi - np.pi)
    dvx = v_i[:, None] * np.cos(th_i) - v_o * np.cos(theta_o)
    dvy = v_i[:, None] * np.sin(th_i) - v_o * np.sin(theta_o)
    phi_dot = (dp[..., 0] * dvy - dp[..., 1] * dvx) / (r * r)
    return BarrierGeometry(h=r - safe_distance_m, d_i=d_i, d_o=d_o, phi_dot=phi_dot)


def psi_bar_1(geo: BarrierGeometry, v_i: np.ndarray, v_o: np.ndarray, k4: float | np.ndarray) -> np.ndarray:
    """The sufficient first-order barrier v_i (1 - |D_i|) + v_o (1 - |D_o|) + k4 h, shape (N, K)."""
    return v_i[:, None] * (1.0 - np.abs(geo.d_i)) + v_o * (1.0 - np.abs(geo.d_o)) + k4 * geo.h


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
    abs_d = np.abs(geo.d_i)
    sgn = np.sign(geo.d_i)
    e = np.empty((*geo.d_i.shape, 2))
    e[..., 0] = abs_d - 1.0
    e[..., 1] = vi * sgn
    c = (
        vi * sgn * geo.phi_dot
        - params.da_max_m_s2 * np.abs(1.0 - abs_d)
        - params.dw_max_rad_s * vi
        + k4 * vi * np.cos(geo.d_i)
        + k5_share * params.k5 * psi_bar_1(geo, v_i, v_o, k4)
    )
    return e, c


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
