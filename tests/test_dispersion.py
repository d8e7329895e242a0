"""Monte Carlo dispersions: drawn from the seed, the same in every process, strict about their ranges."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from sitl.scenario import scenario_from_table
from sitl.schema import ScenarioError
from sitl.sweep import plan

ROOT = Path(__file__).resolve().parent.parent
JSBSIM = ROOT / "scenarios" / "jsbsim_5uav.toml"
DISPERSION = {
    "start_pos_m": 10.0, "start_speed_m_s": 1.0, "start_course_deg": 5.0,
    "wind_speed_m_s": [0.0, 8.0], "wind_from_deg": [0.0, 360.0], "turbulence_severity": [1, 4],
}


def table(seed: int = 1, **dispersion: object) -> dict:
    t = tomllib.loads(JSBSIM.read_text())
    t["seed"] = seed
    t["dispersion"] = dispersion
    return t


def test_no_dispersion_changes_nothing() -> None:
    t = tomllib.loads(JSBSIM.read_text())
    assert scenario_from_table(t) == scenario_from_table(table())


def test_draw_is_within_ranges_and_repeatable() -> None:
    plain = scenario_from_table(table())
    a = scenario_from_table(table(seed=7, **DISPERSION))
    assert a == scenario_from_table(table(seed=7, **DISPERSION))  # the same seed gives the same draw everywhere
    for u0, u in zip(plain.uav, a.uav, strict=True):
        assert np.all(np.abs(np.subtract(u.start_ned_m, u0.start_ned_m)) <= 10.0)
        assert abs(u.speed_m_s - u0.speed_m_s) <= 1.0 + 1e-12
        assert abs(u.course_deg - u0.course_deg) <= 5.0
        assert u.start_ned_m != u0.start_ned_m
    wind = math.hypot(a.jsbsim.wind_north_m_s, a.jsbsim.wind_east_m_s)
    assert 0.0 <= wind <= 8.0
    assert a.jsbsim.turbulence == "milspec" and 1 <= a.jsbsim.turbulence_severity <= 4


def test_seeds_differ_and_cover_the_ranges() -> None:
    draws = [scenario_from_table(table(seed=k, **DISPERSION)) for k in range(40)]
    winds = np.array([[d.jsbsim.wind_north_m_s, d.jsbsim.wind_east_m_s] for d in draws])
    speed = np.hypot(winds[:, 0], winds[:, 1])
    # the wind blows from every quadrant and spans the speed range; severities take several values
    quadrants = {int(q) for q in np.floor(np.mod(np.arctan2(-winds[:, 1], -winds[:, 0]), 2 * np.pi) / (np.pi / 2))}
    assert quadrants == {0, 1, 2, 3}
    assert speed.min() < 2.0 and speed.max() > 6.0
    assert len({d.jsbsim.turbulence_severity for d in draws}) >= 3
    assert len({d.uav[0].start_ned_m for d in draws}) == 40


def test_wind_direction_is_where_it_blows_from() -> None:
    d = scenario_from_table(table(wind_speed_m_s=[5.0, 5.0], wind_from_deg=[270.0, 270.0]))
    assert d.jsbsim.wind_east_m_s == pytest.approx(5.0)  # a west wind blows to the east
    assert d.jsbsim.wind_north_m_s == pytest.approx(0.0, abs=1e-9)


def test_sweep_seeds_vary_the_draw(tmp_path: Path) -> None:
    path = tmp_path / "disp.toml"
    text = JSBSIM.read_text() + "\n[dispersion]\nstart_pos_m = 5.0\nwind_speed_m_s = [0.0, 8.0]\n"
    path.write_text(text)
    specs = plan(path, 3, [])
    drawn = [scenario_from_table(s.table) for s in specs]
    assert len({(d.jsbsim.wind_north_m_s, d.uav[0].start_ned_m) for d in drawn}) == 3


@pytest.mark.parametrize(("field", "value", "match"), [
    ("start_pos_m", -1.0, "dispersion.start_pos_m"),
    ("wind_speed_m_s", [5.0, 2.0], "dispersion.wind_speed_m_s"),
    ("wind_speed_m_s", [-1.0, 2.0], "dispersion.wind_speed_m_s"),
    ("turbulence_severity", [0, 9], "dispersion.turbulence_severity"),
    ("wind_gust_m_s", 1.0, "dispersion.wind_gust_m_s"),
])
def test_bad_ranges_name_the_field(field: str, value: object, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        scenario_from_table(table(**{field: value}))
