"""Receive guard: what an endpoint checks in a datagram before any field is read, and MAVLink 2 signing.

Every datagram a plant endpoint or an agent link receives goes through :meth:`FrameGuard.frames` first.  It
walks the MAVLink 2 frames by their headers alone (a few slices, no decoding) and drops, counting by reason:

* ``not_mavlink2``: the datagram does not start with the MAVLink 2 magic 0xFD (random bytes, MAVLink 1);
* ``truncated``: a frame's header or its declared length runs past the end of the datagram;
* ``trailing_bytes``: bytes after the last whole frame that are not another frame;
* ``unused_msgid``: a message id this endpoint does not handle (unknown ids included: nothing is decoded);
* with a signing key: ``unsigned`` (no signature, and not HEARTBEAT: the only message that may arrive
  unsigned, so that a ground station can see the vehicle), ``bad_signature`` (the SHA-256 signature does not
  match the key) and ``replayed`` (its 48-bit timestamp is not newer than the last one accepted on its
  stream (link id, system, component), or a new stream starts more than :data:`NEW_STREAM_WINDOW_S` behind
  the local clock).

Only whole frames that pass are handed to :meth:`FrameGuard.decode`, one frame at a time through
``MAVLink.decode`` (never the streaming parser, whose buffer a corrupted frame could leave holding half a frame
that swallows the next good one); a bad checksum counts as ``bad_crc``.

Signing (MAVLink 2, 32-byte secret key): the signature is checked here, before pymavlink sees the frame,
because pymavlink's own check records a stream's timestamp *before* it compares the signature: one forged
packet with a far-future timestamp would then lock the real sender out.  Outgoing frames are signed by
pymavlink (:func:`sign_outgoing`).  The key file holds 64 hexadecimal digits (whitespace around them is
ignored); :func:`load_key` refuses anything else with one line that says what is wrong.
"""

from __future__ import annotations

import hashlib
import hmac
import string
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

from bridge.wire import CHECKSUM_LEN, HEADER_V2, MAGIC_V2, SIGNATURE_LEN, SIGNED_FLAG, SeqTracker, mavlink

KEY_BYTES = 32
KEY_HEX_DIGITS = 2 * KEY_BYTES
#: The one message accepted unsigned when signing is on.
UNSIGNED_ALLOWED = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT})
#: MAVLink signing timestamps count 10 us units since 2015-01-01 00:00 UTC.
SIGNING_EPOCH_UNIX_S = 1420070400
SIGNING_TICKS_PER_S = 100_000
#: A new stream whose first timestamp is this far behind the local clock is a replay (pymavlink's rule) [s].
NEW_STREAM_WINDOW_S = 60.0
#: Offsets in a signed frame, counted from its end: link id, 6-byte timestamp, 6-byte signature.
_SIG_LINK = -SIGNATURE_LEN
_SIG_STAMP = -SIGNATURE_LEN + 1
_SIG_HASH = -6
_MSGID = slice(7, 10)
_HEX = frozenset(string.hexdigits)


class SigningError(ValueError):
    """A signing key file is missing or malformed; the message says which file and what is wrong."""


