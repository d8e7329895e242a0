"""``--set`` overrides, one setter for every command: dotted keys, array items by index, TOML values."""

from __future__ import annotations

from pathlib import Path

import pytest

from sitl.overrides import apply_sets, parse_set
from sitl.scenario import load_scenario
from sitl.schema import ScenarioError
from sitl.sweep import plan

PAPER = Path(__file__).resolve().parent.parent / "scenarios" / "paper_5uav.toml"


@pytest.mark.parametrize(("item", "key", "value"), [
    ("duration_s=10", "duration_s", 10),
    ("hocbf.k4=1.5", "hocbf.k4", 1.5),
    ("method=dmpc", "method", "dmpc"),  # a bare word is a string
    ('mavlink.clock="wall"', "mavlink.clock", "wall"),
    ("uav.0.start_ned_m=[1.0, 2.0]", "uav.0.start_ned_m", [1.0, 2.0]),
])
def test_an_item_is_a_dotted_key_and_a_toml_value(item: str, key: str, value: object) -> None:
    assert parse_set(item) == (key, value)


def test_array_items_are_set_by_index_in_run_and_sweep_alike() -> None:
    s = load_scenario(PAPER, ["uav.0.speed_m_s=1.6", "obstacle.1.radius_m=2.5"])
    assert s.uav[0].speed_m_s == 1.6 and s.uav[1].speed_m_s != 1.6 and s.obstacle[1].radius_m == 2.5
    (spec,) = plan(PAPER, 1, ["uav.0.speed_m_s=1.6"])
    assert spec.table["uav"][0]["speed_m_s"] == 1.6


@pytest.mark.parametrize(("item", "message"), [
    ("duration_s", "expected KEY=VALUE"),
    ("=3", "expected KEY=VALUE"),
    ("uav.9.speed_m_s=1", "uav.9 is not in the scenario (uav has 5 items, from 0)"),
    ("uav.x.speed_m_s=1", "uav.x is not in the scenario"),
    ("duration_s.x=1", "duration_s is a value, not a table"),
])
def test_a_bad_item_names_itself(item: str, message: str) -> None:
    with pytest.raises(ScenarioError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_scenario(PAPER, [item])


def test_an_unknown_key_is_named_by_the_loader() -> None:
    with pytest.raises(ScenarioError, match=r"hocbf\.k9"):
        load_scenario(PAPER, ["hocbf.k9=1"])


def test_overrides_apply_in_order() -> None:
    table = apply_sets({"a": {"b": 1}}, ["a.b=2", "a.b=3", "c=x"])
    assert table == {"a": {"b": 3}, "c": "x"}
