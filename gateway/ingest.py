"""Pose ingest: one body's samples from the wire to NED measurements on the gateway's clock. Pure.

Every sample is decoded, checked and converted, or rejected with a counted reason:
  ``malformed`` (wrong size, version, encoding, JSON or CDR), ``non_finite``,
  ``non_unit_quaternion`` (|norm - 1| > tolerance; refused, not renormalised), ``reordered``
  (capture time not after the last accepted one), ``future`` (captured after ``now``),
  ``stale`` (older than ``stale_after_s`` on arrival), ``untracked`` (the system flagged the body
  as not tracked in that frame).
Clocks: with ``shared_clock`` the capture time is on the gateway's monotonic clock (vehicle_sim's
sim time, host-stamped SDK frames), so age = now - capture. Otherwise the offset is learnt as the
smallest (arrival - capture) seen over a window, so age excludes the unknown minimum latency; a
sample claiming to be more than ``clock_jump_s`` newer than that offset allows is ``future`` and
teaches the offset nothing, so one future-stamped pose cannot poison it.
Clock restarts: a capture time more than ``clock_jump_s`` behind the last accepted one (a mocap
host that restarted its clock), or that far ahead of the learnt offset, is refused; but
``restart_after`` such samples in a row re-anchor the gate (order and offset learnt afresh,
counted as ``clock_restart``), so a restarted clock is followed, where before every later pose was
"reordered" for good.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass

import numpy as np

from gateway.frames import MocapAlignment, to_ned
from gateway.pose_wire import PoseRejected, WirePose, decode
from mhg_geometry.rotations import FloatArray


@dataclass(frozen=True, slots=True, eq=False)
class Measurement:
    """An accepted pose: NED position, FRD->NED attitude, capture time and arrival on the gateway clock."""

    seq: int
    capture_s: float
    arrival_s: float
    position_ned_m: FloatArray
    q_wxyz_frd_to_ned: FloatArray

    @property
    def age_s(self) -> float:
        """How old the pose was when it arrived."""
        return self.arrival_s - self.capture_s


@dataclass(frozen=True, slots=True)
class IngestSettings:
    """How strict the gate is, and how the mocap clock relates to the gateway's."""

    shared_clock: bool = True
    stale_after_s: float = 0.05
    future_tolerance_s: float = 0.002
    quaternion_tolerance: float = 1e-3
    default_frame_id: int = 1
    offset_window: int = 400
    clock_jump_s: float = 0.5
    restart_after: int = 5


class PoseIngest:
    """The gate for one body (see the module docstring)."""

    def __init__(self, settings: IngestSettings, alignment: MocapAlignment | None = None) -> None:
        self.settings = settings
        self.alignment = alignment or MocapAlignment()
        self.counters: Counter[str] = Counter()
        self._last_capture_ns: int | None = None
        self._cdr_seq = 0
        self._offsets: deque[float] = deque(maxlen=settings.offset_window)
        self._jumps = 0

    def receive(self, data: bytes, encoding: str, now: float) -> Measurement | PoseRejected:
        """Decode and check one sample arriving at ``now``; the rejection is returned, and counted."""
        self._cdr_seq += 1
        try:
            wire = decode(data, encoding, self._cdr_seq, self.settings.default_frame_id)
        except PoseRejected as rejection:
            self.counters[rejection.reason] += 1
            return rejection
        return self.receive_wire(wire, now)

    def receive_wire(self, wire: WirePose, now: float) -> Measurement | PoseRejected:
        """Check one already decoded sample (a body's row of a frame) arriving at ``now``."""
        try:
            result = self._accept(wire, now)
        except PoseRejected as rejection:
            self.counters[rejection.reason] += 1
            return rejection
        self.counters["accepted"] += 1
        return result

    def _accept(self, wire: WirePose, now: float) -> Measurement:
        s = self.settings
        if not (np.all(np.isfinite(wire.position_m)) and np.all(np.isfinite(wire.q_wxyz))):
            raise PoseRejected("non_finite", f"seq {wire.seq} holds NaN or infinity")
        # A component above 2 is no unit quaternion; checked first so a huge one cannot overflow the norm.
        norm = float(np.linalg.norm(wire.q_wxyz)) if float(np.max(np.abs(wire.q_wxyz))) <= 2.0 else math.inf
        if abs(norm - 1.0) > s.quaternion_tolerance:
            raise PoseRejected("non_unit_quaternion", f"seq {wire.seq} quaternion norm {norm:.6f}")
        if not wire.valid:
            raise PoseRejected("untracked", f"seq {wire.seq} is flagged as not tracked")
        capture_s = wire.capture_time_ns * 1e-9
        jump = self._clock_jump(wire.capture_time_ns, now - capture_s)
        if jump is not None:
            self._jumps += 1
            if self._jumps < s.restart_after:
                raise PoseRejected(*jump)
            self._last_capture_ns, self._jumps = None, 0
            self._offsets.clear()
            self.counters["clock_restart"] += 1
        if self._last_capture_ns is not None and wire.capture_time_ns <= self._last_capture_ns:
            raise PoseRejected(
                "reordered", f"seq {wire.seq} captured at {wire.capture_time_ns} ns, not after {self._last_capture_ns}"
            )
        if s.shared_clock:
            if capture_s > now + s.future_tolerance_s:
                raise PoseRejected("future", f"seq {wire.seq} captured {capture_s - now:.4f} s in the future")
        else:
            self._offsets.append(now - capture_s)
            capture_s += min(self._offsets)
        age = now - capture_s
        if age > s.stale_after_s:
            raise PoseRejected(
                "stale", f"seq {wire.seq} is {age * 1e3:.1f} ms old (limit {s.stale_after_s * 1e3:.0f} ms)"
            )
        try:
            position, q = to_ned(wire.position_m, wire.q_wxyz / norm, wire.frame_id, self.alignment)
        except KeyError:
            raise PoseRejected("malformed", f"seq {wire.seq} has unknown frame id {wire.frame_id}") from None
        self._last_capture_ns = wire.capture_time_ns
        self._jumps = 0
        return Measurement(wire.seq, capture_s, now, position, q)

    def _clock_jump(self, capture_ns: int, offset_s: float) -> tuple[str, str] | None:
        """(reason, detail) when the capture time jumped by more than clock_jump_s, else None."""
        jump_s = self.settings.clock_jump_s
        if self._last_capture_ns is not None and (self._last_capture_ns - capture_ns) * 1e-9 > jump_s:
            behind = (self._last_capture_ns - capture_ns) * 1e-9
            return "reordered", f"captured {behind:.3f} s before the last accepted pose (a clock restart?)"
        if not self.settings.shared_clock and self._offsets and offset_s < min(self._offsets) - jump_s:
            ahead = min(self._offsets) - offset_s
            return "future", f"captured {ahead:.3f} s later than the mocap clock's learnt offset allows"
        return None

    @property
    def clock_offset_s(self) -> float:
        """The learnt offset gateway clock - mocap clock (0 for a shared clock)."""
        return 0.0 if self.settings.shared_clock or not self._offsets else min(self._offsets)
