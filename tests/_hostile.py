"""Helpers of the security tests: a two-UAV JSBSim scenario file, and a hostile sender aimed at a plant endpoint.

Every hostile datagram built here is refused by exactly one rule of the plant's receive path, so a test can
compare the plant's ``rejected_packets_total`` with the number sent.
"""

from __future__ import annotations

import math
import random
import socket
import time
import tomllib
from collections.abc import Callable
from pathlib import Path

from tomlgen import toml_dumps

from bridge.guard import sign_outgoing, signing_now
from bridge.mapping import NATIVE_FRAME, NATIVE_TYPE_MASK
from bridge.wire import COMP_AGENT, COMP_AUTOPILOT, HEADER_V2, MAGIC_V2, mavlink, new_codec

ROOT = Path(__file__).resolve().parent.parent
#: Port bases of this module's tests (19000-19999, in steps of PORT_STEP; below the ephemeral range).
PORT_BASES = range(19000, 20000, 40)
PORT_STEP = 20
MAX_RANDOM_BYTES = 300
#: The plant's socket queue the sender lets build up before it waits [bytes] (the kernel grants about 2 MB).
MAX_QUEUED_BYTES = 256 * 1024
BATCH = 200
NON_FINITE = (math.nan, math.inf, -math.inf)
ABSURD = (1e6, -1e9, 3.4e38, 50.0, -7.5)
UNKNOWN_MSGID_MIN = 60000
UNKNOWN_MSGID_MAX = 0xFFFFFF


def two_uav_scenario(path: Path, plant_base: int, **mavlink: object) -> Path:
    """jsbsim_5uav cut to UAVs 1 and 2 (one plant and one agent process), written to ``path``."""
    table = tomllib.loads((ROOT / "scenarios" / "jsbsim_5uav.toml").read_text(encoding="utf-8"))
    table["uav"] = table["uav"][:2]
    table["graph"]["edges"] = [[0, 1], [1, 2]]
    table["mavlink"].update(plant_base_port=plant_base, swarm_base_port=plant_base + PORT_STEP // 2,
                            plants_per_process=2, agents_per_process=2, **mavlink)
    path.write_text(toml_dumps(table), encoding="utf-8")
    return path


def rx_queue_bytes(port: int) -> int:
    """Bytes waiting in the receive queue of the UDP socket bound to 127.0.0.1:``port`` (0 when none)."""
    want = f"0100007F:{port:04X}"
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        cols = line.split()
        if cols[1] == want:
            return int(cols[4].split(":")[1], 16)
    return 0


def socket_drops(port: int) -> int:
    """Datagrams the kernel dropped at the UDP socket bound to 127.0.0.1:``port`` (its buffer was full)."""
    want = f"0100007F:{port:04X}"
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        cols = line.split()
        if cols[1] == want:
            return int(cols[-1])
    return 0


