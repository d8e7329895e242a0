"""Communication graph checks and the observer on its own."""

from __future__ import annotations

import numpy as np
import pytest

from controller.graph import CommGraph, GraphError
from controller.observer import InboxRouter, LeaderEstimate, ObserverParams, initial_estimate, observer_step


def h_matrix(g: CommGraph) -> np.ndarray:
    """H = L + A0, shape (N, N): nonsingular exactly when every follower is reached from the leader."""
    return g.laplacian() + np.diag(g.leader_gain)


def test_spanning_tree_from_the_leader_is_required():
    ok = CommGraph.from_edges(4, [(0, 1), (1, 2), (2, 3), (3, 4)])
    ok.check_spanning_tree()
    assert np.linalg.matrix_rank(h_matrix(ok)) == 4
    cut = CommGraph.from_edges(4, [(0, 1), (1, 2), (3, 4)])
    with pytest.raises(GraphError, match=r"\[3, 4\]"):
        cut.check_spanning_tree()
    assert np.linalg.matrix_rank(h_matrix(cut)) < 4
    # directed: 1 hears the leader, 2 hears 1, 1 hears 3, but 3 hears nobody
    directed = CommGraph.from_edges(3, [(0, 1), (2, 1), (1, 3)], undirected=False)
    assert directed.unreached_followers() == [3]


def test_directed_reachability():
    # edge (i, j) with undirected=False means i hears j
    g = CommGraph.from_edges(3, [(0, 1), (2, 1), (3, 2)], undirected=False)
    assert g.unreached_followers() == []
    g = CommGraph.from_edges(3, [(0, 1), (1, 2), (3, 2)], undirected=False)
    assert g.unreached_followers() == [2, 3]


def test_bad_edges_are_named():
    with pytest.raises(GraphError, match="node 7"):
        CommGraph.from_edges(3, [(0, 7)])
    with pytest.raises(GraphError, match="self-loop"):
        CommGraph.from_edges(3, [(2, 2)])


def leader_state(t: float) -> LeaderEstimate:
    """A leader turning at constant rate: position on a circle of radius v / omega."""
    v, w = 1.5, 0.1
    th = w * t
    pos = np.array([[v / w * np.sin(th), v / w * (1 - np.cos(th))]])
    return LeaderEstimate(pos, np.array([v]), np.zeros(1), np.array([th]), np.array([w]), np.array([t]))


@pytest.mark.parametrize("substep_s", [0.025, 0.01])
def test_observer_tracks_a_turning_leader_through_a_chain(substep_s):
    """Followers 2..4 hear only their predecessor; their estimates converge anyway."""
    graph = CommGraph.from_edges(4, [(0, 1), (1, 2), (2, 3), (3, 4)])
    router = InboxRouter(graph)
    params = ObserverParams(b_v1=3.0, b_v2=3.0, b_theta1=3.0, b_theta2=3.0, substep_s=substep_s)
    rng = np.random.default_rng(0)
    est = initial_estimate(rng.uniform(-3, 3, (4, 2)), rng.uniform(1, 2, 4), rng.uniform(-0.3, 0.3, 4),
                           np.zeros((4, 2)), 0.0)
    dt = 0.05
    errs = []
    for k in range(200):
        t = k * dt
        lead = leader_state(t)
        errs.append([np.hypot(*(est.position_m - lead.position_m).T).max(),
                     np.abs(est.speed_m_s - 1.5).max(), np.abs(est.course_rad - lead.course_rad).max()])
        est = observer_step(est, router.route(est, lead), t, dt, params)
    errs = np.array(errs)
    assert errs[0, 0] > 1.0
    assert np.all(errs[int(6.0 / dt):] < 1e-2), errs[int(6.0 / dt):].max(axis=0)
