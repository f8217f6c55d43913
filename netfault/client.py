"""Talk to a running proxy's control socket (tests, bench/faults.py, an operator's shell)."""

from __future__ import annotations

import json
import socket
from typing import Any


def control(port: int, request: dict[str, Any], host: str = "127.0.0.1", timeout_s: float = 2.0) -> dict[str, Any]:
    """Send one control request and return the proxy's reply; raises TimeoutError if none comes,
    RuntimeError with the proxy's reason if it refused the request."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(timeout_s)
        s.sendto(json.dumps(request).encode(), (host, port))
        reply: dict[str, Any] = json.loads(s.recv(65536))
    if not reply.get("ok"):
        raise RuntimeError(f"netfault refused {request}: {reply.get('error')}")
    return reply
