"""Flight modes and arming of a plant endpoint, with ArduPlane's mode numbers, and who flies the UAV.

ArduPlane custom modes (HEARTBEAT.custom_mode; SET_MODE / MAV_CMD_DO_SET_MODE with param1 = 1 and param2 =
the number): MANUAL 0, CIRCLE 1, STABILIZE 2, TRAINING 3, ACRO 4, FBWA 5, FBWB 6, CRUISE 7, AUTOTUNE 8,
AUTO 10, RTL 11, LOITER 12, TAKEOFF 13, AVOID_ADSB 14, GUIDED 15, INITIALISING 16.

The modes a plant flies (:data:`FLOWN_MODES`); any other is refused (DENIED, "not simulated"):

* GUIDED is the **formation mode**: the UAV's agent flies it, with the native or the GUIDED command profile
  (an ArduPlane obeys a companion computer's attitude and speed targets only in GUIDED).  A guided goto from
  a ground station (DO_REPOSITION, SET_POSITION_TARGET_GLOBAL_INT, MISSION_ITEM_INT with current = 2) hands
  the UAV to the operator, still in GUIDED: it flies to the point and loiters there.
* LOITER: orbit the point where the mode was entered at WP_LOITER_RAD; CIRCLE: the same (ArduPlane's CIRCLE
  is a gentle loiter); RTL: fly home and loiter there; AUTO: fly the mission (:mod:`bridge.mission`), then
  RTL as ArduPlane does; FBWA: wings level, altitude and the speed held.
* Any mode change away from the formation mode, or a guided goto, takes the UAV from its agent (the agent's
  setpoints still release lockstep ticks but are not flown).  A ground station's change to GUIDED gives it
  back: the agent flies it again.  Each hand-over is an event (:attr:`ModeState.events`).

Arming: the UAV starts armed and in flight (there is no ground phase).  Arm when armed is ACCEPTED;
disarm in flight is refused with FAILED, as ArduPlane's disarm checks refuse it.  ArduPlane accepts a disarm
forced with param2 = 21196 and stops the motor; the plant cannot glide without its motor (its autopilot
holds altitude), so a forced disarm is DENIED with a STATUSTEXT that says so.

base_mode (as ArduPlane builds it): CUSTOM_MODE_ENABLED always; STABILIZE_ENABLED in every flown mode;
GUIDED_ENABLED in the navigating modes (GUIDED, AUTO, RTL, LOITER, CIRCLE); SAFETY_ARMED when armed.  Beyond
ArduPlane: AUTO_ENABLED ("the system finds its own goal positions", a flag ArduPlane never sets) while the
operator's mode flies the UAV, so that a guided goto, which keeps the mode GUIDED, is told from the formation mode.
system_status: ACTIVE when armed, STANDBY when disarmed, CRITICAL while the link-loss failsafe flies.

:func:`flies_formation` reads a HEARTBEAT that way: the agent flies the UAV only in the formation mode, without
AUTO_ENABLED and outside the failsafe (an ArduPlane, which never sets the flag, is judged by its mode).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from bridge.wire import mavlink

MANUAL, CIRCLE, STABILIZE, TRAINING, ACRO, FBWA, FBWB, CRUISE, AUTOTUNE = 0, 1, 2, 3, 4, 5, 6, 7, 8
AUTO, RTL, LOITER, TAKEOFF, AVOID_ADSB, GUIDED, INITIALISING = 10, 11, 12, 13, 14, 15, 16
MODE_NAMES = {
    MANUAL: "MANUAL", CIRCLE: "CIRCLE", STABILIZE: "STABILIZE", TRAINING: "TRAINING", ACRO: "ACRO", FBWA: "FBWA",
    FBWB: "FBWB", CRUISE: "CRUISE", AUTOTUNE: "AUTOTUNE", AUTO: "AUTO", RTL: "RTL", LOITER: "LOITER",
    TAKEOFF: "TAKEOFF", AVOID_ADSB: "AVOID_ADSB", GUIDED: "GUIDED", INITIALISING: "INITIALISING",
}
FORMATION_MODE = GUIDED
FLOWN_MODES = frozenset({GUIDED, LOITER, CIRCLE, RTL, AUTO, FBWA})
NAVIGATING_MODES = frozenset({GUIDED, AUTO, RTL, LOITER, CIRCLE})
#: MAV_CMD_COMPONENT_ARM_DISARM param2 that forces a disarm (ArduPilot's magic number).
FORCE_DISARM = 21196.0
AGENT = "agent"
OPERATOR = "operator"
OPERATOR_EVENT = "operator"
"""Kind of the events of a hand-over between agent and operator and of mode and arming changes."""


def mode_name(number: int) -> str:
    return MODE_NAMES.get(number, f"MODE({number})")


def flies_formation(custom_mode: int, base_mode: int, system_status: int) -> bool:
    """Does a plant's HEARTBEAT say its agent flies it (module docstring)?"""
    return (custom_mode == FORMATION_MODE and not base_mode & mavlink.MAV_MODE_FLAG_AUTO_ENABLED
            and system_status != mavlink.MAV_STATE_CRITICAL)


