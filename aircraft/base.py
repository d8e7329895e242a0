"""The one small interface every plant implements.

A plant holds N UAVs and advances them under commanded longitudinal acceleration ``a`` [m/s^2] and
course rate ``omega`` [rad/s]. Frame: local NED, horizontal part (x = north, y = east, course clockwise
from north). The controller sees only the :class:`PlanarState` a plant reports.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from types import TracebackType

import numpy as np


class PlantError(RuntimeError):
    """A plant could not be built or stepped; the message says what to change."""


@dataclass(frozen=True)
class PlanarState:
    """Horizontal kinematic state of N UAVs; every field has shape (N,).

    ``speed_m_s`` is the ground speed and ``course_rad`` the course over ground in (-pi, pi].
    """

    north_m: np.ndarray
    east_m: np.ndarray
    speed_m_s: np.ndarray
    course_rad: np.ndarray

    @property
    def n(self) -> int:
        return int(self.north_m.shape[0])

    def position_m(self) -> np.ndarray:
        """Positions, shape (N, 2): columns north, east."""
        return np.stack([self.north_m, self.east_m], axis=1)

    def as_array(self) -> np.ndarray:
        """Shape (N, 4): north, east, speed, course."""
        return np.stack([self.north_m, self.east_m, self.speed_m_s, self.course_rad], axis=1)

    @staticmethod
    def from_array(arr: np.ndarray) -> PlanarState:
        """Inverse of :meth:`as_array`; ``arr`` has shape (N, 4)."""
        arr = np.asarray(arr, dtype=float)
        return PlanarState(arr[:, 0].copy(), arr[:, 1].copy(), arr[:, 2].copy(), arr[:, 3].copy())


@dataclass(frozen=True)
class PlantEvent:
    """Something a plant noticed: ``kind`` is e.g. 'stall', 'altitude_loss', 'envelope', 'nan'."""

    time_s: float
    uav: int
    kind: str
    detail: str = ""


@dataclass
class PlantTelemetry:
    """What a plant measured over its last step, beyond the planar state (optional per plant).

    ``disturbance_a_m_s2`` / ``disturbance_omega_rad_s``: the part of the achieved acceleration and course
    rate that the command did not explain (the paper's delta terms), shape (N,), NaN where unknown.
    """

    disturbance_a_m_s2: np.ndarray
    disturbance_omega_rad_s: np.ndarray
    extras: dict[str, np.ndarray] = field(default_factory=dict)


class Plant(abc.ABC):
    """N UAVs advanced under (a, omega) commands held constant over each step (zero-order hold)."""

    @property
    @abc.abstractmethod
    def n_uav(self) -> int:
        """Number of UAVs."""

    @property
    @abc.abstractmethod
    def time_s(self) -> float:
        """Plant simulation time [s]."""

    @abc.abstractmethod
    def state(self) -> PlanarState:
        """Current planar state of every UAV."""

    @abc.abstractmethod
    def step(self, a_cmd_m_s2: np.ndarray, omega_cmd_rad_s: np.ndarray, dt_s: float) -> None:
        """Advance by ``dt_s`` seconds with commands of shape (N,) held constant."""

    def telemetry(self) -> PlantTelemetry | None:
        """Measurements beyond the planar state, or None if the plant has none."""
        return None

    def events(self) -> list[PlantEvent]:
        """Events since the last call (drained)."""
        return []

    def wind_ned(self) -> np.ndarray | None:
        """The wind each UAV flies in now (N, 2) [m/s, towards north and east], as its air data measure it, or
        None if the plant has no air."""
        return None

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources; idempotent."""

    def __enter__(self) -> Plant:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
