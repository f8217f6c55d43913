"""Pose ingest: every body's samples from the wire to NED measurements on the gateway's clock. Pure.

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

``FleetIngest`` holds the gate of every vehicle as arrays and checks any set of them in one pass:
a mocap frame's rows for the whole fleet, or one vehicle's single pose. ``PoseIngest`` is one
vehicle's view of it (a fleet of one when made alone), so both paths run the same checks.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from gateway import gate_rows
from gateway.frames import MocapAlignment
from gateway.pose_wire import PoseRejected, WirePose, decode
from mhg_geometry.frames import KNOWN_FRAMES, ned_from_frame
from mhg_geometry.rotations import BoolArray, FloatArray, IntArray, quaternion_multiply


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
    ros_time_stamps: bool = True
    """ROS headers (PoseStamped, NamedPoseArray) carry ROS time, the wall clock's epoch, as every ROS
    node stamps; ``[mocap] ros_stamps = "monotonic"`` says they carry the shared monotonic clock."""


@dataclass(frozen=True, slots=True, eq=False)
class Samples:
    """One capture's samples for some vehicles of a fleet (``rows``, distinct), still in the mocap
    frame: a frame's rows, or one body's pose. A capture has one sequence number, time and frame."""

    rows: IntArray
    seq: int
    capture_time_ns: int
    frame_id: int
    position_m: FloatArray  # (k, 3)
    q_wxyz: FloatArray  # (k, 4)
    valid: BoolArray  # (k,)
    ros_stamped: bool = False
    """The capture time is a ROS header's stamp (see ``FleetIngest.ros_minus_monotonic_ns``)."""

    @staticmethod
    def of(row: int, wire: WirePose) -> Samples:
        """One vehicle's one pose."""
        return Samples(
            np.array([row]),
            wire.seq,
            wire.capture_time_ns,
            wire.frame_id,
            np.asarray(wire.position_m, dtype=np.float64).reshape(1, 3),
            np.asarray(wire.q_wxyz, dtype=np.float64).reshape(1, 4),
            np.array([wire.valid]),
            wire.ros_stamped,
        )


@dataclass(frozen=True, slots=True, eq=False)
class Accepted:
    """The samples that passed, converted: vehicle ``rows[j]`` has ``position_ned_m[j]`` etc."""

    rows: IntArray
    capture_s: FloatArray
    position_ned_m: FloatArray
    q_wxyz_frd_to_ned: FloatArray


