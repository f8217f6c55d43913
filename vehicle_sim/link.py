"""The emulated radio between gateway and vehicle: sans-IO, seeded, one instance per direction.

Theory of operation. Each datagram offered with ``send(data, now)`` meets, in order:
  1. a scheduled blackout (profile-relative times): dropped;
  2. the rate limit: time is cut into slots of 1/``rate_limit_hz``; the first frame in a slot
     gets through and the rest are dropped, as a saturated radio does (the paper's 16 Hz);
  3. loss: i.i.d. with ``loss``, or bursty with a two-state Gilbert-Elliott chain stepped once
     per frame (``ge_*``), whose state-dependent loss replaces the i.i.d. one;
  4. delivery after latency + U(0, jitter), plus ``reorder_delay_s`` for a ``reorder_probability``
     share (so later frames overtake it), and a ``duplicate_probability`` share delivered twice.
``datagrams_to_send(now)`` returns what has arrived; ``get_timer()`` says when the next will.
An ideal profile (``LinkProfile.ideal``: link emulation off) passes each datagram as it is
offered, with no random draw and no queue, unless datagrams of an earlier profile are still in
flight (they arrive first).
``set_profile`` changes the behaviour of a live link; counters record every fate.
"""

from __future__ import annotations

import heapq
import math
from collections import Counter
from dataclasses import dataclass, field, fields
from typing import Any, Generic, TypeVar

import numpy as np

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class LinkProfile:
    """How one direction of the link behaves (times in seconds, probabilities in [0, 1])."""

    rate_limit_hz: float = 0.0
    loss: float = 0.0
    ge_p_good_to_bad: float = 0.0
    ge_p_bad_to_good: float = 1.0
    ge_loss_good: float = 0.0
    ge_loss_bad: float = 1.0
    latency_s: float = 0.0
    jitter_s: float = 0.0
    reorder_probability: float = 0.0
    reorder_delay_s: float = 0.05
    duplicate_probability: float = 0.0
    blackouts: tuple[tuple[float, float], ...] = field(default=())

    def __post_init__(self) -> None:
        for name in ("loss", "ge_p_good_to_bad", "ge_p_bad_to_good", "ge_loss_good", "ge_loss_bad",
                     "reorder_probability", "duplicate_probability"):  # fmt: skip
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {value}")
        for name in ("rate_limit_hz", "latency_s", "jitter_s", "reorder_delay_s"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for start, duration in self.blackouts:
            if start < 0 or duration <= 0:
                raise ValueError(f"blackout ({start}, {duration}) needs start >= 0 and duration > 0")

    @property
    def bursty(self) -> bool:
        """Whether the Gilbert-Elliott chain is in use."""
        return self.ge_p_good_to_bad > 0.0

    @property
    def ideal(self) -> bool:
        """Whether every datagram passes at once: no blackout, rate limit, loss, latency, jitter,
        reordering or duplication (link emulation off)."""
        return (
            not self.blackouts
            and self.rate_limit_hz == 0.0
            and self.loss == 0.0
            and not self.bursty
            and self.latency_s == 0.0
            and self.jitter_s == 0.0
            and self.reorder_probability == 0.0
            and self.duplicate_probability == 0.0
        )

    @classmethod
    def from_table(cls, table: dict[str, Any]) -> LinkProfile:
        """Build from a TOML table; unknown keys raise KeyError naming them."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(table) - known)
        if unknown:
            raise KeyError(f"unknown key {unknown[0]!r}; known: {', '.join(sorted(known))}")
        blackouts = tuple((float(b["start_s"]), float(b["duration_s"])) for b in table.get("blackouts", ()))
        numbers = {k: float(v) for k, v in table.items() if k != "blackouts"}
        return cls(blackouts=blackouts, **numbers)


class LinkEmulator(Generic[T]):
    """One direction of the emulated radio (see the module docstring); carries any payload T."""

    def __init__(self, profile: LinkProfile, rng: np.random.Generator, start_s: float = 0.0) -> None:
        self._profile = profile
        self._rng = rng
        self._start_s = start_s
        self._last_slot = -1
        self._bad = False
        self._queue: list[tuple[float, int, T]] = []
        self._order = 0
        self._ideal = profile.ideal
        self._passed: list[T] = []
        """On an ideal link, datagrams offered while nothing was in flight: they arrived when
        offered, without a random draw or the queue (vehicle_sim's default link, a fleet's
        telemetry of some 56 datagrams a second per vehicle)."""
        self._passed_s = math.inf
        self.counters: Counter[str] = Counter()

    @property
    def profile(self) -> LinkProfile:
        """The behaviour in force."""
        return self._profile

    def set_profile(self, profile: LinkProfile, now: float, restart_clock: bool = False) -> None:
        """Change the behaviour from ``now`` on; frames already in flight keep their arrival times."""
        self._profile = profile
        self._ideal = profile.ideal
        if restart_clock:
            self._start_s = now
            self._last_slot = -1
        self.counters["profile_changes"] += 1

    def _in_blackout(self, now: float) -> bool:
        t = now - self._start_s
        return any(start <= t < start + duration for start, duration in self._profile.blackouts)

    def _rate_allows(self, now: float) -> bool:
        rate = self._profile.rate_limit_hz
        if rate <= 0:
            return True
        slot = math.floor((now - self._start_s) * rate)
        if slot > self._last_slot:
            self._last_slot = slot
            return True
        return False

    def _lost(self) -> bool:
        p = self._profile
        if p.bursty:
            switch = p.ge_p_bad_to_good if self._bad else p.ge_p_good_to_bad
            if self._rng.random() < switch:
                self._bad = not self._bad
            return bool(self._rng.random() < (p.ge_loss_bad if self._bad else p.ge_loss_good))
        return bool(self._rng.random() < p.loss)

    def send(self, data: T, now: float) -> None:
        """Offer one datagram to the link at ``now``."""
        p = self._profile
        self.counters["offered"] += 1
        if self._ideal and not self._queue:  # then nothing offered earlier arrives later than this
            if not self._passed:
                self._passed_s = now
            self._passed.append(data)
            return
        if self._in_blackout(now):
            self.counters["dropped_blackout"] += 1
            return
        if not self._rate_allows(now):
            self.counters["dropped_rate"] += 1
            return
        if self._lost():
            self.counters["dropped_loss"] += 1
            return
        copies = 2 if self._rng.random() < p.duplicate_probability else 1
        if copies == 2:
            self.counters["duplicated"] += 1
        for _ in range(copies):
            delay = p.latency_s + self._rng.uniform(0.0, p.jitter_s)
            if self._rng.random() < p.reorder_probability:
                delay += p.reorder_delay_s
                self.counters["delayed_for_reorder"] += 1
            heapq.heappush(self._queue, (now + delay, self._order, data))
            self._order += 1

    def get_timer(self) -> float | None:
        """When the next datagram arrives, or None if none is in flight."""
        if self._passed:
            return self._passed_s
        return self._queue[0][0] if self._queue else None

    def datagrams_to_send(self, now: float) -> list[T]:
        """Datagrams that have arrived by ``now``, in arrival order (those an ideal link passed
        first: the queue only fills after them)."""
        out, self._passed = self._passed, []
        while self._queue and self._queue[0][0] <= now:
            out.append(heapq.heappop(self._queue)[2])
        self.counters["delivered"] += len(out)
        return out
