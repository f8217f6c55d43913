"""The wire forms of ``mocap/frame``: every body of one capture in one message (docs/wire.md).

Two forms:
  * native: a 24-byte header and one 80-byte record per body, little-endian, fixed size, so a
    receiver reads the bodies with one ``np.frombuffer`` (``FRAME_ENCODING``);
  * ROS 2 ``motion_capture_tracking_interfaces/msg/NamedPoseArray`` in CDR, what
    motion_capture_tracking (Crazyswarm2's mocap node) publishes on ``/poses``
    (``NAMED_POSE_ARRAY_ENCODING``).
Every decoder either returns a frame or raises PoseDecodeError: no other exception escapes.
"""

from __future__ import annotations

import functools
import struct
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from mocap.errors import PoseDecodeError
from mocap.frame import MocapFrame
from mocap.frames import WorldFrame
from mocap.wire import labelled_frame, ros_time

FRAME_KEY = "mocap/frame"
FRAME_VERSION = 1
FRAME_ENCODING = "application/octet-stream;mpc-hil-gateway/frame-v1"
FRAME_HEADER = struct.Struct("<BBBBIIIq")
"""version u8, frame id u8, flags u8 (bit 0 host_stamped), reserved u8, number u32, count u32,
reserved u32, capture_time_ns i64."""
FRAME_BODY = np.dtype(
    [("name", "S20"), ("flags", "u1"), ("quality", "u1"), ("reserved", "<u2"), ("p", "<f8", (3,)), ("q", "<f8", (4,))]
)
"""name 20 bytes UTF-8 NUL-padded, flags u8 (bit 0 valid), quality u8, reserved u16, position 3 f64, q 4 f64."""
NAME_BYTES = 20
FRAME_FLAG_HOST_STAMPED = 0x01
BODY_FLAG_VALID = 0x01
MAX_BODIES = 4096
"""A frame of more bodies is refused: 4096 × 80 bytes is already a 320 kB message."""

NAMED_POSE = "motion_capture_tracking_interfaces/msg/NamedPose"
NAMED_POSE_ARRAY = "motion_capture_tracking_interfaces/msg/NamedPoseArray"
NAMED_POSE_ARRAY_DDS_TYPE = "motion_capture_tracking_interfaces::msg::dds_::NamedPoseArray_"
NAMED_POSE_ARRAY_ENCODING = f"application/cdr;{NAMED_POSE_ARRAY}"
_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
_TYPESTORE.register(
    {
        **get_types_from_msg("string name\ngeometry_msgs/Pose pose", NAMED_POSE),
        **get_types_from_msg("std_msgs/Header header\nNamedPose[] poses", NAMED_POSE_ARRAY),
    }
)
NAMED_POSE_ARRAY_HASH = _TYPESTORE.hash_rihs01(NAMED_POSE_ARRAY)
"""RIHS01 hash of the definitions above (motion_capture_tracking's NamedPose: ``string name``,
``geometry_msgs/Pose pose``), for rmw_zenoh keys; inputs match any hash."""


def name_field(name: str) -> bytes:
    """A body name as the 20-byte field holds it; ValueError if it cannot be one."""
    raw = name.encode()
    if not 1 <= len(raw) <= NAME_BYTES or b"\x00" in raw:
        raise ValueError(f"body name {name!r} must be 1..{NAME_BYTES} UTF-8 bytes without NUL to go in a frame")
    return raw


# -- native ---------------------------------------------------------------------------------


@functools.lru_cache(maxsize=64)
def _name_column(names: tuple[str, ...]) -> np.ndarray:
    """The records' name column for ``names``: a source sends the same bodies frame after frame,
    and encoding a 100-body fleet's names anew drew a seventh of the simulated mocap's py-spy
    samples. A few sets recur (bodies left out while occluded), so a small cache holds them."""
    column = np.array([name_field(n) for n in names], dtype="S20")
    column.flags.writeable = False
    return column


def encode_frame(frame: MocapFrame) -> bytes:
    """The native form: header, then one record per body in the frame's order."""
    if len(frame) > MAX_BODIES:
        raise ValueError(f"a frame holds at most {MAX_BODIES} bodies, this one {len(frame)}")
    records = np.zeros(len(frame), dtype=FRAME_BODY)
    records["name"] = _name_column(frame.names)
    records["flags"] = np.where(frame.valid, BODY_FLAG_VALID, 0)
    records["quality"] = frame.quality
    records["p"] = frame.positions_m
    records["q"] = frame.q_wxyz
    header = FRAME_HEADER.pack(
        FRAME_VERSION,
        int(frame.frame),
        FRAME_FLAG_HOST_STAMPED if frame.host_stamped else 0,
        0,
        frame.number,
        len(frame),
        0,
        frame.capture_time_ns,
    )
    return header + records.tobytes()


