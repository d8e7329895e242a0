"""The safety metrics against hand-placed positions: every UAV pair in turn is the closest one, and the obstacle
clearance is measured against radius + margin read from the scenario file itself (not from the loader's field).
"""

from __future__ import annotations

import dataclasses
import itertools
import tomllib

import numpy as np
import pytest
from conftest import SCENARIOS

from sitl.metrics import BOUND_TOL, summarize
from sitl.run import RunLog, run_scenario
from sitl.safety import obstacle_clearance, pairwise_separation, separation_events, separation_stats
from sitl.scenario import load_scenario

N_UAV = 5
#: Spacing of the far-apart layout [m] and the distance the chosen pair is brought to [m].
FAR_M = 40.0
CLOSE_M = 1.5
D_S_M = 2.0
#: Obstacle margin of the safe-radius case [m]: wider than the clearance paper_5uav keeps without one (0.69 m),
#: so a controller that keeps only the radius clear enters radius + margin.
MARGIN_M = 1.5


def layout(pair: tuple[int, int], close_m: float = CLOSE_M) -> np.ndarray:
    """Five UAVs on a line FAR_M apart, then UAV pair[1] moved to close_m east of UAV pair[0]: (1, N, 2)."""
    pos = np.column_stack([np.arange(N_UAV) * FAR_M, np.zeros(N_UAV)])
    pos[pair[1]] = pos[pair[0]] + [0.0, close_m]
    return pos[None]


PAIRS = list(itertools.combinations(range(N_UAV), 2))


@pytest.mark.parametrize("pair", PAIRS, ids=[f"{i}-{j}" for i, j in PAIRS])
def test_pairwise_separation_sees_every_pair(pair):
    sep = pairwise_separation(layout(pair))
    assert sep.shape == (1, N_UAV * (N_UAV - 1) // 2)
    assert sep.min() == pytest.approx(CLOSE_M, abs=1e-12)


@pytest.mark.parametrize("probe_m", [10.0, 1.0], ids=["pair-within-probe", "all-pairs-fallback"])
@pytest.mark.parametrize("pair", PAIRS, ids=[f"{i}-{j}" for i, j in PAIRS])
def test_separation_events_see_every_pair(pair, probe_m):
    """Within the probe radius the neighbour search finds the pair; beyond it the all-pairs fallback must."""
    close = CLOSE_M if probe_m > CLOSE_M else 3.0  # the fallback case: no pair within the probe radius
    pos = np.concatenate([layout(pair, 30.0), layout(pair, close), layout(pair, 30.0)])
    min_sep, episodes = separation_events(pos, D_S_M, probe_m)
    np.testing.assert_allclose(min_sep, [min(30.0, FAR_M), close, 30.0], atol=1e-12)
    if close < D_S_M:
        assert [(e.i, e.j, e.start, e.stop) for e in episodes] == [(*pair, 1, 2)]
        assert episodes[0].min_m == pytest.approx(close, abs=1e-12)
    else:
        assert episodes == []
    assert separation_stats(pos, D_S_M, probe_m)[1] == len(episodes)


@pytest.mark.parametrize("pair", PAIRS, ids=[f"{i}-{j}" for i, j in PAIRS])
def test_a_violation_still_open_at_the_end_is_counted(pair):
    pos = np.concatenate([layout(pair, 30.0), layout(pair, CLOSE_M), layout(pair, CLOSE_M)])
    _, episodes = separation_events(pos, D_S_M, 10.0)
    assert [(e.i, e.j, e.start, e.stop) for e in episodes] == [(*pair, 1, 3)]


def test_obstacle_clearance_sees_every_uav_and_obstacle():
    centres = np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0]])
    safe = np.array([3.0, 4.0, 5.0])
    for i, k in itertools.product(range(N_UAV), range(3)):
        pos = np.column_stack([np.arange(N_UAV) * 7.0 + 40.0, np.full(N_UAV, 50.0)])[None]
        pos[0, i] = centres[k] + [0.0, safe[k] + 0.25]
        clear = obstacle_clearance(pos, centres, safe)
        assert clear.shape == (1, N_UAV, 3)
        assert clear.min() == pytest.approx(0.25, abs=1e-12)
        assert np.unravel_index(np.argmin(clear), clear.shape) == (0, i, k)


