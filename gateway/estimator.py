"""Position and velocity from mocap poses: a Kalman filter on the commanded acceleration, with outlier gating. Pure.

Mocap gives no velocity (the paper "estimates v"), so each axis runs the same two-state filter
[p, v]: its prediction between two poses integrates the acceleration the controller expects (below,
``predict_on_commands``), and white acceleration of density ``accel_noise_m_s2``² covers what that
model misses, with measurement noise ``position_noise_m``. All axes share one covariance, since
their noises are equal. A measurement
whose innovation is both beyond the chi-square gate and larger than ``gate_floor_m`` is an outlier:
counted and skipped. ``reset_after`` outliers in a row mean the body really moved (or the filter
is wrong), so the filter restarts at the measurement.

Attitude is the newest accepted pose's, smoothed by a complementary filter: the previous filtered
attitude turned by the body rates the controller commanded (``set_rates``, each from the moment it
reaches the vehicle) over the capture interval, pulled towards the pose with a time constant of
``attitude_time_constant_s``. The mocap's attitude noise otherwise goes straight into the law's
acceleration state (1.4 mm of the figure-8's error, bench/error_budget.py's raw-attitude rows); a short constant keeps
the filter's own model error small when a setpoint was lost and the vehicle flew other rates.

The controller's expected acceleration (``set_acceleration``: its force state, disturbance
estimate included, over the mass) drives the filter's prediction from pose to pose and shapes the
extrapolation past the newest pose, so a gap in the poses is bridged on the model. Each expected
acceleration takes effect when its setpoint reaches the vehicle (its send time + the link latency),
and is held until the next one does: over a delayed link the vehicle is still flying the setpoints
already in flight, and prediction and extrapolation integrate exactly those
(gateway/held_motion.py). With the manoeuvre in the model, the white acceleration need only cover
the model's error, so the velocity the controller sees carries less of the mocap's noise without
lagging a manoeuvre. ``predict(t)`` extrapolates to the moment a setpoint will act (pose age + link
latency + half the hold interval), the quantity the controller should see.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from gateway import kalman_rows
from gateway.attitude_filter import filter_rows
from gateway.control.setpoints import Estimate
from gateway.held_motion import held_motion
from gateway.ingest import Measurement
from mhg_geometry.rotations import BoolArray, FloatArray, IntArray

MAX_MODEL_EXTRAPOLATION_S = 0.25
"""Beyond this the prediction coasts at constant velocity: the expected acceleration is the
controller's own, and feeding it back for long would let the estimate chase itself. The filter's
prediction, too, holds the newest expected acceleration no longer than this after it took effect
(the controller stopped: descending, idle, or a fault)."""

CHI2_3DOF_999 = 16.27
"""99.9% quantile of chi-square with 3 degrees of freedom."""


COMMAND_HISTORY = 32
"""Commands kept per body (rates, expected accelerations): two seconds at 16 Hz, far beyond any
usable link latency."""

ATTITUDE_FILTER_MAX_GAP_S = 0.1
"""A longer gap between a body's poses restarts its attitude filter at the pose: the commanded
rates over a gap that long say too little about where the vehicle turned."""


@dataclass(frozen=True, slots=True)
class EstimatorSettings:
    """Filter noises and gating."""

    accel_noise_m_s2: float = 0.05
    """The white acceleration the model allows besides the commanded one (density, m/s² per √Hz).
    Lower smooths the velocity the controller sees (at 1.0 the lab system's 0.2 mm of position
    noise made ~4 mm of hover error through it; bench/error_budget.py); higher follows what the
    model misses with less lag. On the commanded acceleration the model misses little: in a
    one-off sweep (bench/tracking.py's cases, three seeds) 0.1 and 0.05 flew the 4x figure-8 alike
    and 0.05 the 1x ones better (lossy 3.0 -> 2.2 mm), with a sag after a fresh engagement 2-3 mm
    deeper. A constant-velocity filter (``predict_on_commands`` off) needs 0.3: 0.1 lagged its 4x
    figure-8 by twice as much."""
    predict_on_commands: bool = True
    """Whether the prediction from pose to pose integrates the held expected accelerations (off:
    a constant-velocity model, free of the control loop; they then shape only the look-ahead)."""
    position_noise_m: float = 0.0005
    attitude_time_constant_s: float = 0.01
    """The attitude filter's pull towards the pose (0: the pose's attitude as it is). At 200 Hz
    mocap, 10 ms halves the attitude noise the law sees; longer trusts the commanded rates for
    longer, which a lost setpoint makes wrong. bench/error_budget.py flies it against 0 (its
    'raw-attitude' rows); in a one-off sweep, 50 ms made the lossy figure-8 worse than the raw pose
    and the ideal one no better than 10 ms."""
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
        self._state = np.zeros((count, 9))
        """Per body: position (3), velocity (3), then the per-axis covariance [[p00, p01], [p01, p11]]
        as p00, p01, p11 — one array, so a frame's update is one gather and one scatter."""
        self.position = self._state[:, 0:3]
        self.velocity = self._state[:, 3:6]
        self.capture_s = np.zeros(count)
        """Capture time of each body's newest taken pose."""
        self.arrival_s = np.full(count, -np.inf)
        """Its arrival on the gateway's clock."""
        self.measured_ned_m = np.zeros((count, 3))
        """Its position as measured (unfiltered)."""
        self.q_wxyz = np.tile([1.0, 0.0, 0.0, 0.0], (count, 1))
        """Its attitude as measured."""
        self.q_filtered = np.tile([1.0, 0.0, 0.0, 0.0], (count, 1))
        """Its attitude through the complementary filter, at its capture time."""
        self.rate_times = np.full((count, COMMAND_HISTORY), -np.inf)
        """When each commanded body rate takes effect, oldest first (-inf: none yet)."""
        self.rate_values = np.zeros((count, COMMAND_HISTORY, 3))
        """The commanded body rates (FRD, rad/s), beside ``rate_times``."""
        self.accel_times = np.full((count, COMMAND_HISTORY), -np.inf)
        """When each expected acceleration takes effect, oldest first (-inf: none yet)."""
        self.accel_values = np.zeros((count, COMMAND_HISTORY, 3))
        """The expected accelerations (NED, m/s²), beside ``accel_times``."""
        self._streak = np.zeros(count, dtype=np.int64)
        self._constants = np.zeros(kalman_rows.CONSTANTS)
        self._constants[kalman_rows.ACCEL_NOISE2] = settings.accel_noise_m_s2**2
        self._constants[kalman_rows.POSITION_NOISE2] = settings.position_noise_m**2
        self._constants[kalman_rows.GATE_FLOOR2] = settings.gate_floor_m**2
        self._constants[kalman_rows.GATE_CHI2] = CHI2_3DOF_999
        self._constants[kalman_rows.PREDICT_ON_COMMANDS] = 1.0 if settings.predict_on_commands else 0.0
        self._constants[kalman_rows.MAX_EXTRAPOLATION_S] = MAX_MODEL_EXTRAPOLATION_S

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
        return math.sqrt(float(self._state[row, 6]))

    def update(
        self, rows: IntArray, capture_s: FloatArray, position_ned_m: FloatArray, q_wxyz: FloatArray, arrival_s: float
    ) -> tuple[IntArray, FloatArray]:
        """Fuse one measurement per row (distinct rows; captures must increase per body, older ones
        are refused as outliers). Returns each row's outcome code (an index into OUTCOMES) and its
        distance from the prediction (m)."""
        s = self.settings
        count = len(rows)
        after, distance, dt = np.empty((count, 9)), np.empty(count), np.empty(count)
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        capture_s = np.ascontiguousarray(capture_s, dtype=np.float64)
        position_ned_m = np.ascontiguousarray(position_ned_m, dtype=np.float64)
        if kalman_rows.fuse_rows(
            rows,
            capture_s,
            position_ned_m,
            self._state,
            self.capture_s,
            self.initialised,
            self.accel_times,
            self.accel_values,
            self._constants,
            after,
            distance,
            dt,
        ):  # every row fused: the common case, compiled (gateway/kalman_rows.py)
            self._state[rows] = after
            self._take(rows, capture_s, position_ned_m, q_wxyz, arrival_s, dt < ATTITUDE_FILTER_MAX_GAP_S)
            self._accepted[rows] += 1
            return np.full(count, _ACCEPTED), distance
        state = self._state[rows]
        dt = capture_s - self.capture_s[rows]
        started = ~self.initialised[rows]
        live = ~started & (dt > 0)
        noise = s.accel_noise_m_s2**2
        p00, p01, p11 = state[:, 6], state[:, 7], state[:, 8]
        a = p00 + dt * (2 * p01 + dt * (p11 + noise * dt / 3))  # F P F' + Q, per axis
        b = p01 + dt * (p11 + noise * dt / 2)
        c = p11 + noise * dt
        predicted = state[:, 0:3] + state[:, 3:6] * dt[:, None]
        if s.predict_on_commands:
            moved_p, moved_v = np.empty((len(rows), 3)), np.empty((len(rows), 3))
            before = self.capture_s[rows]
            held_until = self.accel_times[rows, -1] + MAX_MODEL_EXTRAPOLATION_S
            window_end = np.where(live, np.minimum(capture_s, held_until), before)
            held_motion(
                np.ascontiguousarray(rows, dtype=np.int64),
                before,
                np.ascontiguousarray(window_end, dtype=np.float64),
                np.ascontiguousarray(capture_s, dtype=np.float64),
                self.accel_times,
                self.accel_values,
                moved_p,
                moved_v,
            )
            predicted += moved_p
            state[:, 3:6] += moved_v
        innovation = position_ned_m - predicted
        variance = np.where(live, a + s.position_noise_m**2, 1.0)
        each = innovation * innovation
        squared = each[:, 0] + each[:, 1] + each[:, 2]  # in the order gateway/kalman_rows.py sums it
        gated = live & (squared > CHI2_3DOF_999 * variance) & (squared > s.gate_floor_m**2)
        gain_p, gain_v = a / variance, b / variance
        after = np.empty_like(state)
        after[:, 0:3] = predicted + gain_p[:, None] * innovation
        after[:, 3:6] = state[:, 3:6] + gain_v[:, None] * innovation
        after[:, 6] = a - gain_p * a
        after[:, 7] = b - gain_p * b
        after[:, 8] = c - gain_v * b
        distance = np.where(live, np.sqrt(squared), 0.0)
        fused = live & ~gated
        code = np.where(started, _INITIALISED, np.where(live, _ACCEPTED, _OUTLIER))  # not live: out of order
        if gated.any():
            self._streak[rows[gated]] += 1
            code[gated] = np.where(self._streak[rows[gated]] >= s.reset_after, _RESET, _OUTLIER)
        fresh = started | (code == _RESET)
        if fresh.any():  # (re)started at the measurement
            after[fresh, 0:3] = position_ned_m[fresh]
            after[fresh, 3:6] = 0.0
            after[fresh, 6:9] = (s.position_noise_m**2, 0.0, s.initial_velocity_std_m_s**2)
            self.initialised[rows[fresh]] = True
        taken = fused | fresh
        kept = rows[taken]
        self._state[kept] = after[taken]
        smooth = fused[taken] & (dt[taken] < ATTITUDE_FILTER_MAX_GAP_S)
        self._take(kept, capture_s[taken], position_ned_m[taken], q_wxyz[taken], arrival_s, smooth)
        self._accepted[rows[fused]] += 1
        for j in np.flatnonzero(~fused):
            self._counters[int(rows[j])][
                "out_of_order" if code[j] == _OUTLIER and not live[j] else OUTCOMES[code[j]]
            ] += 1
        return code, distance

    def _take(
        self,
        rows: IntArray,
        capture_s: FloatArray,
        position_ned_m: FloatArray,
        q_wxyz: FloatArray,
        arrival_s: float,
        smooth: BoolArray,
    ) -> None:
        """These rows' measurements are now their newest poses; the ``smooth`` ones follow on from
        the previous through the attitude filter, the others restart it at the pose."""
        filter_rows(
            np.ascontiguousarray(rows, dtype=np.int64),
            np.ascontiguousarray(capture_s, dtype=np.float64),
            self.capture_s,
            self.q_filtered,
            np.ascontiguousarray(q_wxyz, dtype=np.float64),
            self.rate_times,
            self.rate_values,
            np.ascontiguousarray(smooth, dtype=np.bool_),
            self.settings.attitude_time_constant_s,
        )
        self.capture_s[rows] = capture_s
        self.arrival_s[rows] = arrival_s
        self.measured_ned_m[rows] = position_ned_m
        self.q_wxyz[rows] = q_wxyz
        self._streak[rows] = 0

    def predict(self, row: int, t: float) -> Estimate | None:
        """Body ``row``'s state extrapolated to time ``t`` on the held accelerations, then at
        constant velocity; None before its first pose."""
        if not self.initialised[row]:
            return None
        out = np.empty(6)  # the model's acceleration trusted only so far ahead (compiled: gateway/kalman_rows.py)
        held = self.accel_times, self.accel_values
        kalman_rows.predict_row(row, float(t), self._state, self.capture_s, *held, MAX_MODEL_EXTRAPOLATION_S, out)
        return Estimate(out[0:3], out[3:6], self.q_filtered[row].copy())

    def look_ahead(self, row: int, t: float, turn_until_s: float) -> Estimate | None:
        """``predict(row, t)`` with the filtered attitude turned by the rates commanded from its pose
        until ``turn_until_s`` (gateway.held_motion.held_turn), normalised with w >= 0: the estimate a
        control tick flies from, in one compiled call (gateway/kalman_rows.py); None before the
        first pose."""
        if not self.initialised[row]:
            return None
        out = np.empty(10)
        held = self.accel_times, self.accel_values
        kalman_rows.look_ahead_row(
            row, float(t), float(turn_until_s), self._state, self.capture_s, *held, MAX_MODEL_EXTRAPOLATION_S,
            self.q_filtered, self.rate_times, self.rate_values, out,
        )  # fmt: skip
        return Estimate(out[0:3], out[3:6], out[6:10])

    def set_rates(self, row: int, rates_frd_rad_s: FloatArray, effective_s: float) -> None:
        """Body ``row`` flies these commanded rates from ``effective_s`` on (never before the newest
        entry's time, so the history stays in time order when the measured latency shrinks)."""
        _hold(self.rate_times[row], self.rate_values[row], rates_frd_rad_s, effective_s)

    def set_acceleration(self, row: int, accel_ned_m_s2: FloatArray, effective_s: float) -> None:
        """Body ``row`` is expected to accelerate so from ``effective_s`` on (in time order, as
        ``set_rates``); a non-finite value is not taken."""
        if np.all(np.isfinite(accel_ned_m_s2)):
            _hold(self.accel_times[row], self.accel_values[row], accel_ned_m_s2, effective_s)


