"""The safety of a run's flown samples: pairwise separation, obstacle clearance and the episodes of a violation,
exact for any swarm size (a neighbour search, widened when a sample has no close pair; a k-d tree for large swarms),
computed once per log (:func:`safety_trace`) for the summary, the recording, its events and the figures.

Shapes: positions (T, N, 2) [m]; separations (T,) or (T, P); clearances (T, N) or (T, N, M) [m].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.neighbours import GRID_MIN_UAVS, sense_uavs
from sitl.runlog import RunLog


def pairwise_separation(position_m: np.ndarray) -> np.ndarray:
    """Horizontal distances of all UAV pairs per sample: (T, N, 2) -> (T, P) with P = N (N-1) / 2."""
    n = position_m.shape[1]
    iu, ju = np.triu_indices(n, 1)
    d = position_m[:, iu, :] - position_m[:, ju, :]
    return np.hypot(d[..., 0], d[..., 1])


#: Largest N for which all pairs of one tick are compared at once.
BRUTE_FORCE_MAX_UAVS = 256


def _nearest_all_pairs(pos: np.ndarray) -> float:
    """Smallest pairwise distance of one tick's positions (N, 2), all pairs, row blocks to bound memory."""
    n = pos.shape[0]
    best = np.inf
    block = max(1, BRUTE_FORCE_MAX_UAVS**2 // max(n, 1))
    for lo in range(0, n, block):
        d = pos[lo:lo + block, None, :] - pos[None, :, :]
        dist = np.hypot(d[..., 0], d[..., 1])
        rows = np.arange(lo, min(lo + block, n))
        dist[rows - lo, rows] = np.inf
        best = min(best, float(dist.min()))
    return best


#: How much the search radius grows each time a sample has no pair within it.
PROBE_GROWTH = 4.0


def _nearest_farther(pos: np.ndarray, radius_m: float) -> float:
    """Smallest pairwise distance of one tick's positions (N, 2) that has no pair within ``radius_m``: the
    neighbour search again with a radius PROBE_GROWTH times larger until a pair is found (exact: every pair
    within the radius is compared), all pairs for a small swarm or once the radius spans the swarm."""
    n = pos.shape[0]
    finite = pos[np.all(np.isfinite(pos), axis=1)]
    span = float(np.ptp(finite, axis=0).max()) if finite.shape[0] > 1 else 0.0
    zeros = np.zeros(n)
    r = radius_m
    while n >= GRID_MIN_UAVS and r < span:
        r *= PROBE_GROWTH
        sensed = sense_uavs(pos, zeros, zeros, r)
        if sensed.valid.any():
            d = sensed.position_m - pos[:, None, :]
            return float(np.where(sensed.valid, np.hypot(d[..., 0], d[..., 1]), np.inf).min())
    return _nearest_all_pairs(pos)


@dataclass(frozen=True)
class SeparationEpisode:
    """UAVs i < j (0-based) closer than D_s from sample ``start`` to ``stop`` (exclusive); ``min_m`` the closest."""

    i: int
    j: int
    start: int
    stop: int
    min_m: float


class _PairEpisodes:
    """Episodes of pairs closer than D_s, built sample by sample from the pairs (i < j) closer at each."""

    def __init__(self) -> None:
        self._open: dict[tuple[int, int], tuple[int, float]] = {}
        self._done: list[SeparationEpisode] = []

    def update(self, k: int, current: dict[tuple[int, int], float]) -> None:
        """Sample k's close pairs with their distances [m]."""
        for pair, dd in current.items():
            start, low = self._open.get(pair, (k, np.inf))
            self._open[pair] = (start, min(low, dd))
        for pair in [p for p in self._open if p not in current]:
            start, low = self._open.pop(pair)
            self._done.append(SeparationEpisode(pair[0], pair[1], start, k, low))

    def close(self, t_n: int) -> list[SeparationEpisode]:
        """Every episode, those still open ending at ``t_n``, by start."""
        out = self._done + [SeparationEpisode(p[0], p[1], a, t_n, low) for p, (a, low) in self._open.items()]
        return sorted(out, key=lambda e: (e.start, e.i, e.j))


def separation_events(position_m: np.ndarray, d_s_m: float, probe_radius_m: float,
                      ) -> tuple[np.ndarray, list[SeparationEpisode]]:
    """Per-sample smallest pairwise distance (T,) and every episode of a pair closer than d_s_m, for positions
    (T, N, 2), without forming all N^2 pairs per sample.

    Pairs within ``probe_radius_m`` come from the neighbour search (a grid for large N); a sample with no pair
    that close searches again with a larger radius (:func:`_nearest_farther`), so the result is exact for any N.
    """
    t_n, n = position_m.shape[:2]
    if n < 2:
        return np.full(t_n, np.inf), []
    if n >= GRID_MIN_UAVS and np.isfinite(position_m).all():
        return _separation_events_tree(position_m, d_s_m)
    radius = max(probe_radius_m, d_s_m)
    zeros = np.zeros(n)
    min_sep = np.empty(t_n)
    episodes = _PairEpisodes()
    for k in range(t_n):
        pos = position_m[k]
        sensed = sense_uavs(pos, zeros, zeros, radius)
        d = sensed.position_m - pos[:, None, :]
        dist = np.where(sensed.valid, np.hypot(d[..., 0], d[..., 1]), np.inf)
        nearest = float(dist.min()) if dist.size else np.inf
        min_sep[k] = nearest if np.isfinite(nearest) else _nearest_farther(pos, radius)
        i_idx, slot = np.nonzero(dist < d_s_m)
        current: dict[tuple[int, int], float] = {}
        for i, j, dd in zip(i_idx, sensed.ids[i_idx, slot], dist[i_idx, slot], strict=True):
            current[(int(min(i, j)), int(max(i, j)))] = float(dd)
        episodes.update(k, current)
    return min_sep, episodes.close(t_n)


def _separation_events_tree(position_m: np.ndarray, d_s_m: float) -> tuple[np.ndarray, list[SeparationEpisode]]:
    """:func:`separation_events` of a large swarm (finite positions) with a k-d tree per sample: each UAV's
    nearest neighbour and the pairs within D_s come from the tree, their distances are taken again with
    ``np.hypot`` (the same numbers as the all-pairs path)."""
    from scipy.spatial import cKDTree  # only large swarms need it

    t_n = position_m.shape[0]
    min_sep = np.empty(t_n)
    episodes = _PairEpisodes()
    for k in range(t_n):
        pos = position_m[k]
        tree = cKDTree(pos)
        _, nn = tree.query(pos, k=2)
        d = pos[nn[:, 1]] - pos
        min_sep[k] = float(np.hypot(d[:, 0], d[:, 1]).min())
        current: dict[tuple[int, int], float] = {}
        pairs = tree.query_pairs(d_s_m * (1.0 + TREE_RADIUS_SLACK), output_type="ndarray")
        if pairs.size:
            dp = pos[pairs[:, 0]] - pos[pairs[:, 1]]
            dist = np.hypot(dp[:, 0], dp[:, 1])
            for (i, j), dd in zip(pairs[dist < d_s_m], dist[dist < d_s_m], strict=True):
                current[(int(min(i, j)), int(max(i, j)))] = float(dd)
        episodes.update(k, current)
    return min_sep, episodes.close(t_n)


#: A k-d tree's distances may differ from np.hypot's by an ulp, so its radii and bounds are widened by this
#: fraction (the pair radius of the separation check, the bounds of the obstacle trace); exact tests follow.
TREE_RADIUS_SLACK = 1e-9


def separation_stats(position_m: np.ndarray, d_s_m: float, probe_radius_m: float) -> tuple[np.ndarray, int]:
    """Per-sample smallest pairwise distance (T,) and the number of entries into violation (see
    :func:`separation_events`)."""
    min_sep, episodes = separation_events(position_m, d_s_m, probe_radius_m)
    return min_sep, len(episodes)


def obstacle_clearance(position_m: np.ndarray, centres_m: np.ndarray, safe_radius_m: np.ndarray) -> np.ndarray:
    """|p_i - p_O| - D_sO per sample: (T, N, 2) -> (T, N, M)."""
    d = position_m[:, :, None, :] - centres_m[None, None, :, :]
    return np.hypot(d[..., 0], d[..., 1]) - safe_radius_m[None, None, :]


@dataclass(frozen=True)
class ObstacleEpisode:
    """UAV i (0-based) inside obstacle j's safe radius from sample ``start`` to ``stop`` (exclusive); ``min_m`` the
    lowest clearance (negative)."""

    i: int
    j: int
    start: int
    stop: int
    min_m: float


#: Obstacle clearances are computed this many (sample, UAV, obstacle) triples at a time (bounds the memory).
CLEARANCE_BLOCK = 1 << 22
#: Above this many obstacles a k-d tree of their centres picks the TREE_NEAREST nearest for each sample.
TREE_MIN_OBSTACLES = 8
TREE_NEAREST = 2


def obstacle_trace(position_m: np.ndarray, centres_m: np.ndarray, safe_radius_m: np.ndarray,
                   ) -> tuple[np.ndarray, list[ObstacleEpisode]]:
    """The clearance of each UAV from the nearest obstacle, (T, N) (+inf without obstacles), and every episode
    of a UAV inside an obstacle's safe radius, for positions (T, N, 2): in blocks of samples, or with a k-d tree
    of the centres above TREE_MIN_OBSTACLES obstacles (the same numbers)."""
    t_n, n = position_m.shape[:2]
    m = safe_radius_m.shape[0]
    if m > TREE_MIN_OBSTACLES and np.all(np.isfinite(position_m)):
        return _obstacle_trace_tree(position_m, centres_m, safe_radius_m)
    nearest = np.full((t_n, n), np.inf)
    inside: list[tuple[np.ndarray, ...]] = []
    step = max(1, CLEARANCE_BLOCK // max(n * m, 1))
    for lo in range(0, t_n if m else 0, step):
        c = obstacle_clearance(position_m[lo:lo + step], centres_m, safe_radius_m)
        nearest[lo:lo + step] = c.min(axis=2)
        k, i, j = np.nonzero(c < 0)
        inside.append((k + lo, i, j, c[k, i, j]))
    return nearest, _obstacle_episodes(inside)


def _obstacle_trace_tree(position_m: np.ndarray, centres_m: np.ndarray, safe_radius_m: np.ndarray,
                         ) -> tuple[np.ndarray, list[ObstacleEpisode]]:
    """:func:`obstacle_trace` of many obstacles, with a k-d tree of their centres: the clearance (as
    :func:`obstacle_clearance` takes it) of each sample's TREE_NEAREST nearest centres.  Another obstacle, at
    least as far as the last of them, can neither be nearer (its clearance is at least that distance less the
    largest safe radius) nor be entered (that needs a distance below the largest safe radius); the samples where
    the tree cannot rule that out get every obstacle's clearance."""
    from scipy.spatial import cKDTree  # only large scenarios take this path

    t_n, n = position_m.shape[:2]
    flat = position_m.reshape(-1, 2)
    dist, idx = cKDTree(centres_m).query(flat, k=TREE_NEAREST)
    d = flat[:, None, :] - centres_m[idx]
    c = np.hypot(d[..., 0], d[..., 1]) - safe_radius_m[idx]
    best = c.min(axis=1)
    r_max = float(safe_radius_m.max())
    slack = TREE_RADIUS_SLACK * (dist[:, -1] + r_max)
    unsure = (dist[:, -1] - r_max - slack <= best) | (dist[:, -1] - slack <= r_max)
    p, q = np.nonzero(c < 0)
    keep = ~unsure[p]
    inside = [(p[keep] // n, p[keep] % n, idx[p[keep], q[keep]], c[p[keep], q[keep]])]
    rows = np.flatnonzero(unsure)
    if rows.size:
        full = obstacle_clearance(flat[rows][None], centres_m, safe_radius_m)[0]
        best[rows] = full.min(axis=1)
        a, j = np.nonzero(full < 0)
        inside.append((rows[a] // n, rows[a] % n, j, full[a, j]))
    return best.reshape(t_n, n), _obstacle_episodes(inside)


def _obstacle_episodes(inside: list[tuple[np.ndarray, ...]]) -> list[ObstacleEpisode]:
    """The episodes of (sample, UAV, obstacle, clearance) entries inside a safe radius, in any order."""
    episodes: list[ObstacleEpisode] = []
    k, i, j, v = (np.concatenate(a) for a in zip(*inside, strict=True)) if inside else (np.zeros(0, int),) * 4
    if k.size:
        order = np.lexsort((k, j, i))
        k, i, j, v = k[order], i[order], j[order], v[order]
        new = np.ones(k.shape, dtype=bool)
        new[1:] = (i[1:] != i[:-1]) | (j[1:] != j[:-1]) | (k[1:] != k[:-1] + 1)
        starts = np.flatnonzero(new)
        stops = np.append(starts[1:], k.size)
        episodes = [ObstacleEpisode(int(i[a]), int(j[a]), int(k[a]), int(k[b - 1]) + 1, float(v[a:b].min()))
                    for a, b in zip(starts, stops, strict=True)]
        episodes.sort(key=lambda e: (e.start, e.i, e.j))
    return episodes


@dataclass(frozen=True)
class SafetyTrace:
    """The safety of the samples flown: smallest pairwise distance (T,) [m], each UAV's clearance from the nearest
    obstacle (T, N) [m], and the episodes of a pair closer than D_s and of a UAV inside a safe radius."""

    min_separation_m: np.ndarray
    pair_episodes: list[SeparationEpisode]
    clearance_m: np.ndarray
    obstacle_episodes: list[ObstacleEpisode]

    @property
    def collisions(self) -> int:
        """Entries into violation: per pair, and per UAV-obstacle pair."""
        return len(self.pair_episodes) + len(self.obstacle_episodes)


def safety_trace(log: RunLog, d_s_m: float, centres_m: np.ndarray, safe_radius_m: np.ndarray) -> SafetyTrace:
    """The :class:`SafetyTrace` of state rows 0..ticks_done, computed once per log and set of bounds (the summary,
    the recording, its events and the figures all read it)."""
    key = ("safety", log.ticks_done, d_s_m, centres_m.tobytes(), safe_radius_m.tobytes())
    if key not in log.derived:
        pos = log.position_m[: log.ticks_done + 1]
        min_sep, pairs = separation_events(pos, d_s_m, SAFETY_PROBE_FACTOR * d_s_m)
        clear, inside = obstacle_trace(pos, centres_m, safe_radius_m)
        log.derived[key] = SafetyTrace(min_sep, pairs, clear, inside)
    return log.derived[key]


#: Neighbour-search radius of the separation checks, in units of D_s (any value is exact; it sets the speed).
SAFETY_PROBE_FACTOR = 4.0