class FleetIngest:
    """The gate for ``len(alignments)`` vehicles sharing one ``IngestSettings`` (module docstring)."""

    def __init__(self, settings: IngestSettings, alignments: Sequence[MocapAlignment]) -> None:
        count = len(alignments)
        if count < 1:
            raise ValueError("a fleet ingest needs at least one vehicle")
        self.settings = settings
        self.alignments = tuple(alignments)
        self._counters: list[Counter[str]] = [Counter() for _ in range(count)]
        self._accepted = np.zeros(count, dtype=np.int64)
        self._last_ns = np.zeros(count, dtype=np.int64)
        self._has_last = np.zeros(count, dtype=np.bool_)
        self._jumps = np.zeros(count, dtype=np.int64)
        window = settings.offset_window
        self._offsets = np.full((count, 0 if settings.shared_clock else window), np.inf)
        self._offset_next = np.zeros(count, dtype=np.int64)
        self._turned = any(a.yaw_offset_deg != 0.0 for a in alignments)
        self._rotation = np.stack([a.rotation() for a in alignments])
        self._quaternion = np.stack([a.quaternion() for a in alignments])
        self._origin = np.stack([np.asarray(a.origin_ned_m, dtype=np.float64) for a in alignments])
        self._constants = np.zeros(gate_rows.CONSTANTS)
        self._constants[gate_rows.QUATERNION_TOLERANCE] = settings.quaternion_tolerance
        self._constants[gate_rows.CLOCK_JUMP_S] = settings.clock_jump_s
        self._constants[gate_rows.FUTURE_TOLERANCE_S] = settings.future_tolerance_s
        self._constants[gate_rows.STALE_AFTER_S] = settings.stale_after_s
        self.ros_minus_monotonic_ns = 0
        """ROS time (the wall clock's epoch, which ROS headers carry) minus the gateway's clock, kept
        current by the daemon when ``[mocap] ros_stamps = "ros_time"``; ROS-stamped samples are
        moved onto the gateway's clock by it. 0 (the default) takes ROS stamps as they are."""

    @property
    def count(self) -> int:
        """How many vehicles this gate checks."""
        return len(self._counters)

    def counters(self, row: int) -> Counter[str]:
        """Vehicle ``row``'s counts by reason (``accepted`` too); the live Counter, so others may add
        their own reasons (a frame's ``absent_from_frame``, the slot's ``superseded``)."""
        counters = self._counters[row]
        if self._accepted[row]:
            counters["accepted"] = int(self._accepted[row])
        return counters

    def clock_offset_s(self, row: int) -> float:
        """The learnt offset gateway clock - mocap clock for vehicle ``row`` (0 for a shared clock)."""
        floor = float(self._offsets[row].min()) if not self.settings.shared_clock else 0.0
        return floor if np.isfinite(floor) else 0.0

    def receive(self, samples: Samples, now: float) -> tuple[Accepted, list[tuple[int, PoseRejected]]]:
        """Check samples arriving at ``now``: the accepted ones converted, and (row, rejection) for
        the others (each counted)."""
        s = self.settings
        rows = samples.rows
        count = len(rows)
        seq = samples.seq
        if (clean := self._clean(samples, now)) is not None:  # the common case, compiled
            return clean, []
        rejected: list[tuple[int, PoseRejected]] = []
        alive = np.ones(count, dtype=np.bool_)

        def refuse(mask: BoolArray | bool, reason: str, describe: Callable[[int], str]) -> None:
            """Reject the live samples in ``mask``; ``describe(j)`` words sample j's fault."""
            bad = mask & alive
            if bad.any():
                for j in np.flatnonzero(bad):
                    self._counters[int(rows[j])][reason] += 1
                    rejected.append((int(rows[j]), PoseRejected(reason, describe(int(j)))))
                alive[bad] = False

        p, q = samples.position_m, samples.q_wxyz
        # The checks that need no state, for the whole batch at once; each reason is refused in
        # turn only when some sample fails one (a clean frame skips them all).
        finite = np.logical_and(np.isfinite(p).all(axis=1), np.isfinite(q).all(axis=1))
        q_live = q if finite.all() else np.where(finite[:, None], q, 0.0)
        # A component above 2 is no unit quaternion; checked first so a huge one cannot overflow the norm.
        small = np.abs(q_live).max(axis=1) <= 2.0
        q_small = q_live if small.all() else np.where(small[:, None], q_live, 0.0)
        norm = np.where(small, _norm(q_small), np.inf)
        unit = np.abs(norm - 1.0) <= s.quaternion_tolerance
        if not (finite & unit & samples.valid).all():
            refuse(~finite, "non_finite", lambda j: f"seq {seq} holds NaN or infinity")
            refuse(~unit, "non_unit_quaternion", lambda j: f"seq {seq} quaternion norm {norm[j]:.6f}")
            refuse(~samples.valid, "untracked", lambda j: f"seq {seq} is flagged as not tracked")

        capture_ns = samples.capture_time_ns
        if samples.ros_stamped:
            capture_ns -= self.ros_minus_monotonic_ns  # a ROS header's stamp, onto the gateway's clock
        capture_s = capture_ns * 1e-9
        offset_now = now - capture_s
        last_ns, has_last = self._last_ns[rows], self._has_last[rows]
        behind_s = (last_ns - float(capture_ns)) * 1e-9  # in floats: a hostile time cannot wrap int64
        jumped_back = alive & has_last & (behind_s > s.clock_jump_s)
        floor = np.full(count, np.inf)
        jumped_ahead: BoolArray | bool = False
        if not s.shared_clock:
            floor = self._offsets[rows].min(axis=1)
            jumped_ahead = alive & ~jumped_back & np.isfinite(floor) & (offset_now < floor - s.clock_jump_s)
        jumped = jumped_back | jumped_ahead
        if np.any(jumped):
            self._jumps[rows[jumped]] += 1
            restart = jumped & (self._jumps[rows] >= s.restart_after)
            refuse(
                jumped_back & ~restart,
                "reordered",
                lambda j: f"captured {behind_s[j]:.3f} s before the last accepted pose (a clock restart?)",
            )
            refuse(
                jumped_ahead & ~restart,
                "future",
                lambda j: f"captured {floor[j] - offset_now:.3f} s later than the learnt clock offset allows",
            )
            if restart.any():
                again = rows[restart]
                self._has_last[again] = has_last[restart] = False
                self._jumps[again] = 0
                self._offsets[again] = np.inf
                floor[restart] = np.inf
                for row in again:
                    self._counters[int(row)]["clock_restart"] += 1
        refuse(
            has_last & (capture_ns <= last_ns),
            "reordered",
            lambda j: f"seq {seq} captured at {capture_ns} ns, not after {last_ns[j]}",
        )
        if s.shared_clock:
            if capture_s > now + s.future_tolerance_s:
                refuse(True, "future", lambda j: f"seq {seq} captured {capture_s - now:.4f} s in the future")
            captured = np.full(count, capture_s)
        else:
            self._learn_offset(rows[alive], offset_now)
            captured = capture_s + np.minimum(floor, offset_now)
        age = now - captured
        refuse(
            age > s.stale_after_s,
            "stale",
            lambda j: f"seq {seq} is {age[j] * 1e3:.1f} ms old (limit {s.stale_after_s * 1e3:.0f} ms)",
        )
        if samples.frame_id not in KNOWN_FRAMES:
            refuse(True, "malformed", lambda j: f"seq {seq} has unknown frame id {samples.frame_id}")

        if alive.all():
            taken, accepted_p, accepted_q, accepted_s = rows, p, q / norm[:, None], captured
        elif not alive.any():
            nothing = rows[:0]
            return Accepted(nothing, captured[:0], p[:0], q[:0]), rejected
        else:
            keep = np.flatnonzero(alive)
            taken, accepted_p, accepted_q = rows[keep], p[keep], q[keep] / norm[keep, None]
            accepted_s = captured[keep]
        position, turned = self._to_ned(taken, accepted_p, accepted_q, samples.frame_id)
        self._took(taken, capture_ns)
        return Accepted(taken, accepted_s, position, turned), rejected

    def _clean(self, samples: Samples, now: float) -> Accepted | None:
        """The samples accepted when every one passes every check (gateway/gate_rows.py), with the
        gate's state moved on as the numpy path moves it; None when one does not (or the capture
        time or frame id is one only the numpy path can word), the state untouched."""
        capture_ns = samples.capture_time_ns
        if samples.ros_stamped:
            capture_ns -= self.ros_minus_monotonic_ns
        if samples.frame_id not in KNOWN_FRAMES or not _INT64_MIN <= capture_ns <= _INT64_MAX:
            return None
        rows = np.ascontiguousarray(samples.rows, dtype=np.int64)
        q, captured = np.empty((len(rows), 4)), np.empty(len(rows))
        if not gate_rows.clean_rows(
            rows,
            capture_ns,
            np.ascontiguousarray(samples.position_m, dtype=np.float64),
            np.ascontiguousarray(samples.q_wxyz, dtype=np.float64),
            np.ascontiguousarray(samples.valid, dtype=np.bool_),
            float(now),
            self._last_ns,
            self._has_last,
            self._offsets,
            self.settings.shared_clock,
            self._constants,
            q,
            captured,
        ):
            return None
        if not self.settings.shared_clock:
            self._learn_offset(rows, now - capture_ns * 1e-9)
        position, turned = self._to_ned(rows, samples.position_m, q, samples.frame_id)
        self._took(rows, capture_ns)
        return Accepted(rows, captured, position, turned)

    def _learn_offset(self, rows: IntArray, offset_s: float) -> None:
        """These rows saw arrival - capture = ``offset_s``: into each one's window (learnt clock only)."""
        self._offsets[rows, self._offset_next[rows]] = offset_s
        self._offset_next[rows] = (self._offset_next[rows] + 1) % self.settings.offset_window

    def _took(self, rows: IntArray, capture_ns: int) -> None:
        """These rows accepted a capture at ``capture_ns``: the order checks go on from it."""
        self._last_ns[rows] = capture_ns
        self._has_last[rows] = True
        self._jumps[rows] = 0
        self._accepted[rows] += 1

    def _to_ned(self, rows: IntArray, p: FloatArray, q: FloatArray, frame_id: int) -> tuple[FloatArray, FloatArray]:
        """Unit mocap poses as NED/FRD (w >= 0) in the flight frame of each vehicle's alignment."""
        position, turned = ned_from_frame(p, q, frame_id)
        if self._turned:
            position = np.einsum("kij,kj->ki", self._rotation[rows], position)
            turned = quaternion_multiply(self._quaternion[rows], turned)
            turned *= np.where(turned[:, :1] < 0, -1.0, 1.0)
        return position + self._origin[rows], turned


