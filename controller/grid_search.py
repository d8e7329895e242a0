"""The uniform-grid neighbour search behind ``controller.neighbours``, compiled (numba).

A query finds, for each of Q query points (Q, 2), the P points (P, 2) in the 3 x 3 cells of side ``cell_m``
around it, and their distances.  Points are bucketed by cell with a stable counting sort (a table of cell
starts) where the grid's bounding box is dense, or by numpy's stable sort of the cell keys and a binary search
where it is sparse (a few points far from the rest).  Either way the candidates of a query are grouped by the nine cells
in the order of ``CELL_OFFSETS`` and by point index within a cell, padded to the fullest cell's occupancy, so
the answer does not depend on which bucketing ran.

Distances are ``math.hypot``'s, the C library's ``hypot`` that ``np.hypot`` also calls, so they are the same
bits as numpy's.  They are measured only where the squared distance is within reach (with ``REACH_REL_MARGIN``
to spare); elsewhere they are inf.  ``tests/test_speed_paths.py`` holds this search to the all-pairs answer on
both bucketings.

Inputs are taken as float64 (the stack's positions are), so the answers are numpy's for float64 inputs.

Numba compiles the kernels on first use and caches them beside this file (``cache=True``).  Only swarms of
``neighbours.GRID_MIN_UAVS`` UAVs or more, or with ``neighbours.GRID_MIN_PAIRS`` agent-obstacle pairs or more,
import this module: a run of five UAVs among fewer than 820 obstacles never loads numba.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: Offsets (di, dj) of a cell's 3 x 3 neighbourhood, in the order the candidates are grouped.
CELL_OFFSETS = tuple((di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1))
#: The same as the (9, 2) int64 array the kernels take, built once.
_OFFSETS = np.array(CELL_OFFSETS, dtype=np.int64)
_OFFSETS.flags.writeable = False
#: A candidate whose squared distance exceeds reach^2 (1 + this) is beyond reach for hypot too (their
#: rounding differs by a few ulp, far less than this).
REACH_REL_MARGIN = 1e-9
#: A cell index of this size or more (|position| / cell) does not convert to int64 safely: the search refuses it.
MAX_CELL_INDEX = 2.0**62


def grid_query(points_m: np.ndarray, queries_m: np.ndarray, cell_m: float, reach_m: float | np.ndarray,
               exclude_self: bool, table_cells_per_point: int) -> tuple[np.ndarray, np.ndarray]:
    """For each of Q queries (Q, 2), the ids (Q, C) of the P >= 1 points (P, 2) in the 3 x 3 cells of side
    ``cell_m`` around it, C = 9 x the fullest cell's occupancy, and their distances |point - query| (Q, C) [m].

    A distance is inf where a slot is empty, where a point or the query is not finite, (``exclude_self``, the
    queries are the points) where the point is the query itself, and where the point is beyond ``reach_m`` of
    the query (a float, or an array (P,) per point).  The cell-start table is used when the grid's bounding box
    has at most ``table_cells_per_point`` cells per point (P + Q), the sorted-key search otherwise.
    """
    points = np.ascontiguousarray(points_m, dtype=np.float64)
    queries = points if exclude_self else np.ascontiguousarray(queries_m, dtype=np.float64)
    reach = np.atleast_1d(np.asarray(reach_m, dtype=np.float64))
    reach2 = np.ascontiguousarray(reach * reach * (1.0 + REACH_REL_MARGIN))
    if not cell_m > 0.0:
        raise ValueError(f"grid_query: cell_m must be > 0, got {cell_m}")
    key, targets, fin_q, table, order, lo, hi = _bucket(points, queries, float(cell_m), int(table_cells_per_point),
                                                         _OFFSETS)
    if not table:  # a sparse box: a stable sort of the keys and a binary search (rare: a few points far away)
        order = np.argsort(key, kind="stable")
        sorted_key = key[order]
        lo = np.searchsorted(sorted_key, targets, side="left")
        hi = np.searchsorted(sorted_key, targets, side="right")
    return _fill(points, queries, order, lo, hi, fin_q, reach2, bool(exclude_self))


def nearest_sensed(cand: np.ndarray, dist: np.ndarray, radius_m: float, max_k: int, position_m: np.ndarray,
                   speed_m_s: np.ndarray, course_rad: np.ndarray) -> tuple[np.ndarray, ...]:
    """The candidates (N, C) of each row ordered by distance (N, C), nearest first, ties in slot order (a
    stable sort; a distance that is not finite counts as inf), cut to the most any row has within ``radius_m``
    (at most ``max_k``), and the sensed UAVs' fields gathered in that order: position (N, K, 2), speed (N, K),
    course (N, K), valid (N, K) (within ``radius_m``) and ids (N, K) (-1 where not valid), the fields of
    ``neighbours.SensedUavs``.  Inputs position_m (P, 2), speed_m_s and course_rad (P,) are indexed by the ids."""
    return _nearest_sensed(np.ascontiguousarray(cand, dtype=np.int64), np.ascontiguousarray(dist, dtype=np.float64),
                           float(radius_m), int(max_k), np.ascontiguousarray(position_m, dtype=np.float64),
                           np.ascontiguousarray(speed_m_s, dtype=np.float64),
                           np.ascontiguousarray(course_rad, dtype=np.float64))


def sensed_slots(ids: np.ndarray, dist_m: np.ndarray, safe_radius_m: np.ndarray,
                 radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """From a query of the obstacles (ids and distances (N, C) of :func:`grid_query`, safe radii (M,)), the
    obstacles each agent senses (|p - c| - D_sO < ``radius_m``) as ``Obstacles.sensed_slots`` gives them:
    indices (N, S) in index order, padded with the lowest indices not sensed, and ``seen`` (N, S)."""
    return _sensed_slots(np.ascontiguousarray(ids, dtype=np.int64), np.ascontiguousarray(dist_m, dtype=np.float64),
                         np.ascontiguousarray(safe_radius_m, dtype=np.float64), float(radius_m))


@numba.njit(cache=True)
def _bucket(points: np.ndarray, queries: np.ndarray, cell_m: float, table_cells_per_point: int,
            offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, np.ndarray, np.ndarray,
                                          np.ndarray]:
    """Cells floor(xy / cell) of the points and queries on one grid with a free ring around them: the points'
    cell keys (P,) (-1 where not finite), the keys of each query's nine neighbour cells (Q, 9), the queries'
    finiteness (Q,), and whether the grid has at most ``table_cells_per_point`` cells per point (P + Q); if so,
    :func:`_table_bounds`'s order and slices as well (else empty ones).  A query that is not finite is taken at
    the origin (it finds nothing).  The keys are int64 and wrap, as numpy's do, on a box of more than 2^63 cells
    (only the sorted-key search then runs, and it matches wrapped keys consistently)."""
    n_p, n_q, n_off = points.shape[0], queries.shape[0], offsets.shape[0]
    cells = np.empty((n_p + n_q, 2), np.int64)
    finite = np.empty(n_p + n_q, np.bool_)
    lo0 = lo1 = hi0 = hi1 = 0
    for i in range(n_p + n_q):
        x, y = (points[i, 0], points[i, 1]) if i < n_p else (queries[i - n_p, 0], queries[i - n_p, 1])
        finite[i] = math.isfinite(x) and math.isfinite(y)
        if not finite[i]:
            x, y = 0.0, 0.0
        fx, fy = np.floor(x / cell_m), np.floor(y / cell_m)  # floats (math.floor would give int64 and wrap)
        if abs(fx) >= MAX_CELL_INDEX or abs(fy) >= MAX_CELL_INDEX:
            raise ValueError("grid search: a position is too far out for int64 cell indices")
        c0, c1 = np.int64(fx), np.int64(fy)
        cells[i, 0], cells[i, 1] = c0, c1
        if i == 0:
            lo0, lo1, hi0, hi1 = c0, c1, c0, c1
        lo0, lo1, hi0, hi1 = min(lo0, c0), min(lo1, c1), max(hi0, c0), max(hi1, c1)
    width = hi1 - lo1 + 3
    key = np.empty(n_p, np.int64)
    for i in range(n_p):
        key[i] = (cells[i, 0] - lo0 + 1) * width + cells[i, 1] - lo1 + 1 if finite[i] else -1
    targets = np.empty((n_q, n_off), np.int64)
    for q in range(n_q):
        c0, c1 = cells[n_p + q, 0] - lo0 + 1, cells[n_p + q, 1] - lo1 + 1
        for j in range(n_off):
            targets[q, j] = (c0 + offsets[j, 0]) * width + c1 + offsets[j, 1]
    # the table's size decided in floats: the int64 product can wrap for a far-out point
    table = (float(hi0) - float(lo0) + 3.0) * (float(hi1) - float(lo1) + 3.0) <= table_cells_per_point * (n_p + n_q)
    if not table:
        none = np.empty((0, n_off), np.int64)
        return key, targets, finite[n_p:].copy(), False, np.empty(0, np.int64), none, none
    order, lo, hi = _table_bounds(key, targets, (hi0 - lo0 + 3) * width)
    return key, targets, finite[n_p:].copy(), True, order, lo, hi


@numba.njit(cache=True)
def _table_bounds(key: np.ndarray, targets: np.ndarray, n_cells: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A stable counting sort of the keys (P,) (each in [-1, n_cells)) into ``order`` (point order within a
    cell), and for each target cell (Q, 9) the slice [lo, hi) of ``order`` that holds its points."""
    n_p = key.shape[0]
    starts = np.zeros(n_cells + 2, np.int64)  # starts[c + 1]: how many keys are below cell c (-1 keys first)
    for i in range(n_p):
        starts[key[i] + 2] += 1
    for c in range(1, n_cells + 2):
        starts[c] += starts[c - 1]
    fill = starts.copy()
    order = np.empty(n_p, np.int64)
    for i in range(n_p):
        order[fill[key[i] + 1]] = i
        fill[key[i] + 1] += 1
    lo = np.empty(targets.shape, np.int64)
    hi = np.empty(targets.shape, np.int64)
    for q in range(targets.shape[0]):
        for j in range(targets.shape[1]):
            lo[q, j], hi[q, j] = starts[targets[q, j] + 1], starts[targets[q, j] + 2]
    return order, lo, hi


