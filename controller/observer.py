"""Distributed finite-time observer of the virtual leader (the paper's section 4.1, DESIGN section 3).

Each follower i keeps an estimate of the leader's position X_i [m] (2,), speed v0_i [m/s], acceleration
a0_i [m/s^2], course th0_i [rad] and course rate w0_i [rad/s].  The paper writes the position part for the
formation error e_i = p_0 - p_i - d_i; with X_i = hat e_i + p_i + d_i its equation

    hat e_i' = hat v0 [cos, sin](hat th0) - v_i [cos, sin](theta_i)
               - alpha sgn( sum_j a_ij [(hat e_i - hat e_j) + (p_i - p_j) + (d_i - d_j)] )

is exactly X_i' = hat v0 [cos, sin](hat th0) - alpha sgn( sum_j a_ij (X_i - X_j) ), with X_0 = p_0 for the
leader.  Speed and course use super-twisting consensus:

    s_v = sum_j a_ij (v0_i - v0_j),  v0_i' = -b_v1 |s_v|^(1/2) sgn(s_v) + a0_i,  a0_i' = -b_v2 sgn(s_v)
    s_t = sum_j a_ij wrap(th0_i - th0_j),  th0_i' = -b_t1 |s_t|^(1/2) sgn(s_t) + w0_i,  w0_i' = -b_t2 sgn(s_t)

Discretisation: explicit Euler at ``substep_s``; the discontinuous sgn terms (the alpha term and the b_2 terms)
may be replaced by the boundary layer sat(s / layer) (layer 0 gives the raw sign).  Neighbour messages carry
the time they were made; between messages a neighbour's values are predicted forward with its own rate
estimates (second order in position), which removes the bias a delayed message would otherwise cause.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from controller.config import ConfigError, check_fields
from controller.geometry import wrap_angle
from controller.graph import CommGraph

#: Message ages below this [s] are round-off of "made now" (stamps are sums of ticks): treated as 0.
STAMP_TOL_S = 1e-9


@dataclass(frozen=True)
class ObserverParams:
    """Gains of the observer; ``layer_*`` are the super-twisting channels' boundary-layer widths (0 = raw sign) in
    the units of the sum.  The position channel has none: its sign term is solved implicitly (see observer_step)."""

    alpha_m_s: float = 2.0
    b_v1: float = 1.5
    b_v2: float = 1.1
    b_theta1: float = 1.5
    b_theta2: float = 1.1
    layer_v_m_s: float = 0.05
    layer_theta_rad: float = 0.05
    substep_s: float = 0.01
    #: A message older than this [s] is dropped from the consensus (``controller.staleness``); inf keeps all.
    max_age_s: float = float("inf")
    #: Super-twisting gains of follower i scale by g = 1 / (1 + age_i / gain_age_s), b_1 by g and b_2 by g^2
    #: (the same channel on a slower time scale), age_i [s] the weighted mean age of its messages: stale data
    #: gets a lower gain, which keeps the consensus from a delay-driven limit cycle.  inf: no scaling.
    gain_age_s: float = float("inf")

    def __post_init__(self) -> None:
        for name in ("max_age_s", "gain_age_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        check_fields(self, ("alpha_m_s", "b_v1", "b_v2", "b_theta1", "b_theta2", "substep_s"))
        check_fields(self, ("layer_v_m_s", "layer_theta_rad"), zero_ok=True)


@dataclass(frozen=True)
class LeaderEstimate:
    """Estimates of the leader by M nodes (followers' observers, or the leader's exact state).

    ``position_m`` (M, 2); ``speed_m_s``, ``accel_m_s2``, ``course_rad``, ``course_rate_rad_s``,
    ``stamp_s`` (M,); ``stamp_s`` is the time at which the values hold.
    """

    position_m: np.ndarray
    speed_m_s: np.ndarray
    accel_m_s2: np.ndarray
    course_rad: np.ndarray
    course_rate_rad_s: np.ndarray
    stamp_s: np.ndarray

    @property
    def n(self) -> int:
        return int(self.speed_m_s.shape[0])

    def take(self, index: np.ndarray) -> LeaderEstimate:
        """Rows picked by an integer index array of any shape (result fields get that shape)."""
        return LeaderEstimate(
            self.position_m[index],
            self.speed_m_s[index],
            self.accel_m_s2[index],
            self.course_rad[index],
            self.course_rate_rad_s[index],
            self.stamp_s[index],
        )

    @staticmethod
    def concat(parts: list[LeaderEstimate]) -> LeaderEstimate:
        return LeaderEstimate(
            np.concatenate([p.position_m for p in parts]),
            np.concatenate([p.speed_m_s for p in parts]),
            np.concatenate([p.accel_m_s2 for p in parts]),
            np.concatenate([p.course_rad for p in parts]),
            np.concatenate([p.course_rate_rad_s for p in parts]),
            np.concatenate([p.stamp_s for p in parts]),
        )


@dataclass(frozen=True)
class Inbox:
    """What N followers heard: K message slots each.  ``weight`` (N, K) holds a_ij (0 = empty slot) and
    ``msgs`` fields have shape (N, K[, 2])."""

    weight: np.ndarray
    msgs: LeaderEstimate


class InboxRouter:
    """Routes messages along a graph: built once, then ``route`` gives every follower its inbox."""

    def __init__(self, graph: CommGraph) -> None:
        n = graph.n
        lists = [[*graph.neighbours(i).tolist(), *([n] if graph.leader_gain[i] > 0 else [])] for i in range(n)]
        weights = [[*graph.neighbour_weights(i).tolist(), *([graph.leader_gain[i]] if graph.leader_gain[i] > 0 else [])]
                   for i in range(n)]
        k = max(1, max(len(lst) for lst in lists))
        self.index = np.full((n, k), n, dtype=int)  # index n is the leader
        self.weight = np.zeros((n, k))
        for i, (lst, w) in enumerate(zip(lists, weights, strict=True)):
            self.index[i, : len(lst)] = lst
            self.weight[i, : len(lst)] = w

    def route(self, followers: LeaderEstimate, leader: LeaderEstimate) -> Inbox:
        """Inbox of every follower from all followers' latest messages (N rows) and the leader's (1 row)."""
        pool = LeaderEstimate.concat([followers, leader])
        return Inbox(weight=self.weight, msgs=pool.take(self.index))


def initial_estimate(position_m: np.ndarray, speed_m_s: np.ndarray, course_rad: np.ndarray,
                     offset_d_m: np.ndarray, time_s: float) -> LeaderEstimate:
    """Start with zero formation-error estimate (X = p + d), the own speed and course, zero rates."""
    n = speed_m_s.shape[0]
    return LeaderEstimate(
        position_m + offset_d_m,
        speed_m_s.astype(float).copy(),
        np.zeros(n),
        course_rad.astype(float).copy(),
        np.zeros(n),
        np.full(n, float(time_s)),
    )


@functools.lru_cache(maxsize=32)
def _channel_gains(p: ObserverParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Gains of the (speed, course) super-twisting channels as columns (2, 1): b1, b2, layer, layer or 1, and the
    square root of that.

    Inside the boundary layer |s| < layer the root term |s|^(1/2) sgn(s) becomes the line s / layer^(1/2),
    which meets the root at the layer's edge, and sgn(s) becomes s / layer; a layer of 0 keeps the raw terms.
    """
    layer = np.array([[p.layer_v_m_s], [p.layer_theta_rad]])
    safe_layer = np.where(layer > 0, layer, 1.0)
    return (np.array([[p.b_v1], [p.b_theta1]]), np.array([[p.b_v2], [p.b_theta2]]), layer, safe_layer,
            np.sqrt(safe_layer))


