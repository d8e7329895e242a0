"""MAVLink 2 signing: the key file's validation and the receive guard's rules (fast, no JSBSim)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from _mavlink_util import ROOT, SCENARIO, run_sitl

from bridge.guard import FrameGuard, sign_outgoing
from bridge.mapping import MotionCommand, encode_heartbeat, encode_native
from bridge.plant_endpoint import PLANT_WANTS
from bridge.wire import COMP_AGENT, COMP_AUTOPILOT, mavlink, new_codec
from sitl.scenario import load_scenario
from sitl.schema import ScenarioError

KEY = bytes(range(32))
FAR_FUTURE_TICKS = 10 ** 12
EXIT_BAD_INPUT = 2


@pytest.mark.parametrize(("content", "what"), [
    (None, "does not exist"),
    ("abc123", "exactly 64 hex digits"),
    ("zz" * 32, "exactly 64 hex digits"),
    ("00" * 33, "exactly 64 hex digits"),
])
def test_a_bad_key_file_is_one_line_naming_the_field(tmp_path: Path, content: str | None, what: str) -> None:
    path = tmp_path / "key.hex"
    if content is not None:
        path.write_text(content)
    with pytest.raises(ScenarioError) as err:
        load_scenario(SCENARIO, [f'mavlink.signing_key_file="{path}"'])
    msg = str(err.value)
    assert msg.startswith("mavlink.signing_key_file: ") and what in msg and "\n" not in msg


@pytest.mark.integration
def test_sitl_run_with_a_bad_key_exits_2_and_starts_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = run_sitl("run", str(SCENARIO), "--out", str(out), "--set",
                    f'mavlink.signing_key_file="{tmp_path / "missing.hex"}"', timeout_s=60.0)
    assert proc.returncode == EXIT_BAD_INPUT and proc.stderr.count("\n") == 1, proc.stderr
    assert "mavlink.signing_key_file" in proc.stderr and not out.exists()


def test_a_good_key_file_loads(tmp_path: Path) -> None:
    path = tmp_path / "key.hex"
    path.write_text(os.urandom(32).hex().upper() + "\n")
    s = load_scenario(SCENARIO, [f'mavlink.signing_key_file="{path}"'])
    assert s.mavlink.signing_key() == bytes.fromhex(path.read_text().strip())
    assert ROOT.is_dir()


def _setpoint(codec: mavlink.MAVLink, k: int) -> bytes:
    return encode_native(codec, 1, MotionCommand(k * 20, 0.1, 0.0))[0]


def test_guard_accepts_the_key_holder_and_refuses_forgeries_by_reason() -> None:
    guard = FrameGuard(PLANT_WANTS, KEY)
    agent = new_codec(1, COMP_AGENT)
    sign_outgoing(agent, KEY)
    good = _setpoint(agent, 1)
    assert guard.frames(good) == [good]
    assert guard.frames(good) == [] and guard.rejected["replayed"] == 1  # the same frame again
    assert guard.frames(_setpoint(new_codec(1, COMP_AGENT), 2)) == [] and guard.rejected["unsigned"] == 1
    plain_hb = encode_heartbeat(new_codec(255, 190))
    assert guard.frames(plain_hb) == [plain_hb]  # HEARTBEAT alone may arrive unsigned
    forger = new_codec(1, COMP_AGENT)
    sign_outgoing(forger, bytes(32))
    assert guard.frames(_setpoint(forger, 3)) == [] and guard.rejected["bad_signature"] == 1


def test_a_forged_far_future_stamp_does_not_lock_the_real_sender_out() -> None:
    """pymavlink's own check stores a stream's timestamp before it compares the signature; the guard does not."""
    agent, forger = new_codec(1, COMP_AGENT), new_codec(1, COMP_AGENT)
    sign_outgoing(agent, KEY)
    sign_outgoing(forger, bytes(b ^ 1 for b in KEY))
    forger.signing.timestamp += FAR_FUTURE_TICKS
    guard = FrameGuard(PLANT_WANTS, KEY)
    assert guard.frames(_setpoint(agent, 1))
    assert not guard.frames(_setpoint(forger, 2))
    assert guard.frames(_setpoint(agent, 3)), "the real agent was locked out"
    # the same sequence through pymavlink's own signature check loses the real agent
    rx = new_codec(1, COMP_AUTOPILOT)
    rx.signing.secret_key, rx.signing.allow_unsigned_callback = KEY, None
    sign_outgoing(agent, KEY)
    forger.signing.timestamp = agent.signing.timestamp + FAR_FUTURE_TICKS
    decoded = [m.get_type() for m in rx.parse_buffer(_setpoint(agent, 4) + _setpoint(forger, 5)
                                                     + _setpoint(agent, 6)) or []]
    assert decoded == ["SET_POSITION_TARGET_LOCAL_NED", "BAD_DATA", "BAD_DATA"], decoded
