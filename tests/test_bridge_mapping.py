"""The MAVLink mapping both ways, the plant-side command semantics and the swarm link's network model."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from bridge.commands import CommandLimits, CommandState
from bridge.identity import heartbeat
from bridge.lockstep import TickClock
from bridge.mapping import (
    GUIDED_ROLL_TYPE_MASK,
    NATIVE_TYPE_MASK,
    SWARM_NOT_FORMATION_INDEX,
    AuxSample,
    MappingError,
    MotionCommand,
    RollTarget,
    SpeedTarget,
    SwarmPacket,
    VehicleSample,
    encode_aux,
    encode_guided,
    encode_local_position,
    encode_native,
    encode_swarm,
    native_command,
    planar_fix,
    roll_for_turn,
    roll_target,
    speed_target,
    swarm_packet,
    turn_for_roll,
)
from bridge.modes import GUIDED, LOITER, RTL, ModeState, flies_formation
from bridge.swarm import NetworkModel, as_received
from bridge.wire import COMP_AGENT, COMP_AUTOPILOT, HEADER_V2, decode, mavlink, new_codec

LIMITS = CommandLimits(a_max_m_s2=1.0, omega_max_rad_s=0.35, v_min_m_s=14.0, v_max_m_s=28.0)
DT_S = 0.02


def _roundtrip(data: list[bytes]) -> list[mavlink.MAVLink_message]:
    rx = new_codec(0, 0)
    return [m for d in data for m in decode(rx, d)]


def test_local_position_gives_the_planar_state() -> None:
    tx = new_codec(3, COMP_AUTOPILOT)
    s = VehicleSample(1240, 812.5, -40.25, -100.0, 20.0 * math.cos(0.3), 20.0 * math.sin(0.3), 0.1)
    (msg,) = _roundtrip([encode_local_position(tx, s)])
    fix = planar_fix(msg)
    assert (fix.system_id, fix.time_ms) == (3, 1240)
    assert fix.north_m == pytest.approx(812.5) and fix.east_m == pytest.approx(-40.25)
    assert fix.speed_m_s == pytest.approx(20.0, rel=1e-6) and fix.course_rad == pytest.approx(0.3, abs=1e-6)


def test_aux_messages_carry_units_a_ground_station_expects() -> None:
    tx = new_codec(2, COMP_AUTOPILOT)
    s = VehicleSample(500, 10.0, 20.0, -100.0, 0.0, 20.0, -0.5)
    x = AuxSample(0.1, 0.02, 1.5, 0.0, 0.0, 0.05, 19.5, 0.5, 0.4, 47.4, 8.5, 600.0, 100.0)
    att, hud, gpos = _roundtrip(encode_aux(tx, s, x))
    assert att.get_type() == "ATTITUDE" and att.roll == pytest.approx(0.1)
    assert hud.groundspeed == pytest.approx(20.0) and hud.throttle == 40 and hud.alt == pytest.approx(600.0)
    assert gpos.lat == round(47.4e7) and gpos.relative_alt == 100000 and gpos.vy == 2000 and gpos.hdg == 9000


def test_native_profile_round_trip() -> None:
    tx = new_codec(4, COMP_AGENT)
    (msg,) = _roundtrip(encode_native(tx, 4, MotionCommand(60, -0.75, 0.2)))
    assert msg.type_mask == NATIVE_TYPE_MASK and msg.target_system == 4
    cmd = native_command(msg)
    assert cmd == MotionCommand(60, pytest.approx(-0.75), pytest.approx(0.2))


def test_native_profile_rejects_another_type_mask() -> None:
    tx = new_codec(1, COMP_AGENT)
    msg = tx.set_position_target_local_ned_encode(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0, *([0.0] * 11))
    (back,) = _roundtrip([msg.pack(tx)])
    with pytest.raises(MappingError, match="SET_POSITION_TARGET_LOCAL_NED"):
        native_command(back)


@pytest.mark.parametrize(("a", "omega", "speed"), [(0.6, 0.2, 20.0), (-0.9, -0.35, 15.0), (0.0, 0.0, 27.0)])
def test_guided_pair_is_inverted_by_the_plant(a: float, omega: float, speed: float) -> None:
    tx = new_codec(1, COMP_AGENT)
    speed_msg, roll_msg = _roundtrip(encode_guided(tx, 1, MotionCommand(20, a, omega), speed, 1.0, 14.0, 28.0))
    assert speed_msg.command == mavlink.MAV_CMD_GUIDED_CHANGE_SPEED and speed_msg.param1 == 0
    assert roll_msg.type_mask == GUIDED_ROLL_TYPE_MASK == 0xC6
    state = CommandState(LIMITS, speed)
    assert state.speed(speed_target(speed_msg), guided=True) == mavlink.MAV_RESULT_ACCEPTED
    assert state.roll(roll_target(roll_msg), speed, now_s=0.0)
    a_out, w_out = state.output(speed, 0.0, DT_S)
    assert a_out == pytest.approx(a, abs=1e-5) and w_out == pytest.approx(omega, abs=1e-6)


def test_roll_and_turn_rate_are_inverse() -> None:
    for v, w in [(14.0, 0.35), (28.0, -0.35), (20.0, 0.01)]:
        assert turn_for_roll(v, roll_for_turn(v, w)) == pytest.approx(w, rel=1e-12)


def test_out_of_bound_and_nonfinite_commands_never_reach_the_plant() -> None:
    state = CommandState(LIMITS, 20.0)
    assert state.native(MotionCommand(0, 0.5, 0.1), 0.0)
    for bad in (MotionCommand(20, math.nan, 0.0), MotionCommand(20, 1.5, 0.0), MotionCommand(20, 0.0, math.inf),
                MotionCommand(20, 0.0, -0.5)):
        assert not state.native(bad, 0.02)
    assert state.output(20.0, 0.02, DT_S) == (0.5, 0.1)  # the last good command stays in force
    assert state.rejected_total == 4
    assert state.speed(_speed(0, 40.0, 0.5), guided=True) == mavlink.MAV_RESULT_DENIED
    assert state.speed(_speed(1, 20.0, 0.5), guided=True) == mavlink.MAV_RESULT_DENIED
    assert state.speed(_speed(0, 20.0, 5.0), guided=True) == mavlink.MAV_RESULT_DENIED
    assert state.rejected_total == 7


def _speed(kind: int, speed: float, accel: float) -> SpeedTarget:
    return SpeedTarget(speed_m_s=speed, accel_m_s2=accel, speed_type=kind)


def test_setpoints_time_out_to_speed_hold_and_roll_expires() -> None:
    state = CommandState(LIMITS, 20.0, setpoint_timeout_s=1.0, roll_timeout_s=3.0)
    state.native(MotionCommand(0, 0.8, 0.2), 0.0)
    assert state.output(20.0, 0.5, DT_S) == (0.8, 0.2)
    assert state.output(21.0, 1.5, DT_S) == (0.0, 0.0)  # stale: hold the speed it had, wings level
    state.roll(roll_target_of(0.3), 21.0, 2.0)
    assert state.output(21.0, 4.9, DT_S)[1] == pytest.approx(turn_for_roll(21.0, 0.3))
    assert state.output(21.0, 5.1, DT_S)[1] == 0.0


def roll_target_of(roll: float) -> RollTarget:
    tx = new_codec(1, COMP_AGENT)
    (_, msg) = _roundtrip(encode_guided(tx, 1, MotionCommand(0, 0.0, turn_for_roll(20.0, roll)), 20.0, 1.0, 14, 28))
    return roll_target(msg)


def test_ground_station_speed_command_is_approached_at_half_a_max() -> None:
    state = CommandState(LIMITS, 20.0)
    assert state.speed(_speed(1, 22.0, -1.0), guided=False) == mavlink.MAV_RESULT_ACCEPTED
    assert state.output(20.0, 0.0, DT_S) == (0.5, 0.0)
    assert state.output(21.995, 1.0, DT_S)[0] == pytest.approx(0.25)


def test_swarm_packet_round_trip_in_float32() -> None:
    tx = new_codec(5, COMP_AGENT)
    p = SwarmPacket(5, 2_340_000, (1000.125, -20.5, 20.0, 0.25), (1060.0, 40.0, 20.0, 0.01, 0.2, -0.001))
    (msg,) = _roundtrip([encode_swarm(tx, p)])
    q = swarm_packet(msg)
    assert q.sender_id == 5 and q.time_us == p.time_us
    np.testing.assert_allclose(q.state, p.state, rtol=1e-7)
    np.testing.assert_allclose(q.estimate, p.estimate, rtol=1e-6)


def test_swarm_packet_carries_the_not_flying_the_formation_flag_at_no_cost_when_clear() -> None:
    tx = new_codec(5, COMP_AGENT)
    p = SwarmPacket(5, 2_340_000, (1000.125, -20.5, 20.0, 0.25), (1060.0, 40.0, 20.0, 0.01, 0.2, -0.001))
    clear, taken = encode_swarm(tx, p), encode_swarm(tx, replace(p, cooperative=False))
    (a,), (b,) = _roundtrip([clear]), _roundtrip([taken])
    assert swarm_packet(a).cooperative and not swarm_packet(b).cooperative
    assert swarm_packet(b).state == swarm_packet(a).state and swarm_packet(b).estimate == swarm_packet(a).estimate
    # MAVLink 2 trims trailing zeros: a cooperative packet is the 10 floats it always was, the flag adds one float
    assert len(clear) == HEADER_V2 + 8 + 10 + 2 + 10 * 4 + 2 and len(taken) == len(clear) + 4
    assert list(a.data[:SWARM_NOT_FORMATION_INDEX + 1])[-1] == 0.0 and b.data[SWARM_NOT_FORMATION_INDEX] == 1.0
    assert as_received(replace(p, cooperative=False)).cooperative is False


@pytest.mark.parametrize("flag", [0.5, -1.0, float("nan"), 2.0])
def test_swarm_packet_with_a_flag_that_is_not_0_or_1_is_refused_by_name(flag: float) -> None:
    tx = new_codec(5, COMP_AGENT)
    data = [1.0] * 10 + [flag] + [0.0] * 47
    (msg,) = _roundtrip([tx.debug_float_array_encode(1, b"SWARM", 5000, data).pack(tx)])
    with pytest.raises(MappingError, match=r"SWARM data\[10\] \(not flying the formation\)"):
        swarm_packet(msg)


def test_a_heartbeat_says_whether_the_agent_flies_the_uav() -> None:
    """The formation mode flown by the agent; an operator's mode, a guided goto (still GUIDED) or the failsafe
    not; an ArduPlane (which never sets AUTO_ENABLED) by its mode."""
    modes = ModeState()

    def flies(in_failsafe: bool = False) -> bool:
        hb = heartbeat(modes, in_failsafe)
        return flies_formation(hb.custom_mode, hb.base_mode, hb.system_status)

    assert flies() and not flies(in_failsafe=True)
    modes.take_guided(40.0, "DO_REPOSITION")
    assert modes.mode == GUIDED and not flies()
    assert modes.set_mode(GUIDED, 55.0, "DO_SET_MODE") == mavlink.MAV_RESULT_ACCEPTED and flies()
    assert modes.set_mode(LOITER, 60.0, "DO_SET_MODE") == mavlink.MAV_RESULT_ACCEPTED and not flies()
    plane = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    assert flies_formation(GUIDED, plane, mavlink.MAV_STATE_ACTIVE)
    assert not flies_formation(RTL, plane, mavlink.MAV_STATE_ACTIVE)


def test_decode_filter_skips_unwanted_frames() -> None:
    tx = new_codec(1, COMP_AUTOPILOT)
    s = VehicleSample(0, 1.0, 2.0, -100.0, 20.0, 0.0, 0.0)
    x = AuxSample(*([0.0] * 13))
    data = b"".join([*encode_aux(tx, s, x), encode_local_position(tx, s)])
    msgs = decode(new_codec(0, 0), data, frozenset({mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED}))
    assert [m.get_type() for m in msgs] == ["LOCAL_POSITION_NED"]
    assert len(decode(new_codec(0, 0), data)) == 4


def test_network_model_is_repeatable_and_keeps_tick_zero() -> None:
    m = NetworkModel(delay_ticks=1, loss_prob=0.3, seed=7)
    a, b = m.lost(1, 2, 5000), m.lost(1, 2, 5000)
    assert np.array_equal(a, b) and not a[0]
    assert 0.27 < a.mean() < 0.33
    assert not np.array_equal(a, m.lost(2, 1, 5000))
    assert not NetworkModel(0, 0.0, 1).lost(1, 2, 10).any()


def test_tick_clock_needs_whole_milliseconds() -> None:
    c = TickClock.from_seconds(0.02)
    assert (c.time_ms(7), c.time_us(7), c.tick_of_ms(140), c.tick_of_us(140_000)) == (140, 140_000, 7, 7)
    with pytest.raises(ValueError, match="milliseconds"):
        TickClock.from_seconds(0.0125)