def decode_frame(data: bytes) -> MocapFrame:
    """Parse the native form; raises PoseDecodeError naming what is wrong."""
    if len(data) < FRAME_HEADER.size:
        raise PoseDecodeError(f"frame is {len(data)} bytes, shorter than its {FRAME_HEADER.size}-byte header")
    version, frame_id, flags, reserved, number, count, reserved2, t_ns = FRAME_HEADER.unpack_from(data)
    if version != FRAME_VERSION:
        raise PoseDecodeError(f"frame has version {version}, this decoder reads {FRAME_VERSION}")
    if flags & ~FRAME_FLAG_HOST_STAMPED or reserved or reserved2:
        raise PoseDecodeError(f"frame sets reserved header bits (flags 0x{flags:02x}, {reserved}, {reserved2})")
    try:
        world = WorldFrame(frame_id)
    except ValueError:
        raise PoseDecodeError(f"frame has unknown frame id {frame_id}") from None
    if count > MAX_BODIES or len(data) != FRAME_HEADER.size + count * FRAME_BODY.itemsize:
        raise PoseDecodeError(
            f"frame of {count} bodies is {len(data)} bytes, "
            f"expected {FRAME_HEADER.size} + {count} × {FRAME_BODY.itemsize}"
        )
    records = np.frombuffer(data, dtype=FRAME_BODY, offset=FRAME_HEADER.size)
    if np.any(records["flags"] & (0xFF ^ BODY_FLAG_VALID)) or np.any(records["reserved"]):
        raise PoseDecodeError("frame sets reserved bits in a body record")
    try:
        names = tuple(raw.decode() for raw in records["name"].tolist())
    except UnicodeDecodeError as err:
        raise PoseDecodeError(f"frame holds a body name that is not UTF-8: {err}") from None
    if "" in names or len(set(names)) != len(names):
        raise PoseDecodeError(f"frame body names must be non-empty and distinct: {list(names)}")
    return MocapFrame(
        number=number,
        capture_time_ns=t_ns,
        frame=world,
        names=names,
        positions_m=records["p"].copy(),
        q_wxyz=records["q"].copy(),
        valid=(records["flags"] & BODY_FLAG_VALID).astype(np.bool_),
        quality=records["quality"].copy(),
        host_stamped=bool(flags & FRAME_FLAG_HOST_STAMPED),
    )


# -- ROS 2 NamedPoseArray -------------------------------------------------------------------


def encode_named_pose_array(frame: MocapFrame, frame_id: str | None = None) -> bytes:
    """NamedPoseArray in CDR. Like motion_capture_tracking, only tracked bodies are in it (the
    type has no validity, frame number or quality); header.stamp is the capture time and
    frame_id defaults to the frame's label. ValueError for a capture time outside ROS Time."""
    t = _TYPESTORE.types
    sec, nanosec = ros_time(frame.capture_time_ns)
    poses = [
        t[NAMED_POSE](
            name=name,
            pose=t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](*(float(v) for v in frame.positions_m[i])),
                orientation=t["geometry_msgs/msg/Quaternion"](*(float(v) for v in frame.q_wxyz[i, [1, 2, 3, 0]])),
            ),
        )
        for i, name in enumerate(frame.names)
        if frame.valid[i]
    ]
    msg = t[NAMED_POSE_ARRAY](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
            frame_id=frame.frame.label if frame_id is None else frame_id,
        ),
        poses=poses,
    )
    return bytes(_TYPESTORE.serialize_cdr(msg, NAMED_POSE_ARRAY))


def _xyz(q: Any) -> tuple[float, float, float]:
    return (q.x, q.y, q.z)


def decode_named_pose_array(data: bytes, number: int, default_frame: WorldFrame) -> MocapFrame:
    """Parse NamedPoseArray CDR. ``number`` is the receiver's count (the type has none); the frame
    is the one frame_id names when that is a known label, else ``default_frame``."""
    try:
        msg: Any = _TYPESTORE.deserialize_cdr(data, NAMED_POSE_ARRAY)
    except Exception as err:  # rosbags raises several types for malformed CDR; all mean bad input
        raise PoseDecodeError(f"CDR frame does not parse as {NAMED_POSE_ARRAY}: {err!r}") from None
    world = labelled_frame(msg.header.frame_id, default_frame)
    names = tuple(str(p.name) for p in msg.poses)
    if "" in names or len(set(names)) != len(names):
        raise PoseDecodeError(f"NamedPoseArray names must be non-empty and distinct: {list(names)}")
    n = len(names)
    return MocapFrame(
        number=number,
        capture_time_ns=int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec),
        frame=world,
        names=names,
        positions_m=np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in msg.poses]).reshape(
            n, 3
        ),
        q_wxyz=np.array(
            [
                [p.pose.orientation.w, p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z]
                for p in msg.poses
            ]
        ).reshape(n, 4),
        valid=np.ones(n, dtype=np.bool_),
        quality=np.full(n, 255, dtype=np.uint8),
    )
