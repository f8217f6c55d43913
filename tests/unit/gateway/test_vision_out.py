"""The mocap's pose to the autopilot as external vision (ODOMETRY): fields, pacing, rate."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from gateway.config import shipped_vehicle
from gateway.control.tuning import default_tuning
from gateway.core import GatewayCore, GatewaySettings
from gateway.fleet import GatewayFleet
from gateway.frame_wire import WireFrame
from gateway.ingest import Measurement
from gateway.mavlink_session import VISION_ALONE_AFTER_S, MavlinkSession


def _frames(data: list[bytes]) -> list[list[str]]:
    """The message names in each datagram."""
    decoder = mav.MAVLink(None)
    return [[m.get_type() for m in decoder.parse_buffer(d) or []] for d in data]


def test_odometry_carries_the_pose_in_the_frames_ekf2_fuses_stamped_with_the_capture_time() -> None:
    session = MavlinkSession(1, 10.0)
    session.send_vision(np.array([1.0, -2.0, -0.5]), np.array([0.5, 0.5, 0.5, 0.5]), 12.345, mav.MAV_FRAME_LOCAL_FRD)
    (odometry,) = [m for m in mav.MAVLink(None).parse_buffer(b"".join(session.datagrams_to_send(12.4))) or []
                   if m.get_type() == "ODOMETRY"]  # fmt: skip
    assert (odometry.frame_id, odometry.child_frame_id) == (mav.MAV_FRAME_LOCAL_FRD, mav.MAV_FRAME_BODY_FRD)
    assert odometry.estimator_type == mav.MAV_ESTIMATOR_TYPE_VISION  # EKF2 fuses 0-3, never MOCAP (6)
    assert odometry.time_usec == 2_345_000  # capture time on the session's clock (since its boot_s)
    assert (odometry.x, odometry.y, odometry.z) == (1.0, -2.0, -0.5)
    assert list(odometry.q) == [0.5, 0.5, 0.5, 0.5]
    assert all(math.isnan(v) for v in (odometry.vx, odometry.rollspeed, odometry.pose_covariance[0]))


def test_only_the_newest_vision_waits_and_on_a_paced_uplink_it_rides_with_a_setpoint() -> None:
    session = MavlinkSession(1, 0.0, uplink_rate_hz=16.0)
    session.datagrams_to_send(0.0)  # the first heartbeat and timesync leave
    session.datagrams_to_send(0.1)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    for k in range(3):
        session.send_vision(np.array([float(k), 0.0, 0.0]), q, 0.2 + 0.01 * k)
    assert session.counters["vision_replaced"] == 2
    session.send_rates((0.0, 0.0, 0.0), 0.5, 0.3)
    out = session.datagrams_to_send(0.3)
    assert _frames(out) == [["SET_ATTITUDE_TARGET", "ODOMETRY"]]  # one datagram: one radio slot
    (odometry,) = [m for m in mav.MAVLink(None).parse_buffer(out[0]) or [] if m.get_type() == "ODOMETRY"]
    assert odometry.x == 2.0
    # Without a setpoint for two periods, what waits shares a free slot: the command, then vision.
    session.send_vision(np.array([3.0, 0.0, 0.0]), q, 0.35)
    session.arm(0.35)
    assert session.datagrams_to_send(0.4) == [], "setpoints may still stream: it waits for the next one"
    assert _frames(session.datagrams_to_send(0.43)) == [["COMMAND_LONG", "ODOMETRY"]]
    assert session.datagrams_to_send(0.47) == []


def test_on_an_unpaced_uplink_vision_still_rides_with_setpoints_and_goes_alone_only_without_them() -> None:
    """A radio the gateway was not told about (the fault matrix turns one to 16 Hz mid-flight)
    spends a slot per datagram: vision in datagrams of its own would take the setpoints' slots."""
    session = MavlinkSession(1, 0.0)
    session.datagrams_to_send(0.0)  # the first heartbeat and timesync leave
    q = np.array([1.0, 0.0, 0.0, 0.0])
    session.send_rates((0.0, 0.0, 0.0), 0.5, 0.3)
    session.datagrams_to_send(0.3)
    session.send_vision(np.array([1.0, 0.0, 0.0]), q, 0.31)
    assert session.datagrams_to_send(0.32) == [], "it waits for the next setpoint"
    session.send_rates((0.0, 0.0, 0.0), 0.5, 0.36)
    assert _frames(session.datagrams_to_send(0.36)) == [["SET_ATTITUDE_TARGET", "ODOMETRY"]]
    session.send_vision(np.array([2.0, 0.0, 0.0]), q, 0.37)
    session.handle_timer(0.37)  # the heartbeat and timesync due leave alone, the vision still waits
    assert _frames(session.datagrams_to_send(0.37)) == [["HEARTBEAT"], ["TIMESYNC"]]
    assert session.get_timer() == pytest.approx(0.46)  # the setpoints stopped: it goes alone then
    assert session.datagrams_to_send(0.4) == []
    assert _frames(session.datagrams_to_send(0.46)) == [["ODOMETRY"]]


