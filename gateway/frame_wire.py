"""Decoding ``mocap/frame`` (every body of one capture) in both forms of docs/wire.md.

The gateway's own decoder: it shares no code with mocap's encoder, and the golden vectors in
tests/contract/golden/frame_v1.json hold the two to the same bytes. The native form is read with
one ``np.frombuffer`` into a structured dtype, whatever the number of bodies; NamedPoseArray
(motion_capture_tracking's ``/poses``) through rosbags. Every failure is a ``PoseRejected``
(reason ``malformed``) naming what was wrong; no other exception escapes.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from gateway.frames import FRAME_IDS
from gateway.pose_wire import PoseRejected, WirePose
from mhg_geometry.frames import KNOWN_FRAMES
from mhg_geometry.rotations import FloatArray

FRAME_KEY = "mocap/frame"
FRAME_ENCODING = "application/octet-stream;mpc-hil-gateway/frame-v1"
NAME_BYTES = 20
"""A body name in a native frame is 1..20 UTF-8 bytes."""
_HEADER = struct.Struct("<BBBBIIIq")
_BODY = np.dtype(
    [
        ("name", f"S{NAME_BYTES}"),
        ("flags", "u1"),
        ("quality", "u1"),
        ("reserved", "<u2"),
        ("p", "<f8", (3,)),
        ("q", "<f8", (4,)),
    ]
)
_FLAGS_AT = NAME_BYTES  # the byte after the name, then quality and the reserved u16
_FLAGS_TO_RESERVED = slice(_FLAGS_AT, _FLAGS_AT + 4)
_RESERVED_BITS = np.array([0xFE, 0x00, 0xFF, 0xFF], dtype=np.uint8)
"""Per record, the bits that must be 0: flags above bit 0, none of quality, all of the reserved u16
(reading bytes is several times cheaper than structured-field reductions)."""
_MAX_BODIES = 4096
_NAMED_POSE = "motion_capture_tracking_interfaces/msg/NamedPose"
_NAMED_POSE_ARRAY = "motion_capture_tracking_interfaces/msg/NamedPoseArray"
_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
_TYPESTORE.register(
    {
        **get_types_from_msg(
            "string name\ngeometry_msgs/Pose pose", "motion_capture_tracking_interfaces/msg/NamedPose"
        ),
        **get_types_from_msg("std_msgs/Header header\nNamedPose[] poses", _NAMED_POSE_ARRAY),
    }
)


@dataclass(frozen=True, slots=True, eq=False)
class WireFrame:
    """One decoded capture, still in the mocap system's frame and clock: body ``names[i]`` has
    ``positions_m[i]`` (n, 3), ``q_wxyz[i]`` (n, 4), ``valid[i]``, ``quality[i]``."""

    number: int
    capture_time_ns: int
    frame_id: int
    host_stamped: bool
    names: tuple[str, ...]
    positions_m: FloatArray
    q_wxyz: FloatArray
    valid: NDArray[np.bool_]
    quality: NDArray[np.uint8]
    ros_stamped: bool = False
    """The stamp is a ROS header's (NamedPoseArray): ROS time unless configured otherwise."""

    def index(self) -> dict[str, int]:
        """Body name → row."""
        return {name: i for i, name in enumerate(self.names)}

    def pose(self, i: int) -> WirePose:
        """Row ``i`` as the single-body pose the per-body keys carry."""
        return WirePose(
            self.number,
            self.capture_time_ns,
            self.positions_m[i],
            self.q_wxyz[i],
            self.frame_id,
            bool(self.valid[i]),
            self.host_stamped,
            int(self.quality[i]),
            self.ros_stamped,
        )


def _distinct(names: tuple[str, ...]) -> tuple[str, ...]:
    if "" in names or len(set(names)) != len(names):
        raise PoseRejected("malformed", f"frame body names must be non-empty and distinct: {list(names)[:8]}")
    return names


