"""The fast paths of the JSBSim / MAVLink loop give exactly what the general paths give.

- ``Autopilot.update_values`` == ``Autopilot.update``; ``JsbsimPlant.vertical`` / ``disturbance`` == the
  matching ``telemetry()`` fields;
- a hub's local swarm delivery (``as_received``) == encoding and decoding the DEBUG_FLOAT_ARRAY frame;
- the batched sensing of an agent process == ``sense_uavs`` (fresh reports) and ``sense_stale`` (reports of
  any age) on each agent's own view, and so is the in-process link's;
- ``FormationController.act`` then ``advance`` (the agent process's order) == ``step``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import controller.neighbours as nb
from aircraft.autopilot import FW110_GAINS, Autopilot, AutopilotInput
from aircraft.jsbsim_config import JsbsimPlantConfig
from aircraft.jsbsim_plant import JsbsimPlant
from bridge.lockstep import TickClock
from bridge.mapping import PlanarFix, SwarmPacket, encode_swarm, swarm_packet
from bridge.swarm import as_received
from bridge.wire import COMP_AGENT, decode, new_codec
from controller.agent import FormationController, Measurement
from controller.neighbours import GRID_MIN_PAIRS, Obstacles, SensedUavs, sense_uavs
from controller.observer import Inbox, InboxRouter, LeaderEstimate
from controller.staleness import StalenessParams, sense_stale, stack_sensed
from sitl.agent_proc import _Ears
from sitl.builders import controller_params, staleness_params
from sitl.inproc_link import InProcessLink
from sitl.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
CONTROL_DT_S = 0.02
#: The tick the sensing tests sense at (reports are up to 29 ticks older).
TICK = 100
SENSING_RADIUS_M = 100.0
#: fw110-like motion bounds for the staleness rule (v_max, a_max, omega_max, da, dw).
STALENESS = StalenessParams(28.0, 1.0, 0.35, 0.18, 0.276)


def test_update_values_is_update() -> None:
    rng = np.random.default_rng(0)
    a, b = Autopilot(FW110_GAINS, 0.01), Autopilot(FW110_GAINS, 0.01)
    first = AutopilotInput(20.0, 20.0, 0.0, 100.0, 0.0, 0.0, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0)
    a.reset(first, 100.0)
    b.reset(first, 100.0)
    for _ in range(200):
        m = AutopilotInput(*rng.uniform(-1, 1, 12) * (5, 5, 3, 5, 2, 0.5, 0.2, 3, 0.5, 0.5, 0.5, 0.1)
                           + (20, 20, 0, 100, 0, 0, 0, 0, 0, 0, 0, 0))
        cmd = rng.uniform(-1, 1, 2) * (1.0, 0.35)
        out = a.update(m, *cmd)
        raw = b.update_values(m.airspeed_m_s, m.ground_speed_m_s, m.course_rad, m.altitude_m, m.climb_rate_m_s,
                              m.roll_rad, m.pitch_rad, m.yaw_rad, m.p_rad_s, m.q_rad_s, m.r_rad_s, m.sideslip_rad,
                              m.wind_north_m_s, m.wind_east_m_s, *cmd)
        assert (out.elevator, out.aileron, out.rudder, out.throttle) == raw
        assert a.status == b.status


@pytest.mark.jsbsim
def test_vertical_and_disturbance_match_telemetry() -> None:
    cfg = JsbsimPlantConfig(north_m=(0.0, 100.0), east_m=(0.0, 0.0), course_rad=(0.0, math.pi / 2),
                            speed_m_s=(20.0, 18.0))
    with JsbsimPlant(cfg) as plant:
        for k in range(20):
            plant.step(np.array([0.5, -0.3]), np.array([0.1 * math.sin(k), 0.0]), CONTROL_DT_S)
            tel = plant.telemetry()
            down, v_down = plant.vertical()
            d_a, d_om = plant.disturbance()
            assert np.array_equal(down, tel.extras["down_m"])
            assert np.array_equal(v_down, tel.extras["velocity_down_m_s"])
            assert np.array_equal(d_a, tel.disturbance_a_m_s2)
            assert np.array_equal(d_om, tel.disturbance_omega_rad_s)


def test_local_swarm_delivery_is_the_wire() -> None:
    rng = np.random.default_rng(1)
    tx, rx = new_codec(3, COMP_AGENT), new_codec(0, COMP_AGENT)
    for k in range(300):
        values = rng.normal(0.0, 10.0 ** rng.integers(-3, 5), 10)
        p = SwarmPacket(3, k * 20000, tuple(values[:4]), tuple(values[4:]))
        wire = swarm_packet(decode(rx, encode_swarm(tx, p))[0])
        local = as_received(p)
        assert (wire.sender_id, wire.time_us) == (local.sender_id, local.time_us)
        assert np.array_equal(np.array(wire.state + wire.estimate), np.array(local.state + local.estimate))


class _SensingOnly(_Ears):
    def __init__(self, n: int, ids: tuple[int, ...]) -> None:  # only what the sensing needs
        self.n, self.ids, self.radius, self.staleness = n, ids, SENSING_RADIUS_M, STALENESS
        self.clock = TickClock(round(CONTROL_DT_S * 1000))


def _as_heard(views: np.ndarray, age_ticks: np.ndarray, ids: tuple[int, ...], k: int,
              ) -> tuple[dict[int, dict[int, SwarmPacket]], list[PlanarFix]]:
    """The swarm view (receiver -> sender -> packet; NaN rows never heard) and own fixes of tick k that hold
    ``views`` (G, n, 4) with reports ``age_ticks`` (G, n) old."""
    dt_ms = round(CONTROL_DT_S * 1000)
    view: dict[int, dict[int, SwarmPacket]] = {}
    fixes = []
    for r, i in enumerate(ids):
        view[i] = {j + 1: SwarmPacket(j + 1, int(k - age_ticks[r, j]) * dt_ms * 1000, tuple(views[r, j]), (0.0,) * 6)
                   for j in range(views.shape[1]) if j != i - 1 and np.all(np.isfinite(views[r, j]))}
        fixes.append(PlanarFix(i, k * dt_ms, *views[r, i - 1]))
    return view, fixes


@pytest.mark.parametrize("stale", [False, True])
def test_batched_sensing_is_per_agent_sensing(stale: bool) -> None:
    """Fresh reports: the batch is ``sense_uavs`` on each agent's view; reports of random ages: it is
    ``sense_stale`` on each agent's view (predicted positions, inflation margins)."""
    rng = np.random.default_rng(2)
    names = ("position_m", "speed_m_s", "course_rad", "valid", "ids", "margin_m")
    inflated = 0
    for trial in range(100):
        n = int(rng.integers(2, 25))
        ids = tuple(sorted(int(i) for i in rng.choice(np.arange(1, n + 1), size=int(rng.integers(1, n + 1)),
                                                       replace=False)))
        views = rng.uniform(-150.0, 150.0, (len(ids), n, 4))
        views[rng.random(views.shape[:2]) < 0.2] = np.nan  # never heard
        if trial % 5 == 0:
            views[:, :, :2] = np.round(views[:, :, :2] / 50.0) * 50.0  # ties in distance
        age_ticks = np.zeros((len(ids), n), dtype=int)
        if stale:
            age_ticks = rng.integers(0, 30, age_ticks.shape) * (rng.random(age_ticks.shape) < 0.7)
        for r, i in enumerate(ids):
            views[r, i - 1] = rng.uniform(-150.0, 150.0, 4)
            age_ticks[r, i - 1] = 0
        ages = age_ticks * CONTROL_DT_S
        ears = _SensingOnly(n, ids)
        view, fixes = _as_heard(views, age_ticks, ids, TICK)
        got = ears.sensed_from(ears.heard(view, TICK), fixes)
        width = max(n - 1, 1)
        for r, i in enumerate(ids):
            v = views[r]
            if stale:
                want_row = sense_stale(i - 1, v[:, :2], v[:, 2], v[:, 3], ages[r], SENSING_RADIUS_M, STALENESS)
            else:
                full = sense_uavs(v[:, :2], v[:, 2], v[:, 3], SENSING_RADIUS_M)
                want_row = SensedUavs(*(getattr(full, name)[i - 1:i] for name in names[:5]),
                                      margin_m=np.zeros((1, full.valid.shape[1])))
            for name in names:
                want = getattr(want_row, name)[0]
                m = want.shape[0]
                assert np.array_equal(getattr(got, name)[r, :m], want, equal_nan=True), (trial, name)
                pad = getattr(got, name)[r, m:width]
                assert np.all(pad == (-1 if name == "ids" else 0)), (trial, name)
        inflated += int(np.sum(got.margin_m > 0))
    assert (inflated > 100) == stale  # the stale case did exercise the inflation



