"""Per-agent disturbance observer of the tracking residual, its error bound, and the inner-loop input model.

Method ``dob_hocbf`` (beyond the paper; after E. Das and R. M. Murray, CDC 2022, and A. Alan, T. G. Molnar,
E. Das, A. D. Ames, G. Orosz, IEEE L-CSS 2023).  One agent's plant answers a command u = [a, omega] held over a
control tick [t_k, t_k+1] with

    v'      = a     + d_a          (v ground speed [m/s], d_a [m/s^2])
    theta'  = omega + d_w          (theta course [rad], d_w [rad/s])

where d = [d_a, d_w] is the residual the inner loop leaves (lag, gusts).  Over a tick the agent measures it from
its own telemetry: m_k = [(v_k+1 - v_k) / dt - a_k, wrap(theta_k+1 - theta_k) / dt - omega_k], known at t_k+1.

Estimate (first order, one tick old), per channel with gain lam = dt / max(tau, dt) in (0, 1]:

    d_hat_k+1 = d_hat_k + lam (m_k - d_hat_k),      d_hat_0 = 0.

Error bound.  With e_k = d_k - d_hat_k (d_k the residual of tick k, the one the rows of tick k must cover):

    e_k+1 = (d_k+1 - d_k) + (1 - lam) e_k.

If the residual changes by at most R dt per tick (R [m/s^3, rad/s^2], a measured bound on its rate), then
|e_k| <= ebar_k with

    ebar_k = R dt / lam + (1 - lam)^k max(0, ebar_0 - R dt / lam),

ebar_0 the bound of |d| itself (before any measurement the estimate is zero).  ``ebar_k`` is what the rows of
tick k assume in place of the paper's da_max, dw_max.  Steps of the command make the residual jump (the aircraft
lags the new command), so R only bounds the residual's rate while the command is rate limited: the QP box of
this method carries |u_k - u_k-1| <= r dt (``InputModel``), and R is measured with that limit in place.

Rows.  With d = d_hat + e, |e| <= ebar componentwise, the paper's worst case over the disturbance box becomes a
worst case over the error box: E (u + d_hat) <= c(ebar), i.e. E u <= c(ebar) - E d_hat, with c built by the
same row builder (``controller.hocbf``) from ebar.  The QP is min |u - u_ref|^2 with u_ref = u_nom - d_slow,
d_slow a slower estimate (time constant ``nominal_tau_s``, 0 = none) that the nominal command compensates
(only the slow part: compensating the fast estimate closes a lightly damped loop with the inner loop's lag).

Input model (the inner loop as the outer loop sees it): the reachable acceleration depends on speed.  Idle
deceleration is small at low speed, so the box of a is [a_min(v), a_max] with a_min(v) < 0 interpolated
(clamped) from an identified table, and omega in [-omega_max, omega_max]; both intersected with the rate-limit
box around the previous command.

Air-relative input (``InputModel.air_relative``).  The aircraft's authority is through the air, the rows' a is
the ground speed's rate.  In a steady wind W, with W_par and W_perp its components along the course and across
it (to the right), the ground velocity v e(theta) is the air vector plus W, and

    a = k a_air + c omega,    k = V_air / (v - W_par),    c = v W_perp / (v - W_par),
    V_air = sqrt((v - W_par)^2 + W_perp^2)

(a_air the airspeed's rate): a turn into the wind slows the ground speed at a held airspeed, a turn downwind
speeds it up.  The QP then solves for u_air = [a_air, omega] with u = T u_air, T = [[k, c], [0, 1]]: each row
E u <= c becomes (E T) u_air <= c, the box is on a_air (a_min at the airspeed), and the command sent is T u_air.
The rows are the same conditions on the same u, so their proof is unchanged; what changes is that the box is
what the aircraft can do in the turn, where a box on a itself asks a turn into the wind for ground-speed rates
beyond reach (``docs/aircraft-scale.md``).  The speed row then involves omega: the projection keeps it hard, the
relaxation keeps it by a heavy penalty (``controller.qp.SPEED_SLACK_WEIGHT``).  W is the steady wind of the
plant's configuration, the one its autopilot flies with, or (``InputModel.measured_wind``) the wind each agent's
air data measures at the tick, gusts included, capped in magnitude.

Shapes: N agents; commands and residuals (N, 2) = [a, omega]; speeds and courses (N,).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from controller.config import ConfigError, check_fields, check_finite
from controller.geometry import wrap_angle
from controller.hocbf import INACTIVE_RHS
from controller.qp import QpRows

#: The air-relative speed along the course, v - W_par [m/s], is taken as at least this (an aircraft that the
#: wind carries backwards along its course is outside the model; the clamp keeps k and c finite).
MIN_AIR_ALONG_M_S = 1.0


@dataclass(frozen=True)
class DobParams:
    """Observer time constants [s] (<= dt: the last measurement), the residual-rate bounds R [m/s^3, rad/s^2]
    the error bound is derived from, the bound of the residual itself before any measurement [m/s^2, rad/s], and
    the time constant of the slow estimate the nominal command compensates [s] (0 = none)."""

    tau_a_s: float
    tau_w_s: float
    rate_a_m_s3: float
    rate_w_rad_s2: float
    initial_a_m_s2: float
    initial_w_rad_s: float
    nominal_tau_s: float = 0.0

    def __post_init__(self) -> None:
        check_fields(self, ("tau_a_s", "tau_w_s", "rate_a_m_s3", "rate_w_rad_s2", "initial_a_m_s2",
                            "initial_w_rad_s", "nominal_tau_s"), zero_ok=True)

    def gains(self, dt_s: float) -> np.ndarray:
        """lam (2,) of the fast estimate for a control period ``dt_s`` [s]."""
        return np.array([dt_s / max(self.tau_a_s, dt_s), dt_s / max(self.tau_w_s, dt_s)])

    def steady_bound(self, dt_s: float) -> np.ndarray:
        """R dt / lam (2,): the error bound once the start-up has decayed, [m/s^2, rad/s]."""
        return np.array([self.rate_a_m_s3, self.rate_w_rad_s2]) * dt_s / self.gains(dt_s)

    def bound(self, n_measured: np.ndarray, dt_s: float) -> np.ndarray:
        """ebar (N, 2) after ``n_measured`` (N,) measurements."""
        lam, steady = self.gains(dt_s), self.steady_bound(dt_s)
        start = np.maximum(np.array([self.initial_a_m_s2, self.initial_w_rad_s]) - steady, 0.0)
        return steady + (1.0 - lam) ** np.asarray(n_measured, dtype=float)[:, None] * start


@dataclass(frozen=True)
class InputModel:
    """Reachable inputs: a in [a_min(v), a_max] with a_min(v) < 0 from the table (``a_min_speed_m_s``
    increasing, clamped outside), omega in [-omega_max, omega_max], and the command rate limits (0 = none)."""

    a_max_m_s2: float
    omega_max_rad_s: float
    a_min_speed_m_s: tuple[float, ...]
    a_min_m_s2: tuple[float, ...]
    a_rate_m_s3: float = 0.0
    omega_rate_rad_s2: float = 0.0
    #: The steady wind the inner loop flies in, towards north and east [m/s] (the autopilot's estimate).
    wind_ned_m_s: tuple[float, float] = (0.0, 0.0)
    #: True: the box is on the air-relative acceleration and the rows see the turn's share of the ground
    #: speed's rate in that wind (:meth:`coupling`, module docstring); False: the box is on a itself.
    air_relative: bool = False
    #: True (with ``air_relative``): the coupling takes the wind each agent measures every tick (its air data,
    #: ``controller.agent.Measurement.wind_ned_m_s``) in place of ``wind_ned_m_s`` (:meth:`agent_wind`).
    measured_wind: bool = False
    #: The largest wind [m/s] the coupling takes from a measurement (a larger one is scaled down to it); the
    #: plant's command limit is sized on it (:meth:`ground_accel_limit`).
    wind_max_m_s: float = 0.0

    def __post_init__(self) -> None:
        check_finite("a_max_m_s2", self.a_max_m_s2)
        if len(self.wind_ned_m_s) != 2 or not np.all(np.isfinite(self.wind_ned_m_s)):
            raise ConfigError(f"wind_ned_m_s must be two finite numbers [m/s], got {list(self.wind_ned_m_s)}")
        check_finite("omega_max_rad_s", self.omega_max_rad_s)
        check_finite("a_rate_m_s3", self.a_rate_m_s3, zero_ok=True)
        check_finite("omega_rate_rad_s2", self.omega_rate_rad_s2, zero_ok=True)
        if self.measured_wind:
            steady = float(np.hypot(*self.wind_ned_m_s))
            if not self.air_relative:
                raise ConfigError("measured_wind needs air_relative = true (the wind enters through the coupling)")
            if not (np.isfinite(self.wind_max_m_s) and self.wind_max_m_s > 0 and self.wind_max_m_s >= steady):
                raise ConfigError(f"wind_max_m_s must be a finite number > 0 and at least the steady wind "
                                  f"{steady:.2f} m/s, got {self.wind_max_m_s}")
        if len(self.a_min_speed_m_s) != len(self.a_min_m_s2) or not self.a_min_m_s2:
            raise ConfigError(f"a_min_m_s2 needs one value per a_min_speed_m_s entry "
                              f"({len(self.a_min_speed_m_s)}), got {len(self.a_min_m_s2)}")
        if np.any(np.diff(self.a_min_speed_m_s) <= 0):
            raise ConfigError(f"a_min_speed_m_s must be increasing, got {list(self.a_min_speed_m_s)}")
        for k, a in enumerate(self.a_min_m_s2):
            if not (np.isfinite(a) and -self.a_max_m_s2 <= a < 0.0):
                raise ConfigError(f"a_min_m_s2[{k}] must be in [-a_max_m_s2, 0) = [{-self.a_max_m_s2}, 0), "
                                  f"got {a}")

    def a_min(self, speed_m_s: np.ndarray) -> np.ndarray:
        """a_min(v) (N,) [m/s^2], clamped linear interpolation."""
        return np.interp(speed_m_s, self.a_min_speed_m_s, self.a_min_m_s2)

    def box(self, speed_m_s: np.ndarray, u_prev: np.ndarray | None, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper input bounds (N, 2) for speeds (N,) and the previous commands (N, 2) (None, or NaN
        in a row: no rate limit yet).  The previous command is clipped into the reachable box first, so the two
        boxes always meet and the result is never empty."""
        n = speed_m_s.shape[0]
        lo = np.stack([self.a_min(speed_m_s), np.full(n, -self.omega_max_rad_s)], axis=1)
        hi = np.broadcast_to(np.array([self.a_max_m_s2, self.omega_max_rad_s]), (n, 2)).copy()
        if u_prev is None:
            return lo, hi
        step = np.array([self.a_rate_m_s3, self.omega_rate_rad_s2]) * dt_s
        limited = (step > 0) & np.isfinite(u_prev)
        prev = np.clip(np.where(limited, u_prev, 0.0), lo, hi)
        lo = np.where(limited, np.maximum(lo, prev - step), lo)
        hi = np.where(limited, np.minimum(hi, prev + step), hi)
        return lo, hi

    def ground_accel_limit(self, v_min_m_s: float) -> float:
        """A bound [m/s^2] of the |a| a command of this box can ask of the ground speed, on every course, at
        ``v_min_m_s`` and at speeds somewhat below it (a_max unless ``air_relative``): k a_max + |c| omega_max with
        k and c each taken at |W_par| = |W_perp| = |W|, which no course reaches at once."""
        if not self.air_relative:
            return self.a_max_m_s2
        wind = self.wind_max_m_s if self.measured_wind else float(np.hypot(*self.wind_ned_m_s))
        along = max(v_min_m_s - wind, MIN_AIR_ALONG_M_S)
        return float(np.hypot(along, wind) / along * self.a_max_m_s2
                     + v_min_m_s * wind / along * self.omega_max_rad_s)

    def agent_wind(self, measured_ned_m_s: np.ndarray | None) -> np.ndarray | None:
        """The wind (N, 2) [m/s, towards north and east] each agent's coupling takes, from the measured winds
        (N, 2): None (the steady wind for every agent) unless ``measured_wind``; a measurement above
        ``wind_max_m_s`` scaled down to it, the steady wind where a measurement is missing or not finite."""
        if not self.measured_wind or measured_ned_m_s is None:
            return None
        w = np.asarray(measured_ned_m_s, dtype=float)
        w = np.where(np.all(np.isfinite(w), axis=1)[:, None], w, np.asarray(self.wind_ned_m_s))
        magnitude = np.hypot(w[:, 0], w[:, 1])
        over = magnitude > self.wind_max_m_s
        return np.where(over[:, None], w * (self.wind_max_m_s / np.where(over, magnitude, 1.0))[:, None], w)

    def coupling(self, speed_m_s: np.ndarray, course_rad: np.ndarray,
                 wind_ned_m_s: np.ndarray | None = None) -> AirCoupling:
        """How ground acceleration, air-relative acceleration and course rate are tied in the wind, for ground
        speeds and courses (N,) (module docstring): the steady wind, or one per agent (N, 2) from
        :meth:`agent_wind`."""
        wn, we = self.wind_ned_m_s if wind_ned_m_s is None else (wind_ned_m_s[:, 0], wind_ned_m_s[:, 1])
        cos_c, sin_c = np.cos(course_rad), np.sin(course_rad)
        w_along = wn * cos_c + we * sin_c
        w_across = -wn * sin_c + we * cos_c
        along = np.maximum(speed_m_s - w_along, MIN_AIR_ALONG_M_S)
        airspeed = np.hypot(along, w_across)
        return AirCoupling(airspeed / along, speed_m_s * w_across / along, airspeed)


