"""MAVLink 2 on UDP: the codec (pymavlink's ardupilotmega dialect, which includes common.xml) and one socket.

Every bridge module gets pymavlink through here, so ``MAVLINK20=1`` is set before any ``pymavlink.mavutil``
import in the process (without it mavutil picks MAVLink 1 and messages with id > 255 do not exist).  The
ardupilotmega dialect is used because ``MAV_CMD_GUIDED_CHANGE_SPEED`` (43000) lives there.

:class:`UdpSocket` binds without ``SO_REUSEADDR``: a second bind on a busy port fails with one clear error
instead of silently stealing the traffic (the pitfall of pymavlink's ``udpin:``).  It is closed explicitly
(:meth:`UdpSocket.close` or ``with``), never by a finaliser.
"""

from __future__ import annotations

import errno
import os
import select
import socket
import time
from collections.abc import Iterable

os.environ.setdefault("MAVLINK20", "1")

import contextlib

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridge.closing import Closing

Address = tuple[str, int]

#: Largest UDP datagram read at once [bytes] (a MAVLink 2 frame is at most 280 bytes; several may share one).
MAX_DATAGRAM_BYTES = 65535
#: Kernel receive buffer asked for [bytes]: room for bursts of telemetry from several endpoints.
RECV_BUFFER_BYTES = 1 << 20
#: MAVLink component ids used by this stack.
COMP_AUTOPILOT = mavlink.MAV_COMP_ID_AUTOPILOT1
COMP_AGENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER


#: MAVLink's sequence number counts up modulo this, per link.
SEQ_MODULUS = 256


class LinkError(RuntimeError):
    """A socket could not be opened or a peer did not answer in time; the message names the port or peer."""


def new_codec(system_id: int, component_id: int) -> mavlink.MAVLink:
    """A MAVLink 2 encoder/decoder with the given source ids; bad bytes become BAD_DATA, never an exception."""
    codec = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    codec.robust_parsing = True
    return codec


def bind_udp(host: str, port: int) -> socket.socket:
    """A UDP socket bound to (host, port) without SO_REUSEADDR; LinkError naming the port when it cannot be."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECV_BUFFER_BYTES)
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        what = "is already in use" if exc.errno == errno.EADDRINUSE else f"cannot be bound ({exc.strerror})"
        raise LinkError(f"UDP port {host}:{port} {what}") from exc
    return sock


def frame(codec: mavlink.MAVLink, msg: mavlink.MAVLink_message) -> bytes:
    """Pack one message with ``codec`` and advance its sequence number (pymavlink does so only in ``send()``).

    One codec is one link: every frame sent on a link goes through its own codec, so a receiver sees the
    sequence numbers 0, 1, ..., 255, 0, ... without a gap."""
    data = msg.pack(codec)
    codec.seq = (codec.seq + 1) % SEQ_MODULUS
    return data


class SeqTracker:
    """Counts the frames missing from each stream (source system, source component) by sequence number, as
    MAVProxy's ``link`` does: a frame whose sequence is not the previous one + 1 (mod 256) adds the gap."""

    def __init__(self) -> None:
        self.frames = 0
        self.gaps = 0
        self._last: dict[tuple[int, int], int] = {}

    def see(self, header: bytes) -> None:
        """One MAVLink 2 frame (at least its 10-byte header)."""
        stream, seq = (header[5], header[6]), header[4]
        last = self._last.get(stream)
        if last is not None:
            self.gaps += (seq - last - 1) % SEQ_MODULUS
        self._last[stream] = seq
        self.frames += 1


