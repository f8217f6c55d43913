"""One mocap frame in, each vehicle's body out: decode once per frame, not once per vehicle. Pure.

A frame carries every body of one capture (gateway/frame_wire.py). The fan-out decodes it once,
finds each configured body's row by name and hands that row to the body's vehicle. What a
vehicle missed is counted in that vehicle's own ingest counters, so its metrics say why it got no
pose: ``frame_malformed`` (the frame did not decode: every vehicle lost this capture) and
``absent_from_frame`` (a good frame without this vehicle's body: occluded beyond the system's
reporting, or a name that does not match the mocap's).
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from gateway.frame_wire import decode_frame
from gateway.pose_wire import PoseRejected, WirePose

log = logging.getLogger("gateway.frames")

LOG_EVERY = 1000
"""A malformed frame is logged the first time and every LOG_EVERY-th time after (always counted)."""


@dataclass(frozen=True, slots=True)
class FrameSubscriber:
    """One vehicle's end of the fan-out: where its body's row goes, and where misses are counted."""

    deliver: Callable[[WirePose, int], None]
    """``deliver(row, superseded)``: the body's row, and how many frames the slot dropped before it."""
    counters: Counter[str]


class FrameFanout:
    """Decodes frames and hands each body's row to its subscriber (see the module docstring)."""

    def __init__(self, subscribers: Mapping[str, FrameSubscriber], default_frame_id: int = 1) -> None:
        self._subscribers = dict(subscribers)
        self._default_frame_id = default_frame_id
        self._number = 0
        self.malformed = 0

    def receive(self, data: bytes, encoding: str, superseded: int = 0) -> None:
        """One frame as it came off the wire (``superseded`` newer-wins drops before it)."""
        self._number = (self._number + 1) % 2**32  # NamedPoseArray carries no frame number
        try:
            frame = decode_frame(data, encoding, self._number, self._default_frame_id)
        except PoseRejected as rejection:
            self.malformed += 1
            for subscriber in self._subscribers.values():
                subscriber.counters["frame_malformed"] += 1
            if self.malformed == 1 or self.malformed % LOG_EVERY == 0:
                log.warning("mocap frame refused (%d so far): %s", self.malformed, rejection)
            return
        rows = frame.index()
        for body, subscriber in self._subscribers.items():
            row = rows.get(body)
            if row is None:
                subscriber.counters["absent_from_frame"] += 1
            else:
                subscriber.deliver(frame.pose(row), superseded)
