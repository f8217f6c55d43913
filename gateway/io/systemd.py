"""systemd's service notification (sd_notify(3)): READY=1 once joined, WATCHDOG=1 from the loop,
STOPPING=1 on the way out.

The protocol is one datagram to the AF_UNIX socket in $NOTIFY_SOCKET; it is written here rather
than taken from a library because the maintained binding (systemd-python) needs libsystemd's
headers to build, and the protocol itself is these few lines. Outside systemd (no NOTIFY_SOCKET)
every call does nothing.
"""

from __future__ import annotations

import os
import socket


def notify(message: str) -> bool:
    """Send ``message`` (e.g. "READY=1") to systemd; False when not run by systemd."""
    path = os.environ.get("NOTIFY_SOCKET")
    if not path:
        return False
    address = "\0" + path[1:] if path.startswith("@") else path  # "@": the abstract namespace
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.connect(address)
        sock.sendall(message.encode())
    return True


def watchdog_period_s() -> float | None:
    """How often to send WATCHDOG=1 (half systemd's WatchdogSec), or None without a watchdog."""
    usec = os.environ.get("WATCHDOG_USEC")
    if not usec or not usec.isdigit() or int(usec) == 0:
        return None
    return int(usec) / 2e6
