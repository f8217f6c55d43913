"""The frame fan-out: one decode per frame, each vehicle its own body's row, every miss counted where
the vehicle's metrics show it."""

from __future__ import annotations

import logging
from collections import Counter

import numpy as np
import pytest

from gateway.frame_fanout import FrameFanout, FrameSubscriber
from gateway.frame_wire import FRAME_ENCODING
from gateway.ingest import IngestSettings, Measurement, PoseIngest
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


class _Vehicle:
    def __init__(self) -> None:
        self.rows: list[tuple[WirePose, int]] = []
        self.counters: Counter[str] = Counter()

    def subscriber(self) -> FrameSubscriber:
        return FrameSubscriber(lambda row, superseded: self.rows.append((row, superseded)), self.counters)


def test_each_vehicle_gets_its_own_bodys_row_and_a_missing_body_is_counted() -> None:
    a, b, c = _Vehicle(), _Vehicle(), _Vehicle()
    fanout = FrameFanout({"cf1": a.subscriber(), "cf2": b.subscriber(), "cf9": c.subscriber()})
    fanout.receive(encode_frame(_frame(("cf2", "cf1", "cf3"))), FRAME_ENCODING, superseded=2)
    assert [row.position_m.tolist() for row, _ in a.rows] == [[3.0, 4.0, 5.0]]
    assert [row.position_m.tolist() for row, _ in b.rows] == [[0.0, 1.0, 2.0]]
    assert a.rows[0][1] == 2 and a.rows[0][0].seq == 5
    assert c.rows == [] and c.counters == Counter(absent_from_frame=1)


def test_a_malformed_frame_is_counted_for_every_vehicle_and_logged_with_its_reason(
    caplog: pytest.LogCaptureFixture,
) -> None:
    a, b = _Vehicle(), _Vehicle()
    fanout = FrameFanout({"cf1": a.subscriber(), "cf2": b.subscriber()})
    with caplog.at_level(logging.WARNING, logger="gateway.frames"):
        truncated = encode_frame(_frame(("cf1",)))[:30]
        fanout.receive(truncated, FRAME_ENCODING)
        fanout.receive(truncated, FRAME_ENCODING)
    assert a.counters["frame_malformed"] == b.counters["frame_malformed"] == 2 and fanout.malformed == 2
    assert a.rows == b.rows == []
    assert len(caplog.records) == 1 and "frame of 1 bodies is 30 bytes" in caplog.records[0].getMessage()


def test_named_pose_array_frames_are_numbered_by_the_receiver() -> None:
    a = _Vehicle()
    fanout = FrameFanout({"cf1": a.subscriber()}, default_frame_id=1)
    for _ in range(3):
        fanout.receive(encode_named_pose_array(_frame(("cf1",)), frame_id="world"), NAMED_POSE_ARRAY_ENCODING)
    assert [row.seq for row, _ in a.rows] == [1, 2, 3]
    assert all(row.frame_id == 1 for row, _ in a.rows)  # "world" is not a known label: the configured frame


def test_a_row_of_a_frame_passes_the_same_gate_as_a_single_pose() -> None:
    ingest = PoseIngest(IngestSettings())
    results = []
    fanout = FrameFanout(
        {"cf1": FrameSubscriber(lambda row, _s: results.append(ingest.receive_wire(row, 10.002)), ingest.counters)}
    )
    fanout.receive(encode_frame(_frame(("cf1",))), FRAME_ENCODING)
    fanout.receive(encode_frame(_frame(("cf1",), valid=(False,), t_ns=10_001_000_000)), FRAME_ENCODING)
    fanout.receive(encode_frame(_frame(("cf1",), t_ns=9_000_000_000)), FRAME_ENCODING)
    assert isinstance(results[0], Measurement)
    np.testing.assert_allclose(results[0].position_ned_m, [0.0, -1.0, -2.0])  # z_up -> NED
    assert ingest.counters == Counter(accepted=1, untracked=1, reordered=1)
