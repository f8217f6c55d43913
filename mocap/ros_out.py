"""What ROS 2 tools see of the mocap: axes, stamps, frame_id, and rmw_zenoh's discovery. Pure.

The ROS forms of docs/wire.md (PoseStamped per body, NamedPoseArray per frame) are for ROS
consumers, who expect ROS conventions, not the mocap's:

  * **Axes** (``[publish] ros_axes``): ``enu`` (the default; REP 103, world east-north-up and body
    forward-left-up, from the NED/FRD the gateway and PX4 use by MAVROS's conversion), ``ned``
    (NED/FRD), or ``source`` (the mocap system's own axes, the old behaviour).
  * **Stamps** (``ros_stamps``): ``ros_time`` (the default) puts the capture time on ROS time, the
    system clock's epoch, as every ROS node stamps; ``monotonic`` keeps the mocap host's
    monotonic clock (what this project's processes share on one host). The offset between the two
    clocks is the caller's to measure (an adapter reads clocks; this module does not).
  * **frame_id** (``ros_frame_id``, default ``world``).
  * **Discovery** (rmw_zenoh forms): rmw_zenoh builds the ROS graph (``ros2 topic list``, ``ros2
    node list``) from liveliness tokens, one per node and one per publisher, and gives each sample
    an attachment (sequence number, source timestamp, publisher GID). Layouts from rmw_zenoh's
    ``liveliness_utils.cpp`` (rolling at bfc065f, 2024-10-16, the line its Jazzy 0.2 releases
    branched from) and ``attachment_helpers.cpp`` (zenoh-cpp 1.x form: i64, i64, 16 bytes through
    zenoh::ext::Serializer, which writes fixed-size integers and arrays as raw little-endian bytes).
"""

from __future__ import annotations

import dataclasses
import hashlib
import struct
from dataclasses import dataclass

import numpy as np

from mhg_geometry.frames import ENU, frame_from_ned
from mocap.frame import MocapFrame
from mocap.frames import WorldFrame, pose_to_ned

ROS_AXES = ("enu", "ned", "source")
ROS_STAMPS = ("ros_time", "monotonic")
ADMIN_SPACE = "@ros2_lv"
SENSOR_QOS = "2:2:,5:,:,:,,"
"""The publishers' QoS in rmw_zenoh's token form: BEST_EFFORT (2), VOLATILE (2), KEEP_LAST with
depth 5 (ROS's sensor-data profile); deadline, lifespan and liveliness at rmw_zenoh's defaults,
which its encoding leaves empty."""


def mangle(name: str) -> str:
    """rmw_zenoh's name mangling for token components: every '/' becomes '%'."""
    return name.replace("/", "%")


@dataclass(frozen=True, slots=True)
class RosEntity:
    """One node's identity in rmw_zenoh's graph: the session's zid, the node's id, its name."""

    domain_id: int
    zid: str
    node_id: int
    node_name: str
    namespace: str = "/"
    enclave: str = "/"

    def _prefix(self, entity_id: int, kind: str) -> str:
        return (
            f"{ADMIN_SPACE}/{self.domain_id}/{self.zid}/{self.node_id}/{entity_id}/{kind}/"
            f"{mangle(self.enclave)}/{mangle(self.namespace)}/{mangle(self.node_name)}"
        )

    def node_token(self) -> str:
        """The node's liveliness token key (entity NN, whose id is the node's own)."""
        return self._prefix(self.node_id, "NN")

    def publisher_token(self, entity_id: int, topic: str, dds_type: str, type_hash: str) -> str:
        """A publisher's liveliness token key (entity MP) for ``topic`` ('/a/b') of ``dds_type``."""
        return f"{self._prefix(entity_id, 'MP')}/{mangle(topic)}/{dds_type}/{type_hash}/{SENSOR_QOS}"


def publisher_gid(token: str) -> bytes:
    """A publisher's 16-byte GID, derived from its token as rmw_zenoh derives its own (there from
    XXH3-128; any stable 16 bytes identify a publisher to subscribers)."""
    return hashlib.blake2b(token.encode(), digest_size=16).digest()


def attachment(sequence_number: int, source_timestamp_ns: int, gid: bytes) -> bytes:
    """rmw_zenoh's per-sample attachment: sequence number and source timestamp as i64 LE, the GID."""
    if len(gid) != 16:
        raise ValueError(f"a GID is 16 bytes, got {len(gid)}")
    return struct.pack("<qq", sequence_number, source_timestamp_ns) + gid


def ros_axes_frame(frame: MocapFrame, axes: str) -> MocapFrame:
    """``frame`` with its poses in the ROS output's axes (``ROS_AXES``)."""
    if axes == "source":
        return frame
    position, q = pose_to_ned(frame.positions_m, frame.q_wxyz, frame.frame)
    target = WorldFrame.ENU if axes == "enu" else WorldFrame.NED
    if target is WorldFrame.ENU:
        position, q = frame_from_ned(position, q, ENU)
    return dataclasses.replace(
        frame, positions_m=np.asarray(position, dtype=np.float64), q_wxyz=np.asarray(q, dtype=np.float64), frame=target
    )


def ros_stamp_ns(capture_time_ns: int, stamps: str, ros_minus_monotonic_ns: int) -> int:
    """The header stamp for a capture: on ROS time (epoch) or the capture clock as it is."""
    return capture_time_ns + ros_minus_monotonic_ns if stamps == "ros_time" else capture_time_ns
