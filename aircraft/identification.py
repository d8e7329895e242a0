"""Identification of the inner loop as the outer loop sees it: what (a, omega) the aircraft really reaches.

Pure numpy on logged samples (no JSBSim): the bench (``bench/identify_inner_loop.py``) flies the plant and hands
the samples here.  Units: speeds [m/s], accelerations [m/s^2], course rates [rad/s], times [s].

- :func:`binned_mean`: the mean of y in speed bins (e.g. the achieved acceleration under an idle-throttle
  command, which gives the reachable deceleration a_min(v)).
- :func:`step_lag`: dead time and first-order time constant of a step response (time to 10 % and to 63 %).
- :func:`per_tick_change`: |x_k+1 - x_k| / dt of a residual, the rate its observer's error bound is built on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Fractions of a step's final value at which the dead time and the time constant are read.
DEAD_TIME_FRACTION = 0.1
TIME_CONSTANT_FRACTION = 1.0 - np.exp(-1.0)


def binned_mean(x: np.ndarray, y: np.ndarray, centres: np.ndarray, half_width: float) -> np.ndarray:
    """Mean of y over the samples with |x - centre| <= half_width, per centre (NaN for an empty bin)."""
    out = np.full(centres.shape, np.nan)
    for k, c in enumerate(centres):
        sel = np.abs(x - c) <= half_width
        if sel.any():
            out[k] = float(np.mean(y[sel]))
    return out


@dataclass(frozen=True)
class StepLag:
    """Dead time (first reach of 10 % of the step) and first-order time constant (63 % minus the dead time)."""

    dead_time_s: float
    time_constant_s: float


def step_lag(t_s: np.ndarray, y: np.ndarray, t_step_s: float, y0: float, y1: float) -> StepLag:
    """Lag of the response y(t) to a step of the command from y0 to y1 at ``t_step_s`` (NaN if never reached)."""
    frac = (y - y0) / (y1 - y0)
    after = t_s >= t_step_s

    def first(level: float) -> float:
        hit = np.flatnonzero(after & (frac >= level))
        return float(t_s[hit[0]] - t_step_s) if hit.size else float("nan")

    dead = first(DEAD_TIME_FRACTION)
    return StepLag(dead, first(TIME_CONSTANT_FRACTION) - dead)


def per_tick_change(x: np.ndarray, dt_s: float) -> np.ndarray:
    """|x_k+1 - x_k| / dt along axis 0 (finite samples only, flattened)."""
    d = np.abs(np.diff(x, axis=0)) / dt_s
    return d[np.isfinite(d)]
