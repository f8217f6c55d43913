"""The frame fan-out and the fleet's pose pass: one decode per frame, each vehicle its own body's
row, gated and filtered as its single poses would be, every miss counted where its metrics show it."""

from __future__ import annotations

import logging
from collections import Counter

import numpy as np
import pytest

from gateway.estimator import EstimatorSettings
from gateway.fleet_poses import FleetPoses, PoseSettings
from gateway.frame_fanout import FrameFanout
from gateway.frame_wire import FRAME_ENCODING, WireFrame, decode_frame
from gateway.frames import MocapAlignment
from gateway.ingest import IngestSettings, Measurement
from gateway.pose_wire import WirePose
from mocap.frame import MocapFrame
from mocap.frame_wire import NAMED_POSE_ARRAY_ENCODING, encode_frame, encode_named_pose_array
from mocap.frames import WorldFrame


def _frame(names: tuple[str, ...], t_ns: int = 10_000_000_000, valid: tuple[bool, ...] | None = None) -> MocapFrame:
    n = len(names)
    return MocapFrame(
        number=5,
        capture_time_ns=t_ns,
        frame=WorldFrame.Z_UP,
        names=names,
        positions_m=np.arange(3 * n, dtype=np.float64).reshape(n, 3),
        q_wxyz=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
        valid=np.array(valid if valid is not None else [True] * n),
        quality=np.full(n, 255, dtype=np.uint8),
    )


class _Fleet:
    """Bodies flown by vehicles 0.., what the fan-out delivered (per vehicle: row, superseded) and counted."""

    def __init__(self, bodies: tuple[str, ...], default_frame_id: int = 1) -> None:
        self.rows: dict[int, list[tuple[WirePose, int]]] = {i: [] for i in range(len(bodies))}
        self.counters: list[Counter[str]] = [Counter() for _ in bodies]
        self.fanout = FrameFanout(bodies, self.counters, self.deliver, default_frame_id)

    def deliver(self, frame: WireFrame, vehicles: np.ndarray, body_rows: np.ndarray, superseded: int) -> None:
        for i, row in zip(vehicles.tolist(), body_rows.tolist(), strict=True):
            self.rows[i].append((frame.pose(row), superseded))


def test_each_vehicle_gets_its_own_bodys_row_and_a_missing_body_is_counted() -> None:
    fleet = _Fleet(("cf1", "cf2", "cf9"))
    fleet.fanout.receive(encode_frame(_frame(("cf2", "cf1", "cf3"))), FRAME_ENCODING, superseded=2)
    a, b, c = fleet.rows[0], fleet.rows[1], fleet.rows[2]
    assert [row.position_m.tolist() for row, _ in a] == [[3.0, 4.0, 5.0]]
    assert [row.position_m.tolist() for row, _ in b] == [[0.0, 1.0, 2.0]]
    assert a[0][1] == 2 and a[0][0].seq == 5
    assert c == [] and fleet.counters[2] == Counter(absent_from_frame=1)
    fleet.fanout.receive(encode_frame(_frame(("cf9", "cf1"))), FRAME_ENCODING)  # other bodies: looked up again
    assert [row.position_m.tolist() for row, _ in fleet.rows[2]] == [[0.0, 1.0, 2.0]]
    assert fleet.counters[1] == Counter(absent_from_frame=1) and len(fleet.rows[0]) == 2


def test_a_malformed_frame_is_counted_for_every_vehicle_and_logged_with_its_reason(
    caplog: pytest.LogCaptureFixture,
) -> None:
    fleet = _Fleet(("cf1", "cf2"))
    with caplog.at_level(logging.WARNING, logger="gateway.frames"):
        truncated = encode_frame(_frame(("cf1",)))[:30]
        fleet.fanout.receive(truncated, FRAME_ENCODING)
        fleet.fanout.receive(truncated, FRAME_ENCODING)
    assert fleet.counters[0]["frame_malformed"] == fleet.counters[1]["frame_malformed"] == 2
    assert fleet.fanout.malformed == 2
    assert fleet.rows == {0: [], 1: []}
    assert len(caplog.records) == 1 and "frame of 1 bodies is 30 bytes" in caplog.records[0].getMessage()


def test_named_pose_array_frames_are_numbered_by_the_receiver() -> None:
    fleet = _Fleet(("cf1",), default_frame_id=1)
    for _ in range(3):
        fleet.fanout.receive(encode_named_pose_array(_frame(("cf1",)), frame_id="world"), NAMED_POSE_ARRAY_ENCODING)
    assert [row.seq for row, _ in fleet.rows[0]] == [1, 2, 3]
    assert all(row.frame_id == 1 for row, _ in fleet.rows[0])  # "world" is not a known label: the configured frame


