"""The arrays of one run (:class:`RunLog`): what both run loops record, tick by tick, and what is merged, summarised
and recorded afterwards.

T = number of ticks, N = UAVs.  States have T + 1 rows (row k is the state at t = k dt; the last is the end).
A log knows how far it was flown: ``ticks_done`` ticks, so state rows ``0 .. ticks_done`` and tick rows
``0 .. ticks_done - 1`` hold data.  ``states_missing`` says that not even state row 0 was recorded (a run whose
plant never reported, or that was interrupted before it did): nothing may be computed from such a log.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Protocol

import numpy as np

from controller.geometry import wrap_angle

#: One event of a run: (sim time [s], level, text); level is a Rerun TextLog level such as "INFO" or "WARN".
Event = tuple[float, str, str]

#: Extras (state rows, (T + 1, N)) of a plant with air (JSBSim): the wind each aircraft flew in at each state, the
#: steady wind plus the turbulence, as its air data measure it [m/s, towards north, east].  A controller that takes
#: the measured wind (``input_model.measured_wind``) took these.
WIND_EXTRAS = ("wind_north_m_s", "wind_east_m_s")
#: Per-tick (T, N) float arrays of the controller side.
TICK_FLOAT_FIELDS = ("a_cmd", "omega_cmd", "a_nom", "omega_nom", "slack", "disturbance_a", "disturbance_omega",
                     "obs_err_pos_m", "obs_err_speed_m_s", "obs_err_course_rad", "a_raw", "omega_raw", "d_hat_a",
                     "d_hat_omega", "e_bound_a", "e_bound_omega")
#: Per-tick (T,) arrays of the whole batch (summed when agent processes are merged).
BATCH_FIELDS = ("qp_time_s", "step_time_s")


class _Qp(Protocol):
    infeasible: np.ndarray
    active_rows: np.ndarray
    slack_max: np.ndarray


class _StepOutput(Protocol):  # controller.agent.StepOutput, by shape
    u: np.ndarray
    u_nom: np.ndarray
    u_raw: np.ndarray | None
    qp: _Qp
    qp_time_s: float
    nonfinite_input: np.ndarray
    d_hat: np.ndarray | None
    e_bound: np.ndarray | None


class _Estimate(Protocol):  # controller.observer.LeaderEstimate, by shape
    position_m: np.ndarray
    speed_m_s: np.ndarray
    course_rad: np.ndarray


@dataclass
class RunLog:
    """Arrays of one run.

    Shapes: ``time_s`` (T+1,), ``position_m`` (T+1, N, 2), ``speed_m_s`` / ``course_rad`` (T+1, N),
    ``leader`` (T+1, 6) (north, east, speed, course, a0, omega0), ``slot_m`` (T+1, N, 2); per tick (T, N):
    ``a_cmd`` / ``omega_cmd`` (sent), ``a_nom`` / ``omega_nom``, ``a_raw`` / ``omega_raw`` (what the method
    commanded before any actuator limit), ``infeasible``, ``active_rows``, ``slack``, ``disturbance_a`` /
    ``disturbance_omega`` (applied or measured; NaN where not measured), ``obs_err_pos_m``,
    ``obs_err_speed_m_s``, ``obs_err_course_rad``, ``nonfinite_input``, ``d_hat_a`` / ``d_hat_omega`` and
    ``e_bound_a`` / ``e_bound_omega`` (a disturbance observer's estimate and the error bound its rows assumed;
    zero for a method without one); per tick (T,): ``qp_time_s`` and
    ``step_time_s`` (wall time of the batched QP and of the whole controller step of all agents).

    ``extras``: plant arrays beyond these, by name, each (T+1, N) or (T, N) (JSBSim: ``altitude_m``,
    ``roll_rad``, ``airspeed_m_s``, ``throttle``, ``failsafe``, and :data:`WIND_EXTRAS`); ``events``: what
    happened, by sim time (failsafe, link regained, a process that died).
    """

    time_s: np.ndarray
    position_m: np.ndarray
    speed_m_s: np.ndarray
    course_rad: np.ndarray
    leader: np.ndarray
    slot_m: np.ndarray
    a_cmd: np.ndarray
    omega_cmd: np.ndarray
    a_nom: np.ndarray
    omega_nom: np.ndarray
    a_raw: np.ndarray
    omega_raw: np.ndarray
    infeasible: np.ndarray
    active_rows: np.ndarray
    slack: np.ndarray
    disturbance_a: np.ndarray
    disturbance_omega: np.ndarray
    obs_err_pos_m: np.ndarray
    obs_err_speed_m_s: np.ndarray
    obs_err_course_rad: np.ndarray
    nonfinite_input: np.ndarray
    d_hat_a: np.ndarray
    d_hat_omega: np.ndarray
    e_bound_a: np.ndarray
    e_bound_omega: np.ndarray
    qp_time_s: np.ndarray
    step_time_s: np.ndarray
    wall_time_s: float = 0.0
    ticks_done: int = 0
    states_missing: bool = False
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    events: list[Event] = field(default_factory=list)
    #: What is computed from the flown arrays once and read by several outputs (``sitl.metrics.safety_trace``).
    derived: dict[Any, Any] = field(default_factory=dict, repr=False, compare=False)

    @staticmethod
    def allocate(n_ticks: int, n_uav: int) -> RunLog:
        t1, n = n_ticks + 1, n_uav
        return RunLog(
            time_s=np.zeros(t1),
            position_m=np.zeros((t1, n, 2)),
            speed_m_s=np.zeros((t1, n)),
            course_rad=np.zeros((t1, n)),
            leader=np.zeros((t1, 6)),
            slot_m=np.zeros((t1, n, 2)),
            infeasible=np.zeros((n_ticks, n), dtype=bool),
            active_rows=np.zeros((n_ticks, n), dtype=int),
            nonfinite_input=np.zeros((n_ticks, n), dtype=bool),
            **{name: np.zeros((n_ticks, n)) for name in TICK_FLOAT_FIELDS},
            **{name: np.zeros(n_ticks) for name in BATCH_FIELDS},
        )

    @property
    def n_ticks(self) -> int:
        """Ticks this log has room for."""
        return int(self.time_s.shape[0]) - 1

    def arrays(self) -> dict[str, np.ndarray]:
        """The named arrays (not extras), by field name."""
        return {f.name: v for f in fields(self) if isinstance(v := getattr(self, f.name), np.ndarray)}

    def plottable_extras(self) -> list[str]:
        """Names of the extras that can be plotted (numeric or bool, first axis T + 1 or T, one or two axes)."""
        t1 = self.time_s.shape[0]
        return [name for name, v in self.extras.items() if v.ndim in (1, 2) and v.shape[0] in (t1, t1 - 1)
                and (np.issubdtype(v.dtype, np.number) or v.dtype == bool)]

    def record_state(self, k: int, position_m: np.ndarray, speed_m_s: np.ndarray, course_rad: np.ndarray,
                     cols: Any = slice(None)) -> None:
        """State row k of UAV columns ``cols``: positions (G, 2) [m], speeds (G,) [m/s], courses (G,) [rad]."""
        self.position_m[k, cols] = position_m
        self.speed_m_s[k, cols] = speed_m_s
        self.course_rad[k, cols] = course_rad

    def record_tick(self, k: int, out: _StepOutput, estimate: _Estimate, leader_row: np.ndarray,
                    step_time_s: float) -> None:
        """Tick k of the controller: the step's output, the errors of the estimate it started from against the
        leader's true state ``leader_row`` (6,), and the step's wall time [s]."""
        self.obs_err_pos_m[k] = np.hypot(*(estimate.position_m - leader_row[None, :2]).T)
        self.obs_err_speed_m_s[k] = np.abs(estimate.speed_m_s - leader_row[2])
        self.obs_err_course_rad[k] = np.abs(wrap_angle(estimate.course_rad - leader_row[3]))
        raw = out.u if out.u_raw is None else out.u_raw
        self.a_cmd[k], self.omega_cmd[k] = out.u[:, 0], out.u[:, 1]
        self.a_raw[k], self.omega_raw[k] = raw[:, 0], raw[:, 1]
        self.a_nom[k], self.omega_nom[k] = out.u_nom[:, 0], out.u_nom[:, 1]
        self.infeasible[k] = out.qp.infeasible
        self.active_rows[k] = out.qp.active_rows
        self.slack[k] = out.qp.slack_max
        self.qp_time_s[k] = out.qp_time_s
        self.nonfinite_input[k] = out.nonfinite_input
        if out.d_hat is not None and out.e_bound is not None:
            self.d_hat_a[k], self.d_hat_omega[k] = out.d_hat[:, 0], out.d_hat[:, 1]
            self.e_bound_a[k], self.e_bound_omega[k] = out.e_bound[:, 0], out.e_bound[:, 1]
        self.step_time_s[k] = step_time_s

    def truncated(self) -> RunLog:
        """The part actually flown: state rows 0..ticks_done, tick rows 0..ticks_done - 1."""
        k = self.ticks_done
        t1 = self.time_s.shape[0]

        def cut(v: np.ndarray) -> np.ndarray:
            return v[: k + 1] if v.shape[0] == t1 else v[:k]

        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out |= {name: cut(v) for name, v in self.arrays().items()}
        out["extras"] = {name: cut(v) for name, v in self.extras.items()}
        out["events"] = list(self.events)
        out["derived"] = {}
        return RunLog(**out)
