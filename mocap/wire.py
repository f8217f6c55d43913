"""The wire forms of ``mocap/<body>/pose`` and of ``sim/truth`` (docs/wire.md).

Three pose forms, all decodable by the gateway:
  * native: 72 bytes little-endian, version byte first (``NATIVE_ENCODING``);
  * JSON: one object, for people and scripts (``JSON_ENCODING``);
  * ROS 2 geometry_msgs/msg/PoseStamped in CDR, through rosbags' typestore, on the key names of
    zenoh-bridge-ros2dds and rmw_zenoh (``CDR_ENCODING``).
Every decoder either returns a value or raises PoseDecodeError: no other exception escapes.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.typesys import Stores, get_typestore

from mhg_geometry.rotations import FloatArray
from mocap.errors import PoseDecodeError
from mocap.frames import WorldFrame
from mocap.pose import PoseSample

NATIVE_VERSION = 1
NATIVE_FORMAT = struct.Struct("<BBBBIq3d4d")
"""version u8, flags u8, frame u8, quality u8, seq u32, capture_time_ns i64, position 3 f64, q 4 f64."""
NATIVE_SIZE = NATIVE_FORMAT.size
FLAG_VALID = 0x01
FLAG_HOST_STAMPED = 0x02
_KNOWN_FLAGS = FLAG_VALID | FLAG_HOST_STAMPED

NATIVE_ENCODING = "application/octet-stream;mpc-hil-gateway/pose-v1"
JSON_ENCODING = "application/json;mpc-hil-gateway/pose-v1"
CDR_ENCODING = "application/cdr;geometry_msgs/msg/PoseStamped"

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_STAMPED_DDS_TYPE = "geometry_msgs::msg::dds_::PoseStamped_"
_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
POSE_STAMPED_HASH = _TYPESTORE.hash_rihs01(POSE_STAMPED)
"""RIHS01 type hash rmw_zenoh puts in the key (ROS 2 Jazzy definitions)."""


def pose_key(body: str) -> str:
    """The native key of a body's poses."""
    return f"mocap/{body}/pose"


def ros2dds_key(topic: str) -> str:
    """zenoh-bridge-ros2dds maps ROS topic '/a/b' to key 'a/b'."""
    return topic.strip("/")


def rmw_zenoh_key(
    topic: str, domain_id: int = 0, type_hash: str = POSE_STAMPED_HASH, dds_type: str = POSE_STAMPED_DDS_TYPE
) -> str:
    """rmw_zenoh's key for a topic (PoseStamped unless told): '<domain>/<topic>/<dds type>/<type hash>'."""
    return f"{domain_id}/{topic.strip('/')}/{dds_type}/{type_hash}"


def rmw_zenoh_key_any_hash(topic: str, domain_id: int = 0) -> str:
    """A key expression matching the topic for any type hash (other ROS 2 distributions)."""
    return rmw_zenoh_key(topic, domain_id, "*")


# -- native ---------------------------------------------------------------------------------


def encode_native(sample: PoseSample) -> bytes:
    """The 72-byte native form."""
    flags = (FLAG_VALID if sample.valid else 0) | (FLAG_HOST_STAMPED if sample.host_stamped else 0)
    return NATIVE_FORMAT.pack(
        NATIVE_VERSION,
        flags,
        int(sample.frame),
        sample.quality,
        sample.seq,
        sample.capture_time_ns,
        *(float(v) for v in sample.position_m),
        *(float(v) for v in sample.q_wxyz),
    )


