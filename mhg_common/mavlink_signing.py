"""MAVLink 2 message signing: the signature check, the replay rules and the key-file layout, once.

Pure: timestamps come in as arguments, nothing reads a clock or a file. Each end (the gateway's
session, vehicle_sim's endpoint) owns its own ``SigningState``; nothing is shared between them.

Why not pymavlink's own check: its ``check_signature`` stores a stream's timestamp *before* it
verifies the signature, so one forged frame with a far-future timestamp makes every later
legitimate frame "old" and locks the link for good. Here the signature is verified first, and a
frame that fails any check changes no state at all.

Rules (MAVLink spec, px4-conformance.md §8.1):
  * A signed frame has incompat flag 0x01 and a 13-byte block after the CRC: link id (1 byte),
    timestamp (6 bytes LE, 10 µs units since 2015-01-01 UTC) and the first 6 bytes of
    SHA-256(key ‖ frame up to and including the timestamp).
  * Streams are keyed (link id, sysid, compid). A timestamp not above the stream's last one is a
    replay. A new stream is accepted only if it is at most 60 s behind the local timestamp.
  * The local timestamp is the maximum of every accepted timestamp and every one sent; outgoing
    frames follow the wall clock and are never stamped below the last one sent + 1, so either end
    may restart after any uptime and still be accepted.
"""

from __future__ import annotations

import hashlib
import hmac
from dataclasses import dataclass, field
from enum import Enum

MAVLINK_EPOCH_UNIX_S = 1_420_070_400
"""2015-01-01 00:00 UTC, the origin of signing timestamps."""
SIGNATURE_BLOCK_LEN = 13
NEW_STREAM_WINDOW_10US = 6_000_000
"""How far (60 s) a new stream may lag the local timestamp."""
KEY_FILE_LEN = 40
"""PX4's key file: a 32-byte secret key, then a little-endian uint64 timestamp."""
_STX_V2 = 0xFD
_HEADER_LEN = 10
_IFLAG_SIGNED = 0x01


class Rejection(Enum):
    """Why a frame was not taken while signing is on."""

    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad_signature"
    REPLAYED = "replayed"
    STALE_STREAM = "stale_stream"


def timestamp_10us(unix_s: float) -> int:
    """A wall-clock time (Unix seconds) as a signing timestamp."""
    return max(0, int((unix_s - MAVLINK_EPOCH_UNIX_S) * 100_000))


def is_signed(frame: bytes) -> bool:
    """Whether ``frame`` (one whole MAVLink frame) is a MAVLink 2 frame with a signature block."""
    return (
        len(frame) >= _HEADER_LEN + 2 + SIGNATURE_BLOCK_LEN and frame[0] == _STX_V2 and bool(frame[2] & _IFLAG_SIGNED)
    )


def signature_valid(key: bytes, frame: bytes) -> bool:
    """Whether a signed frame's signature is the one ``key`` gives (constant-time comparison)."""
    expected = hashlib.sha256(key + frame[:-6]).digest()[:6]
    return hmac.compare_digest(expected, frame[-6:])


def parse_key_file(data: bytes) -> tuple[bytes, int]:
    """(key, timestamp) from a key file's bytes; ValueError says what is wrong."""
    if len(data) != KEY_FILE_LEN:
        raise ValueError(f"a key file is {KEY_FILE_LEN} bytes (32-byte key, uint64 LE timestamp), got {len(data)}")
    key = data[:32]
    if not any(key):
        raise ValueError("the key is all zeros (PX4 reads that as 'signing off')")
    return key, int.from_bytes(data[32:], "little")


def key_file_bytes(key: bytes, timestamp: int = 0) -> bytes:
    """A key file's 40 bytes for ``key`` (32 bytes, not all zero)."""
    if len(key) != 32 or not any(key):
        raise ValueError("a signing key is 32 bytes, not all zero")
    return key + int(timestamp).to_bytes(8, "little")


@dataclass(slots=True)
class SigningState:
    """One end's signing: its key, its local timestamp and the replay state of each stream it heard."""

    key: bytes
    timestamp_10us: int = 0
    streams: dict[tuple[int, int, int], int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.key) != 32:
            raise ValueError(f"a MAVLink signing key is 32 bytes, got {len(self.key)}")

    def check(self, frame: bytes) -> Rejection | None:
        """None if ``frame`` is signed with this key and is not a replay (its stream then advances);
        otherwise why not, with nothing changed."""
        if not is_signed(frame):
            return Rejection.UNSIGNED
        if not signature_valid(self.key, frame):
            return Rejection.BAD_SIGNATURE
        stamp = int.from_bytes(frame[-12:-6], "little")
        stream = (frame[-13], frame[5], frame[6])
        last = self.streams.get(stream)
        if last is not None and stamp <= last:
            return Rejection.REPLAYED
        if last is None and stamp + NEW_STREAM_WINDOW_10US < self.timestamp_10us:
            return Rejection.STALE_STREAM
        self.streams[stream] = stamp
        self.timestamp_10us = max(self.timestamp_10us, stamp)
        return None

    def next_outgoing(self, wall_10us: int) -> int:
        """The timestamp for the next frame sent: the wall clock, never below the last one + 1."""
        self.timestamp_10us = max(self.timestamp_10us + 1, wall_10us)
        return self.timestamp_10us
