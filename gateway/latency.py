"""Pose-to-setpoint latency in a fixed-size histogram: constant memory for any uptime, a true p99.

0.1 ms buckets from 0 to 50 ms and one bucket above (whose samples report the largest seen), so
percentiles are exact to 0.1 ms wherever a lab's latency lives. Pure: fed seconds, no clock.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

BUCKET_S = 1e-4
BUCKETS = 500
"""0.1 ms x 500 = 50 ms; one more bucket holds everything above."""


class LatencyHistogram:
    """Counts of latencies by 0.1 ms bucket (see the module docstring)."""

    def __init__(self) -> None:
        self.counts = np.zeros(BUCKETS + 1, dtype=np.int64)
        self.count = 0
        self.max_s = 0.0

    def add(self, latency_s: float) -> None:
        """One sample (seconds); negative or NaN samples (clock trouble) land in bucket 0 and are not the max."""
        if not math.isfinite(latency_s) or latency_s < 0:
            latency_s = 0.0
        self.counts[min(int(latency_s / BUCKET_S), BUCKETS)] += 1
        self.count += 1
        self.max_s = max(self.max_s, latency_s)

    def percentile_s(self, q: float) -> float:
        """The q-th percentile (0..100) to the bucket's upper edge; the max for the overflow bucket; 0 if empty."""
        if self.count == 0:
            return 0.0
        rank = max(1, math.ceil(q / 100.0 * self.count))
        index = int(np.searchsorted(np.cumsum(self.counts), rank))
        return self.max_s if index >= BUCKETS else min((index + 1) * BUCKET_S, self.max_s)

    def cumulative(self, edges_s: tuple[float, ...]) -> list[int]:
        """How many samples lie below each edge, to the 0.1 ms bucket (Prometheus' cumulative buckets)."""
        running = np.cumsum(self.counts)
        return [int(running[min(round(edge / BUCKET_S) - 1, BUCKETS - 1)]) for edge in edges_s]

    def to_json(self) -> dict[str, Any]:
        """Sparse counts and the headline figures."""
        nonzero = np.flatnonzero(self.counts)
        return {
            "bucket_s": BUCKET_S,
            "counts": {str(int(i)): int(self.counts[i]) for i in nonzero},
            "count": self.count,
            "max_s": self.max_s,
            "p50_s": self.percentile_s(50),
            "p99_s": self.percentile_s(99),
        }

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> LatencyHistogram:
        """Read back what ``to_json`` wrote."""
        histogram = cls()
        for index, n in doc["counts"].items():
            histogram.counts[int(index)] = int(n)
        histogram.count = int(doc["count"])
        histogram.max_s = float(doc["max_s"])
        return histogram
