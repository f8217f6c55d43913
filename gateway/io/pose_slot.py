"""Latest-wins hand-off of one body's poses from Zenoh's callback threads to the event loop.

Why not one ``call_soon_threadsafe`` per pose: each one writes a byte to the loop's self-pipe, an
AF_UNIX socket whose buffer holds only a few hundred such writes; a burst of poses (a mocap host
catching up after a stall) while the loop is busy fills it, and asyncio's signal handling writes
to that same socket, so a SIGTERM arriving then was lost (seen in the fault matrix: a gateway
that never shut down). Here at most one wake-up per body is pending, the loop always takes the
newest pose, and the poses it never saw are counted (``superseded``): the estimator wants the
newest measurement, not a backlog.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable


class PoseSlot:
    """One body's slot: ``put`` from any thread, delivery on the loop."""

    def __init__(self, loop: asyncio.AbstractEventLoop, deliver: Callable[[bytes, str, int], None]) -> None:
        """``deliver(payload, encoding, superseded)`` runs on the loop with the newest pose and
        the number of poses replaced since the last delivery."""
        self._loop = loop
        self._deliver = deliver
        self._lock = threading.Lock()
        self._latest: tuple[bytes, str] | None = None
        self._superseded = 0
        self._pending = False

    def put(self, payload: bytes, encoding: str) -> None:
        """A pose arrived (Zenoh's thread): keep it, and wake the loop unless a wake-up is pending."""
        with self._lock:
            if self._latest is not None:
                self._superseded += 1
            self._latest = (payload, encoding)
            if self._pending:
                return
            self._pending = True
        self._loop.call_soon_threadsafe(self._drain)

    def _drain(self) -> None:
        with self._lock:
            latest, superseded = self._latest, self._superseded
            self._latest, self._superseded, self._pending = None, 0, False
        if latest is not None:
            self._deliver(latest[0], latest[1], superseded)
