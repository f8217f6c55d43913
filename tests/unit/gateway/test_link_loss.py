"""The session tells a link that loses frames from one that loses none (``MavlinkSession.lossy``),
from the autopilot's sequence numbers and from TIMESYNC requests left unanswered."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mav

from gateway.mavlink_session import LOSS_MEMORY_S, TIMESYNC_LOST_AFTER_S, MavlinkSession


def _packed(codec: mav.MAVLink, message: mav.MAVLink_message) -> bytes:
    """One frame, numbered as a sender numbers them (pymavlink's pack leaves the count to send)."""
    data = bytes(message.pack(codec))
    codec.seq = (codec.seq + 1) % 256
    return data


def _heartbeat(codec: mav.MAVLink) -> bytes:
    return _packed(
        codec,
        codec.heartbeat_encode(
            mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3 << 16, 3
        ),
    )


def test_only_a_gap_in_the_autopilots_sequence_is_a_loss() -> None:
    session = MavlinkSession(1, 0.0)
    autopilot = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    camera = mav.MAVLink(None, srcSystem=1, srcComponent=100)  # its own sequence
    frames = [_heartbeat(autopilot) for _ in range(300)]  # the sequence wraps at 256
    for k, frame in enumerate(frames[:280]):
        session.receive_datagram(frame, 0.01 * k)
        session.receive_datagram(_heartbeat(camera), 0.01 * k)
        if k % 3 == 0:
            session.receive_datagram(_heartbeat(camera), 0.01 * k)  # the camera's frames skip nothing either
    session.receive_datagram(frames[279], 2.8)  # a duplicate
    session.receive_datagram(frames[270], 2.8)  # a late one, reordered
    assert not session.lossy(2.8) and session.counters["downlink_frames_missed"] == 0
    session.receive_datagram(frames[283], 2.9)  # 280, 281 and 282 lost
    assert session.lossy(2.9) and session.counters["downlink_frames_missed"] == 3
    session.receive_datagram(frames[284], 3.0)
    assert session.lossy(2.9 + LOSS_MEMORY_S - 0.01) and not session.lossy(2.9 + LOSS_MEMORY_S)


def _requests(data: list[bytes]) -> list[int]:
    decoder = mav.MAVLink(None)
    return [m.ts1 for d in data for m in decoder.parse_buffer(d) or [] if m.get_type() == "TIMESYNC" and m.tc1 == 0]


def test_a_timesync_request_left_unanswered_is_a_loss_once_the_vehicle_listens() -> None:
    """Uplink loss alone leaves the vehicle's sequence whole: an unanswered TIMESYNC shows it.
    Requests sent before the vehicle connected count for nothing."""
    session = MavlinkSession(1, 0.0)
    autopilot = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    session.handle_timer(0.0)
    assert _requests(session.datagrams_to_send(0.0))  # asked before anyone listens
    session.receive_datagram(_heartbeat(autopilot), 0.5)
    assert session.connected
    answered_until = 2.0
    unanswered: list[float] = []
    t = 0.5
    while t < 8.0:
        session.handle_timer(t)
        for ts1 in _requests(session.datagrams_to_send(t)):
            if t < answered_until:
                session.receive_datagram(_packed(autopilot, autopilot.timesync_encode(7, ts1)), t + 0.02)
            else:
                unanswered.append(t)
        if not unanswered or t < unanswered[0] + TIMESYNC_LOST_AFTER_S:
            assert not session.lossy(t), t
        session.receive_datagram(_heartbeat(autopilot), t)
        t = round(t + 0.05, 2)
    assert unanswered and session.lossy(t) and session.counters["timesync_unanswered"] >= 1
    assert session.counters["downlink_frames_missed"] == 0
