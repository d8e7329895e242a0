"""Which UAVs and obstacles each agent takes into its rows: those within its sensing radius."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SensedUavs:
    """Other UAVs seen by N agents, K slots each: ``position_m`` (N, K, 2), ``speed_m_s``, ``course_rad``,
    ``valid`` (N, K); ``ids`` (N, K) are the 0-based UAV ids (-1 in an empty slot).  ``margin_m`` (N, K) [m],
    when given, is added to the pair's safety distance (stale data, ``controller.staleness``).  ``cooperative``
    (N, K) bool, when given, is False in a slot whose UAV does not fly the formation (an operator or a failsafe
    flies it): the rows then treat it as a non-cooperative body (``controller.hocbf``); None: all cooperative."""

    position_m: np.ndarray
    speed_m_s: np.ndarray
    course_rad: np.ndarray
    valid: np.ndarray
    ids: np.ndarray
    margin_m: np.ndarray | None = None
    cooperative: np.ndarray | None = None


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
        """Obstacles whose safety circle comes within ``radius_m`` of each agent: (N, M) bool.

        From ``GRID_MIN_PAIRS`` agent-obstacle pairs on, only the obstacles in the 3 x 3 cells of a grid of
        (``radius_m`` + the largest safe radius) around each agent are measured (the same clearance, so the same
        answer), which keeps the cost O(N) instead of O(N M)."""
        n, m = position_m.shape[0], self.m
        if n * m < GRID_MIN_PAIRS or not np.all(np.isfinite(self.centre_m)):
            return self.clearance_m(position_m) < radius_m
        cell_m = radius_m + float(self.safe_radius_m.max())
        both = np.concatenate([self.centre_m, position_m])
        ids, dist = _grid_candidates(both, cell_m)  # candidates of every point among all of them, and |p - c|
        ids, dist = ids[m:], dist[m:]  # the agents' rows
        ok = ids < m  # obstacles only
        c = np.where(ok, ids, 0)
        near = ok & (dist - self.safe_radius_m[c] < radius_m)
        out = np.zeros((n, m), dtype=bool)
        rows, slots = np.nonzero(near)
        out[rows, c[rows, slots]] = True
        return out


#: Below this many agent-obstacle pairs the dense clearance matrix is faster than the grid.
GRID_MIN_PAIRS = 4096
#: Below this many UAVs the all-pairs search is faster than the grid.
GRID_MIN_UAVS = 64


def sense_uavs(
    position_m: np.ndarray,
    speed_m_s: np.ndarray,
    course_rad: np.ndarray,
    radius_m: float,
    max_neighbours: int | None = None,
) -> SensedUavs:
    """For every UAV, the others within ``radius_m``, nearest first, at most ``max_neighbours``.

    Inputs have shape (N, 2) and (N,).  Small swarms use all pairs; from ``GRID_MIN_UAVS`` on, a uniform
    grid of ``radius_m`` cells (a UAV's neighbours lie in its own and the 8 adjacent cells), so the cost grows
    with N times the cell occupancy instead of N^2.  Non-finite positions are never sensed.
    """
    n = speed_m_s.shape[0]
    if n <= 1:
        return _gather(position_m, speed_m_s, course_rad, np.zeros((n, 0), int), np.zeros((n, 0)), radius_m)
    if n < GRID_MIN_UAVS:
        d = position_m[:, None, :] - position_m[None, :, :]
        dist = np.hypot(d[..., 0], d[..., 1])
        np.fill_diagonal(dist, np.inf)
        cand = np.broadcast_to(np.arange(n), (n, n))
    else:
        cand, dist = _grid_candidates(position_m, radius_m)
    dist = np.where(np.isfinite(dist), dist, np.inf)
    within = int(np.max(np.sum(dist < radius_m, axis=1), initial=0))
    k = within if max_neighbours is None else min(max_neighbours, within)
    order = np.argsort(dist, axis=1, kind="stable")[:, :k]
    return _gather(position_m, speed_m_s, course_rad, np.take_along_axis(cand, order, axis=1),
                   np.take_along_axis(dist, order, axis=1), radius_m)


def _gather(position_m: np.ndarray, speed_m_s: np.ndarray, course_rad: np.ndarray, ids: np.ndarray,
            dist: np.ndarray, radius_m: float) -> SensedUavs:
    valid = dist < radius_m
    return SensedUavs(
        position_m=position_m[ids],
        speed_m_s=speed_m_s[ids],
        course_rad=course_rad[ids],
        valid=valid,
        ids=np.where(valid, ids, -1),
    )


#: Offsets of a cell's 3 x 3 neighbourhood.
_CELL_OFFSETS = np.array([(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1)])


def _grid_candidates(position_m: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Candidate ids (N, C) from the 3 x 3 cells around each UAV and their distances (N, C), inf where
    a slot is empty or is the UAV itself."""
    n = position_m.shape[0]
    finite = np.all(np.isfinite(position_m), axis=1)
    cell = np.floor(np.where(finite[:, None], position_m, 0.0) / radius_m).astype(np.int64)
    base = cell.min(axis=0) - 1
    cell -= base
    width = int(cell[:, 1].max()) + 2
    key = cell[:, 0] * width + cell[:, 1]
    key[~finite] = -1  # never matches a neighbourhood key (all >= 0)
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    targets = (cell[:, None, 0] + _CELL_OFFSETS[None, :, 0]) * width + cell[:, None, 1] + _CELL_OFFSETS[None, :, 1]
    lo = np.searchsorted(sorted_key, targets, side="left")
    hi = np.searchsorted(sorted_key, targets, side="right")
    occupancy = int((hi - lo).max())
    slot = lo[..., None] + np.arange(occupancy)  # (N, 9, occ)
    ok = slot < hi[..., None]
    ids = order[np.minimum(slot, n - 1)].reshape(n, -1)
    ok = ok.reshape(n, -1) & (ids != np.arange(n)[:, None]) & finite[:, None]
    d = position_m[ids] - position_m[:, None, :]
    dist = np.where(ok, np.hypot(d[..., 0], d[..., 1]), np.inf)
    return ids, dist
