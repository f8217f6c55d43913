"""The gateway's UDP sockets: bound with a receive buffer sized for a fleet, read in bursts.

A fleet's telemetry arrives in bursts: every vehicle_sim tick sends one datagram per vehicle
due, and PX4 SITL instances 9 and up share one port. asyncio's datagram transport reads one
datagram per readiness event, so a waiting burst costs one loop iteration (a select call and the
ready queue) per datagram; ``drain`` reads what else is already waiting, up to ``DRAIN_MAX``,
from inside the callback. Read that way, with Linux's default receive buffer (about 208 KiB,
``net.core.rmem_default``), the daemon overflowed at 100 vehicles while the loop ran a mocap
frame's ticks: tens of thousands of datagrams (heartbeats, acknowledgements, states) in one
hover (``/proc/net/udp``'s drops column; an earlier session's measurement). The socket also asks
for ``RECEIVE_BUFFER_BYTES``, the margin for the loop's longest frames; the kernel grants at most
``net.core.rmem_max`` (docs/operations.md). The start of 100 untrimmed PX4 links (~340 frames a
second each, until the trims land) still overflows either size: 1-5 thousand datagrams in some
hovers of 2026-12-24, with 4 MiB and with the default alike; none in the hover after it.
"""

from __future__ import annotations

import socket
from collections.abc import Iterator

RECEIVE_BUFFER_BYTES = 4 * 1024 * 1024
"""What each socket asks for: twenty times Linux's usual default. The kernel charges each
datagram its payload and its own bookkeeping, so how many datagrams this holds depends on the
kernel; the drops column of ``/proc/net/udp`` says whether it was enough (docs/operations.md)."""
DRAIN_MAX = 64
"""Datagrams read per readiness event at most, so one busy socket cannot hold the loop."""


def bind_udp(host: str, port: int, receive_buffer_bytes: int = RECEIVE_BUFFER_BYTES) -> socket.socket:
    """A non-blocking UDP socket bound to (host, port), asking for ``receive_buffer_bytes``.

    Raises OSError as ``socket.bind`` does (the port taken, the address not local)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer_bytes)
        sock.bind((host, port))
        sock.setblocking(False)
    except OSError:
        sock.close()
        raise
    return sock


def receive_buffer_bytes(sock: socket.socket) -> int:
    """The receive buffer the kernel granted, in the units asked (Linux reports twice what it
    grants, the other half being its bookkeeping)."""
    return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) // 2


def drain(sock: socket.socket, limit: int = DRAIN_MAX) -> Iterator[tuple[bytes, tuple[str, int]]]:
    """The datagrams already waiting on ``sock`` (non-blocking), ``limit`` at most.

    Stops at the first would-block. A receive error (an ICMP port-unreachable reported for an
    earlier send) ends the burst too; it propagates to the caller, which counts it as asyncio's
    transport would have (``error_received``)."""
    for _ in range(limit):
        try:
            data, addr = sock.recvfrom(65536)
        except BlockingIOError:
            return
        yield data, addr
