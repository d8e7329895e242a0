"""What the operator's modes fly: the target of each mode, the mission's progress, and the resulting u.

The path following itself is :mod:`aircraft.guidance` (u = (a, omega) for the plant's inner loop); this
module only chooses the target, in local NED about home:

* GUIDED (operator): fly to the guided point and loiter about it (WP_LOITER_RAD, or the radius and direction
  the command gave);
* LOITER, CIRCLE: loiter about the position where the mode was entered;
* RTL: fly home and loiter there;
* AUTO: fly the mission from its current item: NAV_WAYPOINT is reached within its param2 (or WP_RADIUS),
  NAV_LOITER_TIME loiters param1 seconds once on its circle, NAV_LOITER_UNLIM loiters for good,
  DO_CHANGE_SPEED sets the speed, NAV_RETURN_TO_LAUNCH and the end of the mission switch to RTL (as
  ArduPlane does); every item reached is reported (:attr:`Navigator.reached`);
* FBWA: wings level.
Every mode flies at the cruise speed (TRIM_ARSPD_CM, or DO_CHANGE_SPEED), inside [v_min, v_max].  Altitudes of
targets are not flown: the plant holds the altitude it flies at (the formation is planar).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from aircraft.geodesy import LocalTangent
from aircraft.guidance import GuidanceGains, Pose, course_to_point, distance_m, loiter, speed_accel
from bridge.commands import CommandLimits
from bridge.mission import Mission
from bridge.modes import AUTO, CIRCLE, FBWA, GUIDED, LOITER, RTL
from bridge.wire import mavlink

M = mavlink
LOITER_ARRIVAL_TOL = 0.1
"""A NAV_LOITER_TIME starts counting once the aircraft is within (1 + this) radii of its centre."""
MISSION_EVENT = "mission"


@dataclass
class NavSettings:
    """The live settings of the operator's modes (parameters WP_LOITER_RAD, WP_RADIUS, TRIM_ARSPD_CM, NAVL1_*)."""

    cruise_speed_m_s: float
    loiter_radius_m: float = 80.0
    waypoint_radius_m: float = 90.0
    gains: GuidanceGains = field(default_factory=GuidanceGains)


@dataclass(frozen=True)
class Target:
    """A point to reach (``loiter`` False) or to loiter about (radius None = WP_LOITER_RAD)."""

    north_m: float
    east_m: float
    loiter: bool = True
    radius_m: float | None = None
    clockwise: bool = True


class Navigator:
    """The operator's modes of one UAV: target, mission progress, speed."""

    def __init__(self, tangent: LocalTangent, mission: Mission, settings: NavSettings) -> None:
        self.tangent = tangent
        self.mission = mission
        self.settings = settings
        self.speed_m_s = settings.cruise_speed_m_s
        self.target: Target | None = None
        self.reached: list[int] = []
        """Mission items reached since the endpoint last looked (it reports and empties the list)."""
        self.mode_request: int | None = None
        """A mode change the mission asks for (RTL at its end)."""
        self.events: list[tuple[float, str, str]] = []
        self._loiter_since_s: float | None = None

    def enter(self, mode: int, pose: Pose) -> None:
        """A mode was entered at ``pose``."""
        self.speed_m_s = self.settings.cruise_speed_m_s
        self._loiter_since_s = None
        if mode in (LOITER, CIRCLE):
            self.target = Target(pose.north_m, pose.east_m)
        elif mode == RTL:
            self.target = Target(0.0, 0.0)
        elif mode == AUTO:  # resume at the current item; a mission flown to its end starts again
            if not 1 <= self.mission.current < len(self.mission.items):
                self.mission.current = 1
            self.target = None
        elif mode == FBWA:
            self.target = None
        elif mode == GUIDED and self.target is None:
            self.target = Target(pose.north_m, pose.east_m)

    def goto(self, north_m: float, east_m: float, radius_m: float | None, clockwise: bool) -> None:
        self.target = Target(north_m, east_m, True, radius_m, clockwise)
        self._loiter_since_s = None

    def set_speed(self, speed_m_s: float) -> None:
        self.speed_m_s = speed_m_s

    def output(self, mode: int, pose: Pose, limits: CommandLimits, now_s: float) -> tuple[float, float]:
        """u = (a, omega) for the tick starting now."""
        g = self.settings.gains
        if mode == AUTO:
            self._advance(pose, now_s)
        speed = min(max(self.speed_m_s, limits.v_min_m_s), limits.v_max_m_s)
        a = speed_accel(pose.speed_m_s, speed, limits.a_max_m_s2, g)
        t = self.target
        if mode == FBWA or t is None:
            return a, 0.0
        if not t.loiter:
            return a, course_to_point(pose, t.north_m, t.east_m, limits.omega_max_rad_s, g)
        radius = t.radius_m if t.radius_m is not None else self.settings.loiter_radius_m
        return a, loiter(pose, t.north_m, t.east_m, radius, t.clockwise, limits.omega_max_rad_s, g)

    def _advance(self, pose: Pose, now_s: float) -> None:
        """Move the mission on past what is done; set the target of the current item."""
        items = self.mission.items
        while self.mission.current < len(items):
            c = self.mission.current
            it = items[c]
            if it.command == M.MAV_CMD_DO_CHANGE_SPEED:
                if math.isfinite(it.param2) and it.param2 > 0:
                    self.speed_m_s = it.param2
                self._next(c, now_s, "speed")
                continue
            if it.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self._next(c, now_s, "return to launch")
                self.mode_request = RTL
                return
            north, east = self.tangent.to_ned_m(it.lat_deg, it.lon_deg)
            d = distance_m(pose, north, east)
            if it.command == M.MAV_CMD_NAV_WAYPOINT:
                radius = it.param2 if it.param2 > 0 else self.settings.waypoint_radius_m
                if d <= radius:
                    self._next(c, now_s, f"waypoint reached at {d:.1f} m (radius {radius:g} m)")
                    continue
                self.target = Target(north, east, loiter=False)
                return
            radius_loiter = abs(it.param3) if it.param3 != 0 else self.settings.loiter_radius_m
            self.target = Target(north, east, True, radius_loiter, it.param3 >= 0)
            if it.command == M.MAV_CMD_NAV_LOITER_TIME:
                if self._loiter_since_s is None and d <= (1.0 + LOITER_ARRIVAL_TOL) * radius_loiter:
                    self._loiter_since_s = now_s
                if self._loiter_since_s is not None and now_s - self._loiter_since_s >= it.param1:
                    self._loiter_since_s = None
                    self._next(c, now_s, f"loitered {it.param1:g} s")
                    continue
            return
        self.mode_request = RTL  # the mission is over: ArduPlane returns home
        self.target = Target(0.0, 0.0)

    def _next(self, c: int, now_s: float, what: str) -> None:
        self.reached.append(c)
        self.events.append((now_s, MISSION_EVENT, f"mission item {c}: {what}"))
        self.mission.current = c + 1
