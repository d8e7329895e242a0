"""Swarm-link faults (issue 7): the staleness rule's math, the in-process link's loss model, and the paper
scenario flown with 20% loss and a 100 ms delay on agent-to-agent messages."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from controller.observer import Inbox, LeaderEstimate, ObserverParams, observer_step
from controller.staleness import StalenessParams, predict_states, prediction_error_bound, sense_stale
from sitl.inproc_link import InProcessLink
from sitl.metrics import summarize
from sitl.run import run_scenario
from sitl.scenario import Scenario

PARAMS = StalenessParams(v_max_m_s=3.0, a_max_m_s2=6.0, omega_max_rad_s=3.0, da_max_m_s2=0.5, dw_max_rad_s=0.1)
#: The issue's fault case on the 20 Hz paper scenario: 2 ticks = 100 ms delay, 20% loss.
FAULT_DELAY_TICKS = 2
FAULT_LOSS = 0.2


def _unicycle(rng: np.random.Generator, p: StalenessParams, tau_s: float, steps: int) -> tuple[np.ndarray, ...]:
    """A random unicycle flown for tau_s with bounded inputs and disturbances: start state and end position."""
    v = rng.uniform(0.0, p.v_max_m_s)
    th = rng.uniform(-np.pi, np.pi)
    x = np.zeros(2)
    start = (x.copy(), v, th)
    h = tau_s / steps
    a = rng.uniform(-1, 1) * (p.a_max_m_s2 + p.da_max_m_s2)
    w = rng.uniform(-1, 1) * (p.omega_max_rad_s + p.dw_max_rad_s)
    for _ in range(steps):
        x = x + h * v * np.array([np.cos(th), np.sin(th)])
        v = float(np.clip(v + h * a, 0.0, p.v_max_m_s))
        th += h * w
    return (*start, x)


def test_prediction_error_bound_covers_bounded_motion() -> None:
    rng = np.random.default_rng(3)
    for _ in range(300):
        tau = rng.uniform(0.0, 1.5)
        p0, v0, th0, p_end = _unicycle(rng, PARAMS, tau, 200)
        pred, err = predict_states(p0[None], np.array([v0]), np.array([th0]), np.array([tau]), PARAMS)
        # first-order integration error of the reference trajectory is far below the 1e-2 allowance
        assert np.hypot(*(pred[0] - p_end)) <= err[0] + 1e-2


def test_prediction_error_bound_shape_and_limits() -> None:
    tau = np.array([0.0, 0.05, 0.5, 5.0])
    err = prediction_error_bound(tau, np.full(4, 1.5), PARAMS)
    assert err[0] == 0.0
    assert np.all(np.diff(err) > 0)
    assert err[-1] == pytest.approx((PARAMS.v_max_m_s + 1.5) * 5.0)  # the speed bound takes over
    assert err[1] == pytest.approx(0.5 * PARAMS.accel_max_m_s2 * 0.05**2)


def test_sense_stale_predicts_and_inflates() -> None:
    pos = np.array([[0.0, 0.0], [5.0, 0.0], [40.0, 0.0]])
    spd, crs = np.array([1.0, 2.0, 2.0]), np.array([0.0, np.pi / 2, np.pi])
    age = np.array([0.0, 0.5, 0.0])
    row = sense_stale(0, pos, spd, crs, age, 10.0, PARAMS)
    assert row.valid.sum() == 1 and row.ids[0, 0] == 1
    np.testing.assert_allclose(row.position_m[0, 0], [5.0, 1.0], atol=1e-12)  # 0.5 s at 2 m/s east
    assert row.margin_m[0, 0] == pytest.approx(float(prediction_error_bound(0.5, 2.0, PARAMS)))
    # a report too old to rule out a UAV now within the sensing radius is sensed, inflated
    far = sense_stale(0, pos, spd, crs, np.array([0.0, 0.0, 6.0]), 10.0, PARAMS)
    assert 2 in far.ids[0]
    fresh = sense_stale(0, pos, spd, crs, np.zeros(3), 10.0, PARAMS)
    assert np.all(fresh.margin_m == 0.0)


def _estimate(n: int, x: float, stamp: float) -> LeaderEstimate:
    return LeaderEstimate(np.full((n, 2), x), np.full(n, 1.0), np.zeros(n), np.zeros(n), np.zeros(n),
                          np.full(n, stamp))


def test_observer_drops_messages_older_than_the_bound() -> None:
    est = _estimate(1, 0.0, 10.0)
    old = Inbox(np.ones((1, 1)), LeaderEstimate(*(f[None] for f in (
        np.full((1, 2), 3.0), np.full(1, 2.0), np.zeros(1), np.full(1, 0.5), np.zeros(1), np.full(1, 8.0)))))
    bounded = ObserverParams(max_age_s=1.0)
    empty = Inbox(np.zeros((1, 1)), old.msgs)
    got = observer_step(est, old, 10.0, 0.05, bounded)
    alone = observer_step(est, empty, 10.0, 0.05, bounded)
    np.testing.assert_array_equal(got.position_m, alone.position_m)  # dead-reckoned, as with nothing heard
    heard = observer_step(est, old, 10.0, 0.05, ObserverParams())
    assert not np.allclose(heard.position_m, alone.position_m)


def test_observer_gain_scaling_is_exact_for_fresh_data() -> None:
    est = _estimate(2, 0.0, 1.0)
    msgs = LeaderEstimate(np.ones((2, 1, 2)), np.full((2, 1), 1.4), np.zeros((2, 1)), np.full((2, 1), 0.1),
                          np.zeros((2, 1)), np.full((2, 1), 1.0))
    inbox = Inbox(np.ones((2, 1)), msgs)
    a = observer_step(est, inbox, 1.0, 0.05, ObserverParams())
    b = observer_step(est, inbox, 1.0, 0.05, ObserverParams(gain_age_s=0.1))
    for f in ("position_m", "speed_m_s", "accel_m_s2", "course_rad", "course_rate_rad_s"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    stale = Inbox(np.ones((2, 1)), replace(msgs, stamp_s=np.full((2, 1), 0.8)))
    slow = observer_step(est, stale, 1.0, 0.05, ObserverParams(gain_age_s=0.1))
    fast = observer_step(est, stale, 1.0, 0.05, ObserverParams())
    assert abs(slow.accel_m_s2[0]) < abs(fast.accel_m_s2[0])  # b_2 scaled by g^2 < 1


def _faulty(s: Scenario) -> Scenario:
    return replace(s, swarm_link=replace(s.swarm_link, delay_ticks=FAULT_DELAY_TICKS, loss_prob=FAULT_LOSS))


def test_in_process_link_loses_deterministically(paper_scenario: Scenario) -> None:
    from controller.observer import InboxRouter

    s = _faulty(paper_scenario)
    a, b = (InProcessLink(s, InboxRouter(s.comm_graph())) for _ in range(2))
    np.testing.assert_array_equal(a.last_ok, b.last_ok)
    n_links = s.n_uav * s.n_uav  # senders 0..N (leader 0) to receivers 1..N, less the self-links
    frac = a.lost_count / (n_links * s.n_ticks)
    assert abs(frac - FAULT_LOSS) < 0.02
    assert np.all(a.last_ok[..., 0] == 0)  # tick 0 always arrives
    other = InProcessLink(replace(s, seed=s.seed + 1), InboxRouter(s.comm_graph()))
    assert not np.array_equal(a.last_ok, other.last_ok)


def test_paper_with_loss_and_delay_converges_and_stays_safe(paper_scenario: Scenario, paper_run) -> None:
    s = _faulty(paper_scenario)
    log = run_scenario(s)
    got = summarize(s, log)
    ideal = summarize(paper_scenario, paper_run)
    assert got["completed"]
    assert got["observer_converged_s"] is not None
    assert got["observer_settled_s"] is not None
    assert got["collisions"] == 0
    assert got["min_separation_m"] >= s.safety.d_s_m
    assert got["min_obstacle_clearance_m"] >= 0.0
    assert got["mean_formation_error_last_5s_m"] < 2 * ideal["mean_formation_error_last_5s_m"]
    again = run_scenario(s)
    np.testing.assert_array_equal(log.position_m, again.position_m)  # the loss draw is seeded
