"""10^4 well-formed but hostile ground-station messages, and a mission of 10^5 items, at one plant endpoint.

Unknown parameter names, NaN and absurd values, modes that do not exist, waypoints and guided targets at the
antipode, commands for another system id: no crash, every command addressed to the UAV is acknowledged with
the result it deserves (none for another system), nothing is accepted, and the flight is the clean flight,
bit for bit.
"""

from __future__ import annotations

import math
import random
from collections import Counter
from collections.abc import Callable

from test_ground_station import HOME, Sim

from bridge.wire import mavlink

M = mavlink
N_HOSTILE = 10_000
N_MISSION_ITEMS = 100_000
PER_TICK = 100
"""Messages sent per control tick (the endpoint serves up to 256 datagrams a poll)."""
ANTIPODE = (round(-HOME.lat_deg * 1e7), round((HOME.lon_deg - 180.0) * 1e7))
SEED = 3
KINDS = 14


def _hostile(sim: Sim, rng: random.Random) -> tuple[list[Callable[[], None]], Counter[tuple[int, int]]]:
    """Message senders and the COMMAND_ACKs (command, result) they must earn."""
    mav = sim.gcs.mav
    nan = float("nan")
    senders: list[Callable[[], None]] = []
    expected: Counter[tuple[int, int]] = Counter()

    def cmd_long(command: int, result: int | None, *p: float, target: int = 1) -> None:
        params = [*p, 0, 0, 0, 0, 0, 0, 0][:7]
        senders.append(lambda: mav.command_long_send(target, 1, command, 0, *params))
        if result is not None:
            expected[(command, result)] += 1

    def cmd_int(command: int, result: int | None, frame: int, x: int, y: int, *p: float) -> None:
        params = [*p, 0, 0, 0, 0][:4]
        senders.append(lambda: mav.command_int_send(1, 1, frame, command, 0, 0, *params, x, y, 100.0))
        expected[(command, result)] += 1

    for k in range(N_HOSTILE):
        kind = k % KINDS
        bad = rng.choice([nan, math.inf, -math.inf, 1e30, -1e30])
        name = f"NOPE_{rng.randrange(10**6)}".encode()
        if kind == 0:
            senders.append(lambda n=name: mav.param_set_send(1, 1, n, 1.0, M.MAV_PARAM_TYPE_REAL32))
        elif kind == 1:
            senders.append(lambda b=bad: mav.param_set_send(1, 1, b"WP_LOITER_RAD", b, M.MAV_PARAM_TYPE_REAL32))
        elif kind == 2:
            senders.append(lambda n=name: mav.param_request_read_send(1, 1, n, -1))
        elif kind == 3:
            cmd_long(M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_RESULT_DENIED, 0, bad, -1)
        elif kind == 4:
            cmd_long(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_DENIED, 1, rng.choice([nan, 14.0, 99.0, 2.5, -1.0]))
        elif kind == 5:
            cmd_int(M.MAV_CMD_DO_REPOSITION, M.MAV_RESULT_DENIED, M.MAV_FRAME_GLOBAL_INT, *ANTIPODE, -1, 1)
        elif kind == 6:
            cmd_int(M.MAV_CMD_DO_REPOSITION, M.MAV_RESULT_DENIED, M.MAV_FRAME_GLOBAL_INT, 2**31 - 1, 0, -1, 1)
        elif kind == 7:
            cmd_long(M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_FAILED, 0)
        elif kind == 8:
            cmd_long(rng.randrange(31000, 32000), M.MAV_RESULT_UNSUPPORTED)
        elif kind == 9:
            cmd_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_RESULT_DENIED, rng.choice([nan, 1e9, 12345.0]), 1e5)
        elif kind == 10:  # for another system: no ACK at all
            cmd_long(M.MAV_CMD_DO_SET_MODE, None, 1, 11, target=rng.randrange(2, 250))
        elif kind == 11:
            senders.append(lambda: mav.set_position_target_global_int_send(
                0, 1, 1, M.MAV_FRAME_GLOBAL_INT, 0xFF8, *ANTIPODE, 100, 0, 0, 0, 0, 0, 0, 0, 0))
        elif kind == 12:  # ArduPilot's guided goto item, at the antipode
            senders.append(lambda: mav.mission_item_int_send(1, 1, 0, M.MAV_FRAME_GLOBAL_INT, 16, 2, 1, 0, 0, 0, 0,
                                                             *ANTIPODE, 100.0))
        else:
            senders.append(lambda: mav.set_mode_send(1, 0, 11))  # no custom-mode flag
            expected[(M.MAVLINK_MSG_ID_SET_MODE, M.MAV_RESULT_DENIED)] += 1
    rng.shuffle(senders)
    return senders, expected


def _mission_flood(sim: Sim) -> list[Callable[[], None]]:
    """A 10^5-item mission: a count MAVLink cannot even carry is clamped by the sender to 65535 (NO_SPACE),
    then 10^5 items nobody asked for, the antipode among them."""
    mav = sim.gcs.mav
    out: list[Callable[[], None]] = [lambda: mav.mission_count_send(1, 1, 65535, M.MAV_MISSION_TYPE_MISSION)]
    for seq in range(N_MISSION_ITEMS):
        out.append(lambda s=seq: mav.mission_item_int_send(1, 1, s % 65536, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16,
                                                           0, 1, 0, 0, 0, 0, *ANTIPODE, 100.0))
    return out


def _fly(hostile: bool, ticks: int) -> tuple[Sim, list[tuple[float, float]], Counter[tuple[int, int]],
                                              Counter[tuple[int, int]]]:
    sim = Sim(0)
    try:
        senders, expected = _hostile(sim, random.Random(SEED)) if hostile else ([], Counter())
        senders += _mission_flood(sim) if hostile else []
        acks: Counter[tuple[int, int]] = Counter()
        mission_acks: Counter[int] = Counter()
        for k in range(ticks):
            for send in senders[k * PER_TICK:(k + 1) * PER_TICK]:
                send()
            sim.step()
            for m in sim.inbox:
                if m.get_type() == "COMMAND_ACK":
                    acks[(m.command, m.result)] += 1
                elif m.get_type() == "MISSION_ACK":
                    mission_acks[m.type] += 1
            sim.inbox.clear()
        assert not hostile or len(senders) <= ticks * PER_TICK
        return sim, list(sim.track), acks, expected
    finally:
        sim.close()


def test_hostile_ground_station_is_answered_right_and_changes_nothing() -> None:
    ticks = (N_HOSTILE + N_MISSION_ITEMS) // PER_TICK + 50
    _, clean, _, _ = _fly(False, ticks)
    sim, track, acks, expected = _fly(True, ticks)
    assert acks == expected
    assert track == clean  # bit for bit
    ep = sim.ep
    assert ep.modes.mode == 15 and ep.modes.agent_flies and ep.modes.armed
    assert len(ep.mission.items) == 1 and ep.params.specs[ep.params.index["WP_LOITER_RAD"]].get() == 80.0
    refused = ep.rejected_packets
    n_of = Counter(k % KINDS for k in range(N_HOSTILE))
    assert refused["param.unknown"] == n_of[0] + n_of[2]
    assert refused["param.WP_LOITER_RAD"] == n_of[1]
    assert refused["foreign_target"] == n_of[10] and refused["mission.no_space"] == 1
    assert refused["mission.no_upload"] == N_MISSION_ITEMS
    assert not [e for e in ep.events if e[1] in ("operator", "param", "mission")]