@pytest.fixture(scope="module")
def margin_scenario(tmp_path_factory):
    """paper_5uav with a margin on every obstacle, and the safe radii computed from the file's own numbers."""
    table = tomllib.loads((SCENARIOS / "paper_5uav.toml").read_text())
    margin = MARGIN_M
    for o in table["obstacle"]:
        o["margin_m"] = margin
    from tomlgen import toml_dumps

    path = tmp_path_factory.mktemp("margin") / "margin.toml"
    path.write_text(toml_dumps(table))
    centres = np.array([o["centre_ned_m"] for o in table["obstacle"]], dtype=float)
    safe = np.array([o["radius_m"] + margin for o in table["obstacle"]], dtype=float)
    return load_scenario(path), centres, safe


def test_the_loader_adds_the_margin_to_the_safe_radius(margin_scenario):
    s, centres, safe = margin_scenario
    obst = s.obstacles()
    np.testing.assert_array_equal(obst.centre_m, centres)
    np.testing.assert_array_equal(obst.safe_radius_m, safe)


@pytest.mark.integration  # flies 60 s of a scenario
def test_the_controller_keeps_radius_plus_margin_clear(margin_scenario):
    """Flown with a margin, the clearance to radius + margin (computed here from the file) stays >= 0 and the
    summary reports exactly that clearance."""
    s, centres, safe = margin_scenario
    s = dataclasses.replace(s, duration_s=60.0)
    log: RunLog = run_scenario(s)
    d = log.position_m[:, :, None, :] - centres[None, None]
    clear = np.hypot(d[..., 0], d[..., 1]) - safe
    assert clear.min() >= 0.0
    # the obstacles are met: some UAV passes within a metre of the safe circle
    assert clear.min() < 1.0
    assert summarize(s, log)["min_obstacle_clearance_m"] == pytest.approx(float(clear.min()), abs=1e-12)


def _one_column(x: np.ndarray, bound: np.ndarray) -> dict:
    """The residual statistics of one column, written out with 1-D numpy calls."""
    ok = np.isfinite(x)
    ax, b = np.abs(x[ok]), bound[ok]
    if ax.size == 0:
        return {"samples": 0}
    return {"samples": int(ax.size), "p99": float(np.percentile(ax, 99.0)), "p99_9": float(np.percentile(ax, 99.9)),
            "max": float(ax.max()), "bound": float(b.min()), "bound_max": float(b.max()),
            "fraction_over": float(np.mean(ax > b + BOUND_TOL)),
            "max_over_bound": float((ax / b).max()) if np.all(b > 0) else None}


def test_residual_columns_in_one_batch_give_the_numbers_of_one_column_at_a_time():
    from sitl.metrics import _residual_channel, _residual_columns

    rng = np.random.default_rng(7)
    x = rng.normal(0.0, 0.3, (400, 5))
    bound = np.full_like(x, 0.5)
    bound[:, 3] = 0.0  # a zero bound (non-robust rows): no ratio
    x[17, 1] = np.nan  # a column with a gap goes one by one
    x[:, 4] = np.nan  # and one with no finite sample
    got = _residual_columns(x, bound)
    want = [_one_column(x[:, i], bound[:, i]) for i in range(5)]
    assert got == want
    assert _residual_channel(x[:, :3], bound[:, :3]) == _one_column(x[:, :3], bound[:, :3])  # all samples pooled
    assert got[3]["max_over_bound"] is None and got[4] == {"samples": 0} and got[1]["samples"] == 399