def load_key(path: str | Path) -> bytes:
    """The 32-byte key in ``path`` (64 hex digits); SigningError otherwise."""
    p = Path(path)
    try:
        text = p.read_text(encoding="ascii").strip()
    except FileNotFoundError:
        raise SigningError(f"key file {str(p)!r} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SigningError(f"key file {str(p)!r} cannot be read as text ({exc})") from None
    if len(text) != KEY_HEX_DIGITS or not set(text) <= _HEX:
        raise SigningError(f"key file {str(p)!r} must hold exactly {KEY_HEX_DIGITS} hex digits (a {KEY_BYTES}-byte "
                           f"key), found {len(text)} characters")
    return bytes.fromhex(text)


def signing_now(wall: Callable[[], float] = time.time) -> int:
    """The local signing clock [10 us since 2015]."""
    return int(max(wall() - SIGNING_EPOCH_UNIX_S, 0.0) * SIGNING_TICKS_PER_S)


def sign_outgoing(codec: mavlink.MAVLink, key: bytes, link_id: int = 0) -> None:
    """Make ``codec`` sign every frame it packs with ``key`` (the timestamp starts at the wall clock)."""
    codec.signing.secret_key = key
    codec.signing.sign_outgoing = True
    codec.signing.link_id = link_id
    codec.signing.timestamp = signing_now()


class FrameGuard:
    """Checks datagrams for one endpoint that handles message ids ``wanted``; ``key`` turns on signing."""

    def __init__(self, wanted: frozenset[int], key: bytes | None = None,
                 unsigned_allowed: frozenset[int] = UNSIGNED_ALLOWED,
                 wall: Callable[[], float] = time.time) -> None:
        if key is not None and len(key) != KEY_BYTES:
            raise SigningError(f"a signing key has {KEY_BYTES} bytes, got {len(key)}")
        self.wanted = wanted
        self.key = key
        self.unsigned_allowed = unsigned_allowed
        self.rejected: Counter[str] = Counter()
        self.signed_ok = 0
        self.seq = SeqTracker()
        """Sequence gaps per sending stream, over every whole frame (wanted or not)."""
        self._wall = wall
        self._streams: dict[tuple[int, int, int], int] = {}

    def frames(self, data: bytes) -> list[bytes]:
        """The whole, wanted (and, with a key, authentic and fresh) frames of one datagram; the rest is counted."""
        n = len(data)
        if n == 0 or data[0] != MAGIC_V2:
            self.rejected["not_mavlink2"] += 1
            return []
        out: list[bytes] = []
        pos = 0
        while pos < n:
            if data[pos] != MAGIC_V2:
                self.rejected["trailing_bytes"] += 1
                break
            if pos + HEADER_V2 > n:
                self.rejected["truncated"] += 1
                break
            signed = data[pos + 2] & SIGNED_FLAG
            end = pos + HEADER_V2 + data[pos + 1] + CHECKSUM_LEN + (SIGNATURE_LEN if signed else 0)
            if end > n:
                self.rejected["truncated"] += 1
                break
            frame = data[pos:end]
            pos = end
            self.seq.see(frame)
            msgid = int.from_bytes(frame[_MSGID], "little")
            if msgid not in self.wanted:
                self.rejected["unused_msgid"] += 1
            elif self.key is None or self._authentic(frame, msgid, signed):
                out.append(frame)
        return out

    def _authentic(self, frame: bytes, msgid: int, signed: int) -> bool:
        if not signed:
            if msgid in self.unsigned_allowed:
                return True
            self.rejected["unsigned"] += 1
            return False
        assert self.key is not None
        digest = hashlib.sha256(self.key + frame[:_SIG_HASH]).digest()[:6]
        if not hmac.compare_digest(digest, frame[_SIG_HASH:]):
            self.rejected["bad_signature"] += 1
            return False
        stamp = int.from_bytes(frame[_SIG_STAMP:_SIG_HASH], "little")
        stream = (frame[_SIG_LINK], frame[5], frame[6])
        last = self._streams.get(stream)
        if (stamp <= last) if last is not None else (
                stamp + NEW_STREAM_WINDOW_S * SIGNING_TICKS_PER_S < signing_now(self._wall)):
            self.rejected["replayed"] += 1
            return False
        self._streams[stream] = stamp
        self.signed_ok += 1
        return True

    def decode(self, codec: mavlink.MAVLink, frame: bytes) -> mavlink.MAVLink_message | None:
        """One frame that :meth:`frames` let through -> its message, or None (counted ``bad_crc``)."""
        try:
            return codec.decode(bytearray(frame))
        except mavlink.MAVError:
            self.rejected["bad_crc"] += 1
            return None

    def messages(self, codec: mavlink.MAVLink, data: bytes) -> list[mavlink.MAVLink_message]:
        """Every message of a datagram that passes the guard and its checksum."""
        out = []
        for frame in self.frames(data):
            msg = self.decode(codec, frame)
            if msg is not None:
                out.append(msg)
        return out
