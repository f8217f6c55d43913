"""Contract tests of mocap/frame: golden bytes for both forms, mocap's encoder against the gateway's
decoder, the layout of docs/wire.md written out here independently, refusals and a fuzzer."""

from __future__ import annotations

import contextlib
import json
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gateway.frame_wire import FRAME_ENCODING, decode_frame, decode_native_frame
from gateway.pose_wire import PoseRejected
from mocap.errors import PoseDecodeError
from mocap.frame import MocapFrame
from mocap.frame_wire import (
    NAMED_POSE_ARRAY_ENCODING,
    decode_named_pose_array,
    encode_frame,
    encode_named_pose_array,
)
from mocap.frame_wire import decode_frame as mocap_decode_frame
from mocap.frames import WorldFrame

GOLDEN = json.loads((Path(__file__).parent / "golden" / "frame_v1.json").read_text())["cases"]
IDS = [f"{len(c['frame']['bodies'])}-bodies-{c['frame']['frame']}" for c in GOLDEN]
FRAME_IDS = {"ned": 0, "z_up": 1, "y_up": 2}


def _frame(c: dict[str, Any]) -> MocapFrame:
    b = c["bodies"]
    return MocapFrame(
        c["number"],
        c["capture_time_ns"],
        WorldFrame.from_label(c["frame"]),
        tuple(x["name"] for x in b),
        np.array([x["position_m"] for x in b], dtype=np.float64).reshape(-1, 3),
        np.array([x["q_wxyz"] for x in b], dtype=np.float64).reshape(-1, 4),
        np.array([x["valid"] for x in b], dtype=np.bool_),
        np.array([x["quality"] for x in b], dtype=np.uint8),
        c["host_stamped"],
    )


def _layout(c: dict[str, Any]) -> bytes:
    """docs/wire.md's native frame, packed field by field with struct."""
    out = struct.pack(
        "<BBBBIIIq",
        1,
        FRAME_IDS[c["frame"]],
        1 if c["host_stamped"] else 0,
        0,
        c["number"],
        len(c["bodies"]),
        0,
        c["capture_time_ns"],
    )
    for x in c["bodies"]:
        out += struct.pack(
            "<20sBBH7d", x["name"].encode(), 1 if x["valid"] else 0, x["quality"], 0, *x["position_m"], *x["q_wxyz"]
        )
    return out


@pytest.mark.parametrize("case", GOLDEN, ids=IDS)
def test_native_golden_bytes_are_the_documented_layout(case: dict[str, Any]) -> None:
    data = encode_frame(_frame(case["frame"]))
    assert data.hex() == case["native_hex"]
    assert data == _layout(case["frame"])
    assert len(data) == 24 + 80 * len(case["frame"]["bodies"])


@pytest.mark.parametrize("case", GOLDEN, ids=IDS)
def test_the_gateway_reads_the_golden_frames(case: dict[str, Any]) -> None:
    c = case["frame"]
    frame = decode_frame(bytes.fromhex(case["native_hex"]), FRAME_ENCODING)
    assert (frame.number, frame.capture_time_ns, frame.frame_id, frame.host_stamped) == (
        c["number"],
        c["capture_time_ns"],
        FRAME_IDS[c["frame"]],
        c["host_stamped"],
    )
    assert frame.names == tuple(x["name"] for x in c["bodies"])
    for i, x in enumerate(c["bodies"]):
        pose = frame.pose(i)
        assert pose.position_m.tolist() == x["position_m"] and pose.q_wxyz.tolist() == x["q_wxyz"]
        assert (pose.seq, pose.valid, pose.quality, pose.frame_id) == (
            c["number"],
            x["valid"],
            x["quality"],
            FRAME_IDS[c["frame"]],
        )


@pytest.mark.parametrize("case", GOLDEN, ids=IDS)
def test_named_pose_array_golden_bytes_carry_the_tracked_bodies(case: dict[str, Any]) -> None:
    c = case["frame"]
    data = encode_named_pose_array(_frame(c))
    assert data.hex() == case["named_pose_array_hex"]
    tracked = [x for x in c["bodies"] if x["valid"]]
    for decoded in (
        decode_frame(data, NAMED_POSE_ARRAY_ENCODING, number=3),
        decode_frame(data, "zenoh/bytes", number=3),  # what a bridge from ROS 2 may label it
    ):
        assert decoded.names == tuple(x["name"] for x in tracked)
        assert decoded.positions_m.tolist() == [x["position_m"] for x in tracked]
        assert decoded.q_wxyz.tolist() == [x["q_wxyz"] for x in tracked]
        assert decoded.capture_time_ns == c["capture_time_ns"] and decoded.frame_id == FRAME_IDS[c["frame"]]
        assert decoded.number == 3 and bool(decoded.valid.all())
    again = decode_named_pose_array(data, 3, WorldFrame.Z_UP)
    assert again.names == tuple(x["name"] for x in tracked)


