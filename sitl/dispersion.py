"""Monte Carlo dispersions: a scenario's ``[dispersion]`` table drawn from its seed.

The table gives ranges; :func:`apply_dispersion` draws one sample from ``numpy.random.default_rng(seed)`` and
returns the scenario with the drawn values in place, so every process that loads the same file and seed flies
the same draw (the plant and agent processes of a MAVLink run load the file each):

- ``start_pos_m`` [m]: each follower's start moved by a uniform offset in [-r, r] on north and east;
- ``start_speed_m_s`` [m/s]: start speed plus a uniform offset in [-r, r] (clipped to the speed bounds);
- ``start_course_deg`` [deg]: start course plus a uniform offset in [-r, r];
- ``wind_speed_m_s`` [lo, hi] and ``wind_from_deg`` [lo, hi]: a steady wind of a uniform speed from a uniform
  direction (the direction it blows from, clockwise from north), replacing ``jsbsim.wind_*``;
- ``turbulence_severity`` [lo, hi]: MIL-F-8785C severity drawn uniformly from the integers lo..hi; hi > 0 turns
  on ``jsbsim.turbulence = "milspec"`` (a draw of 0 turns it off).

A table with all ranges at zero (the default) changes nothing.  The draw order is fixed (starts, then wind,
then turbulence) so that adding a range to a table does not change the draws before it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sitl.schema import ScenarioError

if TYPE_CHECKING:
    from sitl.scenario import Scenario

#: MIL-F-8785C severities JSBSim knows (0 = off).
MAX_SEVERITY = 7
#: A drawn start must keep this much more than the safety distance from every other UAV [m]; draws that do not
#: are drawn again (deterministically), at most ``MAX_REDRAWS`` times.
START_CLEARANCE_MARGIN_M = 1.0
MAX_REDRAWS = 100


@dataclass(frozen=True)
class DispersionSpec:
    """Ranges of the draw (see the module docstring); zero ranges draw nothing."""

    start_pos_m: float = 0.0
    start_speed_m_s: float = 0.0
    start_course_deg: float = 0.0
    wind_speed_m_s: tuple[float, float] = (0.0, 0.0)
    wind_from_deg: tuple[float, float] = (0.0, 360.0)
    turbulence_severity: tuple[int, int] = (0, 0)

    @property
    def active(self) -> bool:
        return bool(self.start_pos_m or self.start_speed_m_s or self.start_course_deg
                    or self.wind_speed_m_s[1] > 0 or self.turbulence_severity[1] > 0)


def validate_dispersion(d: DispersionSpec) -> None:
    """Signs and ranges; raises ScenarioError naming the field."""
    for name in ("start_pos_m", "start_speed_m_s", "start_course_deg"):
        value = getattr(d, name)
        if not (math.isfinite(value) and value >= 0):
            raise ScenarioError(f"dispersion.{name}: must be a finite number >= 0, got {value}")
    for name in ("wind_speed_m_s", "wind_from_deg", "turbulence_severity"):
        lo, hi = getattr(d, name)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ScenarioError(f"dispersion.{name}: must be [low, high] with low <= high, got [{lo}, {hi}]")
    if d.wind_speed_m_s[0] < 0:
        raise ScenarioError(f"dispersion.wind_speed_m_s: must be >= 0, got {d.wind_speed_m_s[0]}")
    if not 0 <= d.turbulence_severity[0] <= d.turbulence_severity[1] <= MAX_SEVERITY:
        raise ScenarioError(f"dispersion.turbulence_severity: must lie in 0..{MAX_SEVERITY}, "
                            f"got {list(d.turbulence_severity)}")


def _starts_clear(starts: np.ndarray, d_s_m: float) -> bool:
    gap = np.hypot(*(starts[:, None, :] - starts[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(gap, np.inf)
    return bool(gap.min() > d_s_m + START_CLEARANCE_MARGIN_M) if len(starts) > 1 else True


def apply_dispersion(s: Scenario) -> Scenario:
    """The scenario ``s`` with one draw of its ``[dispersion]`` table (``s`` itself when nothing is dispersed)."""
    d = s.dispersion
    validate_dispersion(d)
    if not d.active:
        return s
    rng = np.random.default_rng(s.seed)
    uavs = s.uav
    base = np.array([u.start_ned_m for u in uavs], dtype=float)
    for _ in range(MAX_REDRAWS):
        moved = base + rng.uniform(-d.start_pos_m, d.start_pos_m, base.shape)
        if _starts_clear(moved, s.safety.d_s_m):
            break
    else:
        raise ScenarioError(f"dispersion.start_pos_m: {MAX_REDRAWS} draws of {d.start_pos_m} m all start two UAVs "
                            "inside safety.d_s_m of each other")
    d_speed = rng.uniform(-d.start_speed_m_s, d.start_speed_m_s, len(uavs))
    d_course = rng.uniform(-d.start_course_deg, d.start_course_deg, len(uavs))
    b = s.bounds
    new_uavs = tuple(
        dataclasses.replace(
            u,
            start_ned_m=(float(moved[k, 0]), float(moved[k, 1])),
            speed_m_s=float(np.clip(u.speed_m_s + d_speed[k], b.v_min_m_s, b.v_max_m_s)),
            course_deg=float(u.course_deg + d_course[k]),
        )
        for k, u in enumerate(uavs)
    )
    j = s.jsbsim
    wind = float(rng.uniform(*d.wind_speed_m_s))
    wind_from = math.radians(float(rng.uniform(*d.wind_from_deg)))
    lo, hi = d.turbulence_severity
    severity = int(rng.integers(lo, hi + 1))
    if d.wind_speed_m_s[1] > 0:  # blowing towards wind_from + 180 degrees
        j = dataclasses.replace(j, wind_north_m_s=-wind * math.cos(wind_from),
                                wind_east_m_s=-wind * math.sin(wind_from))
    if hi > 0:
        j = dataclasses.replace(j, turbulence="milspec" if severity > 0 else "none",
                                turbulence_severity=severity if severity > 0 else j.turbulence_severity)
    return dataclasses.replace(s, uav=new_uavs, jsbsim=j)