class HostileSender:
    """Sends at the plant endpoint of UAV ``uav_id`` on ``port`` and reads its telemetry to stamp commands."""

    def __init__(self, port: int, uav_id: int, seed: int) -> None:
        self.port, self.uav_id = port, uav_id
        self.rng = random.Random(seed)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.agent = new_codec(uav_id, COMP_AGENT)  # forges the agent's identity
        self.other = new_codec(77, COMP_AGENT)
        self.rx = new_codec(255, 0)
        self.time_ms = 0
        self.sent = 0

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> HostileSender:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- telemetry ------------------------------------------------------------------------------------------
    def hello(self) -> None:
        """An unsigned HEARTBEAT (the one message accepted unsigned): the plant then sends telemetry here."""
        self.sock.sendto(self.other.heartbeat_encode(6, 8, 0, 0, 4).pack(self.other), ("127.0.0.1", self.port))
        time.sleep(0.1)

    def _listen(self) -> None:
        while True:
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, ConnectionRefusedError):
                return
            for msg in self.rx.parse_buffer(data) or []:
                if msg.get_type() == "LOCAL_POSITION_NED":
                    self.time_ms = max(self.time_ms, int(msg.time_boot_ms))

    def send_all(self, datagrams: list[Callable[[], bytes]], stop: Callable[[], bool] | None = None) -> int:
        """Send every datagram (built just before it goes, with the newest stamp), pacing on the plant's queue."""
        for k, make in enumerate(datagrams):
            if k % BATCH == 0:
                self._listen()
                while rx_queue_bytes(self.port) > MAX_QUEUED_BYTES:
                    time.sleep(0.001)
                if stop is not None and stop():
                    break
            self.sock.sendto(make(), ("127.0.0.1", self.port))
            self.sent += 1
        self._listen()
        return self.sent

    # ---- frames ---------------------------------------------------------------------------------------------
    def setpoint(self, codec: mavlink.MAVLink, target: int, a: float, omega: float) -> bytes:
        return codec.set_position_target_local_ned_encode(
            self.time_ms, target, COMP_AUTOPILOT, NATIVE_FRAME, NATIVE_TYPE_MASK,
            0, 0, 0, 0, 0, 0, a, 0, 0, 0, omega).pack(codec)

    def valid(self) -> bytes:
        """A well-formed, in-bounds setpoint from the agent's identity for the open tick (what gets corrupted)."""
        return self.setpoint(self.agent, self.uav_id, 0.1, 0.01)

    def random_bytes(self) -> bytes:
        n = self.rng.randint(1, MAX_RANDOM_BYTES)
        first = self.rng.choice([b for b in range(256) if b != MAGIC_V2])
        return bytes([first]) + self.rng.randbytes(n - 1)

    def truncated(self) -> bytes:
        frame = self.valid()
        return frame[: self.rng.randint(1, len(frame) - 1)]

    def corrupted(self) -> bytes:
        frame = bytearray(self.valid())
        at = self.rng.randrange(HEADER_V2, len(frame))
        frame[at] ^= self.rng.randint(1, 255)
        return bytes(frame)

    def foreign(self) -> bytes:
        target = self.rng.choice([t for t in range(1, 250) if t != self.uav_id])
        return self.setpoint(self.agent, target, 0.1, 0.01)

    def wrong_source(self) -> bytes:
        return self.setpoint(self.other, self.uav_id, 0.1, 0.01)

    def bad_values(self) -> bytes:
        bad = self.rng.choice(NON_FINITE + ABSURD)
        kind = self.rng.randrange(4)
        if kind == 0:
            return self.setpoint(self.agent, self.uav_id, bad, 0.0)
        if kind == 1:
            return self.setpoint(self.agent, self.uav_id, 0.0, bad)
        if kind == 2:  # a ground station's DO_CHANGE_SPEED to a non-finite or absurd speed (DENIED)
            return self.other.command_long_encode(self.uav_id, COMP_AUTOPILOT, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0,
                                                  1, bad, -1, 0, 0, 0, 0).pack(self.other)
        q = [bad, 0.0, 0.0, 0.0]  # a SET_ATTITUDE_TARGET whose quaternion is not a rotation
        return self.agent.set_attitude_target_encode(self.time_ms, self.uav_id, COMP_AUTOPILOT, 0x07, q, 0, 0, 0,
                                                     0).pack(self.agent)

    def unknown_msgid(self) -> bytes:
        """A well-formed MAVLink 2 frame (bad checksum, unused id) or a known message the plant does not use."""
        if self.rng.random() < 0.5:
            return self.agent.manual_control_encode(self.uav_id, 0, 0, 0, 0, 0).pack(self.agent)  # a joystick
        msgid = self.rng.randint(UNKNOWN_MSGID_MIN, UNKNOWN_MSGID_MAX)
        payload = self.rng.randbytes(self.rng.randint(1, 40))
        header = bytes([MAGIC_V2, len(payload), 0, 0, 0, self.uav_id, COMP_AGENT]) + msgid.to_bytes(3, "little")
        return header + payload + self.rng.randbytes(2)

    def flood(self, n_each: dict[str, int]) -> list[Callable[[], bytes]]:
        """A shuffled list of datagram makers, ``n_each[kind]`` of each kind."""
        makers = [getattr(self, kind) for kind, n in n_each.items() for _ in range(n)]
        self.rng.shuffle(makers)
        return makers

    # ---- forged signed traffic ------------------------------------------------------------------------------
    def wrong_key(self, key: bytes) -> Callable[[], bytes]:
        codec = new_codec(self.uav_id, COMP_AGENT)
        sign_outgoing(codec, bytes(b ^ 0x5A for b in key))
        codec.signing.timestamp += 10 ** 9  # far in the future: must not lock the real agent out
        return lambda: self.setpoint(codec, self.uav_id, 0.1, 0.01)

    def replayed(self, key: bytes, age_s: float) -> Callable[[], bytes]:
        """Frames signed with the right key but ``age_s`` old: what a recorded packet replayed looks like."""
        codec = new_codec(self.uav_id, COMP_AGENT)
        sign_outgoing(codec, key)
        codec.signing.timestamp = signing_now() - int(age_s * 100_000)
        return lambda: self.setpoint(codec, self.uav_id, 0.1, 0.01)