def _hold(times: FloatArray, values: FloatArray, value: FloatArray, effective_s: float) -> None:
    """Append ``value`` to a history held from ``effective_s`` on, dropping the oldest entry."""
    times[:-1], values[:-1] = times[1:], values[1:]
    times[-1] = max(effective_s, times[-2])
    values[-1] = value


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

    def set_rates(self, rates_frd_rad_s: FloatArray, effective_s: float) -> None:
        """The body rates commanded from ``effective_s`` on (the attitude filter's model, and the
        look-ahead's: ``look_ahead``)."""
        self.fleet.set_rates(self.row, rates_frd_rad_s, effective_s)

    def set_acceleration(self, accel_ned_m_s2: FloatArray, effective_s: float = -math.inf) -> None:
        """The acceleration the controller expects (its force state / m) from ``effective_s`` on
        (when its setpoint reaches the vehicle; by default at once): the filter's prediction from
        pose to pose and the extrapolation past the newest (``predict``) follow it."""
        self.fleet.set_acceleration(self.row, accel_ned_m_s2, effective_s)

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

    def look_ahead(self, t: float, turn_until_s: float) -> Estimate | None:
        """The state at ``t`` with the attitude turned by the commanded rates until ``turn_until_s``,
        unit and w >= 0 (``FleetEstimator.look_ahead``), or None before the first pose."""
        return self.fleet.look_ahead(self.row, t, turn_until_s)