def pilot_text(custom_mode: int, base_mode: int, system_status: int) -> str:
    """Who flies a UAV whose HEARTBEAT is this, in words (for events)."""
    if system_status == mavlink.MAV_STATE_CRITICAL:
        return f"failsafe ({mode_name(custom_mode)})"
    if flies_formation(custom_mode, base_mode, system_status):
        return f"its agent ({mode_name(custom_mode)})"
    return f"the operator ({mode_name(custom_mode)})"


@dataclass
class ModeState:
    """The mode, the arming state and who flies the UAV (the agent or the operator)."""

    mode: int = FORMATION_MODE
    armed: bool = True
    pilot: str = AGENT
    events: list[tuple[float, str, str]] = field(default_factory=list)

    @property
    def agent_flies(self) -> bool:
        return self.pilot == AGENT

    def base_mode(self) -> int:
        flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode in NAVIGATING_MODES:
            flags |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if not self.agent_flies:
            flags |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        return flags

    def system_status(self, in_failsafe: bool) -> int:
        if not self.armed:
            return mavlink.MAV_STATE_STANDBY
        return mavlink.MAV_STATE_CRITICAL if in_failsafe else mavlink.MAV_STATE_ACTIVE

    def set_mode(self, number: int, now_s: float, why: str) -> int:
        """A ground station's mode change; the MAV_RESULT.  GUIDED gives the UAV back to its agent."""
        if number not in FLOWN_MODES:
            return mavlink.MAV_RESULT_DENIED
        pilot = AGENT if number == FORMATION_MODE else OPERATOR
        if number != self.mode or pilot != self.pilot:
            self._event(now_s, f"mode {mode_name(self.mode)} -> {mode_name(number)} ({why}): {pilot} flies")
        self.mode, self.pilot = number, pilot
        return mavlink.MAV_RESULT_ACCEPTED

    def take_guided(self, now_s: float, why: str) -> None:
        """A guided goto from a ground station: GUIDED, flown by the operator."""
        if self.pilot != OPERATOR or self.mode != GUIDED:
            self._event(now_s, f"mode {mode_name(self.mode)} -> GUIDED ({why}): operator flies")
        self.mode, self.pilot = GUIDED, OPERATOR

    def arm(self, arm: bool, force: bool) -> tuple[int, str]:
        """COMPONENT_ARM_DISARM: the MAV_RESULT and, when refused, why (for a STATUSTEXT)."""
        if arm == self.armed:
            return mavlink.MAV_RESULT_ACCEPTED, ""
        if not force:
            return mavlink.MAV_RESULT_FAILED, "Disarm: vehicle is flying (force with param2 = 21196)"
        return mavlink.MAV_RESULT_DENIED, "Disarm: a motor stop in flight is not simulated"

    def _event(self, now_s: float, text: str) -> None:
        self.events.append((now_s, OPERATOR_EVENT, text))
