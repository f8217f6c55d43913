"""Keep Python's cyclic garbage collector out of a real-time loop's way, and count what it costs.

Why: a full (generation 2) collection scans every object the collector tracks. After startup a
process holds about 145,000 (pymavlink's dialect classes, numpy, Zenoh's bindings, the fleet's
state). In a gateway flying 32 vehicles on this 2-core host, a gc callback measured full collections
of 40-80 ms, and of up to 66 ms in vehicle_sim. Each one stalls the event loop for one or more
62.5 ms control periods, at a moment nothing chooses. What startup built lives as long as the
process, so ``freeze_startup`` moves it to the collector's permanent generation once setup is
done: a full collection then scans only what the process made since (a fraction of a
millisecond). Young collections are left as they are; they scan only new objects.

``GcPauses`` measures every collection from the interpreter's own callback, so a pause that still
happens is seen in the metrics, not guessed at from a latency tail. It reads the monotonic
performance counter: this module is process plumbing, used by the daemons' adapters only.
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass, field
from typing import Any

GENERATIONS = 3


def freeze_startup() -> int:
    """Collect once (garbage is not frozen), then freeze every object alive now: call when setup
    is done and the loop is about to run. Returns how many objects were frozen."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


@dataclass
class GcPauses:
    """Collections and their pauses, by generation (0, 1, 2), since ``install``."""

    collections: list[int] = field(default_factory=lambda: [0] * GENERATIONS)
    seconds: list[float] = field(default_factory=lambda: [0.0] * GENERATIONS)
    longest_s: float = 0.0
    _started_s: float = 0.0

    def install(self) -> GcPauses:
        """Start counting (the interpreter calls ``_observe`` around every collection)."""
        gc.callbacks.append(self._observe)
        return self

    def uninstall(self) -> None:
        """Stop counting."""
        if self._observe in gc.callbacks:
            gc.callbacks.remove(self._observe)

    def _observe(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._started_s = time.perf_counter()
            return
        pause = time.perf_counter() - self._started_s
        generation = min(int(info["generation"]), GENERATIONS - 1)
        self.collections[generation] += 1
        self.seconds[generation] += pause
        self.longest_s = max(self.longest_s, pause)

    def to_json(self) -> dict[str, Any]:
        """A copy for a status or summary file: collections and seconds by generation, the longest pause."""
        return {
            "collections": list(self.collections),
            "seconds": [round(s, 6) for s in self.seconds],
            "longest_s": round(self.longest_s, 6),
        }
