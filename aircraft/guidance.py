"""Path following for the operator's modes: course to a point, loiter about a point, hold a speed.

Each function turns the aircraft's planar state and a target into the same plant input the formation
controller gives, u = (a [m/s^2], omega [rad/s]), for the same inner loop (:mod:`aircraft.autopilot`): it is
the outer navigation layer of an autopilot, not a second autopilot.  Frame: local NED about home (north_m,
east_m), course clockwise from north [rad], omega > 0 turns right.

* speed: a = clip((v_target - v) / tau, -a_lim, a_lim).
* course to a point (L1 guidance, as ArduPlane's ``AP_L1_Control``): L1 = damping * period * V / pi,
  eta = wrap(bearing to the point - course) limited to +-pi/2, lateral acceleration 2 V^2 sin(eta) / L1,
  so omega = 2 V sin(eta) / L1.
* loiter (an L1-style circle follower, written as a vector field): the desired course at bearing gamma from
  the centre and distance r is gamma + s (pi/2 + atan(k (r - R) / R)), s = +1 clockwise / -1
  counter-clockwise; omega = s V / max(r, R) (the circle's own turn rate) + k_course wrap(desired - course).
Every omega is clipped to +-omega_max and every a to +-a_lim, and nothing non-finite comes out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class GuidanceGains:
    """Gains of the navigation layer (ArduPlane's NAVL1_PERIOD / NAVL1_DAMPING for the L1 part)."""

    l1_period_s: float = 17.0
    l1_damping: float = 0.75
    loiter_capture_gain: float = 1.5
    """k of the loiter vector field: how sharply the desired course turns towards the circle."""
    course_gain_1_s: float = 1.0
    """omega per rad of course error in loiter [1/s]."""
    speed_time_constant_s: float = 2.0
    speed_accel_fraction: float = 0.5
    """The speed is changed at up to this fraction of a_max."""

    def __post_init__(self) -> None:
        for name in ("l1_period_s", "l1_damping", "loiter_capture_gain", "course_gain_1_s", "speed_time_constant_s",
                     "speed_accel_fraction"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"GuidanceGains.{name} must be > 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class Pose:
    """The planar state path following reads."""

    north_m: float
    east_m: float
    speed_m_s: float
    course_rad: float


def wrap(angle_rad: float) -> float:
    """Wrap to (-pi, pi]."""
    return math.pi - (math.pi - angle_rad) % (2.0 * math.pi)


def _clip(x: float, bound: float) -> float:
    return min(max(x, -bound), bound) if math.isfinite(x) else 0.0


def speed_accel(speed_m_s: float, target_m_s: float, a_max_m_s2: float, gains: GuidanceGains) -> float:
    """a [m/s^2] that brings the speed to ``target_m_s``."""
    return _clip((target_m_s - speed_m_s) / gains.speed_time_constant_s, gains.speed_accel_fraction * a_max_m_s2)


def distance_m(pose: Pose, north_m: float, east_m: float) -> float:
    return math.hypot(north_m - pose.north_m, east_m - pose.east_m)


def course_to_point(pose: Pose, north_m: float, east_m: float, omega_max_rad_s: float, gains: GuidanceGains) -> float:
    """omega [rad/s] that turns the course onto the point (L1 guidance)."""
    v = max(pose.speed_m_s, 1.0)
    l1_m = gains.l1_damping * gains.l1_period_s * v / math.pi
    bearing = math.atan2(east_m - pose.east_m, north_m - pose.north_m)
    eta = min(max(wrap(bearing - pose.course_rad), -0.5 * math.pi), 0.5 * math.pi)
    return _clip(2.0 * v * math.sin(eta) / l1_m, omega_max_rad_s)


def loiter(pose: Pose, north_m: float, east_m: float, radius_m: float, clockwise: bool, omega_max_rad_s: float,
           gains: GuidanceGains) -> float:
    """omega [rad/s] that flies onto, then around, the circle of ``radius_m`` about the point."""
    s = 1.0 if clockwise else -1.0
    dn, de = pose.north_m - north_m, pose.east_m - east_m
    r = math.hypot(dn, de)
    gamma = math.atan2(de, dn)  # bearing of the aircraft from the centre
    desired = gamma + s * (0.5 * math.pi + math.atan(gains.loiter_capture_gain * (r - radius_m) / radius_m))
    omega = s * pose.speed_m_s / max(r, radius_m) + gains.course_gain_1_s * wrap(desired - pose.course_rad)
    return _clip(omega, omega_max_rad_s)
