"""Decoding ``mocap/<body>/pose`` in all three forms of docs/wire.md (native, JSON, ROS 2 CDR).

The gateway's own decoder: it shares no code with mocap's encoder, and the golden vectors in
tests/contract/golden/pose_v1.json hold the two to the same bytes. Every failure is a
``PoseRejected`` naming what was wrong; no other exception escapes.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

from gateway.frames import FRAME_IDS
from mhg_geometry.frames import KNOWN_FRAMES
from mhg_geometry.rotations import FloatArray

NATIVE = struct.Struct("<BBBBIq3d4d")
NATIVE_ENCODING = "application/octet-stream;mpc-hil-gateway/pose-v1"
JSON_ENCODING = "application/json;mpc-hil-gateway/pose-v1"
_POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


class PoseRejected(ValueError):
    """A pose that cannot be used; ``reason`` is the counter name, the message says why."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


@dataclass(frozen=True, slots=True, eq=False)
class WirePose:
    """One decoded pose, still in the mocap system's frame and clock."""

    seq: int
    capture_time_ns: int
    position_m: FloatArray
    q_wxyz: FloatArray
    frame_id: int
    valid: bool
    host_stamped: bool
    quality: int
    ros_stamped: bool = False
    """The stamp is a ROS header's: ROS time (epoch) unless the sender said otherwise ([mocap] ros_stamps)."""


def decode_native(data: bytes) -> WirePose:
    """The 72-byte native form."""
    if len(data) != NATIVE.size:
        raise PoseRejected("malformed", f"native pose is {len(data)} bytes, expected {NATIVE.size}")
    version, flags, frame, quality, seq, t_ns, *values = NATIVE.unpack(data)
    if version != 1:
        raise PoseRejected("malformed", f"native pose version {version}, expected 1")
    if flags & ~0x03 or frame not in KNOWN_FRAMES:
        raise PoseRejected("malformed", f"native pose flags 0x{flags:02x} / frame {frame} not in the v1 layout")
    return WirePose(
        seq, t_ns, np.array(values[:3]), np.array(values[3:]), frame, bool(flags & 1), bool(flags & 2), quality
    )


def decode_json(data: bytes) -> WirePose:
    """The JSON form."""
    try:
        doc: Any = json.loads(data)
        if not isinstance(doc, dict) or doc.get("v") != 1:
            raise ValueError("not a version-1 pose object")
        position, q = doc["p"], doc["q"]
        if not (isinstance(position, list) and isinstance(q, list) and len(position) == 3 and len(q) == 4):
            raise ValueError("p needs 3 numbers and q 4")
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in (*position, *q)):
            raise ValueError("p and q must be numbers (not booleans or strings)")
        frame = FRAME_IDS[doc["frame"]]
        seq, t_ns = doc["seq"], doc["t_ns"]
        if not (isinstance(seq, int) and isinstance(t_ns, int)) or isinstance(seq, bool) or isinstance(t_ns, bool):
            raise ValueError("seq and t_ns must be integers")
        if not (0 <= seq < 2**32 and -(2**63) <= t_ns < 2**63):
            raise ValueError(f"seq {seq} or t_ns {t_ns} outside the native form's u32 / i64")
        valid, host = doc.get("valid", True), doc.get("host_stamped", False)
        quality = doc.get("quality", 255)
        if not (isinstance(valid, bool) and isinstance(host, bool) and isinstance(quality, int)):
            raise ValueError("valid/host_stamped must be booleans and quality an integer")
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError, KeyError, TypeError, ValueError) as err:
        raise PoseRejected("malformed", f"JSON pose: {type(err).__name__}: {err}") from None
    return WirePose(seq, t_ns, np.array(position, dtype=float), np.array(q, dtype=float), frame, valid, host, quality)


def decode_cdr(data: bytes, seq: int, default_frame_id: int) -> WirePose:
    """PoseStamped CDR; ``seq`` is the receiver's count; frame from frame_id if it is a known label."""
    try:
        msg: Any = _TYPESTORE.deserialize_cdr(data, _POSE_STAMPED)
    except Exception as err:  # rosbags raises several types for malformed CDR; all mean bad input
        raise PoseRejected("malformed", f"CDR PoseStamped: {err!r}") from None
    p, q = msg.pose.position, msg.pose.orientation
    frame = FRAME_IDS.get(msg.header.frame_id, default_frame_id)
    t_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    return WirePose(
        seq, t_ns, np.array([p.x, p.y, p.z]), np.array([q.w, q.x, q.y, q.z]), frame, True, False, 255, ros_stamped=True
    )


def decode(data: bytes, encoding: str, seq: int = 0, default_frame_id: int = 1) -> WirePose:
    """Decode by the Zenoh sample's encoding."""
    if encoding == NATIVE_ENCODING:
        return decode_native(data)
    if encoding.startswith("application/json"):
        return decode_json(data)
    if encoding.startswith("application/cdr") or encoding in ("zenoh/bytes", "application/octet-stream"):
        return decode_cdr(data, seq, default_frame_id)
    raise PoseRejected("malformed", f"encoding {encoding!r} is none of native, JSON or CDR")