def decode_native(body: str, data: bytes) -> PoseSample:
    """Parse the native form; raises PoseDecodeError naming what is wrong."""
    if len(data) != NATIVE_SIZE:
        raise PoseDecodeError(f"native pose for {body!r} is {len(data)} bytes, expected {NATIVE_SIZE}")
    version, flags, frame, quality, seq, t_ns, *values = NATIVE_FORMAT.unpack(data)
    if version != NATIVE_VERSION:
        raise PoseDecodeError(f"native pose for {body!r} has version {version}, this decoder reads {NATIVE_VERSION}")
    if flags & ~_KNOWN_FLAGS:
        raise PoseDecodeError(f"native pose for {body!r} sets reserved flag bits 0x{flags & ~_KNOWN_FLAGS:02x}")
    try:
        world = WorldFrame(frame)
    except ValueError:
        raise PoseDecodeError(f"native pose for {body!r} has unknown frame id {frame}") from None
    return PoseSample(
        body=body,
        seq=seq,
        capture_time_ns=t_ns,
        position_m=np.array(values[:3]),
        q_wxyz=np.array(values[3:]),
        frame=world,
        valid=bool(flags & FLAG_VALID),
        host_stamped=bool(flags & FLAG_HOST_STAMPED),
        quality=quality,
    )


# -- JSON -----------------------------------------------------------------------------------


def encode_json(sample: PoseSample) -> bytes:
    """The JSON form (floats written so they read back exactly)."""
    return json.dumps(
        {
            "v": NATIVE_VERSION,
            "seq": sample.seq,
            "t_ns": sample.capture_time_ns,
            "frame": sample.frame.label,
            "valid": sample.valid,
            "host_stamped": sample.host_stamped,
            "quality": sample.quality,
            "p": [float(v) for v in sample.position_m],
            "q": [float(v) for v in sample.q_wxyz],
        },
        separators=(",", ":"),
    ).encode()


def _field(doc: dict[str, Any], name: str, kind: type | tuple[type, ...], body: str) -> Any:
    if name not in doc:
        raise PoseDecodeError(f"JSON pose for {body!r} lacks {name!r}")
    value = doc[name]
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise PoseDecodeError(f"JSON pose for {body!r}: {name!r} must be {kind}, got {value!r}")
    return value


def _numbers(doc: dict[str, Any], name: str, count: int, body: str) -> FloatArray:
    values = _field(doc, name, list, body)
    if len(values) != count or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        raise PoseDecodeError(f"JSON pose for {body!r}: {name!r} must be {count} numbers, got {values!r}")
    return np.array(values, dtype=np.float64)


def decode_json(body: str, data: bytes) -> PoseSample:
    """Parse the JSON form; raises PoseDecodeError naming what is wrong."""
    try:
        doc = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:  # deep nesting: RecursionError
        raise PoseDecodeError(f"JSON pose for {body!r} is not JSON: {type(err).__name__}: {err}") from None
    if not isinstance(doc, dict):
        raise PoseDecodeError(f"JSON pose for {body!r} must be an object")
    if _field(doc, "v", int, body) != NATIVE_VERSION:
        raise PoseDecodeError(f"JSON pose for {body!r} has version {doc['v']}, this decoder reads {NATIVE_VERSION}")
    try:
        frame = WorldFrame.from_label(_field(doc, "frame", str, body))
    except ValueError as err:
        raise PoseDecodeError(f"JSON pose for {body!r}: {err}") from None
    quality = _field(doc, "quality", int, body) if "quality" in doc else 255
    if not 0 <= quality <= 255:
        raise PoseDecodeError(f"JSON pose for {body!r}: quality must be 0..255, got {quality}")
    seq = _field(doc, "seq", int, body)
    if not 0 <= seq < 2**32:
        raise PoseDecodeError(f"JSON pose for {body!r}: seq must be 0..2^32-1, got {seq}")
    return PoseSample(
        body=body,
        seq=seq,
        capture_time_ns=_field(doc, "t_ns", int, body),
        position_m=_numbers(doc, "p", 3, body),
        q_wxyz=_numbers(doc, "q", 4, body),
        frame=frame,
        valid=_field(doc, "valid", bool, body) if "valid" in doc else True,
        host_stamped=_field(doc, "host_stamped", bool, body) if "host_stamped" in doc else False,
        quality=quality,
    )


