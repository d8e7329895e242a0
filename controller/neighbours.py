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
        # the obstacles near each agent and |p - c| (inf beyond radius + D_sO)
        ids, dist = _grid_query(self.centre_m, position_m, cell_m, radius_m + self.safe_radius_m)
        near = dist - self.safe_radius_m[ids] < radius_m  # inf (no candidate) is never near
        out = np.zeros((n, m), dtype=bool)
        rows, slots = np.nonzero(near)
        out[rows, ids[rows, slots]] = True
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
#: A grid whose bounding box has at most this many cells per point looks cells up in a table of cell starts;
#: a sparser one (a few UAVs far from the rest) searches the sorted cell keys instead.
TABLE_CELLS_PER_POINT = 64
#: A candidate whose squared distance exceeds reach^2 (1 + this) is beyond reach for np.hypot too (their
#: rounding differs by a few ulp, far less than this).
REACH_REL_MARGIN = 1e-9


def _grid_candidates(position_m: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Candidate ids (N, C) from the 3 x 3 cells around each UAV and their distances (N, C), inf where
    a slot is empty, is the UAV itself or is beyond ``radius_m``."""
    return _grid_query(position_m, position_m, radius_m, radius_m, exclude_self=True)


def _grid_query(points_m: np.ndarray, queries_m: np.ndarray, cell_m: float, reach_m: float | np.ndarray,
                exclude_self: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """For each of Q queries (Q, 2), the ids (Q, C) of the P >= 1 points (P, 2) in the 3 x 3 cells of side ``cell_m``
    around it (grouped by cell, in point order within a cell) and their distances |point - query| (Q, C): inf
    where a slot is empty, where a point or the query is not finite, (``exclude_self``, queries are the points)
    where the point is the query itself, and where the point is clearly beyond ``reach_m`` of the query (a
    float, or an array (P,) per point).  The distances within reach are np.hypot's, bit for bit; the squared
    distance only decides which ones need it (np.hypot is most of the cost), with ``REACH_REL_MARGIN`` to spare."""
    n_p, n_q = points_m.shape[0], queries_m.shape[0]
    fin_p = np.all(np.isfinite(points_m), axis=1)
    fin_q = np.all(np.isfinite(queries_m), axis=1)
    cell_p = np.floor(np.where(fin_p[:, None], points_m, 0.0) / cell_m).astype(np.int64)
    cell_q = cell_p if exclude_self else np.floor(np.where(fin_q[:, None], queries_m, 0.0) / cell_m).astype(np.int64)
    base = np.minimum(cell_p.min(axis=0), cell_q.min(axis=0)) - 1
    cell_p, cell_q = cell_p - base, cell_q - base
    width = int(max(cell_p[:, 1].max(), cell_q[:, 1].max())) + 2
    rows = int(max(cell_p[:, 0].max(), cell_q[:, 0].max())) + 2
    key = cell_p[:, 0] * width + cell_p[:, 1]
    key[~fin_p] = -1  # never matches a neighbourhood key (all >= 0)
    order = np.argsort(key, kind="stable")
    targets = (cell_q[:, None, 0] + _CELL_OFFSETS[None, :, 0]) * width + cell_q[:, None, 1] + _CELL_OFFSETS[None, :, 1]
    if rows * width <= TABLE_CELLS_PER_POINT * (n_p + n_q):
        # starts[c + 1]: how many keys are below cell c (the non-finite points' -1 keys first)
        starts = np.concatenate([[0], np.cumsum(np.bincount(key + 1, minlength=rows * width + 1))])
        lo, hi = starts[targets + 1], starts[targets + 2]
    else:
        sorted_key = key[order]
        lo = np.searchsorted(sorted_key, targets, side="left")
        hi = np.searchsorted(sorted_key, targets, side="right")
    occupancy = int((hi - lo).max(initial=0))
    slot = lo[..., None] + np.arange(occupancy)  # (Q, 9, occ)
    ok = (slot < hi[..., None]).reshape(n_q, -1)
    ids = order[np.minimum(slot, n_p - 1)].reshape(n_q, -1)
    ok &= fin_q[:, None]
    if exclude_self:
        ok &= ids != np.arange(n_q)[:, None]
    dx = points_m[:, 0][ids] - queries_m[:, None, 0]
    dy = points_m[:, 1][ids] - queries_m[:, None, 1]
    reach = np.asarray(reach_m, dtype=float)
    reach2 = reach * reach * (1.0 + REACH_REL_MARGIN)
    ok &= dx * dx + dy * dy <= (reach2[ids] if reach.ndim else reach2)
    dist = np.full(ids.shape, np.inf)
    np.hypot(dx, dy, out=dist, where=ok)
    return ids, dist
