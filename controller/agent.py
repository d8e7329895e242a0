"""One control step of the paper's method for N agents at once (N = 1 for a single distributed agent).

Per agent i, at time t, from its own state, its inbox (graph neighbours' estimate messages) and what it senses:

1. nominal command u_nom from the observer's current estimates (``controller.nominal``, the paper's law, or
   ``controller.formation_law``, chosen by ``ControllerParams.law``);
2. rows: UAV-pair halves against the sensed UAVs (whole rows with the other's worst input against a UAV that
   does not fly the formation, ``SensedUavs.cooperative``), obstacle rows, the speed row (``controller.hocbf``);
3. u = argmin |u - u_nom|^2 over those rows and the input box (``controller.qp``);
4. the observer and the nominal filter advance to t + dt with the inbox.

With a disturbance observer (``ControllerParams.dob``, method ``dob_hocbf``, ``controller.disturbance_observer``)
step 2 builds the rows with the observer's error bound in place of the disturbance bounds and shifts them by
the estimate (E (u + d_hat) <= c(ebar)), step 3 projects u_nom - d_slow onto them within the input model's box
(asymmetric, speed-dependent, rate-limited), and the observer keeps this tick's speed, course and command to
measure the residual at the next one.  With ``InputModel.air_relative`` step 3 solves for [a_air, omega], the
acceleration through the air and the course rate, and sends the ground speed's rate it gives in the steady wind
(``controller.disturbance_observer.AirCoupling``).

Agents share nothing but the inbox and the sensed states, so batching over N changes no result.
Non-finite inputs never reach the output: a non-finite sensed body is dropped from the rows, a non-finite own
state or nominal command is replaced by zero before the QP, and each case is flagged.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from controller.config import ConfigError, check_finite
from controller.disturbance_observer import AirCoupling, DobParams, DobState, InputModel, observe, remember, shift_rows
from controller.formation_law import LAWS, LookaheadParams, lookahead_step
from controller.hocbf import (
    INACTIVE_RHS,
    HocbfParams,
    barrier_geometry,
    barrier_rows,
    other_input_term,
    speed_row,
)
from controller.neighbours import Obstacles, SensedUavs
from controller.nominal import NominalParams, nominal_step
from controller.observer import Inbox, LeaderEstimate, ObserverParams, initial_estimate, observer_step
from controller.qp import ExactQp, OsqpQp, QpParams, QpRows, QpSolution, QpSolver

SOLVERS = ("exact", "osqp")
#: Slack penalty of an obstacle row relative to a UAV-pair row.  When the rows are infeasible the pair rows give
#: way first: the other UAV carries its own half of the pair's condition, an obstacle cannot move.  The penalty
#: is on the squared slack, so at the relaxed optimum an obstacle row is violated about sqrt(100) = 10 times less
#: than a pair row of the same geometry (with equal weights, paper_5uav under the adversarial disturbance split
#: a pair/obstacle clash evenly and gave up obstacle clearance).  A UAV that does not fly the formation carries
#: nothing either: its rows get this weight too.
OBSTACLE_SLACK_WEIGHT = 100.0


@dataclass(frozen=True)
class ControllerParams:
    """Everything one agent's controller needs; ``sensing_radius_m`` bounds the rows it builds.

    ``law`` picks the nominal formation law: "paper" (``controller.nominal``, with ``nominal``) or "lookahead"
    (``controller.formation_law``, with ``lookahead``)."""

    observer: ObserverParams
    nominal: NominalParams
    hocbf: HocbfParams
    qp: QpParams
    sensing_radius_m: float
    solver: str = "exact"
    #: The disturbance observer of method ``dob_hocbf`` (None: the paper's rows with hocbf's bounds).
    dob: DobParams | None = None
    #: The reachable-input box of that method (None: the symmetric box of ``qp``).
    input_model: InputModel | None = None
    law: str = "paper"
    lookahead: LookaheadParams | None = None

    def __post_init__(self) -> None:
        check_finite("sensing_radius_m", self.sensing_radius_m)
        if self.solver not in SOLVERS:
            raise ConfigError(f"solver must be one of {SOLVERS}, got {self.solver!r}")
        if self.law not in LAWS:
            raise ConfigError(f"law must be one of {LAWS}, got {self.law!r}")
        if self.law == "lookahead" and self.lookahead is None:
            raise ConfigError("lookahead: the lookahead law needs its parameters")


@dataclass(frozen=True)
class AgentState:
    """Controller memory of N agents: leader estimates, the nominal filter state phi (N,), and whatever a
    method keeps besides (``extra``, e.g. an MPC's previous plan)."""

    estimate: LeaderEstimate
    phi: np.ndarray
    extra: object = None


@dataclass(frozen=True)
class StepOutput:
    """u (N, 2) = [a, omega] to send; u_nom (N, 2); the QP's bookkeeping; body-frame errors (N, 3);
    ``qp_time_s`` from the injected clock (0 without one); ``nonfinite_input`` (N,) flags.

    ``u_raw`` (N, 2) is what the method's law commanded before any actuator limit (None: the same as ``u``;
    a baseline without a QP, such as the potential field, sends ``u`` clipped to the box but reports this)."""

    u: np.ndarray
    u_nom: np.ndarray
    qp: QpSolution
    body_error: np.ndarray
    qp_time_s: float
    nonfinite_input: np.ndarray
    u_raw: np.ndarray | None = None
    #: With a disturbance observer: the estimate d_hat (N, 2) the rows used and their error bound ebar (N, 2).
    d_hat: np.ndarray | None = None
    e_bound: np.ndarray | None = None


@dataclass(frozen=True)
class Measurement:
    """What N agents measure at one tick: own position (N, 2) [m], speed (N,) [m/s] and course (N,) [rad],
    the UAVs each one senses and the static obstacles; ``wind_ned_m_s`` (N, 2) [m/s, towards north and east]
    the wind each one's air data gives (None: not measured; used by ``InputModel.measured_wind``)."""

    position_m: np.ndarray
    speed_m_s: np.ndarray
    course_rad: np.ndarray
    sensed: SensedUavs
    obstacles: Obstacles
    wind_ned_m_s: np.ndarray | None = None

    @property
    def own_finite(self) -> np.ndarray:
        """(N,) True where the agent's own state is finite."""
        p, v, c = self.position_m, self.speed_m_s, self.course_rad
        return np.isfinite(p[:, 0] + p[:, 1] + v + c)

    def own_filled(self, speed_fill_m_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(own_finite, position, speed, course) with a non-finite own state replaced by the origin, course 0
        and ``speed_fill_m_s``, so that nothing non-finite reaches a law or a QP."""
        ok = self.own_finite
        if ok.all():
            return ok, self.position_m, self.speed_m_s, self.course_rad
        return (ok, np.where(ok[:, None], self.position_m, 0.0), np.where(ok, self.speed_m_s, speed_fill_m_s),
                np.where(ok, self.course_rad, 0.0))


class AgentController(Protocol):
    """What the run loop needs of any method (the paper's, or a baseline): memory in, commands out."""

    def initial_state(self, position_m: np.ndarray, speed_m_s: np.ndarray, course_rad: np.ndarray,
                      t_s: float) -> AgentState: ...

    def step(self, state: AgentState, meas: Measurement, inbox: Inbox, t_s: float, dt_s: float,
             clock: Callable[[], float] | None = None) -> tuple[AgentState, StepOutput]: ...


class FormationController:
    """The robust HOCBF-QP formation controller, built once from checked parameters.

    ``offset_d_m`` (N, 2) are the paper's offsets d_i (slot = p_0 - d_i) of the agents this instance runs;
    ``solver``: the QP solver (None: the one ``params.solver`` names; a benchmark passes one that records).
    """

    def __init__(self, params: ControllerParams, offset_d_m: np.ndarray, solver: QpSolver | None = None) -> None:
        self.params = params
        self.offset_d_m = np.asarray(offset_d_m, dtype=float)
        if solver is None:
            solver = ExactQp(params.qp) if params.solver == "exact" else OsqpQp(params.qp)
        self._qp: QpSolver = solver

    def with_rows(self, hocbf: HocbfParams) -> FormationController:
        """The same controller with other row parameters (e.g. disturbance bounds zero: non-robust)."""
        return FormationController(replace(self.params, hocbf=hocbf), self.offset_d_m)

    def initial_state(self, position_m: np.ndarray, speed_m_s: np.ndarray, course_rad: np.ndarray,
                      t_s: float) -> AgentState:
        """Observer started at zero formation-error estimate; filter at rest."""
        est = initial_estimate(position_m, speed_m_s, course_rad, self.offset_d_m, t_s)
        return AgentState(estimate=est, phi=np.zeros(speed_m_s.shape[0]))

    def noncooperative_bounds(self) -> tuple[float, float]:
        """The worst total input (|a| [m/s^2], |omega| [rad/s]) of a UAV that does not fly the formation: the
        input box plus the disturbance bounds of the parameters (not an observer's: it is the other UAV's)."""
        hp, qp = self.params.hocbf, self.params.qp
        return qp.a_max_m_s2 + hp.da_max_m_s2, qp.omega_max_rad_s + hp.dw_max_rad_s

    def rows(self, position_m: np.ndarray, speed_m_s: np.ndarray, course_rad: np.ndarray,
             sensed: SensedUavs, obstacles: Obstacles, hocbf: HocbfParams | None = None) -> QpRows:
        """The QP rows of N agents: pair halves against the sensed UAVs, then obstacle rows (as many slots as the
        agent that senses most obstacles needs); speed row (``hocbf``: other bounds than the parameters', e.g. an
        observer's error bound)."""
        hp = self.params.hocbf if hocbf is None else hocbf
        n, k = speed_m_s.shape[0], sensed.speed_m_s.shape[1]
        sensed_ok = sensed.valid & np.isfinite(sensed.speed_m_s + sensed.course_rad) & np.isfinite(
            sensed.position_m[..., 0] + sensed.position_m[..., 1]
        )
        # each agent's sensed obstacles in as many slots as the one that senses most needs, not all M: O(N) at scale
        pick, seen = obstacles.sensed_slots(position_m, self.params.sensing_radius_m)
        o_centre, o_safe, m = obstacles.centre_m[pick], obstacles.safe_radius_m[pick], pick.shape[1]
        # one body axis: K sensed UAVs (half of the pair's k5 term) then M obstacles (v = 0, full k5 term)
        p_o = np.empty((n, k + m, 2))
        p_o[:, :k] = np.where(sensed_ok[..., None], sensed.position_m, 0.0)
        p_o[:, k:] = o_centre
        v_o = np.zeros((n, k + m))
        th_o = np.zeros((n, k + m))
        v_o[:, :k] = np.where(sensed_ok, sensed.speed_m_s, 0.0)
        th_o[:, :k] = np.where(sensed_ok, sensed.course_rad, 0.0)
        safe = np.concatenate([np.full((n, k), hp.d_s_m), np.broadcast_to(o_safe, (n, m))], axis=1)
        if sensed.margin_m is not None:  # stale neighbour data: the inflated safety distance of the rule
            safe[:, :k] += np.where(sensed_ok, sensed.margin_m, 0.0)
        share = np.concatenate([np.full(k, 0.5), np.ones(m)])
        k4 = hp.k4 if hp.k4_obstacle is None else np.concatenate([np.full(k, hp.k4), np.full(m, hp.k4_obstacle)])
        weight = np.broadcast_to(np.concatenate([np.ones(k), np.full(m, OBSTACLE_SLACK_WEIGHT)]), (n, k + m))
        noncoop = None if sensed.cooperative is None else sensed_ok & ~sensed.cooperative
        if noncoop is not None and noncoop.any():  # a UAV nobody flies in formation: the whole k5 term, and hard
            share = np.broadcast_to(share, (n, k + m)).copy()
            share[:, :k] = np.where(noncoop, 1.0, 0.5)
            weight = weight.copy()
            weight[:, :k] = np.where(noncoop, OBSTACLE_SLACK_WEIGHT, 1.0)
        else:
            noncoop = None
        valid = np.concatenate([sensed_ok, seen], axis=1)
        geo = barrier_geometry(position_m, speed_m_s, course_rad, p_o, v_o, th_o, safe)
        e, c = barrier_rows(geo, speed_m_s, v_o, hp, share, k4)
        if noncoop is not None:  # ... and the other UAV's part of psi_bar_1' at its worst input
            a_o, w_o = self.noncooperative_bounds()
            term = other_input_term(geo, v_o, a_o, w_o, hp.k4, hp.kink_band_rad)[:, :k]
            c[:, :k] = np.where(noncoop, c[:, :k] + term, c[:, :k])
        e_s, c_s = speed_row(speed_m_s, hp)
        return QpRows(
            collision_e=np.where(valid[..., None], e, 0.0),
            collision_c=np.where(valid, c, INACTIVE_RHS),
            speed_e=e_s,
            speed_c=c_s,
            collision_weight=weight,
        )

    def step(self, state: AgentState, meas: Measurement, inbox: Inbox, t_s: float, dt_s: float,
             clock: Callable[[], float] | None = None) -> tuple[AgentState, StepOutput]:
        """One step of N agents from what they measure at ``t_s``; returns the next memory and the commands to
        hold over [t_s, t_s + dt_s].  The same as :meth:`act` then :meth:`advance`."""
        state, out = self.act(state, meas, dt_s, clock)
        return self.advance(state, inbox, t_s, dt_s), out

    def act(self, state: AgentState, meas: Measurement, dt_s: float,
            clock: Callable[[], float] | None = None) -> tuple[AgentState, StepOutput]:
        """Steps 1-3 for N agents: the commands to hold over the next ``dt_s`` [s], and the memory with the
        nominal filter advanced (the leader estimates still those of now: :meth:`advance` moves them on).

        The estimates a command uses are those of now, so a process that has sent the command can run
        :meth:`advance` while its plant flies the tick."""
        own_ok, pos, spd, crs = meas.own_filled(self.params.hocbf.v_centre_m_s)
        sensed, obstacles = meas.sensed, meas.obstacles
        if self.params.law == "lookahead":
            nom = lookahead_step(pos, spd, crs, self.offset_d_m, state.estimate, state.phi, self.params.lookahead,
                                 obstacles, sensed)
        else:
            nom = nominal_step(pos, spd, crs, self.offset_d_m, state.estimate, state.phi, dt_s,
                               self.params.nominal)
        nom_ok = own_ok & np.isfinite(nom.u_nom[:, 0] + nom.u_nom[:, 1])
        u_nom = nom.u_nom if nom_ok.all() else np.where(nom_ok[:, None], nom.u_nom, 0.0)
        dob = self.params.dob
        d_state = d_hat = e_bound = coupling = None
        u_ref = u_nom
        if dob is None:
            rows = self.rows(pos, spd, crs, sensed, obstacles)
        else:
            d_state = state.extra if isinstance(state.extra, DobState) else DobState.start(spd.shape[0])
            d_state = observe(d_state, dob, np.where(own_ok, meas.speed_m_s, np.nan),
                              np.where(own_ok, meas.course_rad, np.nan), dt_s)
            d_hat, e_bound = d_state.d_hat, dob.bound(d_state.n_measured, dt_s)
            model = self.params.input_model
            if model is not None and model.air_relative:
                coupling = model.coupling(spd, crs, model.agent_wind(meas.wind_ned_m_s))
            rows = self._observer_rows(pos, spd, crs, sensed, obstacles, d_state, e_bound, dt_s, coupling)
            u_ref = u_nom - d_state.d_slow
            if coupling is not None:
                u_ref = coupling.to_air(u_ref)
        t0 = clock() if clock is not None else 0.0
        sol = self._qp.solve(u_ref, rows)
        qp_time = (clock() - t0) if clock is not None else 0.0
        u_sol = sol.u if coupling is None else coupling.to_ground(sol.u)
        u = np.where((np.isfinite(u_sol[:, 0]) & np.isfinite(u_sol[:, 1]))[:, None], u_sol, 0.0)
        phi_next = np.where(nom_ok, nom.phi_next, state.phi)
        out = StepOutput(
            u=u,
            u_nom=u_nom,
            qp=sol,
            body_error=nom.body_error,
            qp_time_s=qp_time,
            nonfinite_input=~nom_ok,
            d_hat=d_hat,
            e_bound=e_bound,
        )
        if d_state is not None:
            return replace(state, phi=phi_next, extra=remember(d_state, meas.speed_m_s, meas.course_rad, u)), out
        return replace(state, phi=phi_next), out

    def _observer_rows(self, pos: np.ndarray, spd: np.ndarray, crs: np.ndarray, sensed: SensedUavs,
                       obstacles: Obstacles, d_state: DobState, e_bound: np.ndarray, dt_s: float,
                       coupling: AirCoupling | None = None) -> QpRows:
        """Rows E (u + d_hat) <= c(ebar) as E u <= c(ebar) - E d_hat (ebar: the largest bound of the batch),
        and the input model's box around the last command; with ``coupling``, rows and box on the air-relative
        input [a_air, omega] (the box's a_min at the airspeed)."""
        hp = replace(self.params.hocbf, da_max_m_s2=float(e_bound[:, 0].max()),
                     dw_max_rad_s=float(e_bound[:, 1].max()))
        rows = shift_rows(self.rows(pos, spd, crs, sensed, obstacles, hp), d_state.d_hat)
        model = self.params.input_model
        if model is None:
            return rows
        if coupling is None:
            lo, hi = model.box(spd, d_state.last_u, dt_s)
            return replace(rows, box_lo=lo, box_hi=hi)
        lo, hi = model.box(coupling.airspeed_m_s, coupling.to_air(d_state.last_u), dt_s)
        return replace(coupling.rows(rows), box_lo=lo, box_hi=hi)

    def advance(self, state: AgentState, inbox: Inbox, t_s: float, dt_s: float) -> AgentState:
        """Step 4: the leader estimates moved from ``t_s`` to ``t_s + dt_s`` [s] with the inbox (the neighbours'
        messages heard at ``t_s``); nothing else changes."""
        return replace(state, estimate=observer_step(state.estimate, inbox, t_s, dt_s, self.params.observer))
