"""Disturbance models for the kinematic plant: delta_a [m/s^2] and delta_omega [rad/s] per UAV.

The paper's section 2 adds them to the inputs: v' = a + delta_a, theta' = omega + delta_omega.
Every model is bounded by its amplitudes: |delta_a| <= a_amp, |delta_omega| <= omega_amp.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np


class DisturbanceConfigError(ValueError):
    """A disturbance model was given impossible parameters; the message names the field."""


class Disturbance(abc.ABC):
    """delta(t, state) for N UAVs; state has shape (N, 4): north, east, speed, course."""

    a_amp: float
    omega_amp: float

    @abc.abstractmethod
    def __call__(self, t_s: float, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(delta_a (N,), delta_omega (N,)) at time t_s."""


def _check_amp(a_amp: float, omega_amp: float) -> None:
    for name, value in (("a_amp", a_amp), ("omega_amp", omega_amp)):
        if not (np.isfinite(value) and value >= 0):
            raise DisturbanceConfigError(f"{name} must be a finite number >= 0, got {value}")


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
        if not (np.isfinite(self.rate_rad_s) and self.rate_rad_s > 0):
            raise DisturbanceConfigError(f"rate_rad_s must be a finite number > 0, got {self.rate_rad_s}")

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
        if not (np.isfinite(hold_s) and hold_s > 0):
            raise DisturbanceConfigError(f"hold_s must be a finite number > 0, got {hold_s}")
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
