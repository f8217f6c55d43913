"""Position and velocity from mocap poses: a constant-velocity Kalman filter with outlier gating. Pure.

Mocap gives no velocity (the paper "estimates v"), so each axis runs the same two-state filter
[p, v] driven by white acceleration of density ``accel_noise_m_s2``², with measurement noise
``position_noise_m``. All axes share one covariance, since their noises are equal. A measurement
whose innovation is both beyond the chi-square gate and larger than ``gate_floor_m`` is an outlier:
counted and skipped. ``reset_after`` outliers in a row mean the body really moved (or the filter
is wrong), so the filter restarts at the measurement. Attitude is the newest accepted pose's.

The controller's expected acceleration (``set_acceleration``) shapes the extrapolation past the
newest pose, so a gap in the poses is bridged on the model. Each expected acceleration takes
effect when its setpoint reaches the vehicle (its send time + the link latency), and is held
until the next one does: over a delayed link the vehicle is still flying the setpoints already
in flight, and the extrapolation integrates exactly those (``held_segments``). ``predict(t)``
extrapolates to the moment a setpoint will act (pose age + link latency + half the hold
interval), the quantity the controller should see.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from gateway.control.setpoints import Estimate
from gateway.ingest import Measurement
from mhg_geometry.rotations import FloatArray, IntArray

MAX_MODEL_EXTRAPOLATION_S = 0.25
"""Beyond this the prediction coasts at constant velocity: the expected acceleration is the
controller's own, and feeding it back for long would let the estimate chase itself."""

CHI2_3DOF_999 = 16.27
"""99.9% quantile of chi-square with 3 degrees of freedom."""


COMMAND_HISTORY = 32
"""Commands kept for the extrapolation: two seconds at 16 Hz, far beyond any usable link latency."""


def hold_from(history: deque[tuple[float, FloatArray]], effective_s: float, value: FloatArray) -> None:
    """Append ``value``, held from ``effective_s`` on; never before the newest entry's time, so the
    history stays in time order when the measured latency shrinks."""
    last = history[-1][0] if history else -math.inf
    history.append((max(effective_s, last), np.array(value, dtype=float)))


def held_segments(history: Sequence[tuple[float, FloatArray]], t0: float, t1: float) -> list[tuple[float, FloatArray]]:
    """(duration, value) pieces covering [t0, t1] when each value of ``history`` ((effective time,
    value), in time order) holds from its effective time until the next one's. Before the first
    effective time the first value holds (nothing older is known); empty if t1 <= t0 or no history."""
    if t1 <= t0 or not history:
        return []
    i = 0
    while i + 1 < len(history) and history[i + 1][0] <= t0:
        i += 1
    pieces: list[tuple[float, FloatArray]] = []
    t = t0
    while t < t1:
        end = min(history[i + 1][0] if i + 1 < len(history) else math.inf, t1)
        if end > t:
            pieces.append((end - t, history[i][1]))
        t = end
        i += 1
        if i >= len(history):
            break
    return pieces


@dataclass(frozen=True, slots=True)
class EstimatorSettings:
    """Filter noises and gating."""

    accel_noise_m_s2: float = 1.0
    position_noise_m: float = 0.0005
    gate_floor_m: float = 0.01
    reset_after: int = 5
    initial_velocity_std_m_s: float = 1.0


class Outcome(StrEnum):
    """What the filter did with a measurement (the value is its counter's name)."""

    INITIALISED = "initialised"
    ACCEPTED = "accepted"
    OUTLIER = "outlier"
    RESET = "reset"


@dataclass(frozen=True, slots=True)
class Verdict:
    """What the filter did with a measurement, and how far it was from the prediction."""

    outcome: Outcome
    innovation_m: float


OUTCOMES = (Outcome.INITIALISED, Outcome.ACCEPTED, Outcome.OUTLIER, Outcome.RESET)
"""``FleetEstimator.update``'s outcome codes, by index."""
_INITIALISED, _ACCEPTED, _OUTLIER, _RESET = range(4)