@numba.njit(cache=True)
def _fill(points: np.ndarray, queries: np.ndarray, order: np.ndarray, lo: np.ndarray, hi: np.ndarray,
          fin_q: np.ndarray, reach2: np.ndarray, exclude_self: bool) -> tuple[np.ndarray, np.ndarray]:
    """The candidates (Q, 9 x occupancy) of each query from its cells' slices [lo, hi) of ``order``, and their
    distances (inf where empty, not finite, itself or beyond reach)."""
    n_p, n_q, n_off = points.shape[0], queries.shape[0], lo.shape[1]
    occupancy = 0
    for q in range(n_q):
        for j in range(n_off):
            occupancy = max(occupancy, hi[q, j] - lo[q, j])
    ids = np.empty((n_q, n_off * occupancy), np.int64)
    dist = np.empty((n_q, n_off * occupancy))
    per_point = reach2.shape[0] > 1
    for q in range(n_q):
        qx, qy = queries[q, 0], queries[q, 1]
        for j in range(n_off):
            for s in range(occupancy):
                slot = lo[q, j] + s
                pid = order[min(slot, n_p - 1)]
                col = j * occupancy + s
                ids[q, col] = pid
                dist[q, col] = np.inf
                if slot >= hi[q, j] or not fin_q[q] or (exclude_self and pid == q):
                    continue
                dx, dy = points[pid, 0] - qx, points[pid, 1] - qy
                if dx * dx + dy * dy <= (reach2[pid] if per_point else reach2[0]):
                    dist[q, col] = math.hypot(dx, dy)
    return ids, dist


