"""Small shared helpers: angle wrapping and saturation."""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray:
    """Wrap angles to (-pi, pi]; exactly +pi stays +pi and -pi maps to +pi (one side, deterministic)."""
    return np.pi - np.mod(np.pi - angle_rad, TWO_PI)


def sat_sign(x: np.ndarray | float, layer: float) -> np.ndarray:
    """sgn(x) when ``layer`` is 0, else the boundary-layer saturation clip(x / layer, -1, 1)."""
    if layer <= 0.0:
        return np.sign(x)
    return np.minimum(np.maximum(np.multiply(x, 1.0 / layer), -1.0), 1.0)
