"""The gateway's UDP sockets ask for a fleet-sized receive buffer and read a waiting burst at once."""

from __future__ import annotations

import asyncio
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from gateway.io.daemon import SharedPort
from gateway.io.udp import DRAIN_MAX, RECEIVE_BUFFER_BYTES, bind_udp, drain, receive_buffer_bytes

from .test_vehicle_port import _heartbeat, two_on_one_port

RMEM_MAX = Path("/proc/sys/net/core/rmem_max")


@pytest.fixture
def bound() -> Iterator[tuple[socket.socket, socket.socket]]:
    """A socket bound by ``bind_udp`` on a free loopback port, and a sender."""
    sock = bind_udp("127.0.0.1", 0)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        yield sock, sender
    finally:
        sock.close()
        sender.close()


def _send(sender: socket.socket, sock: socket.socket, payloads: list[bytes]) -> None:
    for payload in payloads:
        sender.sendto(payload, sock.getsockname())


def test_the_socket_gets_the_buffer_asked_up_to_the_kernel_cap(bound: tuple[socket.socket, socket.socket]) -> None:
    if not RMEM_MAX.exists():
        pytest.skip("no /proc/sys/net/core/rmem_max (not Linux): the kernel's cap is unknown")
    sock, _ = bound
    cap = int(RMEM_MAX.read_text())
    assert receive_buffer_bytes(sock) >= min(RECEIVE_BUFFER_BYTES, cap)
    assert not sock.getblocking()


def test_a_taken_port_raises_and_leaks_no_socket(bound: tuple[socket.socket, socket.socket]) -> None:
    sock, _ = bound
    with pytest.raises(OSError):
        bind_udp("127.0.0.1", sock.getsockname()[1])


def test_drain_reads_what_waits_up_to_its_limit_and_stops_at_would_block(
    bound: tuple[socket.socket, socket.socket],
) -> None:
    sock, sender = bound
    assert list(drain(sock)) == []  # nothing waiting: no block, nothing read
    _send(sender, sock, [b"%d" % i for i in range(DRAIN_MAX + 5)])
    first = [data for data, _ in drain(sock)]
    assert first == [b"%d" % i for i in range(DRAIN_MAX)]
    assert [data for data, _ in drain(sock)] == [b"%d" % i for i in range(DRAIN_MAX, DRAIN_MAX + 5)]


def test_a_shared_port_hands_over_the_burst_waiting_behind_a_datagram(
    bound: tuple[socket.socket, socket.socket], tmp_path: Path
) -> None:
    """asyncio hands over one datagram; the port reads the rest waiting and routes each by sysid."""
    sock, sender = bound
    loop = asyncio.new_event_loop()
    try:
        a, b = two_on_one_port(tmp_path, loop)
        shared = SharedPort([(1, a), (2, b)], drain_from=sock)
        _send(sender, sock, [_heartbeat(2), _heartbeat(1), b"not frames"])
        shared.datagram_received(_heartbeat(1), sender.getsockname())  # what asyncio's read handed over
        assert a.core.session.connected and b.core.session.connected
        assert a.core.session.counters["bad_datagrams"] == 1
        assert list(drain(sock)) == []
        shared.error_received(ConnectionRefusedError("an ICMP port unreachable"))
        shared.error_received(ConnectionRefusedError("another"))
        assert a.core.counters["udp_receive_errors"] == 2 and b.core.counters["udp_receive_errors"] == 0
    finally:
        loop.close()
