"""A VICON-like simulated mocap source: samples the simulator's truth with a real system's artifacts.

Sans-IO: feed ``receive_truth(body, truth, now)`` as truth arrives, publish what
``frames_to_send(now)`` returns, and wake at ``get_timer()``. Every random draw comes from the
injected generator, so a seed reproduces a run exactly.

Theory of operation. Like a real system, it captures every body at once and delivers frames
(mocap/frame.py), and it works on arrays over bodies, so 100 bodies cost about what one does:
  * Capture instants are multiples of 1/rate on the mocap clock (= sim time + clock_offset).
    An instant is captured once every live body's truth has passed it (a body whose truth is
    ``max_truth_gap_s`` behind the newest is not live: a dead vehicle does not hold up the
    others). Each body's pose there is interpolated between the two truth samples around it,
    from a short per-body history (linear position, normalised-lerp attitude), and expressed in
    the world frame.
  * The frame number is the instant's index on the mocap clock (instant / period, u32), so a
    receiver sees gaps whether or not a frame survives.
  * Artifacts: per body, burst occlusions (a Poisson process of occlusions with exponential
    durations; occluded bodies are sent marked invalid, or left out), Gaussian position and
    orientation noise and rare one-frame outliers (a jump of ``outlier_magnitude_m`` in a
    random direction); per frame, i.i.d. network dropouts (the datagram carrying the frame is
    lost) and a delivery delay of latency + U(0, jitter) after the capture instant, never
    reordering frames.
  * Delivery is timed from the capture instant, as a real system's cameras are on their own
    clock, not from when the truth happened to arrive: the simulator's truth reaches this process
    a varying while after its instant (a loaded simulator publishes late, then two steps at once),
    and timing from the arrival would pass that jitter on as bunched frames. The instant is put on
    the receiving clock by ``DeliveryClock`` (the smallest truth delay lately seen); a frame whose
    truth came later than its delivery time leaves as soon as it is captured (counted,
    ``frames_late``).
  * A body whose truth has a hole longer than ``max_truth_gap_s`` around an instant is left out
    of that frame (counted), since there is nothing true to show.
"""

from __future__ import annotations

import heapq
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mhg_geometry.frames import frame_from_ned
from mhg_geometry.rotations import FloatArray, quaternion_from_rotation_vector, quaternion_multiply
from mocap.frame import MocapFrame
from mocap.frames import WorldFrame
from mocap.wire import TruthSample


@dataclass(frozen=True, slots=True)
class SimSourceParams:
    """The artifacts of the simulated system. Defaults are those of a good lab system."""

    rate_hz: float = 200.0
    position_noise_std_m: float = 0.0002
    orientation_noise_std_rad: float = math.radians(0.2)
    latency_s: float = 0.004
    jitter_s: float = 0.001
    dropout_probability: float = 0.002
    occlusion_rate_per_s: float = 0.05
    occlusion_mean_duration_s: float = 0.1
    report_occluded: bool = True
    outlier_probability: float = 0.001
    outlier_magnitude_m: float = 0.03
    frame: WorldFrame = WorldFrame.Z_UP
    clock_offset_ns: int = 0
    max_truth_gap_s: float = 0.05

    @classmethod
    def perfect(cls, frame: WorldFrame = WorldFrame.Z_UP) -> SimSourceParams:
        """No noise, latency, jitter, dropouts, occlusions or outliers: truth at the frame rate."""
        return cls(
            frame=frame,
            position_noise_std_m=0.0,
            orientation_noise_std_rad=0.0,
            latency_s=0.0,
            jitter_s=0.0,
            dropout_probability=0.0,
            occlusion_rate_per_s=0.0,
            outlier_probability=0.0,
        )

    def __post_init__(self) -> None:
        checks = {
            "rate_hz": 50.0 <= self.rate_hz <= 360.0,
            "position_noise_std_m": self.position_noise_std_m >= 0,
            "orientation_noise_std_rad": self.orientation_noise_std_rad >= 0,
            "latency_s": self.latency_s >= 0,
            "jitter_s": self.jitter_s >= 0,
            "dropout_probability": 0 <= self.dropout_probability < 1,
            "occlusion_rate_per_s": self.occlusion_rate_per_s >= 0,
            "occlusion_mean_duration_s": self.occlusion_mean_duration_s > 0,
            "outlier_probability": 0 <= self.outlier_probability < 1,
            "outlier_magnitude_m": self.outlier_magnitude_m >= 0,
            "max_truth_gap_s": self.max_truth_gap_s > 0,
        }
        rules = {
            "rate_hz": "must lie in 50..360 Hz",
            "dropout_probability": "must lie in [0, 1)",
            "outlier_probability": "must lie in [0, 1)",
            "occlusion_mean_duration_s": "must be positive",
            "max_truth_gap_s": "must be positive",
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"{name} = {getattr(self, name)} {rules.get(name, 'must be >= 0')}")


HISTORY = 4
"""Truth samples kept per body: enough to bracket an instant when one body's truth runs a few
samples ahead of another's (they arrive as separate messages)."""
_NEVER = np.iinfo(np.int64).min // 2