@dataclass(frozen=True)
class AirCoupling:
    """a = k a_air + c omega per agent: ``k`` (N,) [-], ``c`` (N,) [m/s] and the airspeed (N,) [m/s] of the
    steady-wind model (module docstring); u = T u_air with T = [[k, c], [0, 1]]."""

    k: np.ndarray
    c: np.ndarray
    airspeed_m_s: np.ndarray

    def to_air(self, u: np.ndarray) -> np.ndarray:
        """Commands [a, omega] (N, 2) as [a_air, omega]."""
        return np.stack([(u[:, 0] - self.c * u[:, 1]) / self.k, u[:, 1]], axis=1)

    def to_ground(self, u_air: np.ndarray) -> np.ndarray:
        """Commands [a_air, omega] (N, 2) as [a, omega]."""
        return np.stack([self.k * u_air[:, 0] + self.c * u_air[:, 1], u_air[:, 1]], axis=1)

    def rows(self, rows: QpRows) -> QpRows:
        """Rows E u <= c on u = [a, omega] as (E T) u_air <= c."""
        def sheared(e: np.ndarray, k: np.ndarray, c: np.ndarray) -> np.ndarray:
            return np.stack([e[..., 0] * k, e[..., 1] + e[..., 0] * c], axis=-1)

        return dataclasses.replace(rows, collision_e=sheared(rows.collision_e, self.k[:, None], self.c[:, None]),
                                   speed_e=sheared(rows.speed_e, self.k, self.c))