class FleetEstimator:
    """The filter of ``count`` bodies as arrays (see the module docstring); any set of them is
    updated in one pass: a mocap frame's rows for the whole fleet, or one vehicle's pose."""

    def __init__(self, settings: EstimatorSettings, count: int) -> None:
        if count < 1:
            raise ValueError(f"count must be at least 1, got {count}")
        self.settings = settings
        self._counters: list[Counter[str]] = [Counter() for _ in range(count)]
        self._accepted = np.zeros(count, dtype=np.int64)
        self.initialised = np.zeros(count, dtype=np.bool_)
        self.position = np.zeros((count, 3))
        self.velocity = np.zeros((count, 3))
        self._p00 = np.zeros(count)  # the shared per-axis covariance [[p00, p01], [p01, p11]]
        self._p01 = np.zeros(count)
        self._p11 = np.zeros(count)
        self.capture_s = np.zeros(count)
        """Capture time of each body's newest taken pose."""
        self.arrival_s = np.full(count, -np.inf)
        """Its arrival on the gateway's clock."""
        self.measured_ned_m = np.zeros((count, 3))
        """Its position as measured (unfiltered)."""
        self.q_wxyz = np.tile([1.0, 0.0, 0.0, 0.0], (count, 1))
        """Its attitude."""
        self._streak = np.zeros(count, dtype=np.int64)
        self.commands: list[deque[tuple[float, FloatArray]]] = [deque(maxlen=COMMAND_HISTORY) for _ in range(count)]

    @property
    def count(self) -> int:
        """How many bodies this filter tracks."""
        return len(self._counters)

    def counters(self, row: int) -> Counter[str]:
        """Body ``row``'s outcomes counted by name (the live Counter)."""
        counters = self._counters[row]
        if self._accepted[row]:
            counters[Outcome.ACCEPTED] = int(self._accepted[row])
        return counters

    def position_std_m(self, row: int) -> float:
        """Standard deviation of body ``row``'s position estimate per axis at its last update."""
        return math.sqrt(float(self._p00[row]))

    def update(
        self, rows: IntArray, capture_s: FloatArray, position_ned_m: FloatArray, q_wxyz: FloatArray, arrival_s: float
    ) -> tuple[IntArray, FloatArray]:
        """Fuse one measurement per row (distinct rows; captures must increase per body, older ones
        are refused as outliers). Returns each row's outcome code (an index into OUTCOMES) and its
        distance from the prediction (m)."""
        s = self.settings
        count = len(rows)
        code = np.full(count, _ACCEPTED)
        distance = np.zeros(count)
        started = ~self.initialised[rows]
        dt = capture_s - self.capture_s[rows]
        disordered = ~started & (dt <= 0)
        code[disordered] = _OUTLIER
        live = ~started & ~disordered
        noise = s.accel_noise_m_s2**2
        p00, p01, p11 = self._p00[rows], self._p01[rows], self._p11[rows]
        a = p00 + 2 * p01 * dt + p11 * dt**2 + noise * dt**3 / 3
        b = p01 + p11 * dt + noise * dt**2 / 2
        c = p11 + noise * dt
        predicted = self.position[rows] + self.velocity[rows] * dt[:, None]
        innovation = position_ned_m - predicted
        variance = a + s.position_noise_m**2
        squared = (innovation**2).sum(axis=1)
        distance = np.where(live, np.sqrt(squared), 0.0)
        gated = live & (squared / variance > CHI2_3DOF_999) & (distance > s.gate_floor_m)
        if gated.any():
            self._streak[rows[gated]] += 1
            reset = gated & (self._streak[rows] >= s.reset_after)
            code[gated] = _OUTLIER
            code[reset] = _RESET
        fused = live & ~gated
        take = rows[fused]
        gain_p, gain_v = a[fused] / variance[fused], b[fused] / variance[fused]
        self.position[take] = predicted[fused] + gain_p[:, None] * innovation[fused]
        self.velocity[take] = self.velocity[take] + gain_v[:, None] * innovation[fused]
        self._p00[take] = a[fused] - gain_p * a[fused]
        self._p01[take] = b[fused] - gain_p * b[fused]
        self._p11[take] = c[fused] - gain_v * b[fused]
        self._accepted[take] += 1
        fresh = started | (code == _RESET)
        code[started] = _INITIALISED
        anew = rows[fresh]
        self.initialised[anew] = True
        self.position[anew] = position_ned_m[fresh]
        self.velocity[anew] = 0.0
        self._p00[anew] = s.position_noise_m**2
        self._p01[anew] = 0.0
        self._p11[anew] = s.initial_velocity_std_m_s**2
        taken = fused | fresh
        kept = rows[taken]
        self.capture_s[kept] = capture_s[taken]
        self.arrival_s[kept] = arrival_s
        self.measured_ned_m[kept] = position_ned_m[taken]
        self.q_wxyz[kept] = q_wxyz[taken]
        self._streak[kept] = 0
        if not fused.all():
            for j in np.flatnonzero(~fused):
                self._counters[int(rows[j])]["out_of_order" if disordered[j] else OUTCOMES[code[j]]] += 1
        return code, distance

    def predict(self, row: int, t: float) -> Estimate | None:
        """Body ``row``'s state extrapolated to time ``t`` on the held accelerations, then at
        constant velocity; None before its first pose."""
        if not self.initialised[row]:
            return None
        t_pose = float(self.capture_s[row])
        dt = t - t_pose
        lead = min(dt, MAX_MODEL_EXTRAPOLATION_S)  # trust the model's acceleration only so far ahead
        position, velocity = self.position[row] + self.velocity[row] * dt, self.velocity[row].copy()
        elapsed = 0.0
        for duration, accel in held_segments(self.commands[row], t_pose, t_pose + lead):
            position += accel * duration * (dt - elapsed - 0.5 * duration)  # then coasts to t
            velocity += accel * duration
            elapsed += duration
        return Estimate(position, velocity, self.q_wxyz[row].copy())


