"""Position and velocity from mocap poses: a constant-velocity Kalman filter with outlier gating. Pure.

Mocap gives no velocity (the paper "estimates v"), so each axis runs the same two-state filter
[p, v] driven by white acceleration of density ``accel_noise_m_s2``², with measurement noise
``position_noise_m``. All axes share one covariance, since their noises are equal. A measurement
whose innovation is both beyond the chi-square gate and larger than ``gate_floor_m`` is an outlier:
counted and skipped. ``reset_after`` outliers in a row mean the body really moved (or the filter
is wrong), so the filter restarts at the measurement. Attitude is the newest accepted pose's.

The controller's expected acceleration (``set_acceleration``) shapes the extrapolation past the
newest pose, so a gap in the poses is bridged on the model. ``predict(t)`` extrapolates to the
moment a setpoint will act (pose age + link latency + half the hold interval), the quantity the
controller should see.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from gateway.control.rotations import FloatArray
from gateway.control.setpoints import Estimate
from gateway.ingest import Measurement

MAX_MODEL_EXTRAPOLATION_S = 0.25
"""Beyond this the prediction coasts at constant velocity: the expected acceleration is the
controller's own, and feeding it back for long would let the estimate chase itself."""

CHI2_3DOF_999 = 16.27
"""99.9% quantile of chi-square with 3 degrees of freedom."""


@dataclass(frozen=True, slots=True)
class EstimatorSettings:
    """Filter noises and gating."""

    accel_noise_m_s2: float = 1.0
    position_noise_m: float = 0.0005
    gate_floor_m: float = 0.01
    reset_after: int = 5
    initial_velocity_std_m_s: float = 1.0


@dataclass(frozen=True, slots=True)
class Verdict:
    """What the filter did with a measurement: 'accepted', 'outlier', 'reset' or 'initialised'."""

    outcome: str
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
        self._accel = np.zeros(3)

    def set_acceleration(self, accel_ned_m_s2: FloatArray) -> None:
        """The acceleration the controller expects (its force state / m). It shapes only the
        extrapolation past the newest pose (``predict``), so gaps and the look-ahead follow the
        model; the filter's own update stays a constant-velocity one, free of the control loop."""
        if np.all(np.isfinite(accel_ned_m_s2)):
            self._accel = np.asarray(accel_ned_m_s2, dtype=float).copy()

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
            self.counters["initialised"] += 1
            return Verdict("initialised", 0.0)
        dt = m.capture_s - self._t
        if dt <= 0:
            self.counters["out_of_order"] += 1
            return Verdict("outlier", 0.0)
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
                self.counters["reset"] += 1
                return Verdict("reset", distance)
            self.counters["outlier"] += 1
            return Verdict("outlier", distance)
        gain = p_pred[:, 0] / variance  # (2,)
        self._x = x_pred + np.outer(gain, innovation)
        self._p = p_pred - np.outer(gain, p_pred[0, :])
        self._t = m.capture_s
        self._q = m.q_wxyz_frd_to_ned
        self._outliers_in_a_row = 0
        self.counters["accepted"] += 1
        return Verdict("accepted", distance)

    def predict(self, t: float) -> Estimate | None:
        """The state extrapolated to time ``t`` (constant velocity), or None before the first pose."""
        if self._x is None:
            return None
        dt = t - self._t
        lead = min(dt, MAX_MODEL_EXTRAPOLATION_S)  # trust the model's acceleration only so far ahead
        position = self._x[0] + self._x[1] * dt + self._accel * lead * (dt - 0.5 * lead)
        return Estimate(position, self._x[1] + self._accel * lead, self._q.copy())
