"""Distributed MPC baseline (the paper's Table 1, "distributed MPC"): one OSQP problem per UAV, every control step.

Model: the unicycle z = [x, y, v, theta], u = [a, omega], z' = [v cos theta, v sin theta, a, omega], discretised
by one classical RK4 step of length h (``step_s``) with the input held: z_{j+1} = F(z_j, u_j).

At every control step each UAV i, from its measured state z_0, solves (sequential convex programming, a fixed
number ``sqp_iterations`` of rounds; round 1 linearises about its previous plan shifted to the current time and
rolled out from z_0, each later round about the previous round's inputs rolled out from z_0):

    minimise   sum_{j=1..H} w_j [ w_pos |p_j - s_j|^2 + w_speed (v_j - v_ref,j)^2 + w_heading (theta_j - th_ref,j)^2 ]
               + sum_{j=0..H-1} [ w_a a_j^2 + w_omega omega_j^2 ]
               + sum_{j=0..H-1} [ w_da (a_j - a_{j-1})^2 + w_domega (omega_j - omega_{j-1})^2 ]
               + sum_b [ rho_1 sigma_b + rho_2 sigma_b^2 ]
    subject to z_{j+1} = A_j z_j + B_j u_j + c_j                    (RK4 map linearised about (zbar_j, ubar_j))
               |a_j| <= a_max,  |omega_j| <= omega_max                (input bounds, hard)
               v_min + dv <= v_j <= v_max - dv,  j = 1..H             (speed bounds, hard)
               n_jb^T (p_j - q_jb) + sigma_b >= D_b,  j = 1..H       (collision, linearised; sigma_b >= 0)

with w_j = 1 and w_H = ``terminal_weight``; dv = ``speed_margin_m_s`` (0 by default); (a_{-1}, omega_{-1})
the command applied at the previous step;
s_j the UAV's formation slot predicted from its observer's leader estimate (the leader flown forward as a
unicycle with its estimated speed, acceleration, course and course rate; slot = leader - d_i), v_ref the
predicted leader speed, th_ref the predicted leader course.  For each body b (a sensed UAV, D_b = D_s + margin;
an obstacle, D_b = D_sO + margin), q_jb is its predicted position at step j: a neighbour's own plan as it
shared it (``1 + delay_ticks`` control ticks old, like every swarm-link message; interpolated in time, held at
constant velocity past its end; before any plan has arrived, its sensed state at constant velocity) or the
obstacle's centre, and n_jb = (pbar_j - q_jb) / |pbar_j - q_jb| the unit normal at the linearisation point.
Because |p - q| >= n^T (p - q), a plan that meets the linearised row keeps the true distance >= D_b from q_jb.
Collision rows are softened by one slack per body (exact L1 penalty rho_1 plus rho_2) so that every problem
is feasible; the bookkeeping reports any slack used.  Input and speed bounds stay hard.

Solver: one OSQP instance per UAV, set up once on the first step with a hand-built CSC pattern (every
structural entry kept, zeros included) and afterwards only updated (``q``, ``l``, ``u``, ``Ax``), warm
started from the previous solution; rho adaptation on a fixed iteration interval and no polishing, so runs are
reproducible.  If OSQP does not report a solution, the UAV keeps its shifted previous plan (counted).
The first input of the last round is applied (clipped to the box only to remove solver round-off).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import osqp
from scipy import sparse

from controller.agent import AgentState, Measurement, StepOutput
from controller.dmpc_params import DmpcParams
from controller.geometry import wrap_angle
from controller.hocbf import MIN_RANGE_M
from controller.neighbours import Obstacles, SensedUavs
from controller.observer import Inbox, LeaderEstimate, ObserverParams, initial_estimate, observer_step
from controller.qp import OSQP_RHO_INTERVAL, QpParams, QpSolution

#: Number of state and input components of the unicycle.
NZ, NU = 4, 2
#: A collision row counts as active in a plan when its margin is below this [m].
ACTIVE_TOL_M = 1e-3
#: Slack below this [m] is solver round-off (OSQP tolerance), not a relaxation.
SLACK_TOL_M = 1e-3
#: Placeholder written into every structural entry at setup (OSQP keeps the pattern; values come by update).
PATTERN_VALUE = 1.0


# ---- the model ------------------------------------------------------------------------------------------------
def unicycle_rhs(z: np.ndarray, u: np.ndarray) -> np.ndarray:
    """z' for states z (..., 4) and inputs u (..., 2)."""
    out = np.empty_like(z)
    out[..., 0] = z[..., 2] * np.cos(z[..., 3])
    out[..., 1] = z[..., 2] * np.sin(z[..., 3])
    out[..., 2] = u[..., 0]
    out[..., 3] = u[..., 1]
    return out