_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


def _norm(q: FloatArray) -> FloatArray:
    """Each row's norm (k, 4) -> (k,), its squares summed in order, as gateway/gate_rows.py sums them."""
    each = q * q
    return np.sqrt(each[:, 0] + each[:, 1] + each[:, 2] + each[:, 3])


class PoseIngest:
    """The gate for one body: row ``row`` of a ``FleetIngest`` (its own fleet of one by default)."""

    def __init__(
        self,
        settings: IngestSettings,
        alignment: MocapAlignment | None = None,
        *,
        fleet: FleetIngest | None = None,
        row: int = 0,
    ) -> None:
        self.fleet = fleet if fleet is not None else FleetIngest(settings, [alignment or MocapAlignment()])
        if not 0 <= row < self.fleet.count:
            raise ValueError(f"row {row} outside a fleet of {self.fleet.count}")
        self.settings = self.fleet.settings
        self.alignment = self.fleet.alignments[row]
        self.row = row
        self._cdr_seq = 0

    @property
    def counters(self) -> Counter[str]:
        """Counts by reason, ``accepted`` included (the fleet's live Counter for this vehicle)."""
        return self.fleet.counters(self.row)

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
        accepted, rejected = self.fleet.receive(Samples.of(self.row, wire), now)
        if rejected:
            return rejected[0][1]
        return Measurement(
            wire.seq, float(accepted.capture_s[0]), now, accepted.position_ned_m[0], accepted.q_wxyz_frd_to_ned[0]
        )

    @property
    def clock_offset_s(self) -> float:
        """The learnt offset gateway clock - mocap clock (0 for a shared clock)."""
        return self.fleet.clock_offset_s(self.row)
