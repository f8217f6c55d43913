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
from mhg_geometry.rotations import FloatArray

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

    @property
    def taken(self) -> bool:
        """The measurement is now the filter's newest pose (everything but an outlier)."""
        return self is not Outcome.OUTLIER


@dataclass(frozen=True, slots=True)
class Verdict:
    """What the filter did with a measurement, and how far it was from the prediction."""

    outcome: Outcome
    innovation_m: float


class PoseEstimator:
    """The filter for one body (see the module docstring)."""

    def __init__(self, settings: EstimatorSettings | None = None) -> None:
        self.settings = settings or EstimatorSettings()
        self.counters: Counter[str] = Counter()
        self._x: FloatArray | None = None  # (2, 3): position row, velocity row
        self._p = np.zeros((2, 2))
        self._t = 0.0
        self._q = np.array([1.0, 0.0, 0.0, 0.0])
        self._outliers_in_a_row = 0
        self._commands: deque[tuple[float, FloatArray]] = deque(maxlen=COMMAND_HISTORY)

    def set_acceleration(self, accel_ned_m_s2: FloatArray, effective_s: float = -math.inf) -> None:
        """The acceleration the controller expects (its force state / m) from ``effective_s`` on
        (when its setpoint reaches the vehicle; by default at once). It shapes only the
        extrapolation past the newest pose (``predict``), so gaps and the look-ahead follow the
        model; the filter's own update stays a constant-velocity one, free of the control loop."""
        if np.all(np.isfinite(accel_ned_m_s2)):
            hold_from(self._commands, effective_s, accel_ned_m_s2)

    @property
    def initialised(self) -> bool:
        """Whether any pose has been taken."""
        return self._x is not None

    @property
    def last_capture_s(self) -> float:
        """Capture time of the newest accepted pose."""
        return self._t

    @property
    def position_std_m(self) -> float:
        """Standard deviation of the position estimate per axis at the last update."""
        return float(np.sqrt(self._p[0, 0]))

    def _start(self, m: Measurement) -> None:
        s = self.settings
        self._x = np.vstack((m.position_ned_m, np.zeros(3)))
        self._p = np.diag([s.position_noise_m**2, s.initial_velocity_std_m_s**2])
        self._t = m.capture_s
        self._q = m.q_wxyz_frd_to_ned
        self._outliers_in_a_row = 0

    def update(self, m: Measurement) -> Verdict:
        """Fuse one measurement (captures must increase; older ones are refused as outliers)."""
        s = self.settings
        if self._x is None:
            self._start(m)
            self.counters[Outcome.INITIALISED] += 1
            return Verdict(Outcome.INITIALISED, 0.0)
        dt = m.capture_s - self._t
        if dt <= 0:
            self.counters["out_of_order"] += 1
            return Verdict(Outcome.OUTLIER, 0.0)
        f = np.array([[1.0, dt], [0.0, 1.0]])
        q = s.accel_noise_m_s2**2 * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        x_pred = f @ self._x
        p_pred = f @ self._p @ f.T + q
        innovation = m.position_ned_m - x_pred[0]
        variance = p_pred[0, 0] + s.position_noise_m**2
        distance = float(np.linalg.norm(innovation))
        if float(innovation @ innovation) / variance > CHI2_3DOF_999 and distance > s.gate_floor_m:
            self._outliers_in_a_row += 1
            if self._outliers_in_a_row >= s.reset_after:
                self._start(m)
                self.counters[Outcome.RESET] += 1
                return Verdict(Outcome.RESET, distance)
            self.counters[Outcome.OUTLIER] += 1
            return Verdict(Outcome.OUTLIER, distance)
        gain = p_pred[:, 0] / variance  # (2,)
        self._x = x_pred + np.outer(gain, innovation)
        self._p = p_pred - np.outer(gain, p_pred[0, :])
        self._t = m.capture_s
        self._q = m.q_wxyz_frd_to_ned
        self._outliers_in_a_row = 0
        self.counters[Outcome.ACCEPTED] += 1
        return Verdict(Outcome.ACCEPTED, distance)

    def predict(self, t: float) -> Estimate | None:
        """The state extrapolated to time ``t`` (constant velocity), or None before the first pose."""
        if self._x is None:
            return None
        dt = t - self._t
        lead = min(dt, MAX_MODEL_EXTRAPOLATION_S)  # trust the model's acceleration only so far ahead
        position, velocity = self._x[0] + self._x[1] * dt, self._x[1].copy()
        elapsed = 0.0
        for duration, accel in held_segments(self._commands, self._t, self._t + lead):
            position += accel * duration * (dt - elapsed - 0.5 * duration)  # then coasts to t
            velocity += accel * duration
            elapsed += duration
        return Estimate(position, velocity, self._q.copy())
