"""Sliding-mode nominal formation law of the paper's section 4.2, fed by the observer's estimates.

With the estimated formation error hat e_i = X_i - p_i - d_i (world frame, d_i the paper's offset so that the
slot is p_0 - d_i) and e_theta = wrap(hat th0 - theta_i), the body-frame errors are

    x_e = cos(theta) e_x + sin(theta) e_y,   y_e = -sin(theta) e_x + cos(theta) e_y,   theta_e = e_theta.

With n = sqrt(1 + x_e^2 + y_e^2) and the filter state phi_i' = -phi_i + alpha1 x_e / n:

    omega_nom = hat w0 + k3 hat v0 (y_e cos(theta_e/2) - x_e sin(theta_e/2)) / n
                + (dw_max + eps_w) sgn(sin(theta_e/2))
    s_i       = v_i - hat v0 - phi_i
    a_nom     = hat a0 - phi_i + alpha1 x_e / n - (da_max + eps_a) sgn(s_i)

The two sgn terms may be replaced by boundary layers sat(./layer) (layer 0 = the paper's raw sign).  The filter
state phi is advanced exactly over a step with its input held.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.config import check_fields
from controller.geometry import sat_sign, wrap_angle
from controller.observer import LeaderEstimate


@dataclass(frozen=True)
class NominalParams:
    """Gains of the nominal law; disturbance bounds it compensates [m/s^2, rad/s]; boundary layers."""

    alpha1_m_s: float = 0.5
    k3: float = 2.0
    eps_a_m_s2: float = 0.1
    eps_w_rad_s: float = 0.1
    da_max_m_s2: float = 0.5
    dw_max_rad_s: float = 0.1
    layer_s_m_s: float = 0.05
    layer_theta: float = 0.05

    def __post_init__(self) -> None:
        check_fields(self, ("alpha1_m_s", "k3"))
        check_fields(self, ("eps_a_m_s2", "eps_w_rad_s", "da_max_m_s2", "dw_max_rad_s", "layer_s_m_s", "layer_theta"),
                     zero_ok=True)


@dataclass(frozen=True)
class NominalOutput:
    """u_nom (N, 2) = [a, omega], the next filter state phi (N,), body-frame errors (N, 3)."""

    u_nom: np.ndarray
    phi_next: np.ndarray
    body_error: np.ndarray


def nominal_step(
    position_m: np.ndarray,
    speed_m_s: np.ndarray,
    course_rad: np.ndarray,
    offset_d_m: np.ndarray,
    est: LeaderEstimate,
    phi: np.ndarray,
    dt_s: float,
    params: NominalParams,
) -> NominalOutput:
    """Nominal commands of N followers: position (N, 2), speed (N,), course (N,), offsets d (N, 2)."""
    e = est.position_m - position_m - offset_d_m
    c, s = np.cos(course_rad), np.sin(course_rad)
    x_e = c * e[:, 0] + s * e[:, 1]
    y_e = -s * e[:, 0] + c * e[:, 1]
    th_e = wrap_angle(est.course_rad - course_rad)
    norm = np.sqrt(1.0 + x_e * x_e + y_e * y_e)
    g = params.alpha1_m_s * x_e / norm
    half = 0.5 * th_e
    omega = (
        est.course_rate_rad_s
        + params.k3 * est.speed_m_s * (y_e * np.cos(half) - x_e * np.sin(half)) / norm
        + (params.dw_max_rad_s + params.eps_w_rad_s) * sat_sign(np.sin(half), params.layer_theta)
    )
    slide = speed_m_s - est.speed_m_s - phi
    accel = est.accel_m_s2 - phi + g - (params.da_max_m_s2 + params.eps_a_m_s2) * sat_sign(
        slide, params.layer_s_m_s
    )
    decay = np.exp(-dt_s)
    phi_next = phi * decay + (1.0 - decay) * g
    return NominalOutput(
        u_nom=np.stack([accel, omega], axis=1),
        phi_next=phi_next,
        body_error=np.stack([x_e, y_e, th_e], axis=1),
    )