def _rhs_jacobian(z: np.ndarray) -> np.ndarray:
    """d z' / d z at z (..., 4): (..., 4, 4)."""
    jac = np.zeros((*z.shape[:-1], NZ, NZ))
    c, s, v = np.cos(z[..., 3]), np.sin(z[..., 3]), z[..., 2]
    jac[..., 0, 2], jac[..., 0, 3] = c, -v * s
    jac[..., 1, 2], jac[..., 1, 3] = s, v * c
    return jac


#: d z' / d u (constant).
_G = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])


def rk4_step(z: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
    """One RK4 step of length h [s] with u held: z (..., 4), u (..., 2) -> (..., 4)."""
    k1 = unicycle_rhs(z, u)
    k2 = unicycle_rhs(z + 0.5 * h * k1, u)
    k3 = unicycle_rhs(z + 0.5 * h * k2, u)
    k4 = unicycle_rhs(z + h * k3, u)
    return z + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_linearised(z: np.ndarray, u: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """F(z, u) (..., 4) and its exact Jacobians A = dF/dz (..., 4, 4), B = dF/du (..., 4, 2) (forward mode
    through the four RK4 stages)."""
    eye = np.broadcast_to(np.eye(NZ), (*z.shape[:-1], NZ, NZ))
    g = np.broadcast_to(_G, (*z.shape[:-1], NZ, NU))
    ks, jz, ju = [], [], []
    stage_z, dz_dz, dz_du = z, eye, np.zeros_like(g)
    for coef in (0.5, 0.5, 1.0, None):
        k = unicycle_rhs(stage_z, u)
        jf = _rhs_jacobian(stage_z)
        kz = jf @ dz_dz
        ku = jf @ dz_du + g
        ks.append(k)
        jz.append(kz)
        ju.append(ku)
        if coef is not None:
            stage_z = z + coef * h * k
            dz_dz = eye + coef * h * kz
            dz_du = coef * h * ku
    w = (1.0, 2.0, 2.0, 1.0)
    f = z + (h / 6.0) * sum(wi * ki for wi, ki in zip(w, ks, strict=True))
    a_mat = eye + (h / 6.0) * sum(wi * ki for wi, ki in zip(w, jz, strict=True))
    b_mat = (h / 6.0) * sum(wi * ki for wi, ki in zip(w, ju, strict=True))
    return f, a_mat, b_mat


def rollout(z0: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
    """States (..., H+1, 4) from z0 (..., 4) under inputs u (..., H, 2); theta is not wrapped."""
    zs = [z0]
    for j in range(u.shape[-2]):
        zs.append(rk4_step(zs[-1], u[..., j, :], h))
    return np.stack(zs, axis=-2)


def shift_inputs(u_plan: np.ndarray, shift_steps: float) -> np.ndarray:
    """Inputs (..., H, 2) of a plan moved ``shift_steps`` steps later: input j of the plan holds over step j, so
    it is taken as the value at the step's midpoint and interpolated linearly (held past the ends)."""
    h_steps = u_plan.shape[-2]
    frac = np.clip(shift_steps + np.arange(h_steps), 0.0, h_steps - 1.0)
    lo = np.minimum(np.floor(frac).astype(int), h_steps - 2) if h_steps > 1 else np.zeros(h_steps, dtype=int)
    if h_steps == 1:
        return u_plan.copy()
    w = (frac - lo)[:, None]
    return u_plan[..., lo, :] * (1.0 - w) + u_plan[..., lo + 1, :] * w


def predict_positions(t_plan_s: float, z_plan: np.ndarray, h: float, times_s: np.ndarray) -> np.ndarray:
    """Positions (..., S, 2) of plans z_plan (..., H+1, 4) made at t_plan_s with step h, at ``times_s`` (S,):
    linear interpolation between plan points, constant velocity (last speed and course) past the end."""
    n_pts = z_plan.shape[-2]
    frac = (times_s - t_plan_s) / h
    idx = np.clip(np.floor(frac).astype(int), 0, n_pts - 2)
    w = np.clip(frac - idx, 0.0, None)[:, None]
    p0 = z_plan[..., idx, :2]
    p1 = z_plan[..., idx + 1, :2]
    inside = (frac <= n_pts - 1)[:, None]
    last = z_plan[..., -1, :]
    beyond = np.maximum(frac - (n_pts - 1), 0.0)[:, None] * h
    vel = np.stack([last[..., 2] * np.cos(last[..., 3]), last[..., 2] * np.sin(last[..., 3])], axis=-1)
    extrap = last[..., None, :2] + beyond * vel[..., None, :]
    return np.where(inside, p0 + w * (p1 - p0), extrap)


# ---- memory and bookkeeping -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class DmpcMemory:
    """What the MPC keeps between steps (``AgentState.extra``) for N UAVs.

    ``t_plan_s``: when the plans were made; ``u_plan`` (N, H, 2), ``z_plan`` (N, H+1, 4) the last plans;
    ``u_prev`` (N, 2) the applied command; ``published``: the last ``delay_ticks + 1`` plan sets
    (t_plan_s, z_plan), oldest first, as the swarm link carries them.
    """

    t_plan_s: float
    u_plan: np.ndarray
    z_plan: np.ndarray
    u_prev: np.ndarray
    published: tuple[tuple[float, np.ndarray], ...] = ()


@dataclass(frozen=True)
class SolveRecord:
    """One UAV's final-round problem and solution, kept when the controller is asked to record.

    ``z`` (H+1, 4) includes the measured z_0; ``u`` (H, 2); ``slack`` (B,); ``body_pos_m`` (H, B, 2) the q_jb;
    ``body_safe_m`` (B,) the D_b; ``body_valid`` (B,); ``a_mat`` (H, 4, 4), ``b_mat`` (H, 4, 2), ``c_vec``
    (H, 4) the linear model; ``solved``: OSQP reported a solution.
    """

    uav: int
    t_s: float
    z: np.ndarray
    u: np.ndarray
    slack: np.ndarray
    body_pos_m: np.ndarray
    body_safe_m: np.ndarray
    body_valid: np.ndarray
    a_mat: np.ndarray
    b_mat: np.ndarray
    c_vec: np.ndarray
    solved: bool


@dataclass
class _Layout:
    """Index bookkeeping of one UAV's QP: variables [u (2H), z_1..z_H (4H), sigma (B)]."""

    h_steps: int
    n_bodies: int
    rows: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    cols: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    @property
    def n_var(self) -> int:
        return (NU + NZ) * self.h_steps + self.n_bodies

    def iu(self, j: int | np.ndarray, c: int | np.ndarray) -> np.ndarray:
        return NU * np.asarray(j) + c

    def iz(self, j: int | np.ndarray, c: int | np.ndarray) -> np.ndarray:
        """Variable index of z_j component c, j = 1..H."""
        return NU * self.h_steps + NZ * (np.asarray(j) - 1) + c

    def isg(self, b: int | np.ndarray) -> np.ndarray:
        return (NU + NZ) * self.h_steps + np.asarray(b)


class DmpcController:
    """The distributed MPC behind the :class:`~controller.agent.AgentController` interface.

    N UAVs are stepped together but each solves only its own problem, with its own OSQP instance, from its own
    measurements, its observer's estimate and what its neighbours shared.  ``record=True`` keeps every UAV's
    final-round problem in ``records`` (for tests; memory grows with the run).
    """

    def __init__(self, params: DmpcParams, observer: ObserverParams, box: QpParams, offset_d_m: np.ndarray,
                 record: bool = False) -> None:
        self.params = params
        self.observer = observer
        self.box = box
        self.offset_d_m = np.asarray(offset_d_m, dtype=float)
        self.record = record
        self.records: list[SolveRecord] = []
        self.fallback_count = 0
        self._solvers: list[osqp.OSQP] = []
        self._layout: _Layout | None = None
        self._perm: np.ndarray | None = None

    # ---- interface ----------------------------------------------------------------------------------------
    def initial_state(self, position_m: np.ndarray, speed_m_s: np.ndarray, course_rad: np.ndarray,
                      t_s: float) -> AgentState:
        """Observer at zero formation-error estimate; plans: zero inputs rolled out from the start state."""
        n, h_steps = speed_m_s.shape[0], self.params.horizon_steps
        est = initial_estimate(position_m, speed_m_s, course_rad, self.offset_d_m, t_s)
        u_plan = np.zeros((n, h_steps, NU))
        z0 = np.column_stack([position_m, speed_m_s, course_rad])
        mem = DmpcMemory(t_plan_s=t_s, u_plan=u_plan, z_plan=rollout(z0, u_plan, self.params.step_s),
                         u_prev=np.zeros((n, NU)))
        return AgentState(estimate=est, phi=np.zeros(n), extra=mem)

    def step(self, state: AgentState, meas: Measurement, inbox: Inbox, t_s: float, dt_s: float,
             clock: Callable[[], float] | None = None) -> tuple[AgentState, StepOutput]:
        """One control step of N UAVs (shapes as in :class:`~controller.agent.FormationController`)."""
        p = self.params
        mem: DmpcMemory = state.extra
        n, h_steps, hs = meas.speed_m_s.shape[0], p.horizon_steps, p.step_s
        own_ok, pos, spd, crs = meas.own_filled(0.5 * (p.v_min_m_s + p.v_max_m_s))
        sensed, obstacles = meas.sensed, meas.obstacles
        z0 = np.column_stack([pos, spd, crs])
        times = t_s + hs * np.arange(1, h_steps + 1)
        u_bar = shift_inputs(mem.u_plan, (t_s - mem.t_plan_s) / hs)
        ref_pos, ref_v, ref_th = self._reference(state.estimate, t_s, times)
        bodies, safe, valid = self._bodies(mem, sensed, obstacles, z0, t_s, times)
        if self._layout is None:
            self._setup(n, n - 1 + obstacles.m)
        q_all = self._q_vectors(ref_pos, ref_v, ref_th, z0, mem.u_prev)
        solve_time = 0.0
        u_plan = u_bar.copy()
        z_plan = rollout(z0, u_bar, hs)
        slack = np.zeros((n, self._layout.n_bodies))
        solved = np.zeros(n, dtype=bool)
        for it in range(p.sqp_iterations):
            z_bar = rollout(z0, u_plan, hs)
            f, a_mat, b_mat = rk4_linearised(z_bar[:, :-1], u_plan, hs)
            c_vec = f - np.einsum("nhij,nhj->nhi", a_mat, z_bar[:, :-1]) - np.einsum("nhij,nhj->nhi", b_mat, u_plan)
            normals = self._normals(z_bar[:, 1:, :2], bodies, z0[:, :2])
            for i in range(n):
                ax, lo, up = self._problem(z0[i], a_mat[i], b_mat[i], c_vec[i], normals[i], bodies[i], safe[i],
                                           valid[i])
                ref_theta_i = z_bar[i, 1:, 3] + wrap_angle(ref_th[i] - z_bar[i, 1:, 3])
                q_i = self._q_heading(q_all[i], ref_theta_i)
                t0 = clock() if clock is not None else 0.0
                self._solvers[i].update(q=q_i, l=lo, u=up, Ax=ax[self._perm])
                res = self._solvers[i].solve(raise_error=False)
                solve_time += (clock() - t0) if clock is not None else 0.0
                ok = res.info.status_val in (osqp.SolverStatus.OSQP_SOLVED,
                                             osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
                x = np.asarray(res.x, dtype=float) if ok else None
                if x is None or x.shape != (self._layout.n_var,) or not np.all(np.isfinite(x)):
                    solved[i] = False
                    continue
                solved[i] = True
                u_plan[i] = x[: NU * h_steps].reshape(h_steps, NU)
                z_plan[i, 0] = z0[i]
                z_plan[i, 1:] = x[NU * h_steps: (NU + NZ) * h_steps].reshape(h_steps, NZ)
                slack[i] = np.maximum(x[(NU + NZ) * h_steps:], 0.0)
            if self.record and it == p.sqp_iterations - 1:
                for i in range(n):
                    self.records.append(SolveRecord(
                        uav=i, t_s=t_s, z=z_plan[i].copy(), u=u_plan[i].copy(), slack=slack[i].copy(),
                        body_pos_m=bodies[i].copy(), body_safe_m=safe[i].copy(), body_valid=valid[i].copy(),
                        a_mat=a_mat[i].copy(), b_mat=b_mat[i].copy(), c_vec=c_vec[i].copy(), solved=bool(solved[i]),
                    ))
        # a UAV whose last round failed flies its shifted previous plan
        failed = ~solved
        self.fallback_count += int(failed.sum())
        u_plan[failed] = u_bar[failed]
        z_plan[failed] = rollout(z0[failed], u_bar[failed], hs)
        u_raw = u_plan[:, 0, :].copy()
        u = np.clip(u_raw, [-self.box.a_max_m_s2, -self.box.omega_max_rad_s],
                    [self.box.a_max_m_s2, self.box.omega_max_rad_s])
        u = np.where(own_ok[:, None], u, 0.0)
        margin = self._plan_margins(z_plan[:, 1:, :2], bodies, safe, valid)
        active = np.count_nonzero(np.any(margin < ACTIVE_TOL_M, axis=1), axis=1)
        slack_max = slack.max(axis=1, initial=0.0)
        sol = QpSolution(u=u, infeasible=failed | (slack_max > SLACK_TOL_M), slack_max=slack_max,
                         speed_row_tightened=np.zeros(n, dtype=bool), active_rows=active)
        published = (*mem.published, (t_s, z_plan.copy()))[-(p.delay_ticks + 1):]
        new_mem = DmpcMemory(t_plan_s=t_s, u_plan=u_plan, z_plan=z_plan, u_prev=u.copy(), published=published)
        est = state.estimate
        e = est.position_m - self.offset_d_m - z0[:, :2]
        cth, sth = np.cos(z0[:, 3]), np.sin(z0[:, 3])
        body_error = np.stack([cth * e[:, 0] + sth * e[:, 1], -sth * e[:, 0] + cth * e[:, 1],
                               wrap_angle(est.course_rad - z0[:, 3])], axis=1)
        est_next = observer_step(est, inbox, t_s, dt_s, self.observer)
        out = StepOutput(u=u, u_nom=u_raw.copy(), qp=sol, body_error=body_error, qp_time_s=solve_time,
                         nonfinite_input=~own_ok, u_raw=u_raw)
        return AgentState(estimate=est_next, phi=state.phi, extra=new_mem), out

    # ---- problem data ---------------------------------------------------------------------------------------
    def _reference(self, est: LeaderEstimate, t_s: float, times_s: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Slots (N, H, 2), speed (N, H) and course (N, H) references from each UAV's leader estimate."""
        p = self.params
        lead0 = np.column_stack([est.position_m, est.speed_m_s, est.course_rad])
        # the estimate holds at its stamp; fly it to t_s, then over the horizon, inputs (a0, w0) held
        lead_u = np.column_stack([est.accel_m_s2, est.course_rate_rad_s])
        tau = t_s - est.stamp_s
        lead_now = lead0 + tau[:, None] * unicycle_rhs(lead0, lead_u)
        lead = rollout(lead_now, np.repeat(lead_u[:, None, :], times_s.shape[0], axis=1), p.step_s)[:, 1:]
        slot = lead[..., :2] - self.offset_d_m[:, None, :]
        v_ref = np.clip(lead[..., 2], p.v_min_m_s, p.v_max_m_s)
        return slot, v_ref, lead[..., 3]

    def _bodies(self, mem: DmpcMemory, sensed: SensedUavs, obstacles: Obstacles, z0: np.ndarray, t_s: float,
                times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Predicted body positions q (N, H, B, 2), safety distances D_b (N, B), valid (N, B).

        B = (N - 1) + M: UAV j has the fixed slot j - (j > i) in UAV i's problem (the N UAVs stepped here are
        the whole swarm, ids 0..N-1, as ``sensed.ids`` numbers them), then the M obstacles.  Only the UAVs
        that i senses get a valid slot, and only their shared plans are read.
        """
        p = self.params
        n, h_steps = z0.shape[0], times_s.shape[0]
        k, m = n - 1, obstacles.m
        q = np.zeros((n, h_steps, k + m, 2))
        valid = np.zeros((n, k + m), dtype=bool)
        valid[:, k:] = True
        sensed_ok = sensed.valid & np.all(np.isfinite(sensed.position_m), axis=2) & np.isfinite(
            sensed.speed_m_s + sensed.course_rad)
        have_plans = len(mem.published) == p.delay_ticks + 1
        if have_plans:
            t_pub, z_pub = mem.published[0]
            shared = predict_positions(t_pub, z_pub, p.step_s, times_s)  # (N_all, H, 2)
        tau = times_s - t_s
        for i, kk in zip(*np.nonzero(sensed_ok), strict=True):
            j = int(sensed.ids[i, kk])
            b = j - int(j > i)
            valid[i, b] = True
            if have_plans:
                q[i, :, b] = shared[j]
            else:
                vel = sensed.speed_m_s[i, kk] * np.array([np.cos(sensed.course_rad[i, kk]),
                                                          np.sin(sensed.course_rad[i, kk])])
                q[i, :, b] = sensed.position_m[i, kk] + tau[:, None] * vel
        q[:, :, k:] = obstacles.centre_m[None, None]
        safe = np.concatenate([np.full((n, k), p.d_s_m), np.broadcast_to(obstacles.safe_radius_m, (n, m))],
                              axis=1) + p.margin_m
        return q, safe, valid

    @staticmethod
    def _normals(p_bar: np.ndarray, bodies: np.ndarray, p_now: np.ndarray) -> np.ndarray:
        """Unit normals (N, H, B, 2) from q_jb towards the linearisation points pbar_j (N, H, 2); where they
        coincide, from q_jb towards the current position."""
        d = p_bar[:, :, None, :] - bodies
        r = np.hypot(d[..., 0], d[..., 1])
        alt = p_now[:, None, None, :] - bodies
        d = np.where((r > MIN_RANGE_M)[..., None], d, alt)
        r = np.maximum(np.hypot(d[..., 0], d[..., 1]), MIN_RANGE_M)
        return d / r[..., None]

    @staticmethod
    def _plan_margins(p_plan: np.ndarray, bodies: np.ndarray, safe: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """True distance minus D_b of planned positions (N, H, 2) to the predicted bodies: (N, H, B); +inf
        where a body is not valid."""
        d = p_plan[:, :, None, :] - bodies
        margin = np.hypot(d[..., 0], d[..., 1]) - safe[:, None, :]
        return np.where(valid[:, None, :], margin, np.inf)

    # ---- the QP -----------------------------------------------------------------------------------------------
    def _setup(self, n: int, n_bodies: int) -> None:
        """Build the fixed sparsity pattern and one OSQP instance per UAV (once per controller)."""
        p = self.params
        h_steps = p.horizon_steps
        lay = _Layout(h_steps, n_bodies)
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        r0 = 0
        # dynamics rows 4j + c: +z_{j+1}[c], -A_j[c, :] z_j (j >= 1), -B_j[c, :] u_j
        for j in range(h_steps):
            for c in range(NZ):
                r = r0 + NZ * j + c
                rows.append(np.array([r]))
                cols.append(lay.iz(j + 1, c)[None])
                if j >= 1:
                    rows.append(np.full(NZ, r))
                    cols.append(lay.iz(j, np.arange(NZ)))
                rows.append(np.full(NU, r))
                cols.append(lay.iu(j, np.arange(NU)))
        r0 += NZ * h_steps
        # collision rows: n_x x_j + n_y y_j + sigma_b
        for j in range(1, h_steps + 1):
            for b in range(n_bodies):
                r = r0 + (j - 1) * n_bodies + b
                rows.append(np.full(3, r))
                cols.append(np.array([lay.iz(j, 0), lay.iz(j, 1), lay.isg(b)]))
        r0 += h_steps * n_bodies
        # speed rows, input rows, slack rows
        for j in range(1, h_steps + 1):
            rows.append(np.array([r0 + j - 1]))
            cols.append(lay.iz(j, 2)[None])
        r0 += h_steps
        for j in range(h_steps):
            for c in range(NU):
                rows.append(np.array([r0 + NU * j + c]))
                cols.append(lay.iu(j, c)[None])
        r0 += NU * h_steps
        for b in range(n_bodies):
            rows.append(np.array([r0 + b]))
            cols.append(lay.isg(b)[None])
        r0 += n_bodies
        lay.rows = np.concatenate(rows).astype(int)
        lay.cols = np.concatenate(cols).astype(int)
        self._n_rows = r0
        perm = np.lexsort((lay.rows, lay.cols))  # CSC order: by column, then row
        self._perm = perm
        indptr = np.searchsorted(lay.cols[perm], np.arange(lay.n_var + 1), side="left")
        a_pattern = sparse.csc_matrix((np.full(perm.size, PATTERN_VALUE), lay.rows[perm], indptr),
                                      shape=(r0, lay.n_var))
        self._layout = lay
        p_mat = self._cost_matrix(lay)
        settings = {
            "eps_abs": p.osqp_eps,
            "eps_rel": p.osqp_eps,
            "max_iter": p.osqp_max_iter,
            "adaptive_rho_interval": OSQP_RHO_INTERVAL,
            "polishing": False,
            "warm_starting": True,
            "verbose": False,
        }
        lo = np.full(r0, -np.inf)
        up = np.full(r0, np.inf)
        self._solvers = []
        for _ in range(n):
            solver = osqp.OSQP()
            solver.setup(P=p_mat, q=np.zeros(lay.n_var), A=a_pattern, l=lo, u=up, **settings)
            self._solvers.append(solver)
        self._build_static_bounds()

    def _cost_matrix(self, lay: _Layout) -> sparse.csc_matrix:
        """The constant Hessian P (upper triangle) of the cost written in the module docstring (times 2)."""
        p = self.params
        h_steps = lay.h_steps
        diag = np.zeros(lay.n_var)
        off_r: list[int] = []
        off_c: list[int] = []
        off_v: list[float] = []
        for c, (w_in, w_rate) in enumerate(((p.w_a, p.w_da), (p.w_omega, p.w_domega))):
            for j in range(h_steps):
                idx = int(lay.iu(j, c))
                # w_in u_j^2 + w_rate (u_j - u_{j-1})^2, u_{-1} fixed: every u_j is in one or two rate terms
                diag[idx] += 2.0 * (w_in + w_rate * (2.0 if j < h_steps - 1 else 1.0))
                if j < h_steps - 1:
                    off_r.append(idx)
                    off_c.append(int(lay.iu(j + 1, c)))
                    off_v.append(-2.0 * w_rate)
        for j in range(1, h_steps + 1):
            wj = p.terminal_weight if j == h_steps else 1.0
            for c, w in enumerate((p.w_pos, p.w_pos, p.w_speed, p.w_heading)):
                diag[int(lay.iz(j, c))] = 2.0 * wj * w
        diag[int(lay.isg(0)):] = 2.0 * p.slack_l2
        full = sparse.diags(diag) + sparse.coo_matrix((off_v, (off_r, off_c)), shape=(lay.n_var, lay.n_var))
        return sparse.triu(full, format="csc")

    def _build_static_bounds(self) -> None:
        p, lay = self.params, self._layout
        h_steps, nb = lay.h_steps, lay.n_bodies
        self._r_coll = NZ * h_steps
        self._r_speed = self._r_coll + h_steps * nb
        self._r_input = self._r_speed + h_steps
        self._r_slack = self._r_input + NU * h_steps
        lo = np.full(self._n_rows, -np.inf)
        up = np.full(self._n_rows, np.inf)
        lo[self._r_speed:self._r_input] = p.v_min_m_s + p.speed_margin_m_s
        up[self._r_speed:self._r_input] = p.v_max_m_s - p.speed_margin_m_s
        box = np.tile([self.box.a_max_m_s2, self.box.omega_max_rad_s], h_steps)
        lo[self._r_input:self._r_slack] = -box
        up[self._r_input:self._r_slack] = box
        lo[self._r_slack:] = 0.0
        self._lo_static, self._up_static = lo, up

    def _problem(self, z0: np.ndarray, a_mat: np.ndarray, b_mat: np.ndarray, c_vec: np.ndarray,
                 normals: np.ndarray, bodies: np.ndarray, safe: np.ndarray, valid: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One UAV's constraint values in the pattern's (COO) order, and the bounds l, u."""
        lay = self._layout
        h_steps, nb = lay.h_steps, lay.n_bodies
        vals: list[np.ndarray] = []
        for j in range(h_steps):
            for c in range(NZ):
                vals.append(np.array([1.0]))
                if j >= 1:
                    vals.append(-a_mat[j, c])
                vals.append(-b_mat[j, c])
        nrm = np.where(valid[None, :, None], normals, 0.0)  # (H, B, 2)
        coll = np.concatenate([nrm, np.ones((h_steps, nb, 1))], axis=2).reshape(-1)
        n_rest = h_steps + NU * h_steps + nb
        ax = np.concatenate([*vals, coll, np.ones(n_rest)])
        lo = self._lo_static.copy()
        up = self._up_static.copy()
        rhs = c_vec.copy()
        rhs[0] += a_mat[0] @ z0
        lo[: self._r_coll] = rhs.reshape(-1)
        up[: self._r_coll] = rhs.reshape(-1)
        coll_lo = safe[None, :] + np.einsum("hbd,hbd->hb", normals, bodies)
        lo[self._r_coll:self._r_speed] = np.where(valid[None, :], coll_lo, -np.inf).reshape(-1)
        return ax, lo, up

    def _q_vectors(self, ref_pos: np.ndarray, ref_v: np.ndarray, ref_th: np.ndarray, z0: np.ndarray,
                   u_prev: np.ndarray) -> np.ndarray:
        """Linear cost terms (N, n_var) except the heading part (added per round by ``_q_heading``)."""
        p, lay = self.params, self._layout
        n, h_steps = z0.shape[0], lay.h_steps
        q = np.zeros((n, lay.n_var))
        q[:, lay.iu(0, 0)] = -2.0 * p.w_da * u_prev[:, 0]
        q[:, lay.iu(0, 1)] = -2.0 * p.w_domega * u_prev[:, 1]
        wj = np.ones(h_steps)
        wj[-1] = p.terminal_weight
        js = np.arange(1, h_steps + 1)
        q[:, lay.iz(js, 0)] = -2.0 * wj * p.w_pos * ref_pos[..., 0]
        q[:, lay.iz(js, 1)] = -2.0 * wj * p.w_pos * ref_pos[..., 1]
        q[:, lay.iz(js, 2)] = -2.0 * wj * p.w_speed * ref_v
        q[:, lay.isg(np.arange(lay.n_bodies))] = p.slack_l1
        return q

    def _q_heading(self, q: np.ndarray, ref_theta: np.ndarray) -> np.ndarray:
        """q with the heading term for references ref_theta (H,) unwrapped next to the linearisation point."""
        p, lay = self.params, self._layout
        wj = np.ones(lay.h_steps)
        wj[-1] = p.terminal_weight
        out = q.copy()
        out[lay.iz(np.arange(1, lay.h_steps + 1), 3)] = -2.0 * wj * p.w_heading * ref_theta
        return out