@numba.njit(cache=True)
def _nearest_sensed(cand: np.ndarray, dist: np.ndarray, radius_m: float, max_k: int, position: np.ndarray,
                    speed: np.ndarray, course: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                                    np.ndarray]:
    """:func:`nearest_sensed`: the longest row within the radius, then each row sorted and gathered."""
    n, c = dist.shape
    within = 0
    for i in range(n):
        count = 0
        for j in range(c):
            count += dist[i, j] < radius_m
        within = max(within, count)
    k = min(within, max_k)
    pos = np.empty((n, k, 2))
    spd = np.empty((n, k))
    crs = np.empty((n, k))
    valid = np.empty((n, k), np.bool_)
    ids = np.empty((n, k), np.int64)
    order = np.empty(c, np.int64)
    key = np.empty(c)
    for i in range(n):
        # the finite slots sorted by distance (an insertion sort: stable, and usually there are few), then the
        # others in slot order, as inf: what a stable sort of the whole row with inf for them gives
        m_fin = 0
        for j in range(c):
            value = dist[i, j]
            if math.isfinite(value):
                m = m_fin
                while m > 0 and key[m - 1] > value:
                    order[m], key[m] = order[m - 1], key[m - 1]
                    m -= 1
                order[m], key[m] = j, value
                m_fin += 1
        m_rest = m_fin
        for j in range(c):
            if m_rest >= k:
                break
            if not math.isfinite(dist[i, j]):
                order[m_rest], key[m_rest] = j, np.inf
                m_rest += 1
        for j in range(k):
            uav = cand[i, order[j]]
            pos[i, j, 0], pos[i, j, 1] = position[uav, 0], position[uav, 1]
            spd[i, j], crs[i, j] = speed[uav], course[uav]
            valid[i, j] = key[j] < radius_m
            ids[i, j] = uav if valid[i, j] else -1
    return pos, spd, crs, valid, ids


