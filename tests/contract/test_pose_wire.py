"""Contract tests of mocap/<body>/pose: golden bytes for every form, exact round trips, and a fuzzer.

The golden vectors in golden/pose_v1.json are shared with the gateway's decoder tests.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore

from mocap.errors import PoseDecodeError
from mocap.frames import WorldFrame
from mocap.pose import PoseSample
from mocap.wire import (
    CDR_ENCODING,
    JSON_ENCODING,
    NATIVE_ENCODING,
    NATIVE_SIZE,
    POSE_STAMPED_HASH,
    decode_cdr,
    decode_json,
    decode_native,
    decode_pose,
    encode_cdr,
    encode_json,
    encode_native,
    pose_key,
    rmw_zenoh_key,
    ros2dds_key,
)

GOLDEN = json.loads((Path(__file__).parent / "golden" / "pose_v1.json").read_text())["cases"]


def _sample(c: dict[str, Any]) -> PoseSample:
    return PoseSample(
        c["body"],
        c["seq"],
        c["capture_time_ns"],
        np.array(c["position_m"]),
        np.array(c["q_wxyz"]),
        WorldFrame.from_label(c["frame"]),
        c["valid"],
        c["host_stamped"],
        c["quality"],
    )


@pytest.mark.parametrize("case", GOLDEN, ids=[c["sample"]["body"] for c in GOLDEN])
def test_native_golden_bytes_and_layout(case: dict[str, Any]) -> None:
    sample = _sample(case["sample"])
    data = encode_native(sample)
    assert data.hex() == case["native_hex"]
    assert len(data) == NATIVE_SIZE == 72
    # The layout of docs/wire.md, written out independently of mocap.wire:
    c = case["sample"]
    flags = (1 if c["valid"] else 0) | (2 if c["host_stamped"] else 0)
    frame_id = {"ned": 0, "z_up": 1, "y_up": 2}[c["frame"]]
    expected = struct.pack(
        "<4BIq7d", 1, flags, frame_id, c["quality"], c["seq"], c["capture_time_ns"], *c["position_m"], *c["q_wxyz"]
    )
    assert data == expected
    assert decode_native(c["body"], data).same_as(sample)


@pytest.mark.parametrize("case", GOLDEN, ids=[c["sample"]["body"] for c in GOLDEN])
def test_json_golden_text_and_round_trip(case: dict[str, Any]) -> None:
    sample = _sample(case["sample"])
    assert encode_json(sample).decode() == case["json"]
    assert decode_json(sample.body, encode_json(sample)).same_as(sample)


@pytest.mark.parametrize("case", GOLDEN, ids=[c["sample"]["body"] for c in GOLDEN])
def test_cdr_golden_bytes_equal_rosbags_and_the_cdr_layout(case: dict[str, Any]) -> None:
    sample = _sample(case["sample"])
    data = encode_cdr(sample)
    assert data.hex() == case["cdr_hex"]
    # rosbags, used directly, gives the same bytes for the same message.
    ts = get_typestore(Stores.ROS2_JAZZY)
    t = ts.types
    c = case["sample"]
    sec, nsec = divmod(c["capture_time_ns"], 10**9)
    q = c["q_wxyz"]
    msg = t["geometry_msgs/msg/PoseStamped"](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=c["frame"]
        ),
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](*c["position_m"]),
            orientation=t["geometry_msgs/msg/Quaternion"](x=q[1], y=q[2], z=q[3], w=q[0]),
        ),
    )
    assert bytes(ts.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped")) == data
    # And the CDR rules by hand: encapsulation, int32 sec, uint32 nanosec, string, pad to 8, 7 doubles.
    name = c["frame"].encode() + b"\x00"
    head = struct.pack("<4siiI", b"\x00\x01\x00\x00", sec, nsec, len(name)) + name
    body = head + b"\x00" * ((-(len(head) - 4)) % 8)
    assert data == body + struct.pack("<7d", *c["position_m"], q[1], q[2], q[3], q[0])


def test_cdr_round_trip_keeps_pose_and_time() -> None:
    sample = _sample(GOLDEN[0]["sample"])
    back = decode_cdr(sample.body, encode_cdr(sample), seq=sample.seq, default_frame=WorldFrame.NED)
    assert back.same_as(sample)


def test_cdr_with_a_foreign_frame_id_takes_the_configured_frame() -> None:
    sample = _sample(GOLDEN[0]["sample"])
    back = decode_cdr("cf1", encode_cdr(sample, frame_id="world"), seq=3, default_frame=WorldFrame.Y_UP)
    assert back.frame is WorldFrame.Y_UP and back.seq == 3


def test_decode_by_encoding_string() -> None:
    sample = _sample(GOLDEN[1]["sample"])
    assert decode_pose("iris", encode_native(sample), NATIVE_ENCODING).same_as(sample)
    assert decode_pose("iris", encode_json(sample), JSON_ENCODING).same_as(sample)
    assert (
        decode_pose("iris", encode_cdr(sample), CDR_ENCODING, seq=sample.seq).position_m.tolist()
        == sample.position_m.tolist()
    )
    with pytest.raises(PoseDecodeError, match="encoding 'text/plain'"):
        decode_pose("iris", b"x", "text/plain")


def test_key_conventions() -> None:
    assert pose_key("cf1") == "mocap/cf1/pose"
    assert ros2dds_key("/vrpn_mocap/cf1/pose") == "vrpn_mocap/cf1/pose"
    assert rmw_zenoh_key("/vrpn_mocap/cf1/pose") == (
        "0/vrpn_mocap/cf1/pose/geometry_msgs::msg::dds_::PoseStamped_/" + POSE_STAMPED_HASH
    )
    assert POSE_STAMPED_HASH.startswith("RIHS01_") and len(POSE_STAMPED_HASH) == 7 + 64


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"\x01" * 71, "71 bytes"),
        (b"\x02" + bytes(71), "version 2"),
        (b"\x01\x80" + bytes(70), "reserved flag"),
        (b"\x01\x01\x09" + bytes(69), "unknown frame id 9"),
    ],
)
def test_native_rejections_say_what_is_wrong(data: bytes, message: str) -> None:
    with pytest.raises(PoseDecodeError, match=message):
        decode_native("cf1", data)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (b"{", "not JSON"),
        (b"[" * 5000 + b"]" * 5000, "RecursionError"),
        (b"[]", "must be an object"),
        (b'{"v": 2}', "version 2"),
        (b'{"v": 1, "frame": "z_up", "seq": 1, "t_ns": 5, "p": [1, 2], "q": [1, 0, 0, 0]}', "'p' must be 3 numbers"),
        (b'{"v": 1, "frame": "x_up", "seq": 1, "t_ns": 5, "p": [1, 2, 3], "q": [1, 0, 0, 0]}', "unknown frame"),
        (b'{"v": 1, "frame": "z_up", "seq": true, "t_ns": 5, "p": [1, 2, 3], "q": [1, 0, 0, 0]}', "'seq' must be"),
        (b'{"v": 1, "frame": "z_up", "seq": 1, "p": [1, 2, 3], "q": [1, 0, 0, 0]}', "lacks 't_ns'"),
    ],
)
def test_json_rejections_say_what_is_wrong(text: bytes, message: str) -> None:
    with pytest.raises(PoseDecodeError, match=message):
        decode_json("cf1", text)


@given(st.binary(max_size=200), st.sampled_from([NATIVE_ENCODING, JSON_ENCODING, CDR_ENCODING]))
def test_any_bytes_decode_or_raise_the_decode_error(data: bytes, encoding: str) -> None:
    """The h11-style contract: garbage is the sender's fault, and nothing else escapes."""
    try:
        sample = decode_pose("cf1", data, encoding)
    except PoseDecodeError as err:
        assert "cf1" in str(err)
    else:
        assert isinstance(sample, PoseSample)