def test_the_in_process_link_senses_as_each_agent_would_on_its_own_view() -> None:
    """With delay and loss, the in-process link's batched sensing of tick k is ``sense_stale`` on each agent's own
    view (its own state exact, every other UAV's from the newest packet it heard), in n - 1 slots."""
    s = load_scenario(ROOT / "scenarios" / "paper_5uav.toml",
                      ["duration_s=2.0", "swarm_link.delay_ticks=2", "swarm_link.loss_prob=0.4"])
    n, router = s.n_uav, InboxRouter(s.comm_graph())
    link = InProcessLink(s, router)
    rng = np.random.default_rng(5)
    names = ("position_m", "speed_m_s", "course_rad", "valid", "ids", "margin_m")
    states, sensed, inflated = [], 0, 0
    for k in range(12):
        st = np.column_stack([rng.uniform(-15.0, 15.0, (n, 2)), rng.uniform(1.0, 3.0, n), rng.uniform(-3.0, 3.0, n)])
        states.append(st)
        t = np.full(n, k * s.control_dt_s)
        est = LeaderEstimate(st[:, :2] + 1.0, st[:, 2], np.zeros(n), st[:, 3], np.zeros(n), t)
        leader = LeaderEstimate(np.zeros((1, 2)), np.ones(1), np.zeros(1), np.zeros(1), np.zeros(1), t[:1])
        link.publish(k, est, leader, st[:, :2], st[:, 2], st[:, 3])
        got = link.sensed(k)
        rows = []
        for r in range(n):
            src = np.array([link.last_ok[j + 1, r, max(k - link.delay, 0)] for j in range(n)])
            src[r] = k
            view = np.array([states[src[j]][j] for j in range(n)])
            rows.append(sense_stale(r, view[:, :2], view[:, 2], view[:, 3], (k - src) * s.control_dt_s,
                                    s.safety.sensing_radius_m, staleness_params(s)))
        want = stack_sensed(rows, width=n - 1)
        for name in names:
            assert np.array_equal(getattr(got, name), getattr(want, name)), (k, name)
        sensed += int(got.valid.sum())
        inflated += int(np.sum(got.margin_m > 0))
    assert link.lost_count > 0 and sensed > 20 and inflated > 10  # losses, neighbours and stale reports were there