@numba.njit(cache=True)
def _sensed_slots(ids: np.ndarray, dist: np.ndarray, safe: np.ndarray, radius_m: float) -> tuple[np.ndarray,
                                                                                                  np.ndarray]:
    """:func:`sensed_slots`: each row's sensed obstacles sorted, then the slots filled."""
    n, c = dist.shape
    m = safe.shape[0]
    near = np.empty((n, c), np.int64)  # each row's sensed obstacles, sorted (a point is in one cell: no repeats)
    count = np.zeros(n, np.int64)
    for i in range(n):
        for j in range(c):
            if dist[i, j] - safe[ids[i, j]] < radius_m:  # inf (no candidate) is never near
                value = ids[i, j]
                q = count[i]
                while q > 0 and near[i, q - 1] > value:
                    near[i, q] = near[i, q - 1]
                    q -= 1
                near[i, q] = value
                count[i] += 1
    slots = 0
    for i in range(n):
        slots = max(slots, count[i])
    pick = np.empty((n, slots), np.int64)
    seen = np.zeros((n, slots), np.bool_)
    if slots == m:  # one agent senses every obstacle: all of them, in index order, in every row
        for i in range(n):
            for j in range(m):
                pick[i, j] = j
            for q in range(count[i]):
                seen[i, near[i, q]] = True
        return pick, seen
    for i in range(n):
        for q in range(count[i]):
            pick[i, q], seen[i, q] = near[i, q], True
        q, candidate = count[i], 0  # the padding: the lowest indices the row does not sense
        for j in range(count[i] + 1):
            end = near[i, j] if j < count[i] else m
            while candidate < end and q < slots:
                pick[i, q] = candidate
                q += 1
                candidate += 1
            candidate = end + 1
    return pick, seen
