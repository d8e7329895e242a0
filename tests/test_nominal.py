"""The nominal formation law of the paper's section 4.2 against values derived by hand.

The paper's text numbers no equations; the equations are named here as they appear in section 4.2:
(T) the transformed error coordinates [x_e, y_e, theta_e] = R(theta_i) [e_x, e_y, e_theta],
(F) the filter phi_i' = -phi_i + alpha1 x_e / sqrt(1 + x_e^2 + y_e^2),
(W) omega_i = omega_0 + k3 v_0 (y_e cos(theta_e/2) - x_e sin(theta_e/2)) / sqrt(1 + x_e^2 + y_e^2)
    + (dw_max + eps_w) sgn(sin(theta_e/2)),
(S) the sliding surface s_i = v_i - v_0 - phi_i,
(A) a_i = a_0 - phi_i + alpha1 x_e / sqrt(1 + x_e^2 + y_e^2) - (da_max + eps_a) sgn(s_i),
with the leader's values v_0, a_0, theta_0, omega_0 replaced by the observer's estimates.

Every expected value below is written out from those equations with the numbers of the case (no call into
``controller``), so a wrong coefficient, a wrong speed in a term or a wrong filter constant fails.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.nominal import NominalParams, nominal_step
from controller.observer import LeaderEstimate

#: The paper's section 7 gains; the sign terms get raw signs (layers 0) unless a test sets them.
PAPER = NominalParams(alpha1_m_s=0.5, k3=2.0, eps_a_m_s2=0.1, eps_w_rad_s=0.1, da_max_m_s2=0.5,
                      dw_max_rad_s=0.1, layer_s_m_s=0.0, layer_theta=0.0)
DT_S = 0.05


def estimate(x: float, y: float, v0: float, a0: float, th0: float, w0: float) -> LeaderEstimate:
    """One follower's estimate of the leader: position (x, y), speed, acceleration, course, course rate."""
    return LeaderEstimate(np.array([[x, y]]), np.array([v0]), np.array([a0]), np.array([th0]), np.array([w0]),
                          np.zeros(1))


def step(est: LeaderEstimate, pos=(0.0, 0.0), v=1.0, course=0.0, d=(0.0, 0.0), phi=0.1,
         params: NominalParams = PAPER, dt: float = DT_S):
    return nominal_step(np.array([pos], dtype=float), np.array([v]), np.array([course]), np.array([d], dtype=float),
                        est, np.array([phi]), dt, params)


def test_heading_north_case_by_hand():
    """theta_i = 0: x_e = e_x = 3, y_e = e_y = 4, n = sqrt(26); theta_e = pi/3; v_i = 1 != hat v0 = 2."""
    out = step(estimate(3.0, 4.0, v0=2.0, a0=0.3, th0=math.pi / 3, w0=0.2), v=1.0, phi=0.1)
    n = math.sqrt(26.0)
    # (T)
    np.testing.assert_allclose(out.body_error[0], [3.0, 4.0, math.pi / 3], atol=1e-12)
    # (W): cos(pi/6) = sqrt(3)/2, sin(pi/6) = 1/2 > 0 so sgn = +1; the k3 term carries hat v0 = 2, not v_i = 1
    omega = 0.2 + 2.0 * 2.0 * (4.0 * math.sqrt(3.0) / 2.0 - 3.0 * 0.5) / n + (0.1 + 0.1)
    # (S): s = 1 - 2 - 0.1 < 0 so sgn = -1; (A)
    accel = 0.3 - 0.1 + 0.5 * 3.0 / n + (0.5 + 0.1)
    np.testing.assert_allclose(out.u_nom[0], [accel, omega], atol=1e-12)
    assert omega == pytest.approx(1.940768, abs=1e-6) and accel == pytest.approx(1.094174, abs=1e-6)