@dataclass(frozen=True)
class DobState:
    """Observer memory of N agents: fast and slow estimates (N, 2), the last speed, course (N,) and command
    (N, 2) (NaN before the first command), and how many residuals each agent has measured (N,)."""

    d_hat: np.ndarray
    d_slow: np.ndarray
    last_speed_m_s: np.ndarray
    last_course_rad: np.ndarray
    last_u: np.ndarray
    n_measured: np.ndarray

    @staticmethod
    def start(n: int) -> DobState:
        nan = np.full(n, np.nan)
        return DobState(np.zeros((n, 2)), np.zeros((n, 2)), nan, nan.copy(), np.full((n, 2), np.nan),
                        np.zeros(n, dtype=int))


def measured_residual(state: DobState, speed_m_s: np.ndarray, course_rad: np.ndarray, dt_s: float) -> np.ndarray:
    """m (N, 2) of the tick that just ended (NaN where no command was sent before or a value is not finite)."""
    m = np.stack([(speed_m_s - state.last_speed_m_s) / dt_s - state.last_u[:, 0],
                  wrap_angle(course_rad - state.last_course_rad) / dt_s - state.last_u[:, 1]], axis=1)
    return np.where(np.isfinite(m), m, np.nan)


def observe(state: DobState, params: DobParams, speed_m_s: np.ndarray, course_rad: np.ndarray,
            dt_s: float) -> DobState:
    """The estimates updated with the residual of the tick that just ended (no change where none is known)."""
    m = measured_residual(state, speed_m_s, course_rad, dt_s)
    ok = np.isfinite(m)
    lam = params.gains(dt_s)
    slow = dt_s / max(params.nominal_tau_s, dt_s) if params.nominal_tau_s > 0 else 0.0
    d_hat = np.where(ok, state.d_hat + lam * (np.where(ok, m, 0.0) - state.d_hat), state.d_hat)
    d_slow = np.where(ok, state.d_slow + slow * (np.where(ok, m, 0.0) - state.d_slow), state.d_slow)
    counted = np.all(ok, axis=1)
    return DobState(d_hat, d_slow, state.last_speed_m_s, state.last_course_rad, state.last_u,
                    state.n_measured + counted)


def remember(state: DobState, speed_m_s: np.ndarray, course_rad: np.ndarray, u: np.ndarray) -> DobState:
    """The state with this tick's speed, course and sent command kept for the next measurement."""
    return DobState(state.d_hat, state.d_slow, np.asarray(speed_m_s, dtype=float).copy(),
                    np.asarray(course_rad, dtype=float).copy(), np.asarray(u, dtype=float).copy(),
                    state.n_measured)


def shift_rows(rows: QpRows, d_hat: np.ndarray) -> QpRows:
    """Rows E (u + d_hat) <= c as E u <= c - E d_hat (collision and speed rows; empty slots stay empty)."""
    live = rows.collision_c < INACTIVE_RHS
    shift = np.einsum("nkd,nd->nk", rows.collision_e, d_hat)
    return dataclasses.replace(rows, collision_c=np.where(live, rows.collision_c - shift, rows.collision_c),
                               speed_c=rows.speed_c - np.sum(rows.speed_e * d_hat, axis=1))
