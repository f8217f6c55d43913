"""TIMESYNC: the session probes fast until it has measured the link, then settles to its slow cadence."""

from __future__ import annotations

import itertools

import pytest
from pymavlink.dialects.v20 import common as mav

from gateway.mavlink_session import RTT_WINDOW, TIMESYNC_PERIOD_S, TIMESYNC_PROBE_PERIOD_S, MavlinkSession


def _timesync_requests(data: list[bytes]) -> list[int]:
    decoder = mav.MAVLink(None)
    return [m.ts1 for d in data for m in decoder.parse_buffer(d) or [] if m.get_type() == "TIMESYNC" and m.tc1 == 0]


def _fly_link(session: MavlinkSession, until_s: float, lost: set[int], one_way_s: float) -> list[float]:
    """Run the session's timer every 10 ms; the vehicle answers each request but the ``lost`` ones
    (by request number) after 2 x ``one_way_s``. The times requests left."""
    vehicle = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    sent: list[float] = []
    replies: list[tuple[float, bytes]] = []
    for step in range(round(until_s / 0.01) + 1):
        now = step * 0.01
        for due, data in [r for r in replies if r[0] <= now + 1e-9]:
            replies.remove((due, data))
            session.receive_datagram(data, now)
        session.handle_timer(now)
        for ts1 in _timesync_requests(session.datagrams_to_send(now)):
            if len(sent) not in lost:
                replies.append((now + 2 * one_way_s, vehicle.timesync_encode(12345, ts1).pack(vehicle)))
            sent.append(now)
    return sent


def test_timesync_probes_every_quarter_second_until_the_window_is_full_then_every_two_seconds() -> None:
    session = MavlinkSession(1, 0.0)
    lost = {1, 2, 4}  # a lossy link: three of the first eight never come back
    sent = _fly_link(session, 8.0, lost, one_way_s=0.05)
    gaps = [round(b - a, 2) for a, b in itertools.pairwise(sent)]
    probes = RTT_WINDOW + len(lost)  # requests until RTT_WINDOW answers are in
    assert gaps[: probes - 1] == [TIMESYNC_PROBE_PERIOD_S] * (probes - 1)
    assert set(gaps[probes:]) == {TIMESYNC_PERIOD_S}
    assert session.counters["timesync_round_trips"] >= RTT_WINDOW
    assert session.one_way_latency_s == pytest.approx(0.05)


def test_before_any_answer_the_session_reports_no_latency_and_keeps_probing() -> None:
    session = MavlinkSession(1, 0.0)
    sent = _fly_link(session, 3.0, lost=set(range(100)), one_way_s=0.05)
    assert session.one_way_latency_s is None
    assert len(sent) == round(3.0 / TIMESYNC_PROBE_PERIOD_S) + 1
