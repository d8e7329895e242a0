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

    def sensed_slots(self, position_m: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
        """The obstacles whose safety circle comes within ``radius_m`` of each agent, in as many slots as the agent
        that senses most needs: their indices (N, S), in index order, and ``seen`` (N, S) bool.  A row with fewer
        holds the lowest indices it does not sense in its last slots, with ``seen`` False (what a stable sort of
        the not-sensed flags gives).  When one agent senses all M, every row holds all M in index order.

        From ``GRID_MIN_PAIRS`` agent-obstacle pairs on, only the obstacles in the 3 x 3 cells of a grid of
        (``radius_m`` + the largest safe radius) around each agent are measured (the same clearance, so the same
        answer), which keeps the cost O(N) instead of O(N M)."""
        n, m = position_m.shape[0], self.m
        cell_m = radius_m + float(self.safe_radius_m.max(initial=0.0))
        if n * m < GRID_MIN_PAIRS or not np.all(np.isfinite(self.centre_m)) or not cell_m > 0.0:
            seen = self.clearance_m(position_m) < radius_m
            slots = int(seen.sum(axis=1).max(initial=0))
            if slots == m:  # one agent senses every obstacle: all of them, in index order, in every row
                return np.broadcast_to(np.arange(m), (n, m)), seen
            pick = np.argsort(~seen, axis=1, kind="stable")[:, :slots]
            return pick, np.take_along_axis(seen, pick, axis=1)
        from controller.grid_search import sensed_slots

        # the obstacles near each agent and |p - c| (inf beyond radius + D_sO)
        ids, dist = _grid_query(self.centre_m, position_m, cell_m, radius_m + self.safe_radius_m)
        return sensed_slots(ids, dist, self.safe_radius_m, radius_m)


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
    with N times the cell occupancy instead of N^2 (computed in float64, as the stack's positions are).
    Non-finite positions are never sensed.
    """
    n = speed_m_s.shape[0]
    if max_neighbours is not None and max_neighbours < 0:
        raise ValueError(f"sense_uavs: max_neighbours must be >= 0 or None, got {max_neighbours}")
    if n <= 1 or not radius_m > 0.0:  # nothing can be within a radius of 0 (or NaN)
        return _gather(position_m, speed_m_s, course_rad, np.zeros((n, 0), int), np.zeros((n, 0)), radius_m)
    if n < GRID_MIN_UAVS:
        d = position_m[:, None, :] - position_m[None, :, :]
        dist = np.hypot(d[..., 0], d[..., 1])
        np.fill_diagonal(dist, np.inf)
        cand = np.broadcast_to(np.arange(n), (n, n))
        dist = np.where(np.isfinite(dist), dist, np.inf)
        within = int(np.max(np.sum(dist < radius_m, axis=1), initial=0))
        k = within if max_neighbours is None else min(max_neighbours, within)
        order = np.argsort(dist, axis=1, kind="stable")[:, :k]
        ids, dist = np.take_along_axis(cand, order, axis=1), np.take_along_axis(dist, order, axis=1)
        return _gather(position_m, speed_m_s, course_rad, ids, dist, radius_m)
    from controller.grid_search import nearest_sensed  # the same selection and gathering, compiled

    cand, dist = _grid_candidates(position_m, radius_m)
    pos, spd, crs, valid, ids = nearest_sensed(cand, dist, radius_m, n if max_neighbours is None else max_neighbours,
                                               position_m, speed_m_s, course_rad)
    return SensedUavs(position_m=pos, speed_m_s=spd, course_rad=crs, valid=valid, ids=ids)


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


#: A grid whose bounding box has at most this many cells per point looks cells up in a table of cell starts;
#: a sparser one (a few UAVs far from the rest) searches the sorted cell keys instead.
TABLE_CELLS_PER_POINT = 64


def _grid_candidates(position_m: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Candidate ids (N, C) from the 3 x 3 cells around each UAV and their distances (N, C), inf where
    a slot is empty, is the UAV itself or is beyond ``radius_m``."""
    return _grid_query(position_m, position_m, radius_m, radius_m, exclude_self=True)


def _grid_query(points_m: np.ndarray, queries_m: np.ndarray, cell_m: float, reach_m: float | np.ndarray,
                exclude_self: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """:func:`controller.grid_search.grid_query` with this module's ``TABLE_CELLS_PER_POINT`` (numba is
    imported on the first call, so small swarms never load it)."""
    from controller.grid_search import grid_query

    return grid_query(points_m, queries_m, cell_m, reach_m, exclude_self, TABLE_CELLS_PER_POINT)
