"""Latest-wins hand-off of one body's poses from Zenoh's callback threads to the event loop.

Why not one ``call_soon_threadsafe`` per pose: each one writes a byte to the loop's self-pipe, an
AF_UNIX socket whose buffer holds only a few hundred such writes; a burst of poses (a mocap host
catching up after a stall) while the loop is busy fills it, and asyncio's signal handling writes
to that same socket, so a SIGTERM arriving then was lost (seen in the fault matrix: a gateway
that never shut down). Here at most one wake-up per body is pending, the loop always takes the
newest pose, and the poses it never saw are counted (``superseded``): the estimator wants the
newest measurement, not a backlog.

A frame slot holds one latest sample per *set of bodies* (``key``): a mocap that sends each body
in a frame of its own (the ros2 source republishing PoseStamped topics) must not have one body's
frame supersede another's; a frame of the whole fleet is one set, so one entry.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable


class PoseSlot:
    """One body's (or one key's) slot: ``put`` from any thread, delivery on the loop."""

    def __init__(
        self,
        loop: asyncio.AbstractEventLoop,
        deliver: Callable[[bytes, str, int], None],
        key: Callable[[bytes, str], bytes | None] | None = None,
    ) -> None:
        """``deliver(payload, encoding, superseded)`` runs on the loop with the newest sample of
        each key and the number of samples of that key replaced since the last delivery; without
        ``key`` every sample shares one entry."""
        self._loop = loop
        self._deliver = deliver
        self._key = key
        self._lock = threading.Lock()
        self._latest: dict[bytes | None, tuple[bytes, str, int]] = {}
        self._pending = False

    def put(self, payload: bytes, encoding: str) -> None:
        """A sample arrived (Zenoh's thread): keep it, and wake the loop unless a wake-up is pending."""
        k = self._key(payload, encoding) if self._key is not None else None
        with self._lock:
            previous = self._latest.get(k)
            self._latest[k] = (payload, encoding, 0 if previous is None else previous[2] + 1)
            if self._pending:
                return
            self._pending = True
        self._loop.call_soon_threadsafe(self._drain)

    def _drain(self) -> None:
        with self._lock:
            latest, self._latest, self._pending = self._latest, {}, False
        for payload, encoding, superseded in latest.values():
            self._deliver(payload, encoding, superseded)