DELIVERY_WINDOW_S = 2.0
"""How far back ``DeliveryClock`` looks for the smallest truth delay: long enough to hold a
quick delivery through a loaded second, short enough to follow a simulator that paused."""


class DeliveryClock:
    """Maps instants of the mocap clock onto the receiving (monotonic) clock: the smallest of
    ``now - instant`` over the last ``DELIVERY_WINDOW_S`` of arrivals, kept as the minima of
    quarter windows so that it follows a clock that jumped (a simulator paused or restarted)."""

    def __init__(self) -> None:
        self._bucket_s = DELIVERY_WINDOW_S / 4
        self._minima: list[tuple[int, float]] = []  # (bucket number, smallest offset in it)

    def observe(self, instant_s: float, now: float) -> None:
        """A truth sample of ``instant_s`` (mocap clock) arrived at ``now`` (receiving clock)."""
        offset, bucket = now - instant_s, math.floor(now / self._bucket_s)
        if self._minima and self._minima[-1][0] == bucket:
            if offset < self._minima[-1][1]:
                self._minima[-1] = (bucket, offset)
        else:
            self._minima.append((bucket, offset))
            self._minima = [m for m in self._minima if m[0] > bucket - 4]

    def local(self, instant_s: float) -> float:
        """``instant_s`` on the receiving clock (the instant itself before any arrival)."""
        return instant_s + min((m[1] for m in self._minima), default=0.0)


