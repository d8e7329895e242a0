"""Scenario overrides, in one place: ``--set KEY.PATH=VALUE`` items applied to a scenario's TOML table before it is
type-checked.  Used by ``sitl run``, ``sitl plant`` / ``sitl agent`` and ``sitl sweep``, so a key means the same
everywhere.

KEY.PATH is a dotted key; a number selects an item of an array of tables (``uav.0.speed_m_s``,
``obstacle.1.radius_m``).  VALUE is read as TOML (``3``, ``1.5``, ``"text"``, ``[1, 2]``); a bare word that is not
TOML is taken as a string (``method=dmpc``).  An unknown key is left to the loader, which names it.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sitl.schema import ScenarioError

#: A dotted key: a name, then names or item indices.
KEY_PATTERN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z0-9_]+)*")


def parse_value(raw: str) -> Any:
    """A --set value: TOML, or the bare text as a string."""
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


def parse_set(item: str) -> tuple[str, Any]:
    """``KEY.PATH=VALUE`` -> (key, value); ScenarioError naming the item when it is not of that form."""
    key, sep, raw = item.partition("=")
    key = key.strip()
    if not sep or not KEY_PATTERN.fullmatch(key):
        raise ScenarioError(f"--set {item!r}: expected KEY=VALUE with a dotted key, e.g. --set duration_s=10")
    return key, parse_value(raw.strip())


def assign(table: dict[str, Any], key: str, value: Any) -> None:
    """Set dotted ``key`` (array items by index) in a scenario table, in place."""
    parts = key.split(".")
    cur: Any = table
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        if isinstance(cur, list):
            if not (part.isdigit() and int(part) < len(cur)):
                raise ScenarioError(f"--set {key}: {'.'.join(parts[:depth + 1])} is not in the scenario "
                                    f"({'.'.join(parts[:depth])} has {len(cur)} items, from 0)")
            if last:
                cur[int(part)] = value
            cur = cur[int(part)]
        elif isinstance(cur, dict):
            if last:
                cur[part] = value
            cur = cur.setdefault(part, {})
        else:
            raise ScenarioError(f"--set {key}: {'.'.join(parts[:depth])} is a value, not a table")


def apply_sets(table: dict[str, Any], sets: Sequence[str]) -> dict[str, Any]:
    """``table`` with every ``--set`` item applied in order (in place; returned for convenience)."""
    for item in sets:
        assign(table, *parse_set(item))
    return table


def read_table(path: str | Path) -> dict[str, Any]:
    """The TOML table of a scenario file; ScenarioError naming the file and what is wrong."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read the scenario file ({exc.strerror})") from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML (not UTF-8 text: {exc.reason} at byte {exc.start})") from exc
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML ({exc})") from exc
