"""Path following of the operator's modes (aircraft.guidance) on the paper's unicycle: it reaches a point from
any heading, settles on a loiter circle in either direction, and never asks for more than the bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aircraft.guidance import GuidanceGains, Pose, course_to_point, distance_m, loiter, speed_accel

GAINS = GuidanceGains()
OMEGA_MAX = 0.35
A_MAX = 1.0
DT = 0.02


def _fly(pose: Pose, law, seconds: float) -> list[Pose]:
    out = [pose]
    for _ in range(round(seconds / DT)):
        omega = law(pose)
        assert abs(omega) <= OMEGA_MAX + 1e-12 and math.isfinite(omega)
        c = pose.course_rad + omega * DT
        pose = Pose(pose.north_m + pose.speed_m_s * math.cos(c) * DT, pose.east_m + pose.speed_m_s * math.sin(c) * DT,
                    pose.speed_m_s, c)
        out.append(pose)
    return out


@pytest.mark.parametrize("course_deg", [0.0, 90.0, 180.0, -135.0])
def test_course_to_point_reaches_the_point_from_any_heading(course_deg: float) -> None:
    target = (800.0, -300.0)
    track = _fly(Pose(0.0, 0.0, 20.0, math.radians(course_deg)),
                 lambda p: course_to_point(p, *target, OMEGA_MAX, GAINS), 80.0)
    assert min(distance_m(p, *target) for p in track) < 5.0


@pytest.mark.parametrize("clockwise", [True, False])
def test_loiter_settles_on_the_circle_in_the_asked_direction(clockwise: bool) -> None:
    centre, radius = (500.0, 200.0), 100.0
    track = _fly(Pose(0.0, 0.0, 20.0, 0.0), lambda p: loiter(p, *centre, radius, clockwise, OMEGA_MAX, GAINS), 200.0)
    last = track[-round(60 / DT):]  # the last minute
    r = np.array([distance_m(p, *centre) for p in last])
    assert np.abs(r - radius).max() < 3.0
    bearing = np.unwrap([math.atan2(p.east_m - centre[1], p.north_m - centre[0]) for p in last])
    assert (bearing[-1] - bearing[0] > 0) == clockwise  # clockwise = bearing grows (north -> east)


def test_speed_accel_is_bounded_and_signed() -> None:
    assert speed_accel(20.0, 25.0, A_MAX, GAINS) == pytest.approx(0.5 * A_MAX)
    assert speed_accel(20.0, 19.5, A_MAX, GAINS) == pytest.approx(-0.25)
    assert speed_accel(20.0, float("nan"), A_MAX, GAINS) == 0.0
    assert course_to_point(Pose(0.0, 0.0, 20.0, 0.0), float("nan"), 0.0, OMEGA_MAX, GAINS) == 0.0