def _poses(count: int) -> FleetPoses:
    """``count`` vehicles with default gates and filters, vehicle i's origin 2 i m east."""
    return FleetPoses(
        [
            PoseSettings(IngestSettings(), MocapAlignment(0.0, np.array([0.0, 2.0 * i, 0.0])), EstimatorSettings())
            for i in range(count)
        ]
    )


def test_a_row_of_a_frame_passes_the_same_gate_as_a_single_pose() -> None:
    poses = _poses(1)
    fanout = FrameFanout(["cf1"], [poses.ingest[0].counters], lambda f, v, r, _s: poses.receive_frame(f, v, r, 10.002))
    fanout.receive(encode_frame(_frame(("cf1",))), FRAME_ENCODING)
    fanout.receive(encode_frame(_frame(("cf1",), valid=(False,), t_ns=10_001_000_000)), FRAME_ENCODING)
    fanout.receive(encode_frame(_frame(("cf1",), t_ns=9_000_000_000)), FRAME_ENCODING)
    estimate = poses.estimator[0].predict(10.0)
    assert estimate is not None
    np.testing.assert_allclose(estimate.position_ned_m, [0.0, -1.0, -2.0])  # z_up -> NED
    assert poses.ingest[0].counters == Counter(accepted=1, untracked=1, reordered=1)
    assert poses.estimator[0].counters == Counter(initialised=1)


def test_a_frame_filters_every_vehicle_as_its_own_poses_would() -> None:
    """One pass over a frame of three bodies equals three single-pose paths, origins and rejections included."""
    fleet, alone = _poses(3), _poses(3)
    rng = np.random.default_rng(4)
    for k in range(60):
        t_ns = 10_000_000_000 + k * 5_000_000
        frame = _frame(("cf1", "cf2", "cf3"), t_ns=t_ns, valid=(True, k % 7 != 3, True))
        positions = frame.positions_m + rng.normal(0.0, 0.001, (3, 3)) + 0.01 * k
        frame = MocapFrame(
            frame.number, t_ns, frame.frame, frame.names, positions, frame.q_wxyz, frame.valid, frame.quality
        )
        now = t_ns * 1e-9 + 0.002
        wire = decode_frame(encode_frame(frame), FRAME_ENCODING)
        fleet.receive_frame(wire, np.arange(3), np.array([2, 0, 1]), now)  # vehicle 0 flies cf3, ...
        for vehicle, row in enumerate((2, 0, 1)):
            result = alone.ingest[vehicle].receive_wire(wire.pose(row), now)
            if isinstance(result, Measurement):
                alone.estimator[vehicle].update(result)
    for vehicle in range(3):
        a, b = fleet.estimator[vehicle].predict(10.4), alone.estimator[vehicle].predict(10.4)
        assert a is not None and b is not None
        np.testing.assert_array_equal(a.position_ned_m, b.position_ned_m)
        np.testing.assert_array_equal(a.velocity_ned_m_s, b.velocity_ned_m_s)
        assert fleet.ingest[vehicle].counters == alone.ingest[vehicle].counters
        assert fleet.estimator[vehicle].counters == alone.estimator[vehicle].counters
    assert fleet.ingest[2].counters["untracked"] == 9  # vehicle 2 flies cf2, flagged untracked in 9 of 60 frames
    measured = fleet.estimator[0].last_measured_ned_m
    assert measured is not None and measured[1] == pytest.approx(-(7.0 + 0.59), abs=0.01)  # cf3: y 7 m left


def test_vehicles_with_other_ingest_settings_are_gated_apart() -> None:
    poses = FleetPoses(
        [
            PoseSettings(IngestSettings(stale_after_s=0.05), MocapAlignment(), EstimatorSettings()),
            PoseSettings(IngestSettings(stale_after_s=0.5), MocapAlignment(), EstimatorSettings()),
        ]
    )
    wire = decode_frame(encode_frame(_frame(("cf1", "cf2"))), FRAME_ENCODING)
    poses.receive_frame(wire, np.array([0, 1]), np.array([0, 1]), 10.1)  # 100 ms old
    assert poses.ingest[0].counters == Counter(stale=1)
    assert poses.ingest[1].counters == Counter(accepted=1) and poses.estimator[1].initialised