# -- ROS 2 CDR ------------------------------------------------------------------------------


def ros_time(capture_time_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a ROS header stamp; ValueError outside ROS Time's int32 seconds (before
    1901 or after 2038 on a Unix clock), instead of a struct error from the serialiser."""
    sec, nanosec = divmod(capture_time_ns, 1_000_000_000)
    if not -(2**31) <= sec < 2**31:
        raise ValueError(f"capture time {capture_time_ns} ns is outside ROS Time's int32 seconds")
    return sec, nanosec


def labelled_frame(frame_id: str, default: WorldFrame) -> WorldFrame:
    """The frame a ROS header's frame_id names when it is a known label, else ``default`` (a ROS
    driver's ``world``, say)."""
    try:
        return WorldFrame.from_label(frame_id)
    except ValueError:
        return default


def encode_cdr(sample: PoseSample, frame_id: str | None = None) -> bytes:
    """PoseStamped in CDR (with its 4-byte encapsulation header), as rosbags serialises it.

    header.stamp carries the capture time; frame_id defaults to the frame's label. PoseStamped
    has no sequence, validity or quality: only valid samples should be sent in this form. A
    capture time outside ROS Time's int32 seconds (before 1901 or after 2038 on a Unix clock)
    raises ValueError instead of a struct error from the serialiser.
    """
    t = _TYPESTORE.types
    sec, nanosec = ros_time(sample.capture_time_ns)
    msg = t[POSE_STAMPED](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
            frame_id=sample.frame.label if frame_id is None else frame_id,
        ),
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](*(float(v) for v in sample.position_m)),
            orientation=t["geometry_msgs/msg/Quaternion"](
                x=float(sample.q_wxyz[1]),
                y=float(sample.q_wxyz[2]),
                z=float(sample.q_wxyz[3]),
                w=float(sample.q_wxyz[0]),
            ),
        ),
    )
    return bytes(_TYPESTORE.serialize_cdr(msg, POSE_STAMPED))


def decode_cdr(body: str, data: bytes, seq: int, default_frame: WorldFrame) -> PoseSample:
    """Parse PoseStamped CDR. ``seq`` is the receiver's count (PoseStamped has none); the frame is
    the one named by frame_id when that is a known label, else ``default_frame``."""
    try:
        msg: Any = _TYPESTORE.deserialize_cdr(data, POSE_STAMPED)
    except Exception as err:  # rosbags raises several types for malformed CDR; all mean bad input
        raise PoseDecodeError(f"CDR pose for {body!r} does not parse as {POSE_STAMPED}: {err!r}") from None
    frame = labelled_frame(msg.header.frame_id, default_frame)
    p, q = msg.pose.position, msg.pose.orientation
    return PoseSample(
        body=body,
        seq=seq,
        capture_time_ns=int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec),
        position_m=np.array([p.x, p.y, p.z], dtype=np.float64),
        q_wxyz=np.array([q.w, q.x, q.y, q.z], dtype=np.float64),
        frame=frame,
    )


def decode_pose(
    body: str, data: bytes, encoding: str, seq: int = 0, default_frame: WorldFrame = WorldFrame.Z_UP
) -> PoseSample:
    """Decode by the Zenoh encoding string of the sample."""
    if encoding == NATIVE_ENCODING:
        return decode_native(body, data)
    if encoding == JSON_ENCODING or encoding.startswith("application/json"):
        return decode_json(body, data)
    if encoding.startswith("application/cdr"):
        return decode_cdr(body, data, seq, default_frame)
    raise PoseDecodeError(f"pose for {body!r} has encoding {encoding!r}; expected native, JSON or CDR")


# -- sim/truth ----------------------------------------------------------------------------

