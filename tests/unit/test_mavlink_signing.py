"""mhg_common.mavlink_signing: the signature is checked before any replay state moves."""

from __future__ import annotations

import hashlib

import pytest

from mhg_common.mavlink_signing import (
    NEW_STREAM_WINDOW_10US,
    Rejection,
    SigningState,
    key_file_bytes,
    parse_key_file,
    timestamp_10us,
)

KEY = bytes(range(1, 33))
HEADER = bytes([0xFD, 2, 0x01, 0, 7, 1, 1, 0, 0, 0])  # MAVLink 2, signed, seq 7, sysid 1, compid 1


def _frame(stamp: int, key: bytes = KEY, link_id: int = 0) -> bytes:
    unsigned = HEADER + b"\x01\x02" + b"\xaa\xbb" + bytes([link_id]) + stamp.to_bytes(6, "little")
    return unsigned + hashlib.sha256(key + unsigned).digest()[:6]


def test_a_forged_far_future_frame_changes_nothing() -> None:
    state = SigningState(KEY, 1_000)
    assert state.check(_frame(2_000)) is None
    assert state.check(_frame(10**14, key=bytes(32))) is Rejection.BAD_SIGNATURE
    assert state.timestamp_10us == 2_000 and state.streams == {(0, 1, 1): 2_000}
    assert state.check(_frame(2_001)) is None


def test_replays_and_stale_new_streams_are_refused() -> None:
    state = SigningState(KEY, 10 * NEW_STREAM_WINDOW_10US)
    assert state.check(_frame(10 * NEW_STREAM_WINDOW_10US)) is None
    assert state.check(_frame(10 * NEW_STREAM_WINDOW_10US)) is Rejection.REPLAYED
    late = 9 * NEW_STREAM_WINDOW_10US - 1
    assert state.check(_frame(late, link_id=3)) is Rejection.STALE_STREAM
    assert state.check(_frame(9 * NEW_STREAM_WINDOW_10US, link_id=3)) is None  # exactly 60 s behind


def test_unsigned_frames_are_named_so() -> None:
    unsigned = bytes([0xFD, 2, 0, 0, 7, 1, 1, 0, 0, 0]) + b"\x01\x02\xaa\xbb"
    assert SigningState(KEY).check(unsigned) is Rejection.UNSIGNED
    assert SigningState(KEY).check(b"\xfe\x00") is Rejection.UNSIGNED


def test_outgoing_stamps_follow_the_wall_clock_and_never_repeat() -> None:
    state = SigningState(KEY, 500)
    assert [state.next_outgoing(100), state.next_outgoing(100), state.next_outgoing(900)] == [501, 502, 900]
    assert timestamp_10us(1_420_070_400 + 1.5) == 150_000


def test_key_file_layout_round_trips_and_refuses_what_px4_would() -> None:
    assert parse_key_file(key_file_bytes(KEY, 42)) == (KEY, 42)
    with pytest.raises(ValueError, match="40 bytes"):
        parse_key_file(KEY)
    with pytest.raises(ValueError, match="all zeros"):
        parse_key_file(bytes(40))
