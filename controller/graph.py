"""Communication graph of N followers and the virtual leader (node 0).

``adjacency[i, j] > 0`` (followers i, j in 0..N-1) means follower i receives follower j's estimates (stored by
rows, sparse);
``leader_gain[i] > 0`` means follower i receives the leader's exact state (the paper's a_i0).
The paper's H = L + A0 with L the Laplacian of ``adjacency`` and A0 = diag(leader_gain).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class GraphError(ValueError):
    """The graph cannot drive every follower's observer to the leader; the message names what to change."""


@dataclass(frozen=True)
class CommGraph:
    """Weighted directed graph, stored by rows: follower i (0-based) hears the followers
    ``heard[indptr[i]:indptr[i + 1]]`` (ascending) with the weights ``weight`` there; ``leader_gain`` (N,).

    Sparse, so that a swarm of 10^4 followers needs O(edges) memory and time, not O(N^2)."""

    indptr: np.ndarray
    heard: np.ndarray
    weight: np.ndarray
    leader_gain: np.ndarray

    def __post_init__(self) -> None:
        indptr = np.asarray(self.indptr, dtype=np.int64)
        heard = np.asarray(self.heard, dtype=np.int64)
        weight = np.asarray(self.weight, dtype=float)
        gain = np.asarray(self.leader_gain, dtype=float)
        n = gain.shape[0]
        if indptr.shape != (n + 1,) or indptr[0] != 0 or np.any(np.diff(indptr) < 0) or indptr[-1] != heard.size:
            raise GraphError(f"indptr must be {n + 1} non-decreasing offsets from 0 to {heard.size}")
        if weight.shape != heard.shape or np.any((heard < 0) | (heard >= n)):
            raise GraphError(f"heard must hold follower ids 0..{n - 1}, one weight each")
        if not (np.all(np.isfinite(weight)) and np.all(np.isfinite(gain))):
            raise GraphError("graph weights must be finite")
        if np.any(weight < 0) or np.any(gain < 0):
            raise GraphError("graph weights must be >= 0")
        if np.any(heard == self._rows(indptr)):
            raise GraphError("a follower must not hear itself (no self-loops)")
        for name, value in (("indptr", indptr), ("heard", heard), ("weight", weight), ("leader_gain", gain)):
            object.__setattr__(self, name, value)

    @staticmethod
    def _rows(indptr: np.ndarray) -> np.ndarray:
        return np.repeat(np.arange(indptr.size - 1), np.diff(indptr))

    @property
    def n(self) -> int:
        return int(self.leader_gain.shape[0])

    @staticmethod
    def from_edges(n: int, edges: list[tuple[int, int]], undirected: bool = True) -> CommGraph:
        """Build from edges (i, j) with 1-based follower ids and 0 for the leader; weight 1.

        An edge (i, 0) or (0, i) means follower i hears the leader. With ``undirected`` an edge between two
        followers is heard both ways; the leader never listens.
        """
        pairs: set[tuple[int, int]] = set()
        gain = np.zeros(n)
        for i, j in edges:
            for k in (i, j):
                if not 0 <= k <= n:
                    raise GraphError(f"edge ({i}, {j}) names node {k}; nodes are 0 (leader) to {n}")
            if i == j:
                raise GraphError(f"edge ({i}, {j}) is a self-loop")
            if i == 0 or j == 0:
                gain[max(i, j) - 1] = 1.0
                continue
            pairs.add((i - 1, j - 1))
            if undirected:
                pairs.add((j - 1, i - 1))
        ordered = np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)
        indptr = np.concatenate([[0], np.cumsum(np.bincount(ordered[:, 0], minlength=n))])
        return CommGraph(indptr, ordered[:, 1], np.ones(len(ordered)), gain)

    @property
    def adjacency(self) -> np.ndarray:
        """The dense (N, N) weights, ``adjacency[i, j]`` > 0 when follower i hears j (small graphs only)."""
        adj = np.zeros((self.n, self.n))
        adj[self._rows(self.indptr), self.heard] = self.weight
        return adj

    def laplacian(self) -> np.ndarray:
        """L = diag(row sums) - adjacency, shape (N, N) (dense: small graphs only)."""
        adj = self.adjacency
        return np.diag(adj.sum(axis=1)) - adj

    def unreached_followers(self) -> list[int]:
        """1-based ids of followers with no directed path from the leader (empty when a spanning tree exists)."""
        reached = self.leader_gain > 0
        rows, live = self._rows(self.indptr), self.weight > 0
        while True:
            grown = reached.copy()
            grown[rows[live & reached[self.heard]]] = True
            if np.array_equal(grown, reached):
                break
            reached = grown
        return [int(i) + 1 for i in np.flatnonzero(~reached)]

    def check_spanning_tree(self) -> None:
        """Raise GraphError unless the graph with the leader has a directed spanning tree rooted at it."""
        missing = self.unreached_followers()
        if missing:
            raise GraphError(
                "the graph has no directed spanning tree rooted at the leader: follower(s) "
                f"{missing} receive nothing that leads back to the leader; add an edge to them"
            )

    def neighbours(self, i: int) -> np.ndarray:
        """0-based ids of the followers that follower ``i`` (0-based) hears, ascending."""
        return self.heard[self.indptr[i]:self.indptr[i + 1]][self.weight[self.indptr[i]:self.indptr[i + 1]] > 0]

    def neighbour_weights(self, i: int) -> np.ndarray:
        """The weights a_ij of :meth:`neighbours` (i), in the same order."""
        w = self.weight[self.indptr[i]:self.indptr[i + 1]]
        return w[w > 0]