def _predict_position(msgs: LeaderEstimate, t_s: np.ndarray) -> np.ndarray:
    """Messages' positions carried forward to times t_s (S,) at their speed and course rates: (2, S, N, K),
    north then east first, so that each component is contiguous for the weighted sums over K."""
    tau = t_s[:, None, None] - msgs.stamp_s[None]
    v_mid = msgs.speed_m_s + 0.5 * msgs.accel_m_s2 * tau
    th_mid = msgs.course_rad + 0.5 * msgs.course_rate_rad_s * tau
    step = v_mid * tau
    pos = np.empty((2, *tau.shape))
    np.add(msgs.position_m[..., 0], step * np.cos(th_mid), out=pos[0])
    np.add(msgs.position_m[..., 1], step * np.sin(th_mid), out=pos[1])
    return pos


def _weighted_sum(w: np.ndarray, values: np.ndarray) -> np.ndarray:
    """sum_k w[n, k] values[..., n, k] for weights (N, K) and values (..., N, K): (..., N).

    Summed term by term in k, in index order; the trajectories' bits depend on that order (``einsum`` over a
    contiguous K axis pairs the terms otherwise).  Like einsum's, the sum starts from +0.0 (so a sum of -0.0
    terms is +0.0) and is 0 for K = 0."""
    if w.shape[1] == 0:
        return np.zeros(values.shape[:-1])
    out = w[:, 0] * values[..., 0]
    out += 0.0
    for k in range(1, w.shape[1]):
        out += w[:, k] * values[..., k]
    return out