TRUTH_KEY = "sim/truth"
"""The key vehicle_sim publishes every vehicle's true state on, one message per tick."""
TRUTH_VERSION = 1
TRUTH_HEADER = struct.Struct("<BBHIq")
"""version u8, reserved u8, vehicle count u16, seq u32, sim_time_ns i64 (16 bytes)."""
TRUTH_RECORD = np.dtype([("name", "S20"), ("flags", "u1"), ("reserved", "u1", (3,)), ("state", "<f8", (18,))])
"""Per vehicle (168 bytes): name (UTF-8, NUL-padded), flags (bit 0 armed, bit 1 landed), reserved,
then position NED 3, velocity NED 3, q body->NED 4, body rates FRD 3, thrust, motor speeds 4 (f64)."""
MAX_TRUTH_VEHICLES = 4096
TRUTH_ENCODING = "application/octet-stream;mpc-hil-gateway/truth-frame-v1"


@dataclass(frozen=True, slots=True, eq=False)
class TruthSample:
    """The simulator's true state of one vehicle at sim_time_ns (NED, FRD, SI)."""

    seq: int
    sim_time_ns: int
    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    q_wxyz_frd_to_ned: FloatArray
    rates_frd_rad_s: FloatArray
    thrust_n: float
    motor_speeds_rad_s: FloatArray
    armed: bool
    landed: bool


@dataclass(frozen=True, slots=True, eq=False)
class TruthFrame:
    """Every vehicle's true state at one sim instant: row i of each array is ``names[i]``."""

    seq: int
    sim_time_ns: int
    names: tuple[str, ...]
    flags: NDArray[np.uint8]
    state: FloatArray
    """(n, 18): position 0:3, velocity 3:6, q 6:10, rates 10:13, thrust 13, motor speeds 14:18."""

    def row(self, name: str) -> int | None:
        """The row of vehicle ``name``, or None if the frame does not hold it."""
        try:
            return self.names.index(name)
        except ValueError:
            return None

    def sample(self, name: str) -> TruthSample | None:
        """One vehicle's state as a TruthSample, or None if the frame does not hold it."""
        i = self.row(name)
        if i is None:
            return None
        x, flags = self.state[i], int(self.flags[i])
        return TruthSample(
            self.seq, self.sim_time_ns, x[0:3], x[3:6], x[6:10], x[10:13], float(x[13]), x[14:18],
            bool(flags & 1), bool(flags & 2),
        )  # fmt: skip


def decode_truth_frame(data: bytes) -> TruthFrame:
    """Parse the sim/truth payload; raises PoseDecodeError naming what is wrong."""
    if len(data) < TRUTH_HEADER.size:
        raise PoseDecodeError(f"truth frame is {len(data)} bytes, shorter than its {TRUTH_HEADER.size}-byte header")
    version, _reserved, count, seq, t_ns = TRUTH_HEADER.unpack_from(data)
    if version != TRUTH_VERSION:
        raise PoseDecodeError(f"truth frame has version {version}, this decoder reads {TRUTH_VERSION}")
    expected = TRUTH_HEADER.size + count * TRUTH_RECORD.itemsize
    if len(data) != expected or count > MAX_TRUTH_VEHICLES:
        raise PoseDecodeError(f"truth frame of {count} vehicles is {len(data)} bytes, expected {expected}")
    records = np.frombuffer(data, dtype=TRUTH_RECORD, offset=TRUTH_HEADER.size)
    state = records["state"].astype(np.float64)
    finite = np.asarray(np.isfinite(state).all(axis=1))
    if not np.all(finite):
        bad = [records["name"][i].decode(errors="replace") for i in np.flatnonzero(~finite)]
        raise PoseDecodeError(f"truth frame holds non-finite numbers for {bad}")
    try:
        names = tuple(n.decode() for n in records["name"])
    except UnicodeDecodeError as err:
        raise PoseDecodeError(f"truth frame has a vehicle name that is not UTF-8: {err}") from None
    return TruthFrame(seq, t_ns, names, records["flags"].copy(), state)
