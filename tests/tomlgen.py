"""A tiny TOML writer for tests that build scenario variants (no TOML writer in the standard library)."""

from __future__ import annotations


def toml_dumps(data: dict) -> str:
    """A tiny TOML writer for the test variants (tables, arrays of tables, scalars, arrays, inline tables)."""

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace('"', '\\"') + '"'
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    lines, tables = [], []
    for k, v in data.items():
        if isinstance(v, dict):
            tables.append((k, v, False))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v) and k in ("uav", "obstacle"):
            tables.append((k, v, True))
        else:
            lines.append(f"{k} = {value(v)}")
    for k, v, many in tables:
        for item in v if many else [v]:
            lines.append(f"\n[[{k}]]" if many else f"\n[{k}]")
            lines.extend(f"{kk} = {value(vv)}" for kk, vv in item.items())
    return "\n".join(lines) + "\n"
