"""Artificial potential-field baseline (the paper's Table 1, "potential function method"): no QP, no barrier.

Per follower i, from the same distributed observer as the proposed method (leader estimate X_i, hat v0,
hat th0, hat w0), the estimated slot is s_i = X_i - d_i.  The field gives a desired velocity (m/s, world frame)

    V_i = hat v0 [cos, sin](hat th0) + k_att (s_i - p_i)                                  (attraction + feed-forward)
          + sum_{o in B_i} k_rep (1/rho_io - 1/rho_0) / rho_io^2 * (p_i - p_o) / |p_i - p_o|   (repulsion)

over the bodies B_i (sensed UAVs with D = D_s, sensed obstacles with D = D_sO) whose clearance
rho_io = |p_i - p_o| - D lies inside the influence distance rho_0 (Khatib's field; rho is floored at
``min_clearance_m`` so the law stays finite at and beyond contact).  A heading/speed law turns it into inputs:

    v_d   = clip(|V_i|, v_min, v_max)
    a     = k_v (v_d - v_i)
    omega = hat w0 + k_theta wrap(atan2(V_y, V_x) - theta_i)

No optimisation problem is solved and nothing limits (a, omega): the command u_raw above is what the law asks
for, and is what the comparison judges.  Only the command sent to the plant, u, is clipped to the actuator box
|a| <= a_max, |omega| <= omega_max (the physical saturation an airframe would apply anyway).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controller.agent import AgentState, Measurement, StepOutput
from controller.config import ConfigError, check_fields
from controller.geometry import wrap_angle
from controller.hocbf import MIN_RANGE_M
from controller.observer import Inbox, ObserverParams, initial_estimate, observer_step
from controller.qp import QpParams, QpSolution


@dataclass(frozen=True)
class PotentialFieldParams:
    """Gains of the field and of the heading/speed law.

    ``k_att_1_s`` [1/s]: desired velocity per metre of slot error; ``k_rep_m4_s`` [m^4/s]: repulsion gain;
    ``influence_m`` [m]: rho_0, the clearance beyond the safety circle inside which a body repels;
    ``min_clearance_m`` [m]: floor of the clearance in the repulsion law; ``k_speed_1_s``, ``k_heading_1_s``
    [1/s]: speed and heading gains; ``d_s_m`` [m]: UAV safety distance; speed bounds [m/s] shape v_d.
    """

    d_s_m: float
    v_min_m_s: float
    v_max_m_s: float
    k_att_1_s: float = 0.5
    k_rep_m4_s: float = 0.5
    influence_m: float = 4.0
    min_clearance_m: float = 0.05
    k_speed_1_s: float = 2.0
    k_heading_1_s: float = 2.0

    def __post_init__(self) -> None:
        check_fields(self, ("k_att_1_s", "k_rep_m4_s", "influence_m", "min_clearance_m", "k_speed_1_s",
                            "k_heading_1_s", "d_s_m", "v_min_m_s", "v_max_m_s"))
        if self.min_clearance_m >= self.influence_m:
            raise ConfigError("min_clearance_m must be below influence_m")
        if self.v_min_m_s >= self.v_max_m_s:
            raise ConfigError("v_min_m_s must be below v_max_m_s")


def repulsion(p_i: np.ndarray, p_o: np.ndarray, safe_m: np.ndarray, valid: np.ndarray,
              params: PotentialFieldParams) -> tuple[np.ndarray, np.ndarray]:
    """Repulsive desired velocity of N agents at p_i (N, 2) from bodies p_o (N, K, 2) with safety distances
    ``safe_m`` (N, K) where ``valid`` (N, K); returns the velocity (N, 2) [m/s] and how many bodies repel (N,)."""
    dp = p_i[:, None, :] - p_o
    r = np.maximum(np.hypot(dp[..., 0], dp[..., 1]), MIN_RANGE_M)
    rho = np.maximum(r - safe_m, params.min_clearance_m)
    inside = valid & (r - safe_m < params.influence_m)
    mag = np.where(inside, params.k_rep_m4_s * (1.0 / rho - 1.0 / params.influence_m) / (rho * rho), 0.0)
    vel = np.sum((mag / r)[..., None] * dp, axis=1)
    return vel, np.count_nonzero(inside, axis=1)


def field_command(
    position_m: np.ndarray,
    speed_m_s: np.ndarray,
    course_rad: np.ndarray,
    slot_m: np.ndarray,
    leader_velocity_m_s: np.ndarray,
    leader_course_rate_rad_s: np.ndarray,
    repulsive_m_s: np.ndarray,
    params: PotentialFieldParams,
) -> np.ndarray:
    """The raw command u_raw (N, 2) = [a, omega] of the heading/speed law for desired velocity
    leader_velocity (N, 2) + k_att (slot - p) (N, 2) + repulsive (N, 2)."""
    vel = leader_velocity_m_s + params.k_att_1_s * (slot_m - position_m) + repulsive_m_s
    v_d = np.clip(np.hypot(vel[:, 0], vel[:, 1]), params.v_min_m_s, params.v_max_m_s)
    heading = np.arctan2(vel[:, 1], vel[:, 0])
    a = params.k_speed_1_s * (v_d - speed_m_s)
    omega = leader_course_rate_rad_s + params.k_heading_1_s * wrap_angle(heading - course_rad)
    return np.stack([a, omega], axis=1)


class PotentialFieldController:
    """The potential-field baseline behind the :class:`~controller.agent.AgentController` interface.

    ``offset_d_m`` (N, 2) are the paper's offsets d_i; ``box`` gives the actuator limits the sent command is
    clipped to; the observer is the proposed method's.
    """

    def __init__(self, params: PotentialFieldParams, observer: ObserverParams, box: QpParams,
                 offset_d_m: np.ndarray) -> None:
        self.params = params
        self.observer = observer
        self.box = box
        self.offset_d_m = np.asarray(offset_d_m, dtype=float)

    def initial_state(self, position_m: np.ndarray, speed_m_s: np.ndarray, course_rad: np.ndarray,
                      t_s: float) -> AgentState:
        est = initial_estimate(position_m, speed_m_s, course_rad, self.offset_d_m, t_s)
        return AgentState(estimate=est, phi=np.zeros(speed_m_s.shape[0]))

    def step(self, state: AgentState, meas: Measurement, inbox: Inbox, t_s: float, dt_s: float,
             clock: Callable[[], float] | None = None) -> tuple[AgentState, StepOutput]:
        """One step of N agents (shapes as in :class:`~controller.agent.FormationController`)."""
        p = self.params
        n = meas.speed_m_s.shape[0]
        own_ok, pos, spd, crs = meas.own_filled(0.5 * (p.v_min_m_s + p.v_max_m_s))
        sensed, obstacles = meas.sensed, meas.obstacles
        t0 = clock() if clock is not None else 0.0
        est = state.estimate
        slot = est.position_m - self.offset_d_m
        lead_vel = est.speed_m_s[:, None] * np.stack([np.cos(est.course_rad), np.sin(est.course_rad)], axis=1)
        k, m = sensed.speed_m_s.shape[1], obstacles.m
        sensed_ok = sensed.valid & np.all(np.isfinite(sensed.position_m), axis=2)
        bodies = np.empty((n, k + m, 2))
        bodies[:, :k] = np.where(sensed_ok[..., None], sensed.position_m, 0.0)
        bodies[:, k:] = obstacles.centre_m[None]
        safe = np.broadcast_to(np.concatenate([np.full(k, p.d_s_m), obstacles.safe_radius_m]), (n, k + m))
        valid = np.concatenate([sensed_ok, np.ones((n, m), dtype=bool)], axis=1)
        rep, n_repel = repulsion(pos, bodies, safe, valid, p)
        u_raw = field_command(pos, spd, crs, slot, lead_vel, est.course_rate_rad_s, rep, p)
        ok = own_ok & np.all(np.isfinite(u_raw), axis=1)
        u_raw = np.where(ok[:, None], u_raw, 0.0)
        u = np.clip(u_raw, [-self.box.a_max_m_s2, -self.box.omega_max_rad_s],
                    [self.box.a_max_m_s2, self.box.omega_max_rad_s])
        law_time = (clock() - t0) if clock is not None else 0.0
        e = slot - pos
        c, s = np.cos(crs), np.sin(crs)
        body_error = np.stack([c * e[:, 0] + s * e[:, 1], -s * e[:, 0] + c * e[:, 1],
                               wrap_angle(est.course_rad - crs)], axis=1)
        zeros = np.zeros(n)
        sol = QpSolution(u=u, infeasible=zeros.astype(bool), slack_max=zeros,
                         speed_row_tightened=zeros.astype(bool), active_rows=n_repel)
        est_next = observer_step(est, inbox, t_s, dt_s, self.observer)
        out = StepOutput(u=u, u_nom=u_raw.copy(), qp=sol, body_error=body_error, qp_time_s=law_time,
                         nonfinite_input=~ok, u_raw=u_raw)
        return AgentState(estimate=est_next, phi=state.phi), out
