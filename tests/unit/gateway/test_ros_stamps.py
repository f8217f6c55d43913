"""ROS headers carry ROS time (the wall clock's epoch): the gateway moves them onto its own clock."""

from __future__ import annotations

import numpy as np

from gateway.estimator import EstimatorSettings
from gateway.fleet_poses import FleetPoses, PoseSettings
from gateway.frames import MocapAlignment
from gateway.ingest import IngestSettings, Measurement, PoseIngest
from gateway.pose_wire import PoseRejected
from mocap.frames import WorldFrame
from mocap.pose import PoseSample
from mocap.wire import CDR_ENCODING, encode_cdr, encode_native

EPOCH_NS = 1_734_480_000_000_000_000
"""ROS time minus the gateway's clock, as the daemon's RosClock would measure it."""


def _cdr(stamp_ns: int) -> bytes:
    return encode_cdr(
        PoseSample("b", 0, stamp_ns, np.array([1.0, 2.0, 3.0]), np.array([1.0, 0, 0, 0]), WorldFrame.Z_UP)
    )


def test_a_ros_stamped_pose_is_moved_onto_the_gateways_clock() -> None:
    ingest = PoseIngest(IngestSettings())
    ingest.fleet.ros_minus_monotonic_ns = EPOCH_NS
    now = 100.0
    result = ingest.receive(_cdr(EPOCH_NS + 99_990_000_000), CDR_ENCODING, now)  # captured 10 ms ago
    assert isinstance(result, Measurement)
    assert abs(result.capture_s - 99.99) < 1e-6


def test_without_the_offset_a_ros_stamp_is_a_far_future_capture_and_refused_by_name() -> None:
    ingest = PoseIngest(IngestSettings())
    result = ingest.receive(_cdr(EPOCH_NS + 99_990_000_000), CDR_ENCODING, 100.0)
    assert isinstance(result, PoseRejected) and result.reason == "future"


def test_native_poses_are_never_moved() -> None:
    ingest = PoseIngest(IngestSettings())
    ingest.fleet.ros_minus_monotonic_ns = EPOCH_NS
    native = encode_native(PoseSample("b", 1, 99_990_000_000, np.zeros(3), np.array([1.0, 0, 0, 0]), WorldFrame.Z_UP))
    result = ingest.receive(native, "application/octet-stream;mpc-hil-gateway/pose-v1", 100.0)
    assert isinstance(result, Measurement) and abs(result.capture_s - 99.99) < 1e-6


def test_the_monotonic_setting_leaves_ros_stamps_alone() -> None:

    poses = FleetPoses([PoseSettings(IngestSettings(ros_time_stamps=False), MocapAlignment(), EstimatorSettings())])
    poses.set_ros_clock(EPOCH_NS)
    result = poses.ingest[0].receive(_cdr(99_990_000_000), CDR_ENCODING, 100.0)
    assert isinstance(result, Measurement)
