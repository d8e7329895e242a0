"""The virtual leader: unicycle flown by piecewise-constant (a0, omega0) segments, no disturbance.

Speed and course are piecewise linear in time and are evaluated exactly; position is their velocity
integrated by the trapezoidal rule on a ``LEADER_STEP_S`` grid (error well below a millimetre over minutes).
After the last segment the leader holds its speed and course.
"""

from __future__ import annotations

import numpy as np

from controller.geometry import wrap_angle
from sitl.tables import LeaderSpec

#: Integration grid of the leader position [s].
LEADER_STEP_S = 0.001


class LeaderTrajectory:
    """Leader states sampled every ``sample_dt_s``: rows (north, east, speed, course, a0, omega0)."""

    def __init__(self, spec: LeaderSpec, duration_s: float, sample_dt_s: float) -> None:
        substeps = max(1, round(sample_dt_s / LEADER_STEP_S))
        n_samples = round(duration_s / sample_dt_s) + 1
        t = np.arange((n_samples - 1) * substeps + 1) * (sample_dt_s / substeps)
        starts = np.concatenate([[0.0], np.cumsum([seg.duration_s for seg in spec.segments])])
        a_seg = np.array([seg.a_m_s2 for seg in spec.segments] + [0.0])
        w_seg = np.array([seg.omega_rad_s for seg in spec.segments] + [0.0])
        v_knots = spec.speed_m_s + np.concatenate([[0.0], np.cumsum(a_seg[:-1] * np.diff(starts))])
        th_knots = np.radians(spec.course_deg) + np.concatenate([[0.0], np.cumsum(w_seg[:-1] * np.diff(starts))])
        seg = np.searchsorted(starts, t, side="right") - 1
        tau = t - starts[seg]
        a, w = a_seg[seg], w_seg[seg]
        v = v_knots[seg] + a * tau
        th = th_knots[seg] + w * tau
        vel = np.stack([v * np.cos(th), v * np.sin(th)], axis=1)
        h = sample_dt_s / substeps
        pos = np.zeros_like(vel)
        pos[1:] = np.cumsum(0.5 * h * (vel[1:] + vel[:-1]), axis=0)
        pos += np.asarray(spec.start_ned_m, dtype=float)
        pick = slice(None, None, substeps)
        self.sample_dt_s = sample_dt_s
        self.samples = np.stack(
            [pos[pick, 0], pos[pick, 1], v[pick], wrap_angle(th[pick]), a[pick], w[pick]],
            axis=1,
        )

    def state_at_index(self, k: int) -> np.ndarray:
        """(6,) at sample k (clamped to the grid)."""
        return self.samples[min(max(k, 0), self.samples.shape[0] - 1)]
