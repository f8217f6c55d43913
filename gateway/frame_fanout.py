"""One mocap frame in, each vehicle's body out: decode once per frame, not once per vehicle. Pure.

A frame carries every body of one capture (gateway/frame_wire.py). The fan-out decodes it once,
finds each configured body's row by name (looked up again only when the frame's bodies change)
and hands the frame with those rows on in one call (gateway/fleet_poses.py). What a vehicle
missed is counted in that vehicle's own ingest counters, so its metrics say why it got no pose:
``frame_malformed`` (the frame did not decode: every vehicle lost this capture) and
``absent_from_frame`` (a good frame without this vehicle's body: occluded beyond the system's
reporting, or a name that does not match the mocap's).
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable, Sequence

import numpy as np

from gateway.frame_wire import WireFrame, decode_frame
from gateway.pose_wire import PoseRejected
from mhg_geometry.rotations import IntArray

log = logging.getLogger("gateway.frames")

LOG_EVERY = 1000
"""A malformed frame is logged the first time and every LOG_EVERY-th time after (always counted)."""


class FrameFanout:
    """Decodes frames and hands each one, with every configured body's row, to ``deliver``."""

    def __init__(
        self,
        bodies: Sequence[str],
        counters: Sequence[Counter[str]],
        deliver: Callable[[WireFrame, IntArray, IntArray, int], object],
        default_frame_id: int = 1,
    ) -> None:
        """Vehicle ``i`` flies body ``bodies[i]`` and counts its misses in ``counters[i]``;
        ``deliver(frame, vehicles, body_rows, superseded)`` gets the vehicles found in a frame,
        their bodies' rows in it, and how many frames the slot dropped before this one."""
        if len(bodies) != len(counters):
            raise ValueError(f"{len(bodies)} bodies but {len(counters)} counters")
        self._bodies = tuple(bodies)
        self._counters = tuple(counters)
        self._deliver = deliver
        self._default_frame_id = default_frame_id
        self._number = 0
        self.malformed = 0
        self._names: tuple[str, ...] | None = None
        self._found: tuple[IntArray, IntArray, list[int]] = (np.zeros(0, np.int64), np.zeros(0, np.int64), [])

    def receive(self, data: bytes, encoding: str, superseded: int = 0) -> None:
        """One frame as it came off the wire (``superseded`` newer-wins drops before it)."""
        self._number = (self._number + 1) % 2**32  # NamedPoseArray carries no frame number
        try:
            frame = decode_frame(data, encoding, self._number, self._default_frame_id)
        except PoseRejected as rejection:
            self.malformed += 1
            for counters in self._counters:
                counters["frame_malformed"] += 1
            if self.malformed == 1 or self.malformed % LOG_EVERY == 0:
                log.warning("mocap frame refused (%d so far): %s", self.malformed, rejection)
            return
        if frame.names != self._names:  # a new set of bodies: where is each vehicle's now
            self._names, self._found = frame.names, self._find(frame.names)
        vehicles, rows, absent = self._found
        for i in absent:
            self._counters[i]["absent_from_frame"] += 1
        if len(vehicles):
            self._deliver(frame, vehicles, rows, superseded)

    def _find(self, names: tuple[str, ...]) -> tuple[IntArray, IntArray, list[int]]:
        """(vehicles present, their rows, vehicles absent) for a frame's body names."""
        index = {name: i for i, name in enumerate(names)}
        present = [(i, index[body]) for i, body in enumerate(self._bodies) if body in index]
        absent = [i for i, body in enumerate(self._bodies) if body not in index]
        return (
            np.array([i for i, _ in present], dtype=np.int64),
            np.array([row for _, row in present], dtype=np.int64),
            absent,
        )
