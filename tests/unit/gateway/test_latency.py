"""The latency histogram: constant memory, percentiles exact to its 0.1 ms bucket."""

from __future__ import annotations

import numpy as np

from gateway.latency import LatencyHistogram


def test_percentiles_match_numpy_to_a_bucket() -> None:
    samples = np.random.default_rng(4).gamma(4.0, 0.002, 20_000)  # ~8 ms, a long tail
    histogram = LatencyHistogram()
    for s in samples:
        histogram.add(float(s))
    for q in (50, 90, 99, 99.9):
        assert abs(histogram.percentile_s(q) - float(np.percentile(samples, q))) <= 1e-4 + 1e-9
    assert histogram.counts.size == 501 and histogram.count == 20_000


def test_the_overflow_bucket_reports_the_largest_sample_and_round_trips() -> None:
    histogram = LatencyHistogram()
    for s in (0.001, 0.002, 0.3, float("nan"), -1.0):
        histogram.add(s)
    assert histogram.percentile_s(100) == 0.3 and histogram.max_s == 0.3
    again = LatencyHistogram.from_json(histogram.to_json())
    assert again.percentile_s(50) == histogram.percentile_s(50) and again.count == 5
    assert histogram.cumulative((0.001, 0.05)) == [2, 4]  # nan and -1 count as 0; 0.3 s is above 50 ms