@pytest.mark.parametrize("measured_wind", [False, True])
def test_input_violations_of_an_air_relative_box_count_the_part_through_the_air(measured_wind: bool):
    """With ``input_model.air_relative`` the box bounds the command's part through the air: a ground-speed rate
    beyond a_max that a turn in the wind explains is no violation, an air-relative part beyond a_max is.  With
    ``measured_wind`` that part is taken in the wind each command was sent in (the log's wind extras)."""
    from sitl.builders import input_model_params
    from sitl.runlog import WIND_EXTRAS

    s = load_scenario(SCENARIOS / "jsbsim_5uav_tight_weather.toml",
                      ("input_model.air_relative=true", "duration_s=0.1",
                       f"input_model.measured_wind={str(measured_wind).lower()}", "input_model.wind_max_m_s=14.0"))
    n, k = s.n_uav, s.n_ticks
    log = RunLog.allocate(k, n)
    rng = np.random.default_rng(5)
    log.speed_m_s[:] = rng.uniform(16.0, 24.0, (k + 1, n))
    log.course_rad[:] = rng.uniform(-np.pi, np.pi, (k + 1, n))
    log.ticks_done = k
    model = input_model_params(s)
    wind = None
    if measured_wind:  # gusts of a few m/s on the steady wind
        gusts = np.asarray(model.wind_ned_m_s) + rng.normal(0.0, 3.0, (k + 1, n, 2))
        log.extras.update({name: gusts[..., c] for c, name in enumerate(WIND_EXTRAS)})
        wind = model.agent_wind(gusts[:k].reshape(k * n, 2))
    coupling = model.coupling(log.speed_m_s[:k].ravel(), log.course_rad[:k].ravel(), wind)
    u_air = np.stack([np.full(k * n, s.bounds.a_max_m_s2), np.full(k * n, s.bounds.omega_max_rad_s)], axis=1)
    u_air[0, 0] = s.bounds.a_max_m_s2 + 0.01  # one command beyond the box
    u = coupling.to_ground(u_air)
    log.a_cmd[:], log.omega_cmd[:] = u[:, 0].reshape(k, n), u[:, 1].reshape(k, n)
    summary = summarize(s, log)
    assert summary["max_abs_a_cmd"] > s.bounds.a_max_m_s2 + 1.0  # the turns' share of the ground speed's rate
    assert summary["input_violations"] == 1
    assert summary["max_abs_a_air_cmd"] == pytest.approx(s.bounds.a_max_m_s2 + 0.01)
    plain = summarize(dataclasses.replace(s, input_model=dataclasses.replace(s.input_model, air_relative=False,
                                                                             measured_wind=False)), log)
    assert plain["max_abs_a_air_cmd"] is None and plain["input_violations"] > k * n // 4  # ground rates over a_max


def test_the_strongest_wind_counts_flown_finite_samples_and_is_null_without_air():
    """``wind_max_m_s``: the largest |wind| over the flown state rows, NaN (an unread row) left out; null for a
    log without the wind extras (a plant without air) or with none finite."""
    from sitl.runlog import WIND_EXTRAS

    s = load_scenario(SCENARIOS / "jsbsim_5uav_tight_weather.toml", ("duration_s=0.1",))
    n, k = s.n_uav, s.n_ticks
    log = RunLog.allocate(k, n)
    log.ticks_done = k - 1  # the last state row is not flown
    assert summarize(s, log)["wind_max_m_s"] is None
    north, east = np.full((k + 1, n), np.nan), np.full((k + 1, n), np.nan)
    log.extras.update(dict(zip(WIND_EXTRAS, (north, east), strict=True)))
    assert summarize(s, log)["wind_max_m_s"] is None
    north[0], east[0] = 3.0, 4.0
    north[k], east[k] = 30.0, 40.0  # beyond the flown rows
    assert summarize(s, log)["wind_max_m_s"] == pytest.approx(5.0)


def test_a_measured_wind_run_without_recorded_wind_is_checked_in_the_steady_wind():
    """A plant without air records no wind; its controller then took the steady wind, and so does the input
    check (no KeyError, the same figures as with the measured wind off)."""
    s = load_scenario(SCENARIOS / "jsbsim_5uav_tight_weather.toml",
                      ("duration_s=0.1", "input_model.measured_wind=true", "input_model.wind_max_m_s=14.0"))
    n, k = s.n_uav, s.n_ticks
    log = RunLog.allocate(k, n)
    rng = np.random.default_rng(7)
    log.speed_m_s[:] = rng.uniform(16.0, 24.0, (k + 1, n))
    log.course_rad[:] = rng.uniform(-np.pi, np.pi, (k + 1, n))
    log.a_cmd[:], log.omega_cmd[:] = rng.uniform(-2.0, 2.0, (k, n)), rng.uniform(-0.35, 0.35, (k, n))
    log.ticks_done = k
    steady = dataclasses.replace(s, input_model=dataclasses.replace(s.input_model, measured_wind=False))
    got, want = summarize(s, log), summarize(steady, log)
    assert got["max_abs_a_air_cmd"] == want["max_abs_a_air_cmd"] and got["input_violations"] == want["input_violations"]
    assert got["wind_max_m_s"] is None
