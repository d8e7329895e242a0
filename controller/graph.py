"""Communication graph of N followers and the virtual leader (node 0).

``adjacency[i, j] > 0`` (followers i, j in 0..N-1) means follower i receives follower j's estimates;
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
    """Weighted directed graph; ``adjacency`` shape (N, N), zero diagonal; ``leader_gain`` shape (N,)."""

    adjacency: np.ndarray
    leader_gain: np.ndarray

    def __post_init__(self) -> None:
        adj = np.asarray(self.adjacency, dtype=float)
        gain = np.asarray(self.leader_gain, dtype=float)
        n = gain.shape[0]
        if adj.shape != (n, n):
            raise GraphError(f"adjacency must be {n}x{n} for {n} followers, got shape {adj.shape}")
        if not (np.all(np.isfinite(adj)) and np.all(np.isfinite(gain))):
            raise GraphError("graph weights must be finite")
        if np.any(adj < 0) or np.any(gain < 0):
            raise GraphError("graph weights must be >= 0")
        if np.any(np.diag(adj) != 0):
            raise GraphError("adjacency must have a zero diagonal (no self-loops)")
        object.__setattr__(self, "adjacency", adj)
        object.__setattr__(self, "leader_gain", gain)

    @property
    def n(self) -> int:
        return int(self.leader_gain.shape[0])

    @staticmethod
    def from_edges(n: int, edges: list[tuple[int, int]], undirected: bool = True) -> CommGraph:
        """Build from edges (i, j) with 1-based follower ids and 0 for the leader; weight 1.

        An edge (i, 0) or (0, i) means follower i hears the leader. With ``undirected`` an edge between two
        followers is heard both ways; the leader never listens.
        """
        adj = np.zeros((n, n))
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
            adj[i - 1, j - 1] = 1.0
            if undirected:
                adj[j - 1, i - 1] = 1.0
        return CommGraph(adj, gain)

    def laplacian(self) -> np.ndarray:
        """L = diag(row sums) - adjacency, shape (N, N)."""
        return np.diag(self.adjacency.sum(axis=1)) - self.adjacency

    def unreached_followers(self) -> list[int]:
        """1-based ids of followers with no directed path from the leader (empty when a spanning tree exists)."""
        reached = self.leader_gain > 0
        while True:
            grown = reached | np.any((self.adjacency > 0) & reached[None, :], axis=1)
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
        """0-based ids of the followers that follower ``i`` (0-based) hears."""
        return np.flatnonzero(self.adjacency[i] > 0)
