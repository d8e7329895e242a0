"""The mission protocol of a plant endpoint (mission_type MISSION only) and the stored mission.

As on ArduPilot, item 0 is home: a download starts with it, an upload's item 0 is stored but home is not
moved by it.  Upload: MISSION_COUNT -> MISSION_REQUEST_INT for seq 0, 1, ... (each item received asks for
the next; a repeated or out-of-order item asks again for the one expected) -> MISSION_ACK ACCEPTED after the
last; the new mission replaces the old one only then.  MISSION_ITEM (float) and MISSION_ITEM_INT are both
taken.  Download: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT / MISSION_REQUEST -> the item as
MISSION_ITEM_INT / MISSION_ITEM.  MISSION_CLEAR_ALL -> MISSION_ACK ACCEPTED (home stays).
MISSION_SET_CURRENT -> MISSION_CURRENT.

Refused, with the MISSION_ACK type that says why (the stored mission is then unchanged):

* more than :data:`MAX_ITEMS` items: MAV_MISSION_NO_SPACE;
* another mission_type (fence, rally): MAV_MISSION_UNSUPPORTED;
* a command a plant does not fly (:data:`FLOWN_COMMANDS`): MAV_MISSION_UNSUPPORTED;
* a frame other than global (absolute or relative altitude): MAV_MISSION_UNSUPPORTED_FRAME;
* a latitude / longitude that is not finite, out of range, or farther than the local frame reaches from home
  (:data:`aircraft.geodesy.MAX_LOCAL_RANGE_M`; the antipode, say): MAV_MISSION_INVALID_PARAM5_X / _PARAM6_Y;
* a non-finite parameter: MAV_MISSION_INVALID_PARAM1 .. 4 or MAV_MISSION_INVALID_PARAM7.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

from aircraft.geodesy import LocalTangent
from bridge.mapping import DEG_E7
from bridge.wire import mavlink

M = mavlink
#: Largest mission accepted (home included); ArduPilot's limit depends on the board's storage.
MAX_ITEMS = 700
FLOWN_COMMANDS = frozenset({M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_NAV_LOITER_TIME,
                            M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_DO_CHANGE_SPEED})
#: Commands without a position (their x, y are not checked).
NO_POSITION = frozenset({M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_DO_CHANGE_SPEED})
GLOBAL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_INT,
                           M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
MISSION = M.MAV_MISSION_TYPE_MISSION
PARAM_ERRORS = (M.MAV_MISSION_INVALID_PARAM1, M.MAV_MISSION_INVALID_PARAM2, M.MAV_MISSION_INVALID_PARAM3,
                M.MAV_MISSION_INVALID_PARAM4)


@dataclass(frozen=True)
class MissionItem:
    """One stored item: position in degE7 (x = latitude, y = longitude), z altitude [m] in ``frame``."""

    command: int
    frame: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    autocontinue: int = 1

    @property
    def lat_deg(self) -> float:
        return self.x / DEG_E7

    @property
    def lon_deg(self) -> float:
        return self.y / DEG_E7


def _item_of(msg: mavlink.MAVLink_message) -> MissionItem:
    if msg.get_type() == "MISSION_ITEM":  # float degrees -> degE7 (non-finite values stay unusable)
        x = round(msg.x * DEG_E7) if math.isfinite(msg.x) and abs(msg.x) <= 90 else 2**31 - 1
        y = round(msg.y * DEG_E7) if math.isfinite(msg.y) and abs(msg.y) <= 180 else 2**31 - 1
    else:
        x, y = int(msg.x), int(msg.y)
    return MissionItem(int(msg.command), int(msg.frame), float(msg.param1), float(msg.param2), float(msg.param3),
                       float(msg.param4), x, y, float(msg.z), int(msg.autocontinue))


class Mission:
    """The stored mission of one UAV (item 0 = home) and the transfer in progress."""

    def __init__(self, tangent: LocalTangent, home_lat_deg: float, home_lon_deg: float, home_alt_m: float) -> None:
        self.tangent = tangent
        self.home = MissionItem(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL, 0.0, 0.0, 0.0, 0.0,
                                round(home_lat_deg * DEG_E7), round(home_lon_deg * DEG_E7), home_alt_m)
        self.items: list[MissionItem] = [self.home]
        self.current = 0
        self.rejected: Counter[str] = Counter()
        self._upload: list[MissionItem] | None = None
        self._upload_count = 0
        self._partner: tuple[int, int] = (0, 0)

    # ---- upload -------------------------------------------------------------------------------------
    def count(self, msg: mavlink.MAVLink_message) -> list[mavlink.MAVLink_message]:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.mission_type != MISSION:
            return [self._ack(src, M.MAV_MISSION_UNSUPPORTED, msg.mission_type, "mission.type")]
        if msg.count > MAX_ITEMS:
            return [self._ack(src, M.MAV_MISSION_NO_SPACE, reason="mission.no_space")]
        if msg.count == 0:
            self.clear()
            return [self._ack(src, M.MAV_MISSION_ACCEPTED)]
        self._upload, self._upload_count, self._partner = [], int(msg.count), src
        return [self._request(0)]

    def item(self, msg: mavlink.MAVLink_message) -> list[mavlink.MAVLink_message]:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.mission_type != MISSION:
            return [self._ack(src, M.MAV_MISSION_UNSUPPORTED, msg.mission_type, "mission.type")]
        if self._upload is None or src != self._partner:
            self.rejected["mission.no_upload"] += 1
            return []
        expected = len(self._upload)
        if msg.seq != expected:
            self.rejected["mission.sequence"] += 1
            return [self._request(expected)]
        item = _item_of(msg)
        error = self._invalid(item) if msg.seq > 0 else None
        if error is not None:
            self._upload = None
            return [self._ack(src, error, reason=f"mission.{M.enums['MAV_MISSION_RESULT'][error].name.lower()}")]
        self._upload.append(item)
        if len(self._upload) < self._upload_count:
            return [self._request(len(self._upload))]
        self.items = [self.home, *self._upload[1:]]
        self.current = min(self.current, len(self.items) - 1)
        self._upload = None
        return [self._ack(src, M.MAV_MISSION_ACCEPTED)]

    def _invalid(self, it: MissionItem) -> int | None:
        if it.command not in FLOWN_COMMANDS:
            return M.MAV_MISSION_UNSUPPORTED
        for k, p in enumerate((it.param1, it.param2, it.param3, it.param4)):
            if not math.isfinite(p) and not (it.command == M.MAV_CMD_NAV_WAYPOINT and k == 3):  # yaw may be NaN
                return PARAM_ERRORS[k]
        if it.command in NO_POSITION:
            return None
        if it.frame not in GLOBAL_FRAMES:
            return M.MAV_MISSION_UNSUPPORTED_FRAME
        if abs(it.x) > 90 * DEG_E7:
            return M.MAV_MISSION_INVALID_PARAM5_X
        if abs(it.y) > 180 * DEG_E7 or not self.tangent.within_range(it.lat_deg, it.lon_deg):
            return M.MAV_MISSION_INVALID_PARAM6_Y
        if not math.isfinite(it.z):
            return M.MAV_MISSION_INVALID_PARAM7
        return None

    # ---- download, clear, current -------------------------------------------------------------------
    def count_msg(self, target: tuple[int, int], mission_type: int) -> mavlink.MAVLink_message:
        n = len(self.items) if mission_type == MISSION else 0
        return M.MAVLink_mission_count_message(target[0], target[1], n, mission_type)

    def request_list(self, msg: mavlink.MAVLink_message) -> list[mavlink.MAVLink_message]:
        return [self.count_msg((msg.get_srcSystem(), msg.get_srcComponent()), msg.mission_type)]

    def request(self, msg: mavlink.MAVLink_message) -> list[mavlink.MAVLink_message]:
        """MISSION_REQUEST_INT / MISSION_REQUEST -> MISSION_ITEM_INT / MISSION_ITEM (or an error ACK)."""
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.mission_type != MISSION:
            return [self._ack(src, M.MAV_MISSION_UNSUPPORTED, msg.mission_type, "mission.type")]
        if not 0 <= msg.seq < len(self.items):
            return [self._ack(src, M.MAV_MISSION_INVALID_SEQUENCE, reason="mission.sequence")]
        it = self.items[msg.seq]
        current = int(msg.seq == self.current)
        if msg.get_type() == "MISSION_REQUEST":
            return [M.MAVLink_mission_item_message(
                src[0], src[1], msg.seq, it.frame, it.command, current, it.autocontinue, it.param1, it.param2,
                it.param3, it.param4, it.lat_deg, it.lon_deg, it.z, MISSION)]
        return [M.MAVLink_mission_item_int_message(
            src[0], src[1], msg.seq, it.frame, it.command, current, it.autocontinue, it.param1, it.param2,
            it.param3, it.param4, it.x, it.y, it.z, MISSION)]

    def clear(self) -> None:
        self.items, self.current, self._upload = [self.home], 0, None

    def clear_all(self, msg: mavlink.MAVLink_message) -> list[mavlink.MAVLink_message]:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.mission_type != MISSION:
            return [self._ack(src, M.MAV_MISSION_UNSUPPORTED, msg.mission_type, "mission.type")]
        self.clear()
        return [self._ack(src, M.MAV_MISSION_ACCEPTED)]

    def set_current(self, seq: float) -> bool:
        """Make item ``seq`` current; False (unchanged) when there is no such item (or it is home)."""
        if not (math.isfinite(seq) and seq == int(seq) and 1 <= int(seq) < len(self.items)):
            self.rejected["mission.set_current"] += 1
            return False
        self.current = int(seq)
        return True

    def current_msg(self, active: bool) -> mavlink.MAVLink_message:
        total = len(self.items) - 1
        if total == 0:
            state = M.MISSION_STATE_NO_MISSION
        elif self.current >= len(self.items):
            state = M.MISSION_STATE_COMPLETE
        else:
            state = M.MISSION_STATE_ACTIVE if active else M.MISSION_STATE_NOT_STARTED
        return M.MAVLink_mission_current_message(min(self.current, total), total, state, 0)

    # ---- helpers ------------------------------------------------------------------------------------
    def _request(self, seq: int) -> mavlink.MAVLink_message:
        return M.MAVLink_mission_request_int_message(self._partner[0], self._partner[1], seq, MISSION)

    def _ack(self, target: tuple[int, int], result: int, mission_type: int = MISSION,
             reason: str | None = None) -> mavlink.MAVLink_message:
        if reason is not None:
            self.rejected[reason] += 1
        return M.MAVLink_mission_ack_message(target[0], target[1], result, mission_type)