def bodies_key(data: bytes, encoding: str) -> bytes | None:
    """Which bodies a native frame carries, as the bytes of its name fields, read without decoding
    (cheap enough for Zenoh's callback thread); None for anything else. The frame slot keeps the
    newest frame per key (gateway/io/pose_slot.py)."""
    if encoding != FRAME_ENCODING or len(data) < _HEADER.size or (len(data) - _HEADER.size) % _BODY.itemsize:
        return None
    return np.frombuffer(data, dtype=_BODY, offset=_HEADER.size)["name"].tobytes()


def decode_native_frame(data: bytes) -> WireFrame:
    """The native form: 24-byte header, then ``count`` 80-byte body records."""
    if len(data) < _HEADER.size:
        raise PoseRejected("malformed", f"frame is {len(data)} bytes, shorter than its header")
    version, frame_id, flags, reserved, number, count, reserved2, t_ns = _HEADER.unpack_from(data)
    if version != 1 or flags & ~0x01 or reserved or reserved2 or frame_id not in KNOWN_FRAMES:
        raise PoseRejected(
            "malformed",
            f"frame header (version {version}, flags 0x{flags:02x}, frame {frame_id}, reserved {reserved}/{reserved2}) "
            "not in the v1 layout",
        )
    if count > _MAX_BODIES or len(data) != _HEADER.size + count * _BODY.itemsize:
        raise PoseRejected("malformed", f"frame of {count} bodies is {len(data)} bytes")
    records = np.frombuffer(data, dtype=_BODY, offset=_HEADER.size)
    raw = np.frombuffer(data, dtype=np.uint8, offset=_HEADER.size).reshape(count, _BODY.itemsize)
    if (raw[:, _FLAGS_TO_RESERVED] & _RESERVED_BITS).any():  # flags, quality, reserved u16 in one pass
        raise PoseRejected("malformed", "frame sets reserved bits in a body record")
    try:
        names = _distinct(tuple(raw.decode() for raw in records["name"].tolist()))
    except UnicodeDecodeError as err:
        raise PoseRejected("malformed", f"frame body name is not UTF-8: {err}") from None
    return WireFrame(
        number,
        t_ns,
        frame_id,
        bool(flags & 0x01),
        names,
        records["p"],
        records["q"],
        raw[:, _FLAGS_AT] == 1,
        records["quality"],
    )


def decode_named_pose_array(data: bytes, number: int, default_frame_id: int) -> WireFrame:
    """NamedPoseArray CDR; ``number`` is the receiver's count; every body in it is tracked."""
    try:
        msg: Any = _TYPESTORE.deserialize_cdr(data, _NAMED_POSE_ARRAY)
    except Exception as err:  # rosbags raises several types for malformed CDR; all mean bad input
        raise PoseRejected("malformed", f"CDR NamedPoseArray: {err!r}") from None
    names = _distinct(tuple(str(p.name) for p in msg.poses))
    n = len(names)
    values = np.array(
        [
            (
                p.pose.position.x,
                p.pose.position.y,
                p.pose.position.z,
                p.pose.orientation.w,
                p.pose.orientation.x,
                p.pose.orientation.y,
                p.pose.orientation.z,
            )
            for p in msg.poses
        ],
        dtype=np.float64,
    ).reshape(n, 7)
    return WireFrame(
        number,
        int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec),
        FRAME_IDS.get(msg.header.frame_id, default_frame_id),
        False,
        names,
        values[:, :3],
        values[:, 3:],
        np.ones(n, dtype=np.bool_),
        np.full(n, 255, dtype=np.uint8),
        ros_stamped=True,
    )


def decode_frame(data: bytes, encoding: str, number: int = 0, default_frame_id: int = 1) -> WireFrame:
    """Decode by the Zenoh sample's encoding: native, else NamedPoseArray CDR (a bridge from ROS 2
    may label it ``zenoh/bytes``)."""
    if encoding == FRAME_ENCODING:
        return decode_native_frame(data)
    if encoding.startswith("application/cdr") or encoding in ("zenoh/bytes", "application/octet-stream"):
        return decode_named_pose_array(data, number, default_frame_id)
    raise PoseRejected("malformed", f"frame encoding {encoding!r} is neither native nor NamedPoseArray CDR")
