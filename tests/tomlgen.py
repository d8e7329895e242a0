"""Tests build scenario variants as dicts and write them with the stack's own TOML writer."""

from __future__ import annotations

from sitl.tomlio import dumps as toml_dumps

__all__ = ["toml_dumps"]
