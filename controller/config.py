"""Checking the controller's parameter dataclasses: one error type and the finite-number check.

Pure Python (no I/O, no numpy needed): every ``*Params.__post_init__`` of ``controller/`` (and the disturbance
models of ``aircraft/``) raises :class:`ConfigError` through these helpers, with a message that names the field.
"""

from __future__ import annotations

import math
from collections.abc import Iterable


class ConfigError(ValueError):
    """A parameter is out of its range; the message names it and gives the value."""


def check_finite(name: str, value: float, *, zero_ok: bool = False) -> None:
    """ConfigError unless ``value`` is a finite number > 0 (>= 0 with ``zero_ok``)."""
    if not (math.isfinite(value) and (value >= 0 if zero_ok else value > 0)):
        raise ConfigError(f"{name} must be a finite number {'>=' if zero_ok else '>'} 0, got {value}")


def check_fields(params: object, names: Iterable[str], *, zero_ok: bool = False) -> None:
    """:func:`check_finite` on each named field of ``params``."""
    for name in names:
        check_finite(name, getattr(params, name), zero_ok=zero_ok)
