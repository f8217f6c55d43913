"""A VICON-like simulated mocap source: samples the simulator's truth with a real system's artifacts.

Sans-IO: feed ``receive_truth(body, truth, now)`` as truth arrives, publish what
``poses_to_send(now)`` returns, and wake at ``get_timer()``. Every random draw comes from the
injected generator, so a seed reproduces a run exactly.

Theory of operation, per body:
  * Capture instants are multiples of 1/rate on the mocap clock (= sim time + clock_offset).
    When truth passes an instant, the pose there is interpolated between the two truth samples
    around it (linear position, normalised-lerp attitude) and converted to the world frame.
  * Each instant gets a frame number (``seq``), whether or not its frame survives, so a receiver
    can see gaps.
  * Artifacts, in order: burst occlusions (a Poisson process of occlusions with exponential
    durations; occluded frames are sent marked invalid, or not at all), Gaussian position and
    orientation noise, rare one-frame outliers (a jump of ``outlier_magnitude_m`` in a random
    direction), i.i.d. network dropouts, and a delivery delay of latency + U(0, jitter),
    never reordering a body's frames.
  * A gap in truth longer than ``max_truth_gap_s`` produces no frames (counted), since there is
    nothing true to show.
"""

from __future__ import annotations

import heapq
import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from mocap.frames import FloatArray, WorldFrame, pose_from_ned
from mocap.pose import PoseSample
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


def _quat_mul(a: FloatArray, b: FloatArray) -> FloatArray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def _small_rotation(rotation_vector: FloatArray) -> FloatArray:
    angle = float(np.linalg.norm(rotation_vector))
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = rotation_vector / angle
    return np.array([math.cos(angle / 2), *(math.sin(angle / 2) * axis)])


@dataclass(slots=True)
class _BodyState:
    last_truth: TruthSample | None = None
    next_capture_ns: int | None = None
    seq: int = 0
    occluded_until_ns: int = -1
    last_release_s: float = -math.inf


class SimulatedMocap:
    """The simulated system for a set of bodies (see the module docstring)."""

    def __init__(self, params: SimSourceParams, bodies: list[str], rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._period_ns = round(1e9 / params.rate_hz)
        self._bodies = {body: _BodyState() for body in bodies}
        self._pending: list[tuple[float, int, PoseSample]] = []
        self._order = 0
        self.counters: Counter[str] = Counter()

    def receive_truth(self, body: str, truth: TruthSample, now: float) -> None:
        """Take one truth sample of ``body`` arriving at ``now`` (monotonic s)."""
        state = self._bodies.get(body)
        if state is None:
            self.counters["truth_unknown_body"] += 1
            return
        t_ns = truth.sim_time_ns + self.params.clock_offset_ns
        previous = state.last_truth
        if previous is not None and truth.sim_time_ns <= previous.sim_time_ns:
            self.counters["truth_not_increasing"] += 1
            return
        state.last_truth = truth
        if previous is None or state.next_capture_ns is None:
            state.next_capture_ns = -(-t_ns // self._period_ns) * self._period_ns
            if state.next_capture_ns == t_ns:
                self._capture(body, state, truth, truth, 1.0, t_ns, now)
            return
        t0_ns = previous.sim_time_ns + self.params.clock_offset_ns
        if (t_ns - t0_ns) * 1e-9 > self.params.max_truth_gap_s:
            skipped = (t_ns - state.next_capture_ns) // self._period_ns + 1
            self.counters["truth_gap_frames_skipped"] += max(0, skipped)
            state.seq = (state.seq + max(0, skipped)) % 2**32
            state.next_capture_ns = -(-t_ns // self._period_ns) * self._period_ns
            return
        while state.next_capture_ns <= t_ns:
            alpha = (state.next_capture_ns - t0_ns) / (t_ns - t0_ns)
            self._capture(body, state, previous, truth, alpha, state.next_capture_ns, now)

    def _capture(
        self, body: str, state: _BodyState, a: TruthSample, b: TruthSample, alpha: float, capture_ns: int, now: float
    ) -> None:
        p = self.params
        rng = self._rng
        seq = state.seq
        state.seq = (state.seq + 1) % 2**32
        state.next_capture_ns = capture_ns + self._period_ns
        self.counters["frames_captured"] += 1
        if capture_ns >= state.occluded_until_ns and rng.random() < p.occlusion_rate_per_s * self._period_ns * 1e-9:
            state.occluded_until_ns = capture_ns + round(rng.exponential(p.occlusion_mean_duration_s) * 1e9)
        occluded = capture_ns < state.occluded_until_ns
        position = (1 - alpha) * a.position_ned_m + alpha * b.position_ned_m
        qa, qb = a.q_wxyz_frd_to_ned, b.q_wxyz_frd_to_ned
        q = (1 - alpha) * qa + alpha * (qb if float(qa @ qb) >= 0 else -qb)
        position_f, q_f = pose_from_ned(position, q / np.linalg.norm(q), p.frame)
        position_f = position_f + rng.normal(0.0, p.position_noise_std_m, 3)
        q_f = _quat_mul(q_f, _small_rotation(rng.normal(0.0, p.orientation_noise_std_rad, 3)))
        if rng.random() < p.outlier_probability:
            direction = rng.normal(size=3)
            position_f = position_f + p.outlier_magnitude_m * direction / np.linalg.norm(direction)
            self.counters["outliers_injected"] += 1
        if rng.random() < p.dropout_probability:
            self.counters["frames_dropped"] += 1
            return
        if occluded:
            self.counters["frames_occluded"] += 1
            if not p.report_occluded:
                return
        release = max(state.last_release_s, now + p.latency_s + rng.uniform(0.0, p.jitter_s))
        state.last_release_s = release
        sample = PoseSample(
            body=body,
            seq=seq,
            capture_time_ns=capture_ns,
            position_m=position_f,
            q_wxyz=q_f / np.linalg.norm(q_f),
            frame=p.frame,
            valid=not occluded,
        )
        heapq.heappush(self._pending, (release, self._order, sample))
        self._order += 1

    def get_timer(self) -> float | None:
        """When the next frame is due for delivery (monotonic s), or None."""
        return self._pending[0][0] if self._pending else None

    def poses_to_send(self, now: float) -> list[PoseSample]:
        """Every frame due at or before ``now``, in delivery order."""
        due = []
        while self._pending and self._pending[0][0] <= now:
            due.append(heapq.heappop(self._pending)[2])
        self.counters["frames_released"] += len(due)
        return due
