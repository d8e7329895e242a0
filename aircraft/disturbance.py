"""Disturbance models for the kinematic plant: delta_a [m/s^2] and delta_omega [rad/s] per UAV.

The paper's section 2 adds them to the inputs: v' = a + delta_a, theta' = omega + delta_omega.
Every model is bounded by its amplitudes: |delta_a| <= a_amp, |delta_omega| <= omega_amp.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np

from controller.config import ConfigError, check_finite


class Disturbance(abc.ABC):
    """delta(t, state) for N UAVs; state has shape (N, 4): north, east, speed, course."""

    a_amp: float
    omega_amp: float

    @abc.abstractmethod
    def __call__(self, t_s: float, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(delta_a (N,), delta_omega (N,)) at time t_s."""


def _check_amp(a_amp: float, omega_amp: float) -> None:
    check_finite("a_amp", a_amp, zero_ok=True)
    check_finite("omega_amp", omega_amp, zero_ok=True)


@dataclass(frozen=True)
class NoDisturbance(Disturbance):
    """delta = 0."""

    a_amp: float = 0.0
    omega_amp: float = 0.0

    def __call__(self, t_s: float, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = np.zeros(state.shape[0])
        return z, z


@dataclass(frozen=True)
class SinusoidDisturbance(Disturbance):
    """The paper's delta_a = a_amp sin(w t), delta_omega = omega_amp cos(w t), the same for every UAV."""

    a_amp: float
    omega_amp: float
    rate_rad_s: float = 1.0

    def __post_init__(self) -> None:
        _check_amp(self.a_amp, self.omega_amp)
        check_finite("rate_rad_s", self.rate_rad_s)

    def __call__(self, t_s: float, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = state.shape[0]
        return (
            np.full(n, self.a_amp * np.sin(self.rate_rad_s * t_s)),
            np.full(n, self.omega_amp * np.cos(self.rate_rad_s * t_s)),
        )


class RandomDisturbance(Disturbance):
    """Uniform in the bound box, independent per UAV, held constant for ``hold_s`` seconds; seeded.

    The value at time t depends only on (seed, floor(t / hold_s)), not on how the plant steps.
    """

    def __init__(self, a_amp: float, omega_amp: float, hold_s: float, n_uav: int, seed: int) -> None:
        _check_amp(a_amp, omega_amp)
        check_finite("hold_s", hold_s)
        self.a_amp, self.omega_amp, self.hold_s = float(a_amp), float(omega_amp), float(hold_s)
        self._rng = np.random.default_rng(seed)
        self._n = n_uav
        self._table = np.zeros((0, n_uav, 2))

    def __call__(self, t_s: float, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = int(np.floor(max(t_s, 0.0) / self.hold_s))
        while k >= self._table.shape[0]:
            grow = max(64, self._table.shape[0])
            fresh = self._rng.uniform(-1.0, 1.0, size=(grow, self._n, 2))
            self._table = np.concatenate([self._table, fresh])
        row = self._table[k]
        return self.a_amp * row[:, 0], self.omega_amp * row[:, 1]


#: The adversary's candidate disturbances, as multiples of (a_amp, omega_amp): the box corners, the edge
#: midpoints and zero.  Ties in the score go to the earlier entry, so corners (the full bound) come first.
ADVERSARY_CANDIDATES = np.array(
    [[1, 1], [1, -1], [-1, 1], [-1, -1], [1, 0], [-1, 0], [0, 1], [0, -1], [0, 0]], dtype=float
)


class AdversarialDisturbance(Disturbance):
    """A disturbance inside the bound box chosen, and held, to drive each UAV's collision barrier down.

    Harsh over time, not per tick: at each decision time t_k = k ``hold_s`` every UAV i gets the candidate
    (delta_a, delta_omega) of :data:`ADVERSARY_CANDIDATES` that minimises its predicted smallest barrier over
    the next ``lookahead_s`` seconds,

        min_{tau in [0, lookahead]} min_b  h_ib(tau),   h_ib = |p_i(tau) - p_b(tau)| - D_b,

    where UAV i coasts under the candidate held constant (speed v + delta_a tau, floored at 0; course
    theta + delta_omega tau) and every body b either stands still (obstacles, D_b = radius + margin) or flies
    straight at its current velocity (other UAVs, D_b = D_s).  The choice is then held until t_{k+1}: a
    sustained push into the nearest encounter, which the per-tick worst case (sign flips every tick) is not.

    Deterministic: the choice for epoch k is made on the first call whose time falls in that epoch and is kept
    in the model's memory (a function of the state the plant passed first, i.e. the state at the epoch start
    when ``hold_s`` is a multiple of the plant step).  ``obstacle_centres_m`` (M, 2), ``obstacle_safe_m`` (M,).
    """

    def __init__(self, a_amp: float, omega_amp: float, d_s_m: float, obstacle_centres_m: np.ndarray,
                 obstacle_safe_m: np.ndarray, hold_s: float, lookahead_s: float, lookahead_step_s: float) -> None:
        _check_amp(a_amp, omega_amp)
        for name, value in (("d_s_m", d_s_m), ("hold_s", hold_s), ("lookahead_s", lookahead_s),
                            ("lookahead_step_s", lookahead_step_s)):
            check_finite(name, value)
        if lookahead_step_s > lookahead_s:
            raise ConfigError("lookahead_step_s must not exceed lookahead_s")
        self.a_amp, self.omega_amp = float(a_amp), float(omega_amp)
        self.d_s_m, self.hold_s = float(d_s_m), float(hold_s)
        self._centres = np.asarray(obstacle_centres_m, dtype=float).reshape(-1, 2)
        self._safe = np.asarray(obstacle_safe_m, dtype=float).reshape(-1)
        self._tau = np.arange(0.0, lookahead_s + 0.5 * lookahead_step_s, lookahead_step_s)
        self._epoch = -1
        self._choice = np.zeros((0, 2))

    def __call__(self, t_s: float, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        epoch = int(np.floor(max(t_s, 0.0) / self.hold_s))
        if epoch != self._epoch or self._choice.shape[0] != state.shape[0]:
            self._choice = self.choose(state)
            self._epoch = epoch
        return self.a_amp * self._choice[:, 0], self.omega_amp * self._choice[:, 1]

    def predicted_margin(self, state: np.ndarray) -> np.ndarray:
        """Smallest predicted barrier (C, N) [m] of every UAV under every candidate; state (N, 4)."""
        n = state.shape[0]
        tau = self._tau[None, None, :]  # (1, 1, T)
        cand = ADVERSARY_CANDIDATES[:, None, :]  # (C, 1, 2)
        v0, th0 = state[None, :, 2:3], state[None, :, 3:4]
        da, dw = self.a_amp * cand[..., 0:1], self.omega_amp * cand[..., 1:2]
        # exact coast: speed linear in tau (floored at 0 via the stop time), course linear in tau
        speed = np.maximum(v0 + da * tau, 0.0)
        course = th0 + dw * tau
        step = np.diff(self._tau, prepend=0.0)[None, None, :]
        vel = np.stack([speed * np.cos(course), speed * np.sin(course)], axis=-1)
        mid = 0.5 * (vel + np.concatenate([vel[:, :, :1], vel[:, :, :-1]], axis=2))
        own = state[None, :, None, :2] + np.cumsum(mid * step[..., None], axis=2)  # (C, N, T, 2)
        margins = [np.full((ADVERSARY_CANDIDATES.shape[0], n), np.inf)]
        if self._centres.shape[0]:
            d = own[:, :, :, None, :] - self._centres[None, None, None]
            h = np.hypot(d[..., 0], d[..., 1]) - self._safe
            margins.append(h.min(axis=(2, 3)))
        if n > 1:
            other_vel = np.stack([state[:, 2] * np.cos(state[:, 3]), state[:, 2] * np.sin(state[:, 3])], axis=1)
            others = state[None, :, :2] + self._tau[:, None, None] * other_vel[None]  # (T, N, 2)
            d = own[:, :, :, None, :] - others[None, None]  # (C, N, T, N, 2)
            h = np.hypot(d[..., 0], d[..., 1]) - self.d_s_m
            h[:, np.arange(n), :, np.arange(n)] = np.inf
            margins.append(h.min(axis=(2, 3)))
        return np.minimum.reduce(margins)

    def choose(self, state: np.ndarray) -> np.ndarray:
        """The held choice (N, 2) in units of the amplitudes for the UAVs in state (N, 4)."""
        best = np.argmin(self.predicted_margin(np.asarray(state, dtype=float)), axis=0)
        return ADVERSARY_CANDIDATES[best].copy()
