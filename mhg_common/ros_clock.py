"""ROS time (the wall clock's epoch, which ROS headers carry) against the monotonic clock this
project's processes share on a host. An adapter's piece: it reads clocks.

Two clocks cannot be read at the same instant; a read of each is bracketed by monotonic reads and
the tightest of a few brackets is kept, so a descheduled read costs nothing. The offset is
measured again each ``refresh_s`` (the wall clock is slewed by NTP) and held in between, so the
spacing of stamps converted within a second is the spacing of their captures.
"""

from __future__ import annotations

import time
from collections.abc import Callable

BRACKETS = 3
"""Monotonic-wall-monotonic reads per measurement; the tightest wins."""


class RosClock:
    """``offset_ns()``: ROS time minus the monotonic clock, in ns (see the module docstring)."""

    def __init__(
        self,
        refresh_s: float = 1.0,
        wall_ns: Callable[[], int] = time.time_ns,
        monotonic_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self._refresh_ns = int(refresh_s * 1e9)
        self._wall_ns = wall_ns
        self._monotonic_ns = monotonic_ns
        self._offset_ns = 0
        self._measured_ns: int | None = None

    def offset_ns(self) -> int:
        """The current offset, measured again if the last measurement is ``refresh_s`` old."""
        now = self._monotonic_ns()
        if self._measured_ns is None or now - self._measured_ns >= self._refresh_ns:
            self._offset_ns = self._measure()
            self._measured_ns = now
        return self._offset_ns

    def _measure(self) -> int:
        brackets = []
        for _ in range(BRACKETS):
            before = self._monotonic_ns()
            wall = self._wall_ns()
            after = self._monotonic_ns()
            brackets.append((after - before, wall - (before + after) // 2))
        return min(brackets)[1]
