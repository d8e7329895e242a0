"""Strict loading of nested TOML tables into frozen dataclasses.

Each dataclass field's annotation is the schema: ``float`` (an int is accepted), ``int`` (a bool is not),
``bool``, ``str``, ``tuple[float, ...]`` / ``tuple[float, float]``, ``tuple[Sub, ...]`` (an array of tables), a
nested dataclass (a table), and ``X | None``.  An unknown key, a missing required key or a wrong type raises
one :class:`ScenarioError` that names the field by its dotted path.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from typing import Any, TypeVar

T = TypeVar("T")


class ScenarioError(ValueError):
    """A scenario file is malformed; the message names the field and says what is expected."""


def _type_name(tp: Any) -> str:
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if dataclasses.is_dataclass(tp):
        return "a table"
    return str(tp)


def _convert(value: Any, tp: Any, path: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _convert(value, inner[0], path)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{path}: expected a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise ScenarioError(f"{path}: must be finite, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{path}: expected an integer, got {value!r}")
        return int(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{path}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{path}: expected a string, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, list):
            raise ScenarioError(f"{path}: expected an array, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{path}[{k}]") for k, v in enumerate(value))
        if len(value) != len(args):
            raise ScenarioError(f"{path}: expected an array of {len(args)} items, got {len(value)}")
        return tuple(_convert(v, a, f"{path}[{k}]") for k, (v, a) in enumerate(zip(value, args, strict=True)))
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ScenarioError(f"{path}: expected a table, got {value!r}")
        return load_table(tp, value, path)
    raise TypeError(f"schema type {tp!r} at {path} is not supported")  # a programming error, not user input


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """The field types of a table's dataclass (resolved once per class: a 10^4-UAV file has 10^4 [[uav]] tables)."""
    return typing.get_type_hints(cls)


def load_table(cls: type[T], table: dict[str, Any], path: str = "") -> T:
    """Build dataclass ``cls`` from ``table``; ``path`` prefixes field names in error messages."""
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        where = f"[{path}]" if path else "the top level"
        raise ScenarioError(
            f"{_join(path, unknown[0])}: unknown key in {where}; allowed keys: {', '.join(sorted(fields))}"
        )
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        sub = _join(path, name)
        if name not in table:
            no_default = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
            if no_default:
                raise ScenarioError(f"{sub}: missing required key ({_type_name(hints[name])})")
            continue
        kwargs[name] = _convert(table[name], hints[name], sub)
    try:
        return cls(**kwargs)
    except ScenarioError:
        raise
    except ValueError as exc:
        raise ScenarioError(f"{path or 'scenario'}: {exc}") from exc


def params_from_spec(cls: type[T], *specs: object, **extra: object) -> T:
    """``cls`` built from the fields of ``specs`` that it shares by name, plus ``extra``; a name that two specs
    share is an error (which one is meant would be unclear)."""
    shared: dict[str, object] = {}
    for f in dataclasses.fields(cls):
        found = [spec for spec in specs if hasattr(spec, f.name)]
        if len(found) > 1:
            raise TypeError(f"{cls.__name__}.{f.name} is on {len(found)} of the specs given")
        if found:
            shared[f.name] = getattr(found[0], f.name)
    return cls(**{**shared, **extra})


def _join(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name


def table_of(cls: type, name: str, doc: str, *, keep: tuple[str, ...] = (), drop: tuple[str, ...] = (),
             defaults: dict[str, Any] | None = None, extra: tuple[tuple[str, Any, Any], ...] = ()) -> type:
    """A scenario table's dataclass made from the fields of ``cls``: same names, types and defaults, so that they
    are written once, in ``cls``.  ``keep`` (all when empty) and ``drop`` choose the fields (those the scenario
    fills in from other tables are dropped); ``defaults`` replaces a default where the file's differs on purpose;
    ``extra`` adds (name, type, default) fields that only the file has."""
    hints = typing.get_type_hints(cls)
    defaults = defaults or {}
    fields: list[tuple[str, Any, Any]] = []
    for f in dataclasses.fields(cls):
        if f.name in drop or (keep and f.name not in keep):
            continue
        if f.name in defaults:
            fields.append((f.name, hints[f.name], dataclasses.field(default=defaults[f.name])))
        elif f.default is not dataclasses.MISSING:
            fields.append((f.name, hints[f.name], dataclasses.field(default=f.default)))
        elif f.default_factory is not dataclasses.MISSING:
            fields.append((f.name, hints[f.name], dataclasses.field(default_factory=f.default_factory)))
        else:
            fields.append((f.name, hints[f.name]))
    fields += [(n, tp, dataclasses.field(default=d)) for n, tp, d in extra]
    return dataclasses.make_dataclass(name, fields, frozen=True,
                                      namespace={"__doc__": doc, "__module__": "sitl.tables"})

