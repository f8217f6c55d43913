"""What the network does to one direction of a UDP flow: sans-IO, seeded, time passed in.

Written apart from vehicle_sim's radio emulator (vehicle_sim/link.py) on purpose: the fault
tests put this one between vehicle and gateway and keep the emulator in the vehicle, so a bug in
either shows up as a disagreement between the two (counters against what arrived).

Each datagram offered with ``offer(data, now)`` meets, in order:
  1. a blackout (``blackout_until``, set live): dropped;
  2. loss: i.i.d. with ``loss``, or, when ``burst_enter`` > 0, a Gilbert-Elliott chain stepped once
     per datagram: in the good state ``loss`` applies, in the bad state ``burst_loss``;
  3. delay: ``delay_s`` + U(0, ``jitter_s``); a ``reorder`` share waits ``reorder_extra_s`` more, so
     later datagrams overtake it; a ``duplicate`` share is delivered twice (each copy its own delay).
``due(now)`` hands out what has arrived; ``next_due()`` says when the next will. ``counts`` records
every fate: offered, blackout, lost, duplicated, reordered, delivered.
"""

from __future__ import annotations

import heapq
import math
import random
from collections import Counter
from dataclasses import dataclass, fields
from typing import Any

_PROBABILITIES = ("loss", "burst_enter", "burst_leave", "burst_loss", "reorder", "duplicate")
_DURATIONS = ("delay_s", "jitter_s", "reorder_extra_s")


@dataclass(frozen=True, slots=True)
class Impairment:
    """One direction's behaviour (seconds, probabilities in [0, 1]); the default passes everything."""

    loss: float = 0.0
    burst_enter: float = 0.0
    burst_leave: float = 1.0
    burst_loss: float = 1.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    reorder: float = 0.0
    reorder_extra_s: float = 0.03
    duplicate: float = 0.0

    def __post_init__(self) -> None:
        for name in _PROBABILITIES:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 <= value <= 1.0):
                raise ValueError(f"{name} must be a number in [0, 1], got {value!r}")
        for name in _DURATIONS:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and 0.0 <= value <= 10.0):
                raise ValueError(f"{name} must be a number of seconds in [0, 10], got {value!r}")

    @classmethod
    def from_mapping(cls, table: dict[str, Any]) -> Impairment:
        """From JSON or TOML; an unknown key or a value of the wrong type raises ValueError naming it."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(table) - known)
        if unknown:
            raise ValueError(f"unknown impairment key {unknown[0]!r}; known: {', '.join(sorted(known))}")
        for key, value in table.items():
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{key} must be a number, got {value!r}")
        return cls(**{k: float(v) for k, v in table.items()})


class Direction:
    """One direction of the proxy: an Impairment in force, a seeded RNG and the datagrams in flight."""

    def __init__(self, impairment: Impairment, seed: int) -> None:
        self.impairment = impairment
        self.blackout_until = -math.inf
        self._rng = random.Random(seed)
        self._in_bad_state = False
        self._in_flight: list[tuple[float, int, bytes]] = []
        self._order = 0
        self.counts: Counter[str] = Counter()

    def _lost(self) -> bool:
        m, draw = self.impairment, self._rng.random
        if m.burst_enter > 0.0:
            if draw() < (m.burst_leave if self._in_bad_state else m.burst_enter):
                self._in_bad_state = not self._in_bad_state
            return draw() < (m.burst_loss if self._in_bad_state else m.loss)
        return draw() < m.loss

    def offer(self, data: bytes, now: float) -> None:
        """A datagram enters the network at ``now``."""
        m = self.impairment
        self.counts["offered"] += 1
        if now < self.blackout_until:
            self.counts["blackout"] += 1
            return
        if self._lost():
            self.counts["lost"] += 1
            return
        copies = 1
        if self._rng.random() < m.duplicate:
            copies = 2
            self.counts["duplicated"] += 1
        for _ in range(copies):
            arrival = now + m.delay_s + self._rng.random() * m.jitter_s
            if self._rng.random() < m.reorder:
                arrival += m.reorder_extra_s
                self.counts["reordered"] += 1
            heapq.heappush(self._in_flight, (arrival, self._order, data))
            self._order += 1

    def next_due(self) -> float | None:
        """When the next datagram in flight arrives (None: nothing in flight)."""
        return self._in_flight[0][0] if self._in_flight else None

    def due(self, now: float) -> list[bytes]:
        """The datagrams that have arrived by ``now``, earliest first."""
        out: list[bytes] = []
        while self._in_flight and self._in_flight[0][0] <= now:
            out.append(heapq.heappop(self._in_flight)[2])
        self.counts["delivered"] += len(out)
        return out
