"""A fleet's periodic chores spread over their period, a slice of the vehicles at a time. Pure.

Why: the daemon publishes every vehicle's status ten times a second and rewrites every vehicle's
gateway.json every few seconds. Done for the whole fleet at once, each is a burst that grows with
the fleet (about 70 µs per status on this host, so 7 ms for 100 vehicles), and a mocap frame that
arrives during the burst waits it out: the burst becomes the pose-to-setpoint latency's tail. Spread
over the period in ``slots`` evenly spaced slices, the same work costs the same CPU, but no frame
waits for more than one slice of it.
"""

from __future__ import annotations

import math

SLOTS = 10
"""The most wake-ups a period is cut into: each costs a round of the daemon's loop, so a large
fleet shares a slot rather than waking the loop once per vehicle."""


class Staggered:
    """Items ``0..count-1``, each due once a period: slot k (of ``min(count, slots)``) holds items
    ``[k·count/slots, (k+1)·count/slots)`` and is due ``k/slots`` of a period after the slot before
    it came round. After a stall the items missed are done once each, then the schedule restarts
    from the present (no catching up in a burst)."""

    def __init__(self, count: int, period_s: float, start_s: float, slots: int = SLOTS) -> None:
        if count < 0 or not period_s > 0.0 or slots < 1:
            raise ValueError(f"need count >= 0, period > 0 and slots >= 1; got {count}, {period_s}, {slots}")
        self._count = count
        self._slots = max(1, min(count, slots))
        self._period_s = period_s
        self._slot = 0
        self._due_s = start_s if count else math.inf

    @property
    def next_s(self) -> float:
        """When the next slot is due (inf for no items)."""
        return self._due_s

    def set_period(self, period_s: float) -> None:
        """A new period (SIGHUP's status_hz), from the next slot on."""
        if not period_s > 0.0:
            raise ValueError(f"period must be > 0, got {period_s}")
        self._period_s = period_s

    def due(self, now: float) -> list[int]:
        """The items whose slots came round by ``now``, in order; each at most once per call."""
        out: list[int] = []
        step = self._period_s / self._slots
        for _ in range(self._slots):
            if self._due_s > now:
                break
            k = self._slot
            out.extend(range(k * self._count // self._slots, (k + 1) * self._count // self._slots))
            self._slot = (k + 1) % self._slots
            self._due_s += step
        if self._due_s <= now:  # a whole period behind: every item was done once; start afresh
            self._due_s = now + step
        return out
