"""Small shared helpers: angle wrapping (arrays and plain floats) and saturation; angles in rad."""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray:
    """Wrap angles to (-pi, pi]; exactly +pi stays +pi and -pi maps to +pi (one side, deterministic)."""
    return np.pi - np.mod(np.pi - angle_rad, TWO_PI)


def wrap_angle_float(angle_rad: float) -> float:
    """:func:`wrap_angle` of one float without numpy, for scalar hot paths (the autopilot's inner loop).

    Same convention; computed by ``fmod``, so beyond about 0.5 rad it can differ from :func:`wrap_angle` in the
    last bit.  The JSBSim trajectories depend on this exact rounding: do not swap one for the other.
    """
    a = math.fmod(angle_rad + math.pi, TWO_PI)
    if a <= 0.0:
        a += TWO_PI
    return a - math.pi


def sat_sign(x: np.ndarray | float, layer: float) -> np.ndarray:
    """sgn(x) when ``layer`` is 0, else the boundary-layer saturation clip(x / layer, -1, 1)."""
    if layer <= 0.0:
        return np.sign(x)
    return np.minimum(np.maximum(np.multiply(x, 1.0 / layer), -1.0), 1.0)