class SimulatedMocap:
    """The simulated system for a set of bodies (see the module docstring)."""

    def __init__(self, params: SimSourceParams, bodies: list[str], rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._period_ns = round(1e9 / params.rate_hz)
        self._names = tuple(bodies)
        self._row = {body: i for i, body in enumerate(bodies)}
        n = len(bodies)
        self._t_ns = np.full((n, HISTORY), _NEVER, dtype=np.int64)  # mocap clock, oldest first
        self._p = np.zeros((n, HISTORY, 3))
        self._q = np.tile([1.0, 0.0, 0.0, 0.0], (n, HISTORY, 1))
        self._occluded_until_ns = np.full(n, _NEVER, dtype=np.int64)
        self._next_capture_ns: int | None = None
        self._pending: list[tuple[float, int, MocapFrame]] = []
        self._order = 0
        self._last_release_s = -math.inf
        self._delivery = DeliveryClock()
        self.counters: Counter[str] = Counter()

    def receive_truth(self, body: str, truth: TruthSample, now: float) -> None:
        """Take one truth sample of ``body`` arriving at ``now`` (monotonic s)."""
        self.receive_states((body,), truth.sim_time_ns, truth.position_ned_m[None], truth.q_wxyz_frd_to_ned[None], now)

    def receive_states(
        self, bodies: Sequence[str], sim_time_ns: int, positions_ned_m: FloatArray, q_wxyz: FloatArray, now: float
    ) -> None:
        """Take the true poses (k, 3) and (k, 4) of ``bodies`` at one sim instant (a sim/truth
        frame), arriving at ``now`` (monotonic s): every body's history moves at once."""
        rows = [self._row.get(body, -1) for body in bodies]
        unknown = rows.count(-1)
        if unknown:
            self.counters["truth_unknown_body"] += unknown
        source = np.array([k for k, row in enumerate(rows) if row >= 0], dtype=np.intp)
        if len(source) == 0:
            return
        target = np.array(rows, dtype=np.intp)[source]
        t_ns = sim_time_ns + self.params.clock_offset_ns
        self._delivery.observe(t_ns * 1e-9, now)
        fresh = t_ns > self._t_ns[target, -1]
        if not np.all(fresh):
            self.counters["truth_not_increasing"] += int(np.count_nonzero(~fresh))
            source, target = source[fresh], target[fresh]
            if len(source) == 0:
                return
        # Truth short of the next instant cannot make that instant ready (nor retire a laggard
        # so that it becomes ready): the common case, skipped cheaply.
        ready_unchanged = self._next_capture_ns is not None and t_ns < self._next_capture_ns
        self._t_ns[target, :-1] = self._t_ns[target, 1:]
        self._p[target, :-1] = self._p[target, 1:]
        self._q[target, :-1] = self._q[target, 1:]
        self._t_ns[target, -1] = t_ns
        self._p[target, -1] = positions_ned_m[source]
        self._q[target, -1] = q_wxyz[source]
        if not ready_unchanged:
            self._capture_due(now)

    def _capture_due(self, now: float) -> None:
        latest = self._t_ns[:, -1]
        newest = int(latest.max())
        live = latest >= newest - round(self.params.max_truth_gap_s * 1e9)
        ready = int(latest[live].min())
        if self._next_capture_ns is None:
            self._next_capture_ns = -(-ready // self._period_ns) * self._period_ns
        if ready - self._next_capture_ns > round(self.params.max_truth_gap_s * 1e9):
            # Every body's truth jumped (the simulator paused or restarted): nothing true to show between.
            skipped = (ready - self._next_capture_ns) // self._period_ns
            self.counters["truth_gap_frames_skipped"] += skipped
            self._next_capture_ns += skipped * self._period_ns
        while self._next_capture_ns <= ready:
            self._capture(self._next_capture_ns, live, now)
            self._next_capture_ns += self._period_ns

    def _capture(self, capture_ns: int, live: np.ndarray, now: float) -> None:
        p = self.params
        rng = self._rng
        self.counters["frames_captured"] += 1
        t = self._t_ns
        rows = np.arange(len(self._names))
        # Per body, the last sample at or before the instant (j) and the one after it (j1); on an
        # exact hit both are that sample. Unfilled history slots (_NEVER) count as "before".
        count = (t <= capture_ns).sum(axis=1)
        j = np.maximum(count - 1, 0)
        exact = (count > 0) & (t[rows, j] == capture_ns)
        j1 = np.where(exact, j, np.minimum(j + 1, HISTORY - 1))
        t0, t1 = t[rows, j], t[rows, j1]
        bracketed = live & (exact | ((count > 0) & (count < HISTORY) & (t0 > _NEVER)))
        hole = bracketed & ~exact & ((t1 - t0) > round(p.max_truth_gap_s * 1e9))
        self.counters["truth_gap_frames_skipped"] += int(np.count_nonzero(hole))
        self.counters["truth_history_missed"] += int(np.count_nonzero(live & ~bracketed))
        take = np.flatnonzero(bracketed & ~hole)
        if take.size == 0:
            return
        j, j1, t0, t1 = j[take], j1[take], t0[take], t1[take]
        span = np.where(t1 > t0, t1 - t0, 1)
        alpha = ((capture_ns - t0) / span)[:, None]
        position = (1 - alpha) * self._p[take, j] + alpha * self._p[take, j1]
        qa, qb = self._q[take, j], self._q[take, j1]
        qb = np.where(np.einsum("ij,ij->i", qa, qb)[:, None] >= 0, qb, -qb)
        q = (1 - alpha) * qa + alpha * qb
        q /= np.linalg.norm(q, axis=1)[:, None]
        n = take.size
        starts = (capture_ns >= self._occluded_until_ns[take]) & (
            rng.random(n) < p.occlusion_rate_per_s * self._period_ns * 1e-9
        )
        if starts.any():
            lengths = rng.exponential(p.occlusion_mean_duration_s, int(starts.sum())) * 1e9
            self._occluded_until_ns[take[starts]] = capture_ns + np.round(lengths).astype(np.int64)
        occluded = capture_ns < self._occluded_until_ns[take]
        position_f, q_f = frame_from_ned(position, q, int(p.frame))
        position_f += rng.normal(0.0, p.position_noise_std_m, (n, 3))
        q_f = quaternion_multiply(
            q_f, quaternion_from_rotation_vector(rng.normal(0.0, p.orientation_noise_std_rad, (n, 3)))
        )
        jumps = rng.random(n) < p.outlier_probability
        if jumps.any():
            direction = rng.normal(size=(int(jumps.sum()), 3))
            position_f[jumps] += p.outlier_magnitude_m * direction / np.linalg.norm(direction, axis=1)[:, None]
            self.counters["outliers_injected"] += int(jumps.sum())
        if rng.random() < p.dropout_probability:
            self.counters["frames_dropped"] += 1
            return
        self.counters["bodies_occluded"] += int(occluded.sum())
        keep = np.ones(n, dtype=bool) if p.report_occluded else ~occluded
        if not keep.any():
            return
        q_f = q_f[keep] / np.linalg.norm(q_f[keep], axis=1)[:, None]
        q_f *= np.where(q_f[:, :1] < 0, -1.0, 1.0)  # w >= 0, as every other encoder writes it
        due = self._delivery.local(capture_ns * 1e-9) + p.latency_s + rng.uniform(0.0, p.jitter_s)
        if due < now:
            self.counters["frames_late"] += 1
        release = max(self._last_release_s, due, now)
        self._last_release_s = release
        frame = MocapFrame(
            number=(capture_ns // self._period_ns) % 2**32,
            capture_time_ns=capture_ns,
            frame=p.frame,
            names=tuple(self._names[i] for i in take[keep]),
            positions_m=position_f[keep],
            q_wxyz=q_f,
            valid=~occluded[keep],
            quality=np.full(int(keep.sum()), 255, dtype=np.uint8),
        )
        heapq.heappush(self._pending, (release, self._order, frame))
        self._order += 1

    def get_timer(self) -> float | None:
        """When the next frame is due for delivery (monotonic s), or None."""
        return self._pending[0][0] if self._pending else None

    def frames_to_send(self, now: float) -> list[MocapFrame]:
        """Every frame due at or before ``now``, in delivery order."""
        due = []
        while self._pending and self._pending[0][0] <= now:
            due.append(heapq.heappop(self._pending)[2])
        self.counters["frames_released"] += len(due)
        return due
