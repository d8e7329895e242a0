"""Which UAVs and obstacles each agent takes into its rows: those within its sensing radius."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SensedUavs:
    """Other UAVs seen by N agents, K slots each: ``position_m`` (N, K, 2), ``speed_m_s``, ``course_rad``,
    ``valid`` (N, K); ``ids`` (N, K) are the 0-based UAV ids (-1 in an empty slot)."""

    position_m: np.ndarray
    speed_m_s: np.ndarray
    course_rad: np.ndarray
    valid: np.ndarray
    ids: np.ndarray


@dataclass(frozen=True)
class Obstacles:
    """Static circular obstacles: ``centre_m`` (M, 2) and safe radius D_sO = radius + margin, (M,)."""

    centre_m: np.ndarray
    safe_radius_m: np.ndarray

    @property
    def m(self) -> int:
        return int(self.safe_radius_m.shape[0])

    def clearance_m(self, position_m: np.ndarray) -> np.ndarray:
        """|p - c_O| - D_sO for positions (N, 2): shape (N, M)."""
        d = position_m[:, None, :] - self.centre_m[None, :, :]
        return np.hypot(d[..., 0], d[..., 1]) - self.safe_radius_m[None, :]

    def sensed(self, position_m: np.ndarray, radius_m: float) -> np.ndarray:
        """Obstacles whose safety circle comes within ``radius_m`` of each agent: (N, M) bool."""
        return self.clearance_m(position_m) < radius_m


def sense_uavs(
    position_m: np.ndarray,
    speed_m_s: np.ndarray,
    course_rad: np.ndarray,
    radius_m: float,
    max_neighbours: int | None = None,
) -> SensedUavs:
    """For every UAV, the others within ``radius_m`` (nearest first, at most ``max_neighbours``).

    Inputs have shape (N, 2) and (N,); brute force over all pairs.
    """
    n = speed_m_s.shape[0]
    k = n - 1 if max_neighbours is None else min(max_neighbours, n - 1)
    if k <= 0:
        empty = np.zeros((n, 0))
        return SensedUavs(np.zeros((n, 0, 2)), empty, empty, empty.astype(bool), empty.astype(int))
    d = position_m[:, None, :] - position_m[None, :, :]
    dist = np.hypot(d[..., 0], d[..., 1])
    np.fill_diagonal(dist, np.inf)
    order = np.argsort(dist, axis=1, kind="stable")[:, :k]
    near = np.take_along_axis(dist, order, axis=1)
    valid = near < radius_m
    return SensedUavs(
        position_m=position_m[order],
        speed_m_s=speed_m_s[order],
        course_rad=course_rad[order],
        valid=valid,
        ids=np.where(valid, order, -1),
    )
