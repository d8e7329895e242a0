"""Writing scenario tables back to TOML (the standard library reads TOML but does not write it).

Enough for scenario files: scalars, arrays, inline tables for nested tables inside a table, ``[table]`` for
top-level tables and ``[[name]]`` for top-level arrays of tables.  ``tomllib.loads(dumps(d)) == d``.
"""

from __future__ import annotations

import math
from typing import Any


class TomlWriteError(TypeError):
    """A value has no TOML form here; the message names its key."""


def _value(v: Any, key: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        escaped = v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
        return f'"{escaped}"'
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x, f'{key}.{k}')}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x, f"{key}[{i}]") for i, x in enumerate(v)) + "]"
    raise TomlWriteError(f"{key}: {type(v).__name__} has no TOML form")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def dumps(data: dict[str, Any]) -> str:
    """A TOML document for ``data`` (top-level scalars first, then tables, then arrays of tables)."""
    lines = [f"{k} = {_value(v, k)}" for k, v in data.items() if not isinstance(v, dict) and not _is_table_array(v)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_value(vv, f'{k}.{kk}')}" for kk, vv in v.items()]
    for k, v in data.items():
        if _is_table_array(v):
            for i, item in enumerate(v):
                lines += ["", f"[[{k}]]"] + [f"{kk} = {_value(vv, f'{k}[{i}].{kk}')}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"
