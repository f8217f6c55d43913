"""What ROS 2 tools need of the mocap's ROS forms, pinned: rmw_zenoh's liveliness tokens and
attachment (golden/ros2_discovery.json says from which rmw_zenoh sources), REP 103 axes, ROS time."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mocap.frame import MocapFrame
from mocap.frame_wire import NAMED_POSE_ARRAY_DDS_TYPE, NAMED_POSE_ARRAY_HASH
from mocap.frames import WorldFrame
from mocap.ros_out import RosEntity, attachment, mangle, ros_axes_frame, ros_stamp_ns
from mocap.wire import POSE_STAMPED_DDS_TYPE, POSE_STAMPED_HASH, rmw_zenoh_key

GOLDEN = json.loads((Path(__file__).parent / "golden" / "ros2_discovery.json").read_text())


def _entity() -> RosEntity:
    e = GOLDEN["entity"]
    return RosEntity(e["domain_id"], e["zid"], e["node_id"], e["node_name"])


def test_liveliness_tokens_and_data_keys_are_rmw_zenohs() -> None:
    entity = _entity()
    assert entity.node_token() == GOLDEN["node_token"]
    for name, dds_type, type_hash in (
        ("pose_publisher", POSE_STAMPED_DDS_TYPE, POSE_STAMPED_HASH),
        ("frame_publisher", NAMED_POSE_ARRAY_DDS_TYPE, NAMED_POSE_ARRAY_HASH),
    ):
        case = GOLDEN[name]
        assert entity.publisher_token(case["entity_id"], case["topic"], dds_type, type_hash) == case["token"]
        assert rmw_zenoh_key(case["topic"], 0, type_hash, dds_type) == case["data_key"]
    # rmw_zenoh splits a token on '/': every name component must come mangled.
    assert mangle("/a/b") == "%a%b" and GOLDEN["node_token"].count("/") == 8


def test_the_attachment_is_two_little_endian_int64_and_the_gid() -> None:
    case = GOLDEN["attachment"]
    data = attachment(case["sequence_number"], case["source_timestamp_ns"], bytes.fromhex(case["gid_hex"]))
    assert data.hex() == case["bytes_hex"] and len(data) == 32
    with pytest.raises(ValueError, match="16 bytes"):
        attachment(1, 2, b"short")


def _frame(frame: WorldFrame, p: list[float], q: list[float]) -> MocapFrame:
    return MocapFrame(
        3, 1_000, frame, ("b",), np.array([p]), np.array([q]), np.array([True]), np.array([255], dtype=np.uint8)
    )


def test_ros_axes_are_rep_103_enu_flu_from_ned_frd_as_mavros_turns_them() -> None:
    half = np.sqrt(0.5)
    # NED: 1 m north, 2 m east, 3 m up, nose east (yaw +90 deg) -> ENU: (2, 1, 3), nose along ENU x: identity.
    out = ros_axes_frame(_frame(WorldFrame.NED, [1.0, 2.0, -3.0], [half, 0.0, 0.0, half]), "enu")
    assert out.frame is WorldFrame.ENU
    np.testing.assert_allclose(out.positions_m[0], [2.0, 1.0, 3.0])
    np.testing.assert_allclose(out.q_wxyz[0], [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    # z_up (x forward, y left, z up): NED is (x, -y, -z), ENU is then (-y, x, z); level stays level.
    out = ros_axes_frame(_frame(WorldFrame.Z_UP, [1.0, 2.0, 3.0], [1.0, 0.0, 0.0, 0.0]), "enu")
    np.testing.assert_allclose(out.positions_m[0], [-2.0, 1.0, 3.0])
    np.testing.assert_allclose(out.q_wxyz[0], [half, 0.0, 0.0, half], atol=1e-12)  # heading north in ENU
    out = ros_axes_frame(_frame(WorldFrame.Z_UP, [1.0, 2.0, 3.0], [1.0, 0.0, 0.0, 0.0]), "ned")
    assert out.frame is WorldFrame.NED
    np.testing.assert_allclose(out.positions_m[0], [1.0, -2.0, -3.0])
    source = _frame(WorldFrame.Y_UP, [1.0, 2.0, 3.0], [1.0, 0.0, 0.0, 0.0])
    assert ros_axes_frame(source, "source") is source


def test_ros_time_is_the_capture_moved_onto_the_epoch() -> None:
    assert ros_stamp_ns(5_000_000_000, "ros_time", 1_734_000_000_000_000_000) == 1_734_000_005_000_000_000
    assert ros_stamp_ns(5_000_000_000, "monotonic", 1_734_000_000_000_000_000) == 5_000_000_000