@pytest.mark.parametrize("seed", range(4))
def test_grid_obstacle_sensing_is_the_dense_clearance_test(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Above GRID_MIN_PAIRS the grid path (and its compiled slot filling) must give exactly the slots the dense
    clearance matrix does, edge cases included (agents on a safety circle's edge, a non-finite agent, agents
    that sense nothing): the sensed obstacles in index order, then the lowest ones not sensed."""
    rng = np.random.default_rng(seed)
    n, m, radius = 3000, 60, 10.0
    assert n * m >= GRID_MIN_PAIRS
    obst = Obstacles(rng.uniform(-300.0, 300.0, (m, 2)), rng.uniform(2.0, 12.0, m))
    pos = rng.uniform(-320.0, 320.0, (n, 2))
    ang = rng.uniform(0.0, 2 * np.pi, 20)
    edge = (obst.safe_radius_m[:20] + radius)[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
    pos[:20] = obst.centre_m[:20] + edge
    pos[20] = np.nan
    want = obst.clearance_m(pos) < radius
    pick, seen = obst.sensed_slots(pos, radius)
    monkeypatch.setattr(nb, "GRID_MIN_PAIRS", 10**9)
    dense_pick, dense_seen = obst.sensed_slots(pos, radius)
    np.testing.assert_array_equal(pick, dense_pick)
    np.testing.assert_array_equal(seen, dense_seen)
    assert pick.shape[1] == want.sum(axis=1).max() >= 2 and want.sum() > n // 10
    np.testing.assert_array_equal(np.take_along_axis(want, pick, axis=1), seen)  # seen is the clearance test
    assert (seen.sum(axis=1) == want.sum(axis=1)).all()  # ... and nothing sensed is left out


@pytest.mark.parametrize("path", ["grid", "dense"])
def test_when_one_agent_senses_every_obstacle_every_row_holds_all_in_index_order(
        path: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The rows' obstacle slots as they always were: when the agent that senses most senses all M obstacles,
    every agent's slots are the M obstacles in index order (not its sensed ones first), ``seen`` the clearance
    test; so the rows keep their order and the solvers their bits."""
    rng = np.random.default_rng(2)
    n, radius = 3000, 20.0
    obst = Obstacles(np.array([[0.0, 0.0], [30.0, 0.0]]), np.array([5.0, 5.0]))
    pos = rng.uniform(-400.0, 400.0, (n, 2))
    pos[0], pos[1] = (15.0, 0.0), (-10.0, 0.0)  # agent 0 senses both, agent 1 only obstacle 0
    assert n * obst.m >= GRID_MIN_PAIRS
    if path == "dense":
        monkeypatch.setattr(nb, "GRID_MIN_PAIRS", 10**9)
    pick, seen = obst.sensed_slots(pos, radius)
    np.testing.assert_array_equal(pick, np.broadcast_to(np.arange(2), (n, 2)))
    np.testing.assert_array_equal(seen, obst.clearance_m(pos) < radius)
    assert seen[0].all() and seen[1].tolist() == [True, False]


def test_grid_sensing_of_a_far_out_uav_is_all_pairs_sensing_or_a_clear_error(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A UAV far from the rest (a box of more cells than int64 holds) takes the sorted-key search and gives the
    all-pairs answer; one too far out for int64 cell indices is refused with one error, not a wrong answer."""
    rng = np.random.default_rng(4)
    n, radius = 300, 10.0
    pos = rng.uniform(-50.0, 50.0, (n, 2))
    speed, course = np.ones(n), np.zeros(n)
    for far in ((85899345845.0, 21474836405.0), (1e19, 0.0), (3.1e10, 3.1e10)):
        pos[5] = far
        grid = sense_uavs(pos, speed, course, radius)
        with monkeypatch.context() as m:
            m.setattr(nb, "GRID_MIN_UAVS", 10**9)
            pairs = sense_uavs(pos, speed, course, radius)
        np.testing.assert_array_equal(grid.ids, pairs.ids)
        np.testing.assert_array_equal(grid.position_m[grid.valid], pairs.position_m[pairs.valid])
    pos[5] = (1e300, 0.0)
    with pytest.raises(ValueError, match="too far out"):
        sense_uavs(pos, speed, course, radius)


@pytest.mark.parametrize("max_neighbours", [None, 2])
@pytest.mark.parametrize("lookup", ["table", "search"])
def test_grid_uav_sensing_is_all_pairs_sensing(lookup: str, max_neighbours: int | None,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """From GRID_MIN_UAVS on, the grid (its cell-start table, or the sorted-key search of a sparse box) and its
    compiled nearest-first selection sense the same UAVs in the same order at the same distances as all pairs
    do, with and without a cap on the neighbours; a non-finite UAV is never sensed."""
    rng = np.random.default_rng(3)
    n, radius = 400, 12.0
    pos = rng.uniform(-150.0, 150.0, (n, 2))
    pos[7] = np.nan
    speed, course = rng.uniform(1.0, 2.0, n), rng.uniform(-np.pi, np.pi, n)
    if lookup == "search":
        monkeypatch.setattr(nb, "TABLE_CELLS_PER_POINT", 0)
    grid = sense_uavs(pos, speed, course, radius, max_neighbours)
    monkeypatch.setattr(nb, "GRID_MIN_UAVS", 10**9)
    pairs = sense_uavs(pos, speed, course, radius, max_neighbours)
    assert grid.ids.shape == pairs.ids.shape
    np.testing.assert_array_equal(grid.ids, pairs.ids)
    np.testing.assert_array_equal(grid.valid, pairs.valid)
    np.testing.assert_array_equal(grid.position_m[grid.valid], pairs.position_m[pairs.valid])
    assert grid.valid.sum() > (n if max_neighbours is None else n // 2) and not (grid.ids == 7).any()
    assert not grid.valid[7].any()


@pytest.mark.integration
def test_a_small_swarm_never_loads_numba_and_a_large_one_does() -> None:
    """Only the grid path imports the compiled search: a run of paper_5uav (5 UAVs, all pairs) leaves numba out
    of the process, one sensing step of 100 UAVs brings it in."""
    import subprocess
    import sys

    code = (
        "import dataclasses, sys; import numpy as np\n"
        "from sitl.scenario import load_scenario; from sitl.run import run_scenario\n"
        "from controller.neighbours import sense_uavs\n"
        "s = load_scenario('scenarios/paper_5uav.toml'); run_scenario(dataclasses.replace(s, duration_s=1.0))\n"
        "small = 'numba' in sys.modules\n"
        "p = np.random.default_rng(0).uniform(0, 200, (100, 2)); sense_uavs(p, np.ones(100), np.zeros(100), 10.0)\n"
        "print(small, 'numba' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
                         check=True)
    assert out.stdout.split() == ["False", "True"]


@pytest.mark.parametrize("max_k", [1, 3, 100])
def test_nearest_first_selection_is_a_stable_sort(max_k: int) -> None:
    """The compiled selection of the grid path orders each row as numpy's stable argsort does (ties in slot
    order, a distance that is not finite as inf after every finite one), cuts it to the most any row has within
    the radius, at most ``max_k``, and gathers the sensed UAVs' fields in that order."""
    from controller.grid_search import nearest_sensed

    rng = np.random.default_rng(5)
    n, c, radius, p = 300, 18, 6.0, 1000
    dist = np.round(rng.uniform(0.0, 12.0, (n, c)))  # whole metres: many ties
    dist[rng.random((n, c)) < 0.3] = np.inf
    dist[rng.random((n, c)) < 0.05] = np.nan
    cand = rng.integers(0, p, (n, c))
    position, speed, course = rng.normal(size=(p, 2)), rng.normal(size=p), np.arange(p, dtype=float)
    pos, spd, crs, valid, ids = nearest_sensed(cand, dist, radius, max_k, position, speed, course)
    clean = np.where(np.isfinite(dist), dist, np.inf)
    k = min(max_k, int(np.sum(clean < radius, axis=1).max()))
    order = np.argsort(clean, axis=1, kind="stable")[:, :k]
    want_ids, want_dist = np.take_along_axis(cand, order, axis=1), np.take_along_axis(clean, order, axis=1)
    np.testing.assert_array_equal(crs, want_ids)  # course holds each UAV's id: the order of every slot
    np.testing.assert_array_equal(valid, want_dist < radius)
    np.testing.assert_array_equal(ids, np.where(want_dist < radius, want_ids, -1))
    np.testing.assert_array_equal(pos, position[want_ids])
    np.testing.assert_array_equal(spd, speed[want_ids])


def test_act_then_advance_is_step() -> None:
    s = load_scenario(ROOT / "scenarios" / "paper_5uav.toml")
    ctrl = FormationController(controller_params(s), s.offsets_d_m())
    router = InboxRouter(s.comm_graph())
    rng = np.random.default_rng(3)
    n = s.n_uav
    state = ctrl.initial_state(rng.uniform(-5, 5, (n, 2)), rng.uniform(1, 2, n), rng.uniform(-1, 1, n), 0.0)
    obstacles = s.obstacles()
    for k in range(20):
        t = k * s.control_dt_s
        pos, spd, crs = rng.uniform(-5, 5, (n, 2)), rng.uniform(0.6, 2.9, n), rng.uniform(-3, 3, n)
        kk = router.index.shape[1]
        msgs = LeaderEstimate(rng.uniform(-5, 5, (n, kk, 2)), rng.uniform(1, 2, (n, kk)), rng.normal(0, 0.1, (n, kk)),
                              rng.uniform(-1, 1, (n, kk)), rng.normal(0, 0.1, (n, kk)), np.full((n, kk), t))
        inbox = Inbox(router.weight, msgs)
        sensed = sense_uavs(pos, spd, crs, s.safety.sensing_radius_m)
        want_state, want = ctrl.step(state, Measurement(pos, spd, crs, sensed, obstacles), inbox, t,
                                     s.control_dt_s)
        mid, got = ctrl.act(state, Measurement(pos, spd, crs, sensed, obstacles), s.control_dt_s)
        assert np.array_equal(got.u, want.u) and np.array_equal(got.u_nom, want.u_nom)
        assert mid.estimate is state.estimate  # the command used the estimate of now
        got_state = ctrl.advance(mid, inbox, t, s.control_dt_s)
        assert np.array_equal(got_state.phi, want_state.phi)
        for name in ("position_m", "speed_m_s", "accel_m_s2", "course_rad", "course_rate_rad_s", "stamp_s"):
            assert np.array_equal(getattr(got_state.estimate, name), getattr(want_state.estimate, name)), name
        state = want_state


def test_pymavlink_packs_with_the_fast_crc_and_it_is_the_same_crc() -> None:
    from pymavlink.dialects.v20 import ardupilotmega as dialect

    assert dialect.x25crc is dialect._x25crc_fast  # fastcrc is installed and found
    rng = np.random.default_rng(4)
    for n in (0, 1, 7, 64, 279):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert dialect._x25crc_fast(data).crc == dialect._x25crc_slow(data).crc


@pytest.mark.parametrize("n", [5, 80])
def test_a_packet_that_says_not_flying_the_formation_flags_that_uav_in_every_sensed_slot(n: int) -> None:
    """Both sensing paths (all pairs below GRID_MIN_UAVS, per agent above): the slot holding UAV 3 is
    non-cooperative wherever it is sorted, every other slot cooperative; with no flag set, no flags at all."""
    rng = np.random.default_rng(4)
    ids = (1, 2, 4)
    views = rng.uniform(-40.0, 40.0, (len(ids), n, 4))
    ears = _SensingOnly(n, ids)
    view, fixes = _as_heard(views, np.zeros((len(ids), n), dtype=int), ids, TICK)
    assert ears.sensed_from(ears.heard(view, TICK), fixes).cooperative is None
    for i in ids:
        view[i][3] = SwarmPacket(3, view[i][3].time_us, view[i][3].state, view[i][3].estimate, cooperative=False)
    got = ears.sensed_from(ears.heard(view, TICK), fixes)
    assert got.cooperative is not None
    np.testing.assert_array_equal(got.cooperative, got.ids != 2)
    assert np.all((got.ids == 2).sum(axis=1) == 1)