class PoseEstimator:
    """The filter for one body: row ``row`` of a ``FleetEstimator`` (its own fleet of one by default)."""

    def __init__(
        self, settings: EstimatorSettings | None = None, *, fleet: FleetEstimator | None = None, row: int = 0
    ) -> None:
        self.fleet = fleet if fleet is not None else FleetEstimator(settings or EstimatorSettings(), 1)
        if not 0 <= row < self.fleet.count:
            raise ValueError(f"row {row} outside a fleet of {self.fleet.count}")
        self.settings = self.fleet.settings
        self.row = row
        self._rows = np.array([row])

    @property
    def counters(self) -> Counter[str]:
        """Outcomes counted by name."""
        return self.fleet.counters(self.row)

    def set_acceleration(self, accel_ned_m_s2: FloatArray, effective_s: float = -math.inf) -> None:
        """The acceleration the controller expects (its force state / m) from ``effective_s`` on
        (when its setpoint reaches the vehicle; by default at once). It shapes only the
        extrapolation past the newest pose (``predict``), so gaps and the look-ahead follow the
        model; the filter's own update stays a constant-velocity one, free of the control loop."""
        if np.all(np.isfinite(accel_ned_m_s2)):
            hold_from(self.fleet.commands[self.row], effective_s, accel_ned_m_s2)

    @property
    def initialised(self) -> bool:
        """Whether any pose has been taken."""
        return bool(self.fleet.initialised[self.row])

    @property
    def last_capture_s(self) -> float:
        """Capture time of the newest accepted pose."""
        return float(self.fleet.capture_s[self.row])

    @property
    def last_arrival_s(self) -> float:
        """When the newest accepted pose arrived (-inf before the first)."""
        return float(self.fleet.arrival_s[self.row])

    @property
    def last_measured_ned_m(self) -> FloatArray | None:
        """The newest accepted pose's measured position (None before the first)."""
        return self.fleet.measured_ned_m[self.row].copy() if self.initialised else None

    @property
    def position_std_m(self) -> float:
        """Standard deviation of the position estimate per axis at the last update."""
        return self.fleet.position_std_m(self.row)

    def update(self, m: Measurement) -> Verdict:
        """Fuse one measurement (captures must increase; older ones are refused as outliers)."""
        code, distance = self.fleet.update(
            self._rows, np.array([m.capture_s]), m.position_ned_m[None], m.q_wxyz_frd_to_ned[None], m.arrival_s
        )
        return Verdict(OUTCOMES[code[0]], float(distance[0]))

    def predict(self, t: float) -> Estimate | None:
        """The state extrapolated to time ``t``, or None before the first pose."""
        return self.fleet.predict(self.row, t)
