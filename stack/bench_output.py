"""What every bench/ script prints and how it times a call: written once (DESIGN.md section 7).

A record is one JSON line: ``{"bench", "case", "metric", "value", "unit", ...context}``, the
value rounded to ``digits``. bench/render_performance.py renders those lines into
docs/performance.md, so the shape is a contract; tests/unit/test_fleet.py checks it.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Protocol

import numpy as np

from mhg_geometry.rotations import FloatArray


class Emit(Protocol):
    """Print one record of a bench."""

    def __call__(self, case: str, metric: str, value: float, unit: str, **context: object) -> None: ...


def emitter(bench: str, digits: int = 3) -> Emit:
    """An ``emit(case, metric, value, unit, **context)`` for the bench named ``bench``."""

    def emit(case: str, metric: str, value: float, unit: str, **context: object) -> None:
        record = {"bench": bench, "case": case, "metric": metric, "value": round(value, digits), "unit": unit}
        print(json.dumps({**record, **context}), flush=True)

    return emit


def median_of_runs(runs: Sequence[Mapping[str, float]]) -> dict[str, float]:
    """Each figure's median over repeated runs of one case (the benches that fly real processes
    on this noisy host report medians of three); every run must have the same figures."""
    if not runs:
        raise ValueError("no runs to take the median of")
    return {name: float(np.median([run[name] for run in runs])) for name in runs[0]}


def time_us(call: Callable[[], object], repeats: int, per: int = 1) -> FloatArray:
    """Per-call times of ``call`` in microseconds, divided by ``per`` (vehicles, bodies), after a warm-up."""
    for _ in range(max(3, repeats // 20)):
        call()
    samples = np.empty(repeats)
    for i in range(repeats):
        start = time.perf_counter_ns()
        call()
        samples[i] = (time.perf_counter_ns() - start) / 1e3 / per
    return samples


def python_loop_ms() -> float:
    """The host's speed now: 10^6 pure-Python additions, best of three (ms). This shared host's
    speed swings by 2x within minutes, so benches that run real processes print it beside their
    figures: compare two runs' figures through it."""
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        total = 0
        for i in range(1_000_000):
            total += i
        best = min(best, time.perf_counter() - start)
    return best * 1e3