def _predict_speed_course(msgs: LeaderEstimate, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Messages' speed and course carried forward to times t_s (S,): (S, N, K) each."""
    tau = t_s[:, None, None] - msgs.stamp_s[None]
    return msgs.speed_m_s + msgs.accel_m_s2 * tau, msgs.course_rad + msgs.course_rate_rad_s * tau


def observer_step(est: LeaderEstimate, inbox: Inbox, t_s: float, dt_s: float,
                  params: ObserverParams) -> LeaderEstimate:
    """Advance N followers' estimates from t_s to t_s + dt_s (explicit Euler at ``params.substep_s``).

    A message with a non-finite field, or older than ``params.max_age_s`` at t_s, is not heard; a follower
    whose inbox is then empty (all weights 0) dead-reckons its estimate with its own rate estimates.
    """
    p = params
    n_sub = max(1, int(np.ceil(dt_s / p.substep_s - 1e-9)))
    h = dt_s / n_sub
    m = inbox.msgs
    finite = np.isfinite(m.position_m[..., 0] + m.position_m[..., 1] + m.speed_m_s + m.accel_m_s2 + m.course_rad
                         + m.course_rate_rad_s + m.stamp_s)
    w = np.where(finite, inbox.weight, 0.0)  # a non-finite message is not heard
    age = t_s - m.stamp_s  # NaN where the stamp is not finite (such a message already has weight 0)
    stale = age > STAMP_TOL_S  # a stamp of now, up to round-off, is fresh
    any_stale = bool(stale.any())
    if any_stale and np.isfinite(p.max_age_s):  # nor a too old one (the consensus part of controller.staleness)
        w = np.where(age <= p.max_age_s, w, 0.0)
    w_sum = w.sum(axis=1)
    heard = w_sum > 0
    if not finite.all():
        m = LeaderEstimate(*(np.where(finite[..., None] if f.ndim == 3 else finite, f, 0.0) for f in (
            m.position_m, m.speed_m_s, m.accel_m_s2, m.course_rad, m.course_rate_rad_s, m.stamp_s)))
    t_sub = t_s + h * np.arange(n_sub + 1)  # the substeps' edges
    pos_j = _predict_position(m, t_sub[1:])  # the positions at each substep's end (the implicit step's) ...
    v_j, th_j = _predict_speed_course(m, t_sub[:-1])  # ... speed and course at its start
    # weighted means of the neighbours' predicted positions (2, S, N) and weighted speed sums (S, N)
    mean_pos = _weighted_sum(w, pos_j) / np.where(heard, w_sum, 1.0)
    sum_v = np.einsum("nk,snk->sn", w, v_j)
    # channel first, so that every operation below runs over the N agents in one inner loop: rows 0/1 of x are
    # north/east, of y and r the two super-twisting channels (speed, course)
    x = est.position_m.T.copy()
    y = np.stack([est.speed_m_s, est.course_rad])
    r = np.stack([est.accel_m_s2, est.course_rate_rad_s])
    b1, b2, layer, safe_layer, sqrt_layer = _channel_gains(p)
    if any_stale and np.isfinite(p.gain_age_s):  # lower gain for stale data (ObserverParams.gain_age_s)
        mean_age = np.einsum("nk,nk->n", w, np.where(stale, age, 0.0)) / np.where(heard, w_sum, 1.0)
        g = 1.0 / (1.0 + mean_age / p.gain_age_s)
        b1, b2 = b1 * g, b2 * g * g
    hb2 = h * b2
    step_max = h * p.alpha_m_s
    sig = np.empty_like(y)
    drift = np.empty_like(x)
    all_heard = bool(heard.all())
    all_layers = bool((layer > 0).all())
    for s in range(n_sub):
        sig[0] = w_sum * y[0] - sum_v[s]
        sig[1] = np.einsum("nk,nk->n", w, wrap_angle(y[1][:, None] - th_j[s]))
        # position: implicit Euler of X' = v0 dir(th0) - alpha sgn(w_sum (X - X_bar)), X_bar the weighted mean
        # of the neighbours at the end of the substep: exact, no chattering, no boundary layer needed
        np.cos(y[1], out=drift[0])
        np.sin(y[1], out=drift[1])
        drift *= h * y[0]
        x = x + drift
        corr = np.clip(x - mean_pos[:, s], -step_max, step_max)
        x -= corr if all_heard else np.where(heard, corr, 0.0)
        abs_sig = np.abs(sig)
        sign_sig = np.sign(sig)
        root = np.where(abs_sig < layer, sig / sqrt_layer, np.sqrt(abs_sig) * sign_sig)
        sat = np.clip(sig / safe_layer, -1.0, 1.0) if all_layers else np.where(
            layer > 0, np.clip(sig / safe_layer, -1.0, 1.0), sign_sig)
        y = y + h * (r - b1 * root)
        r = r - hb2 * sat
        y[1] = wrap_angle(y[1])
    return LeaderEstimate(x.T.copy(), y[0].copy(), r[0].copy(), y[1].copy(), r[1].copy(),
                          np.full(est.n, t_s + dt_s))
