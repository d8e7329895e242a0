"""The conservative rule for neighbour data that arrives late or not at all (swarm-link delay and loss).

A neighbour's last message was made at time t_j; the agent uses it at time t, age tau = t - t_j [s].

1. Rows (collision avoidance): stale neighbour states are never dropped, since ignoring a nearby UAV is not
   conservative.  The last reported state (p, v, theta) is predicted forward at constant velocity,

       p_hat = p + v [cos theta, sin theta] tau,

   and the pair row's safety distance is inflated by the worst-case error of that prediction,

       e(tau) = min((v_max + v) tau, 0.5 A_max tau^2),
       A_max = sqrt((a_max + da_max)^2 + (v_max (omega_max + dw_max))^2),

   the first term because neither UAV position can have moved farther than its speed allows, the second
   because |p''| <= A_max for a unicycle whose inputs and disturbances are bounded.  A neighbour is sensed if
   its inflated circle may reach inside the sensing radius: |p_hat - p_i| - e < R.
2. Consensus (observer): a message older than ``max_age_s`` is dropped from the sums (weight 0); a follower
   left with no fresh message dead-reckons its estimate with its own rate estimates (``controller.observer``).

The row still uses the neighbour's last reported speed and course in its h' terms; their error is not in the
bound (it is second order in tau for the bearing rate).  A fresh report (tau = 0) gives the ideal rows exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.config import check_fields
from controller.neighbours import GRID_MIN_UAVS, SensedUavs, sense_uavs


@dataclass(frozen=True)
class StalenessParams:
    """Bounds of any UAV's motion used by the rule: speed [m/s], acceleration and course-rate commands
    [m/s^2, rad/s], and the disturbance bounds [m/s^2, rad/s] the controller assumes."""

    v_max_m_s: float
    a_max_m_s2: float
    omega_max_rad_s: float
    da_max_m_s2: float = 0.0
    dw_max_rad_s: float = 0.0

    def __post_init__(self) -> None:
        check_fields(self, ("v_max_m_s", "a_max_m_s2", "omega_max_rad_s", "da_max_m_s2", "dw_max_rad_s"), zero_ok=True)

    @property
    def accel_max_m_s2(self) -> float:
        """A_max: the largest |p''| of a UAV [m/s^2]."""
        return math.hypot(self.a_max_m_s2 + self.da_max_m_s2,
                          self.v_max_m_s * (self.omega_max_rad_s + self.dw_max_rad_s))


def prediction_error_bound(age_s: np.ndarray, speed_m_s: np.ndarray, p: StalenessParams) -> np.ndarray:
    """e(tau) [m], same shape as ``age_s``: the worst-case distance between a UAV's true position and its
    constant-velocity prediction from a report ``age_s`` old at speed ``speed_m_s``; 0 for age <= 0."""
    tau = np.maximum(np.asarray(age_s, dtype=float), 0.0)
    by_speed = (p.v_max_m_s + np.abs(speed_m_s)) * tau
    by_accel = 0.5 * p.accel_max_m_s2 * tau * tau
    return np.minimum(by_speed, by_accel)


def predict_states(position_m: np.ndarray, speed_m_s: np.ndarray, course_rad: np.ndarray,
                   age_s: np.ndarray, p: StalenessParams) -> tuple[np.ndarray, np.ndarray]:
    """Constant-velocity prediction of reports ``age_s`` old: positions (..., 2) and the error bound (...)."""
    tau = np.maximum(np.asarray(age_s, dtype=float), 0.0)
    pos = np.empty(np.shape(position_m))
    pos[..., 0] = position_m[..., 0] + speed_m_s * np.cos(course_rad) * tau
    pos[..., 1] = position_m[..., 1] + speed_m_s * np.sin(course_rad) * tau
    return pos, prediction_error_bound(tau, speed_m_s, p)


def sense_stale(own: int, position_m: np.ndarray, speed_m_s: np.ndarray, course_rad: np.ndarray,
                age_s: np.ndarray, radius_m: float, p: StalenessParams) -> SensedUavs:
    """What agent ``own`` (0-based) senses from the last reports of all N UAVs (its own exact, age 0).

    ``position_m`` (N, 2), ``speed_m_s``, ``course_rad``, ``age_s`` (N,): each report's age [s] (0 for the
    agent's own state); a non-finite report is never sensed.  Returns one agent's row (1, K) with positions
    predicted and ``margin_m`` the inflation e of the rule (module docstring)."""
    pos, err = predict_states(position_m, speed_m_s, course_rad, age_s, p)
    err = np.where((np.arange(err.shape[0]) == own) | ~np.isfinite(err), 0.0, err)  # a non-finite report: unsensed
    # sense by the inflated circle: widen the radius by the largest inflation, then keep those that may reach
    full = sense_uavs(pos, speed_m_s, course_rad, radius_m + float(np.max(err, initial=0.0)))
    row = {name: getattr(full, name)[own:own + 1] for name in ("position_m", "speed_m_s", "course_rad", "ids")}
    ids = row["ids"]
    margin = np.where(ids >= 0, err[np.maximum(ids, 0)], 0.0)
    d = row["position_m"] - pos[own][None, None, :]
    valid = full.valid[own:own + 1] & (np.hypot(d[..., 0], d[..., 1]) - margin < radius_m)
    return SensedUavs(row["position_m"], row["speed_m_s"], row["course_rad"], valid, np.where(valid, ids, -1),
                      margin_m=np.where(valid, margin, 0.0))


def stack_sensed(rows: list[SensedUavs], width: int | None = None) -> SensedUavs:
    """One (N, K) SensedUavs from N one-agent rows of different widths (empty slots invalid); K is ``width``
    (at least the widest row) or, without it, the widest row."""
    n = len(rows)
    k = max(1, max((r.valid.shape[1] for r in rows), default=1), width or 0)
    pos = np.zeros((n, k, 2))
    spd, crs, margin = np.zeros((n, k)), np.zeros((n, k)), np.zeros((n, k))
    valid = np.zeros((n, k), dtype=bool)
    ids = np.full((n, k), -1, dtype=int)
    for i, r in enumerate(rows):
        w = r.valid.shape[1]
        pos[i, :w], spd[i, :w], crs[i, :w] = r.position_m[0], r.speed_m_s[0], r.course_rad[0]
        valid[i, :w], ids[i, :w] = r.valid[0], r.ids[0]
        if r.margin_m is not None:
            margin[i, :w] = r.margin_m[0]
    return SensedUavs(pos, spd, crs, valid, ids, margin_m=margin)



def senses_in_batch(n: int) -> bool:
    """Whether a swarm of ``n`` UAVs is sensed with :func:`sense_stale_batch` (the all-pairs branch of
    ``sense_uavs``, from 2 UAVs up to ``GRID_MIN_UAVS``); otherwise agent by agent with :func:`sense_stale`."""
    return 1 < n < GRID_MIN_UAVS


def sense_stale_batch(views: np.ndarray, predicted_m: np.ndarray, error_m: np.ndarray, own: np.ndarray,
                      radius_m: float) -> SensedUavs:
    """:func:`sense_stale` (small swarms: the all-pairs branch of ``sense_uavs``) for G agents at once, each on
    its own view: the same elementwise arithmetic, the same stable order and the same width per agent (the most
    UAVs any UAV of that view has within the widened radius), zero-padded to n - 1 slots.

    ``views`` (G, n, 4): north, east, speed, course of the last report of every UAV (NaN: none), agent g's own
    state exact in row ``own[g]`` (0-based); ``predicted_m`` (G, n, 2) and ``error_m`` (G, n) [m]: the reports
    predicted forward and their error bounds (:func:`predict_states`; a non-finite bound counts as 0, its report is
    never sensed).  Own rows of these two are ignored: an own state is not predicted.  Returns (G, n - 1) slots
    with ``margin_m``.
    """
    g, n = views.shape[0], views.shape[1]
    agents = np.arange(g)
    pos, err = predicted_m.copy(), np.where(np.isfinite(error_m), error_m, 0.0)
    pos[agents, own] = views[agents, own, :2]
    err[agents, own] = 0.0
    radius = radius_m + np.max(err, axis=1)  # (G,): sensing by the inflated circles
    d = pos[:, :, None, :] - pos[:, None, :, :]
    dist = np.hypot(d[..., 0], d[..., 1])  # (G, n, n)
    dist[:, np.arange(n), np.arange(n)] = np.inf
    dist = np.where(np.isfinite(dist), dist, np.inf)
    width = np.max(np.sum(dist < radius[:, None, None], axis=2), axis=1)  # (G,)
    own_dist = dist[agents, own]  # (G, n): each agent's own row
    order = np.argsort(own_dist, axis=1, kind="stable")
    kk = max(n - 1, 1)
    ids = order[:, :kk]  # (G, kk); slots from each agent's width on are padding
    used = np.arange(kk)[None, :] < width[:, None]
    rows_g = agents[:, None]
    margin = err[rows_g, ids]
    picked_pos = np.where(used[:, :, None], pos[rows_g, ids], 0.0)
    picked = np.where(used[:, :, None], views[rows_g, ids, 2:], 0.0)
    gap = picked_pos - pos[agents, own][:, None, :]
    valid = used & (own_dist[rows_g, ids] < radius[:, None]) & (np.hypot(gap[..., 0], gap[..., 1]) - margin
                                                                 < radius_m)
    return SensedUavs(picked_pos, picked[:, :, 0].copy(), picked[:, :, 1].copy(), valid,
                      np.where(valid, ids, -1), margin_m=np.where(valid, margin, 0.0))