@pytest.mark.parametrize("case", GOLDEN, ids=IDS)
def test_mocap_round_trip_is_exact(case: dict[str, Any]) -> None:
    frame = _frame(case["frame"])
    back = mocap_decode_frame(encode_frame(frame))
    assert back.names == frame.names and back.number == frame.number and back.frame is frame.frame
    assert np.array_equal(back.positions_m, frame.positions_m) and np.array_equal(back.q_wxyz, frame.q_wxyz)
    assert np.array_equal(back.valid, frame.valid) and np.array_equal(back.quality, frame.quality)
    assert [s.same_as(t) for s, t in zip(back.samples(), frame.samples(), strict=True)] == [True] * len(frame)


def test_a_frame_of_a_hundred_bodies_is_one_message_read_in_one_pass() -> None:
    n = 100
    rng = np.random.default_rng(1)
    q = rng.normal(size=(n, 4))
    frame = MocapFrame(
        42,
        10**12,
        WorldFrame.Z_UP,
        tuple(f"cf{i}" for i in range(n)),
        rng.normal(size=(n, 3)),
        q / np.linalg.norm(q, axis=1)[:, None],
        np.ones(n, dtype=np.bool_),
        np.full(n, 255, dtype=np.uint8),
    )
    wire = decode_native_frame(encode_frame(frame))
    assert wire.index()["cf57"] == 57
    assert np.array_equal(wire.positions_m, frame.positions_m) and np.array_equal(wire.q_wxyz, frame.q_wxyz)


def _golden_native(i: int = 0) -> bytearray:
    return bytearray.fromhex(GOLDEN[i]["native_hex"])


def _tampered() -> list[tuple[str, bytes]]:
    good = _golden_native()
    cases = [
        ("truncated header", bytes(good[:10])),
        ("one byte short", bytes(good[:-1])),
        ("one byte long", bytes(good + b"\0")),
    ]
    for label, offset, value in (
        ("version 2", 0, 2),
        ("frame id 4", 1, 4),
        ("header flag bit 1", 2, 2),
        ("reserved header byte", 3, 1),
        ("count 4", 8, 4),
        ("reserved header word", 12, 1),
        ("body flag bit 1", 24 + 20, 3),
        ("reserved body half-word", 24 + 22, 1),
    ):
        bad = bytearray(good)
        bad[offset] = value
        cases.append((label, bytes(bad)))
    duplicate = bytearray(good)
    duplicate[24 + 80 : 24 + 80 + 20] = duplicate[24 : 24 + 20]
    cases.append(("duplicate names", bytes(duplicate)))
    empty_name = bytearray(good)
    empty_name[24 : 24 + 20] = bytes(20)
    cases.append(("empty name", bytes(empty_name)))
    not_utf8 = bytearray(good)
    not_utf8[24] = 0xFF
    cases.append(("name not UTF-8", bytes(not_utf8)))
    return cases


@pytest.mark.parametrize(("label", "data"), _tampered(), ids=[label for label, _ in _tampered()])
def test_both_decoders_refuse_a_frame_outside_the_layout(label: str, data: bytes) -> None:
    with pytest.raises(PoseRejected, match="malformed"):
        decode_frame(data, FRAME_ENCODING)
    with pytest.raises(PoseDecodeError):
        mocap_decode_frame(data)


def test_the_encoder_refuses_names_a_frame_cannot_carry() -> None:
    for name in ("", "twenty-one-bytes-long", "nul\0inside"):
        frame = MocapFrame(
            0,
            0,
            WorldFrame.NED,
            (name,),
            np.zeros((1, 3)),
            np.array([[1.0, 0, 0, 0]]),
            np.ones(1, bool),
            np.ones(1, np.uint8),
        )
        with pytest.raises(ValueError, match="body name"):
            encode_frame(frame)


def test_an_unknown_encoding_is_refused_by_name() -> None:
    with pytest.raises(PoseRejected, match="text/plain"):
        decode_frame(bytes(_golden_native()), "text/plain")


@given(st.binary(max_size=600))
def test_random_bytes_only_ever_raise_the_decode_errors(data: bytes) -> None:
    for encoding in (FRAME_ENCODING, NAMED_POSE_ARRAY_ENCODING):
        with contextlib.suppress(PoseRejected):  # anything else escaping fails the test
            decode_frame(data, encoding)
    with contextlib.suppress(PoseDecodeError):
        mocap_decode_frame(data)
