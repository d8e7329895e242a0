"""Tests build scenario variants as dicts and write them with the stack's own TOML writer.

``variant(base, overrides)`` is a committed scenario with dotted-path overrides applied: ``"uav.0.speed_m_s"``
indexes the array of tables, and the value ``DELETE`` removes the key.
"""

from __future__ import annotations

import copy
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from sitl.overrides import assign
from sitl.tomlio import dumps as toml_dumps

__all__ = ["DELETE", "SCENARIOS", "set_path", "toml_dumps", "variant"]

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
class _Delete:
    """The type of ``DELETE``: its repr names it, so test ids are the same in every process."""

    def __repr__(self) -> str:
        return "DELETE"


#: An override value that removes the key.
DELETE = _Delete()


def set_path(d: dict[str, Any], path: str, v: Any) -> dict[str, Any]:
    """Set (with the stack's own ``--set`` setter: missing tables are made) or, with ``DELETE``, remove the dotted
    ``path`` of ``d`` in place; returns ``d``."""
    if v is not DELETE:
        assign(d, path, v)
        return d
    keys = re.findall(r"[^.\[\]]+", path)
    cur: Any = d
    for k in keys[:-1]:
        cur = cur[int(k)] if k.isdigit() else cur[k]
    del cur[int(keys[-1]) if keys[-1].isdigit() else keys[-1]]
    return d


def variant(base: str, overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``scenarios/<base>.toml`` as a dict, with ``overrides`` applied in order."""
    d = copy.deepcopy(tomllib.loads((SCENARIOS / f"{base}.toml").read_text()))
    for path, value in overrides.items():
        set_path(d, path, value)
    return d