def test_vision_that_waits_for_a_setpoint_sends_nothing_now_and_sets_no_earlier_deadline() -> None:
    """A fleet names a vehicle for its vision only when the pose leaves now: while setpoints stream
    the pose waits, nothing is ready, and its deadline (VISION_ALONE_AFTER_S) is past the next tick."""
    session = MavlinkSession(1, 0.0)
    session.datagrams_to_send(0.0)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    session.send_rates((0.0, 0.0, 0.0), 0.5, 0.3)
    session.datagrams_to_send(0.3)
    before = session.get_timer()
    session.send_vision(np.array([1.0, 0.0, 0.0]), q, 0.31)
    assert session.vision_waits(0.31)
    assert session.datagrams_to_send(0.31) == []
    assert session.get_timer() == pytest.approx(min(before, 0.3 + VISION_ALONE_AFTER_S))
    assert not session.vision_waits(0.3 + VISION_ALONE_AFTER_S)  # the setpoints stopped: it goes alone
    assert not MavlinkSession(1, 0.0, uplink_rate_hz=16.0).vision_waits(0.0)  # a paced uplink's slots decide


@pytest.mark.parametrize(("hz", "expected"), [(30.0, 30), (50.0, 50), (0.0, 0)])
def test_a_200_hz_mocap_is_forwarded_at_the_configured_rate_of_capture_time(hz: float, expected: int) -> None:
    core = GatewayCore(GatewaySettings(shipped_vehicle("iris"), default_tuning(), vision_hz=hz), 0.0)
    for k in range(400):  # 2 s of poses at 200 Hz
        t = 0.005 * k
        core.estimator.update(Measurement(k, t, t + 0.002, np.array([0.0, 0.0, -1.0]), np.array([1.0, 0, 0, 0])))
        core.forward_vision()
    forwarded = core.session.counters["vision_queued"]
    assert abs(forwarded - 2 * expected) <= 1


def test_a_fleet_names_the_vehicles_whose_vision_is_due_so_the_daemon_sends_it_at_the_rate_set() -> None:
    settings = GatewaySettings(shipped_vehicle("iris"), default_tuning(), vision_hz=30.0)
    fleet = GatewayFleet([settings, settings], 0.0)
    named: list[int] = []  # vehicles named because a vision pose was queued on this frame
    for k in range(200):  # 1 s of frames at 200 Hz: the vehicles stay disconnected, so nothing ticks
        t = 0.005 * k
        positions, q = np.array([[0.0, 0, 1], [1.0, 0, 1]]), np.array([[1.0, 0, 0, 0]] * 2)
        valid, quality = np.ones(2, dtype=bool), np.full(2, 255, dtype=np.uint8)
        frame = WireFrame(k, round(t * 1e9), 1, False, ("a", "b"), positions, q, valid, quality)
        before = [core.session.counters["vision_queued"] for core in fleet.cores]
        sent = fleet.receive_frame(frame, np.array([0, 1]), np.array([0, 1]), t + 0.002)
        queued = [i for i, core in enumerate(fleet.cores) if core.session.counters["vision_queued"] > before[i]]
        assert set(queued) <= set(sent)  # a vehicle with vision to send is named, ticking or not
        named += queued
    assert 29 <= named.count(0) <= 31 and 29 <= named.count(1) <= 31


def test_on_a_paced_uplink_every_frame_rides_in_a_setpoint_s_datagram() -> None:
    """One datagram per slot: a heartbeat, a command or a TIMESYNC due while setpoints stream goes in
    the next setpoint's datagram instead of a slot of its own (which would cost that setpoint)."""
    session = MavlinkSession(1, 0.0, uplink_rate_hz=16.0)
    session.handle_timer(0.0)
    assert _frames(session.datagrams_to_send(0.0)) == [["HEARTBEAT", "TIMESYNC"]]  # no setpoints yet: one free slot
    sent: list[list[str]] = []
    t = 0.0
    while t < 3.0:
        t = round(t + 0.0625, 6)
        if t >= session.get_timer():
            session.handle_timer(t)
        if abs(t - 1.5) < 1e-9:
            session.arm(t)
        session.send_rates((0.0, 0.0, 0.0), 0.5, t)
        out = session.datagrams_to_send(t)
        assert len(out) == 1, out  # one datagram a tick: the radio's one slot
        sent += _frames(out)
    assert all(frames[-1] == "SET_ATTITUDE_TARGET" for frames in sent)
    riders = [name for frames in sent for name in frames[:-1]]
    assert riders.count("HEARTBEAT") == 3 and "COMMAND_LONG" in riders, riders
    assert session.counters["frames_with_setpoint"] == len(riders)
    assert session.counters["setpoints_displaced"] == 0
