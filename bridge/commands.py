"""Plant side of the command profiles (:mod:`bridge.mapping`): what an autopilot-like endpoint does with them.

The endpoint turns the commands it accepted into the plant's input u = (a [m/s^2], omega [rad/s]) for each tick:

* a fresh native setpoint (younger than ``setpoint_timeout_s`` of sim time) is u itself;
* otherwise a is the approach to the speed target (GUIDED_CHANGE_SPEED / DO_CHANGE_SPEED, or the speed held
  when the setpoints stopped): a = clip((target - V) / dt, -rate, rate), rate = the command's |a| (0 = a_max);
  omega = g tan(phi) / V from a fresh roll target (ArduPlane drops a forced roll after ``roll_timeout_s``),
  else 0 (wings level).

Nothing non-finite or outside the limits reaches the plant: such a command is rejected (setpoints) or DENIED
(commands), counted by reason, and the previous command stays in force.

Link-loss failsafe: once the agent has been heard (an accepted native setpoint, roll target or GUIDED speed
command), the endpoint enters the failsafe when no agent command has been accepted for more than
``failsafe_after_s`` of sim time (wall mode; :class:`~bridge.plant_endpoint.PlantEndpoint` sets
:data:`FAILSAFE_AFTER_S` unless the scenario says otherwise; a bare CommandState has no time-out), or at once
when :meth:`CommandState.enter_failsafe` is called
(lockstep: the plant gave up waiting for the tick's command).  Failsafe = hold altitude (the plant always
does), hold the speed flown at entry clipped to [v_min, v_max] (approached at up to a_max), wings level
(omega = 0); the agent's old setpoints and roll target are dropped.  The next accepted agent command ends it.
Both moments are appended to :attr:`CommandState.events` as (sim time [s], kind, text).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

from bridge.mapping import (
    GCS_ACCEL_FRACTION,
    SPEED_TYPE_AIRSPEED,
    SPEED_TYPE_GROUNDSPEED,
    SPEED_UNCHANGED,
    MotionCommand,
    RollTarget,
    SpeedTarget,
    turn_for_roll,
)
from bridge.wire import mavlink

#: Relative tolerance of the bound checks: a command computed at a bound and rounded to float32 still passes.
BOUND_REL_TOL = 1e-6
#: ArduPlane drops a forced roll this long after the last SET_ATTITUDE_TARGET [s].
ROLL_TIMEOUT_S = 3.0
#: A native setpoint older than this stops acting [s of sim time]; the plant then holds speed, wings level.
SETPOINT_TIMEOUT_S = 1.0
#: Sim time without an accepted agent command after which the link-loss failsafe starts [s] (default).
FAILSAFE_AFTER_S = 0.2
FAILSAFE = "failsafe"
LINK_REGAINED = "link_regained"


@dataclass(frozen=True)
class CommandLimits:
    """What the plant accepts: |a| <= a_max, |omega| <= omega_max, speed targets in [v_min, v_max]."""

    a_max_m_s2: float
    omega_max_rad_s: float
    v_min_m_s: float
    v_max_m_s: float

    def within(self, value: float, bound: float) -> bool:
        return math.isfinite(value) and abs(value) <= bound * (1.0 + BOUND_REL_TOL)


class CommandState:
    """The commands in force at one plant endpoint and the counts of those it refused."""

    def __init__(self, limits: CommandLimits, initial_speed_m_s: float,
                 setpoint_timeout_s: float = SETPOINT_TIMEOUT_S, roll_timeout_s: float = ROLL_TIMEOUT_S,
                 failsafe_after_s: float = math.inf) -> None:
        self.limits = limits
        self.failsafe_after_s = failsafe_after_s
        self.linked = False
        """Has an agent command ever been accepted (the failsafe only guards a link that existed)?"""
        self.in_failsafe = False
        self.events: list[tuple[float, str, str]] = []
        self._agent_at_s = -math.inf
        self.setpoint_timeout_s = setpoint_timeout_s
        self.roll_timeout_s = roll_timeout_s
        self.rejected: Counter[str] = Counter()
        self._native: MotionCommand | None = None
        self._native_at_s = -math.inf
        self._roll_rad = 0.0
        self._roll_at_s = -math.inf
        self._speed_target: float | None = initial_speed_m_s
        self._speed_rate = 0.0

    @property
    def rejected_total(self) -> int:
        return int(sum(self.rejected.values()))

    def _reject(self, reason: str) -> bool:
        self.rejected[reason] += 1
        return False

    def native(self, cmd: MotionCommand, now_s: float) -> bool:
        """Take a native setpoint; False (counted) when out of bounds or non-finite."""
        lim = self.limits
        if not lim.within(cmd.a_m_s2, lim.a_max_m_s2):
            return self._reject("native.a_m_s2")
        if not lim.within(cmd.omega_rad_s, lim.omega_max_rad_s):
            return self._reject("native.omega_rad_s")
        self._native, self._native_at_s = cmd, now_s
        self._speed_target = None
        self._agent_heard(now_s)
        return True

    def roll(self, target: RollTarget, speed_m_s: float, now_s: float) -> bool:
        """Take a roll target (checked as the turn rate it means at the current speed)."""
        if not (math.isfinite(target.roll_rad) and abs(target.roll_rad) < 0.5 * math.pi):
            return self._reject("roll.roll_rad")
        if not self.limits.within(turn_for_roll(speed_m_s, target.roll_rad), self.limits.omega_max_rad_s):
            return self._reject("roll.omega_rad_s")
        self._roll_rad, self._roll_at_s = target.roll_rad, now_s
        self._agent_heard(now_s)
        return True

    def check_speed(self, target: SpeedTarget, guided: bool) -> int:
        """The MAV_RESULT a speed command's values earn (ACCEPTED or DENIED, counted), without taking it."""
        lim = self.limits
        allowed = (SPEED_TYPE_AIRSPEED,) if guided else (SPEED_TYPE_AIRSPEED, SPEED_TYPE_GROUNDSPEED)
        if target.speed_type not in allowed:
            self._reject("speed.speed_type")
            return mavlink.MAV_RESULT_DENIED
        if not guided and target.speed_m_s == SPEED_UNCHANGED:
            return mavlink.MAV_RESULT_ACCEPTED
        v = target.speed_m_s
        tol = BOUND_REL_TOL * lim.v_max_m_s
        if not (math.isfinite(v) and lim.v_min_m_s - tol <= v <= lim.v_max_m_s + tol):
            self._reject("speed.speed_m_s")
            return mavlink.MAV_RESULT_DENIED
        if guided and not (math.isfinite(target.accel_m_s2)
                           and 0.0 <= target.accel_m_s2 <= lim.a_max_m_s2 * (1.0 + BOUND_REL_TOL)):
            self._reject("speed.accel_m_s2")
            return mavlink.MAV_RESULT_DENIED
        return mavlink.MAV_RESULT_ACCEPTED

    def speed(self, target: SpeedTarget, guided: bool, now_s: float | None = None) -> int:
        """Take a speed command; returns the MAV_RESULT for its COMMAND_ACK."""
        result = self.check_speed(target, guided)
        if result != mavlink.MAV_RESULT_ACCEPTED or (not guided and target.speed_m_s == SPEED_UNCHANGED):
            return result
        rate = target.accel_m_s2 if guided else GCS_ACCEL_FRACTION * self.limits.a_max_m_s2
        self._speed_target, self._speed_rate = target.speed_m_s, rate
        if guided and now_s is not None:
            self._agent_heard(now_s)
        if not guided:
            self._native = None  # a ground station's speed command takes over from a stale stream at once
        return mavlink.MAV_RESULT_ACCEPTED

    # ---- link-loss failsafe ------------------------------------------------------------------------------
    def _agent_heard(self, now_s: float) -> None:
        self._agent_at_s = now_s
        self.linked = True
        if self.in_failsafe:
            self.in_failsafe = False
            self.events.append((now_s, LINK_REGAINED, "agent command accepted: the agent has control again"))

    def enter_failsafe(self, now_s: float, speed_m_s: float, why: str) -> None:
        """Start the failsafe now: hold this speed (clipped to the speed bounds) and altitude, wings level."""
        if self.in_failsafe:
            return
        lim = self.limits
        self.in_failsafe = True
        self._native = None
        self._roll_at_s = -math.inf
        self._speed_target = min(max(speed_m_s, lim.v_min_m_s), lim.v_max_m_s)
        self._speed_rate = 0.0
        self.events.append((now_s, FAILSAFE, f"link-loss failsafe ({why}): hold altitude and "
                                             f"{self._speed_target:.2f} m/s, wings level"))

    def output(self, speed_m_s: float, now_s: float, dt_s: float) -> tuple[float, float]:
        """u = (a, omega) for the tick starting at ``now_s`` with measured speed ``speed_m_s``."""
        if self.linked and not self.in_failsafe and now_s - self._agent_at_s > self.failsafe_after_s:
            self.enter_failsafe(now_s, speed_m_s, f"no agent command for {now_s - self._agent_at_s:.3f} s")
        if self._native is not None and now_s - self._native_at_s <= self.setpoint_timeout_s:
            return self._native.a_m_s2, self._native.omega_rad_s
        if self._speed_target is None:
            self._speed_target, self._speed_rate = speed_m_s, 0.0  # setpoints stopped: hold this speed
        rate = self._speed_rate if self._speed_rate > 0.0 else self.limits.a_max_m_s2
        a = min(max((self._speed_target - speed_m_s) / dt_s, -rate), rate)
        omega = 0.0
        if now_s - self._roll_at_s <= self.roll_timeout_s:
            omega = turn_for_roll(speed_m_s, self._roll_rad)
            bound = self.limits.omega_max_rad_s
            omega = min(max(omega, -bound), bound)  # the speed changed since the check: stay inside the box
        return a, omega
