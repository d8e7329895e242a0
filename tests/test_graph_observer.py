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


def test_one_substep_of_the_super_twisting_channels_by_hand():
    """One explicit-Euler substep of DESIGN section 3's observer for one follower hearing only the leader
    (a_10 = 1), written out by hand, with four different gains so that each one shows:

        s_v = v0_1 - v0_0 = 1.0 - 2.0 = -1,  s_t = wrap(th0_1 - th0_0) = 0.0 - 0.5 = -0.5   (outside the layers)
        v0'  = -b_v1 |s_v|^(1/2) sgn(s_v) + a0_1 = +b_v1,        a0' = -b_v2 sgn(s_v) = +b_v2
        th0' = -b_t1 |s_t|^(1/2) sgn(s_t) + w0_1 = +b_t1 sqrt(0.5) + 0.2,   w0' = +b_t2
        X' = v0 [cos, sin](th0) - alpha sgn(X - p_0), the sign term solved at the end of the step.
    """
    h = 0.01
    params = ObserverParams(alpha_m_s=2.0, b_v1=1.5, b_v2=1.1, b_theta1=1.3, b_theta2=0.9, substep_s=h)
    router = InboxRouter(CommGraph.from_edges(1, [(0, 1)]))
    est = LeaderEstimate(np.array([[1.0, -1.0]]), np.array([1.0]), np.array([0.3]), np.array([0.0]),
                         np.array([0.2]), np.zeros(1))
    leader = LeaderEstimate(np.zeros((1, 2)), np.array([2.0]), np.zeros(1), np.array([0.5]), np.zeros(1),
                            np.zeros(1))
    nxt = observer_step(est, router.route(est, leader), 0.0, h, params)
    assert nxt.speed_m_s[0] == pytest.approx(1.0 + h * (0.3 + 1.5 * 1.0), abs=1e-15)
    assert nxt.accel_m_s2[0] == pytest.approx(0.3 + h * 1.1, abs=1e-15)
    assert nxt.course_rad[0] == pytest.approx(0.0 + h * (0.2 + 1.3 * np.sqrt(0.5)), abs=1e-15)
    assert nxt.course_rate_rad_s[0] == pytest.approx(0.2 + h * 0.9, abs=1e-15)
    # position: drift h v0 [cos 0, sin 0] = (0.01, 0), then the sign term moves each axis by h alpha = 0.02
    # towards the leader (at about (0.02, 0.01) at the end of the step, farther than 0.02 on both axes)
    np.testing.assert_allclose(nxt.position_m[0], [1.0 + h * 1.0 - 2.0 * h, -1.0 + 2.0 * h], atol=1e-15)
    assert nxt.stamp_s[0] == pytest.approx(h)


def test_inside_the_layer_the_channels_are_linear():
    """|s| < layer: |s|^(1/2) sgn(s) becomes s / layer^(1/2) and sgn(s) becomes s / layer (observer docstring)."""
    h = 0.01
    params = ObserverParams(b_v1=1.5, b_v2=1.1, b_theta1=1.3, b_theta2=0.9, layer_v_m_s=0.2,
                            layer_theta_rad=0.1, substep_s=h)
    router = InboxRouter(CommGraph.from_edges(1, [(0, 1)]))
    est = LeaderEstimate(np.zeros((1, 2)), np.array([2.05]), np.zeros(1), np.array([0.53]), np.zeros(1),
                         np.zeros(1))
    leader = LeaderEstimate(np.zeros((1, 2)), np.array([2.0]), np.zeros(1), np.array([0.5]), np.zeros(1),
                            np.zeros(1))
    nxt = observer_step(est, router.route(est, leader), 0.0, h, params)
    s_v, s_t = 0.05, 0.03
    assert nxt.speed_m_s[0] == pytest.approx(2.05 - h * 1.5 * s_v / np.sqrt(0.2), abs=1e-14)
    assert nxt.accel_m_s2[0] == pytest.approx(-h * 1.1 * s_v / 0.2, abs=1e-14)
    assert nxt.course_rad[0] == pytest.approx(0.53 - h * 1.3 * s_t / np.sqrt(0.1), abs=1e-14)
    assert nxt.course_rate_rad_s[0] == pytest.approx(-h * 0.9 * s_t / 0.1, abs=1e-14)


@pytest.mark.parametrize("k", [0, 1, 3, 9])
def test_the_mean_over_neighbours_is_einsums_sum_bit_for_bit(k: int) -> None:
    """The observer's weighted sum over the K neighbours keeps einsum's order and its +0.0 start (the
    trajectories' digests depend on it): the same bytes as ``einsum("nk,snkd->snd")`` on positions laid out
    (S, N, K, 2), signed zeros and empty inboxes included."""
    from controller.observer import _weighted_sum

    rng = np.random.default_rng(k)
    w = rng.uniform(0.0, 2.0, (7, k)) * (rng.random((7, k)) < 0.7)
    pos = rng.normal(0.0, 100.0, (3, 7, k, 2))
    pos[rng.random(pos.shape) < 0.2] = -0.0
    want = np.einsum("nk,snkd->snd", w, pos)
    got = _weighted_sum(w, np.ascontiguousarray(np.moveaxis(pos, -1, 0)))
    assert got.shape == (2, 3, 7)
    assert np.moveaxis(want, -1, 0).tobytes() == got.tobytes()
