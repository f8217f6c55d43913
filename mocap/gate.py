"""The gate every pose passes before publication: known body, finite, unit quaternion, time moving on.

Real drivers hand over NaN for a lost body, quaternions that are not unit, names nobody
configured, and timestamps that jump back when a system restarts. None of that may reach the
wire. The gate keeps a counter per reason (the names of ``check_sample``, plus
``unknown_body``), says why in a log line the first time a (body, reason) pair occurs and every
``log_every`` times after, and never raises.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Mapping

from mocap.pose import PoseSample, check_sample

log = logging.getLogger("mocap.gate")


class PoseGate:
    """Maps source names to body names and filters samples (see the module docstring)."""

    def __init__(self, name_map: Mapping[str, str], source: str, log_every: int = 1000) -> None:
        self._name_map = dict(name_map)
        self._source = source
        self._log_every = log_every
        self._last_time_ns: dict[str, int] = {}
        self._seen: Counter[tuple[str, str]] = Counter()
        self.counters: Counter[str] = Counter()

    def body_for(self, source_name: str) -> str | None:
        """The configured body for a source's rigid-body name, counting and logging unknown ones."""
        body = self._name_map.get(source_name)
        if body is None:
            self._reject(source_name, "unknown_body", f"rigid body {source_name!r} is not in the name map")
        return body

    def admit(self, sample: PoseSample) -> bool:
        """True if the sample may be published; otherwise counted and logged."""
        reason = check_sample(sample, self._last_time_ns.get(sample.body))
        if reason is not None:
            self._reject(sample.body, reason, f"seq {sample.seq} t={sample.capture_time_ns} ns")
            return False
        self._last_time_ns[sample.body] = sample.capture_time_ns
        self.counters["published"] += 1
        return True

    def _reject(self, body: str, reason: str, detail: str) -> None:
        self.counters[reason] += 1
        key = (body, reason)
        self._seen[key] += 1
        count = self._seen[key]
        if count == 1 or count % self._log_every == 0:
            log.warning("%s: rejected pose of %s: %s (%s; %d so far)", self._source, body, reason, detail, count)
