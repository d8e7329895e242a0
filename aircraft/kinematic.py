"""The paper's kinematic fixed-wing model (section 2) for N UAVs:

    x' = v cos(theta),  y' = v sin(theta),  v' = a + delta_a,  theta' = omega + delta_omega

integrated with classical Runge-Kutta 4 at ``substeps`` per plant step, commands held constant.
"""

from __future__ import annotations

import numpy as np

from aircraft.base import PlanarState, Plant, PlantError, PlantTelemetry
from aircraft.disturbance import Disturbance, NoDisturbance
from controller.geometry import wrap_angle


class UnicyclePlant(Plant):
    """N unicycles; ``initial`` has shape (N, 4): north [m], east [m], speed [m/s], course [rad]."""

    def __init__(self, initial: np.ndarray, disturbance: Disturbance | None = None, substeps: int = 1,
                 t0_s: float = 0.0) -> None:
        x = np.array(initial, dtype=float)
        if x.ndim != 2 or x.shape[1] != 4:
            raise PlantError(f"initial state must have shape (N, 4), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise PlantError("initial state must be finite")
        if substeps < 1:
            raise PlantError(f"substeps must be >= 1, got {substeps}")
        x[:, 3] = wrap_angle(x[:, 3])
        self._x = x.T.copy()  # (4, N): each state row contiguous for the integration's operations
        self._t = float(t0_s)
        self._dist = disturbance if disturbance is not None else NoDisturbance()
        self._substeps = int(substeps)
        self._last_delta = (np.zeros(x.shape[0]), np.zeros(x.shape[0]))

    @property
    def n_uav(self) -> int:
        return int(self._x.shape[1])

    @property
    def time_s(self) -> float:
        return self._t

    def state(self) -> PlanarState:
        x = self._x
        return PlanarState(x[0].copy(), x[1].copy(), x[2].copy(), x[3].copy())

    def _rhs(self, t: float, x: np.ndarray, a: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The state's rate for the state rows x (4, N)."""
        da, dw = self._dist(t, x.T)
        out = np.empty_like(x)
        out[0] = x[2] * np.cos(x[3])
        out[1] = x[2] * np.sin(x[3])
        out[2] = a + da
        out[3] = w + dw
        return out

    def step(self, a_cmd_m_s2: np.ndarray, omega_cmd_rad_s: np.ndarray, dt_s: float) -> None:
        a = np.asarray(a_cmd_m_s2, dtype=float)
        w = np.asarray(omega_cmd_rad_s, dtype=float)
        if a.shape != (self.n_uav,) or w.shape != (self.n_uav,):
            raise PlantError(f"commands must have shape ({self.n_uav},), got {a.shape} and {w.shape}")
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(w))):
            raise PlantError("commands must be finite")
        h = dt_s / self._substeps
        x, t = self._x, self._t
        self._last_delta = self._dist(t, x.T)
        for _ in range(self._substeps):
            k1 = self._rhs(t, x, a, w)
            k2 = self._rhs(t + 0.5 * h, x + 0.5 * h * k1, a, w)
            k3 = self._rhs(t + 0.5 * h, x + 0.5 * h * k2, a, w)
            k4 = self._rhs(t + h, x + h * k3, a, w)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            t += h
        x[3] = wrap_angle(x[3])
        self._x, self._t = x, t

    def telemetry(self) -> PlantTelemetry:
        """The disturbance applied at the start of the last step (the model's own delta terms)."""
        return PlantTelemetry(self._last_delta[0].copy(), self._last_delta[1].copy())