def test_heading_east_rotates_the_error_into_the_body_frame():
    """theta_i = pi/2 (east): x_e = e_y, y_e = -e_x; with an offset d the error is X - p - d (section 2)."""
    est = estimate(10.0, 20.0, v0=1.5, a0=0.0, th0=math.pi / 2 - 0.4, w0=-0.1)
    out = step(est, pos=(5.0, 17.0), v=2.5, course=math.pi / 2, d=(2.0, -1.0), phi=-0.2)
    e_x, e_y = 10.0 - 5.0 - 2.0, 20.0 - 17.0 + 1.0  # 3, 4
    x_e, y_e, th_e = e_y, -e_x, -0.4
    np.testing.assert_allclose(out.body_error[0], [x_e, y_e, th_e], atol=1e-12)
    n = math.sqrt(1.0 + x_e**2 + y_e**2)
    # sin(-0.2) < 0: sgn = -1; s = 2.5 - 1.5 + 0.2 > 0: sgn = +1
    omega = -0.1 + 2.0 * 1.5 * (y_e * math.cos(-0.2) - x_e * math.sin(-0.2)) / n - 0.2
    accel = 0.0 + 0.2 + 0.5 * x_e / n - 0.6
    np.testing.assert_allclose(out.u_nom[0], [accel, omega], atol=1e-12)


def test_filter_is_the_exact_solution_of_its_first_order_equation():
    """(F) with its input g held over the step: phi(dt) = g + (phi(0) - g) exp(-dt), time constant 1 s."""
    out = step(estimate(3.0, 4.0, 2.0, 0.0, 0.0, 0.0), phi=0.1, dt=DT_S)
    g = 0.5 * 3.0 / math.sqrt(26.0)
    assert out.phi_next[0] == pytest.approx(g + (0.1 - g) * math.exp(-DT_S), abs=1e-12)
    # one second of held input closes 1 - 1/e of the gap, whatever the step
    phi = np.array([0.0])
    est = estimate(3.0, 4.0, 2.0, 0.0, 0.0, 0.0)
    for _ in range(20):
        phi = nominal_step(np.zeros((1, 2)), np.array([1.0]), np.zeros(1), np.zeros((1, 2)), est, phi, DT_S,
                           PAPER).phi_next
    assert phi[0] == pytest.approx(g * (1.0 - math.exp(-1.0)), abs=1e-12)


def test_boundary_layers_replace_the_signs_by_a_saturated_line():
    """Inside its layer each sgn term is linear: sat(sin(theta_e/2) / layer_theta), sat(s / layer_s)."""
    layered = NominalParams(**{**PAPER.__dict__, "layer_s_m_s": 0.5, "layer_theta": 0.2})
    out = step(estimate(0.0, 0.0, v0=1.0, a0=0.0, th0=0.1, w0=0.0), v=1.1, phi=0.0, params=layered)
    # zero position error: x_e = y_e = 0, n = 1; theta_e = 0.1; s = 1.1 - 1.0 - 0 = 0.1
    omega = 0.0 + 0.0 + 0.2 * (math.sin(0.05) / 0.2)
    accel = 0.0 - 0.0 + 0.0 - 0.6 * (0.1 / 0.5)
    np.testing.assert_allclose(out.u_nom[0], [accel, omega], atol=1e-12)


def test_at_the_slot_with_matched_leader_the_law_commands_the_leader():
    """Zero error and s = 0: u = (hat a0, hat w0), and the filter stays at 0 (the equilibrium of Lemma 5)."""
    layered = NominalParams(**{**PAPER.__dict__, "layer_s_m_s": 0.05, "layer_theta": 0.05})
    out = step(estimate(7.0, -2.0, v0=1.5, a0=0.25, th0=0.7, w0=0.1), pos=(7.0, -2.0), v=1.5, course=0.7,
               phi=0.0, params=layered)
    np.testing.assert_allclose(out.u_nom[0], [0.25, 0.1], atol=1e-15)
    assert out.phi_next[0] == 0.0