def parse_address(text: str) -> Address:
    """``HOST:PORT`` -> (host, port); raises ValueError naming the text."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"expected HOST:PORT with a port in 1..65535, got {text!r}")
    return host, int(port)


class InheritedSockets:
    """UDP sockets a parent process bound and handed down (by file descriptor), by the address they are bound to.

    A supervisor that binds every port of a run before it starts the processes reserves them atomically: no other
    run can take one in between.  The text form, for a command line, is ``HOST:PORT=FD[,HOST:PORT=FD...]``."""

    def __init__(self, fds: dict[Address, int] | None = None) -> None:
        self._fds = dict(fds or {})

    @staticmethod
    def parse(text: str) -> InheritedSockets:
        """``HOST:PORT=FD,...`` -> the sockets; ValueError naming the item that is not of that form."""
        fds: dict[Address, int] = {}
        for item in filter(None, text.split(",")):
            addr, sep, fd = item.rpartition("=")
            if not sep or not fd.isdigit():
                raise ValueError(f"expected HOST:PORT=FD, got {item!r}")
            fds[parse_address(addr)] = int(fd)
        return InheritedSockets(fds)

    def format(self) -> str:
        return ",".join(f"{h}:{p}={fd}" for (h, p), fd in self._fds.items())

    def take(self, address: Address) -> socket.socket | None:
        """The inherited socket bound to ``address`` (each is taken once), or None."""
        fd = self._fds.pop(address, None)
        return None if fd is None else socket.socket(socket.AF_INET, socket.SOCK_DGRAM, fileno=fd)


#: The sockets handed down to this process (set by the ``sitl plant`` / ``sitl agent`` commands at start).
INHERITED = InheritedSockets()


class UdpSocket(Closing):
    """A non-blocking UDP socket bound to (host, port); port 0 picks a free one.  A socket of that address in
    :data:`INHERITED` is adopted instead of binding a new one."""

    def __init__(self, host: str, port: int) -> None:
        inherited = INHERITED.take((host, port))
        if inherited is not None:
            self._sock = inherited
        else:
            self._sock = bind_udp(host, port)
        self._sock.setblocking(False)
        self.address: Address = self._sock.getsockname()

    def fileno(self) -> int:
        return self._sock.fileno()

    def send(self, data: bytes, peer: Address) -> None:
        """Send one datagram; a peer that has gone away (ICMP refused) is ignored, as UDP allows."""
        with contextlib.suppress(ConnectionRefusedError, BlockingIOError):
            self._sock.sendto(data, peer)

    def receive(self) -> tuple[bytes, Address] | None:
        """One waiting datagram, or None."""
        try:
            return self._sock.recvfrom(MAX_DATAGRAM_BYTES)
        except (BlockingIOError, ConnectionRefusedError):
            return None

    def close(self) -> None:
        """Release the port; idempotent."""
        self._sock.close()


def wait_readable(sockets: Iterable[UdpSocket], timeout_s: float, spin_s: float = 0.0) -> list[UdpSocket]:
    """The sockets with data waiting, after at most ``timeout_s`` seconds (empty on timeout).

    The first ``spin_s`` [s] of the wait poll without sleeping: data that comes then is seen at once, without
    the tens of microseconds it takes to wake a sleeping process; the rest of the wait sleeps in select()."""
    socks = list(sockets)
    fds = [sock.fileno() for sock in socks]  # select() on plain fds: no Python call per socket per poll
    if spin_s > 0.0 and timeout_s > 0.0:
        spin_end = time.perf_counter() + min(spin_s, timeout_s)
        while True:
            ready, _, _ = select.select(fds, [], [], 0.0)
            if ready:
                return [sock for sock, fd in zip(socks, fds, strict=True) if fd in ready]
            if time.perf_counter() >= spin_end:
                break
        timeout_s -= min(spin_s, timeout_s)
    ready, _, _ = select.select(fds, [], [], max(0.0, timeout_s))
    return [sock for sock, fd in zip(socks, fds, strict=True) if fd in ready]


#: MAVLink 2 frame layout: start byte, header length (start byte included), checksum and signature lengths.
MAGIC_V2 = 0xFD
HEADER_V2 = 10
CHECKSUM_LEN = 2
SIGNATURE_LEN = 13
SIGNED_FLAG = 0x01


def decode(codec: mavlink.MAVLink, data: bytes, wanted: frozenset[int] | None = None) -> list[mavlink.MAVLink_message]:
    """The MAVLink messages in one datagram (BAD_DATA included, for the caller to count).

    With ``wanted`` (message ids), MAVLink 2 frames of other ids are skipped without being decoded (a datagram
    that is not a clean sequence of MAVLink 2 frames is decoded whole).
    """
    if wanted is not None:
        keep, pos, n = [], 0, len(data)
        while pos + HEADER_V2 <= n and data[pos] == MAGIC_V2:
            end = pos + HEADER_V2 + data[pos + 1] + CHECKSUM_LEN + (SIGNATURE_LEN if data[pos + 2] & SIGNED_FLAG else 0)
            if int.from_bytes(data[pos + 7:pos + 10], "little") in wanted:
                keep.append(data[pos:end])
            pos = end
        if pos == n:
            return [m for frame in keep for m in (codec.parse_buffer(frame) or [])]
    return codec.parse_buffer(data) or []
