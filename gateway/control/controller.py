"""The controller object: estimate + reference + now in, a rate + thrust setpoint out.

One pure object that the gateway, the in-process tests and any outside simulator share. Per tick:
  1. F from (R, v, T) with T the controller's own thrust integrator (eq. 17);
  2. the MPC over the reference previewed on the horizon, with feedforward
     F_d = m a_d + m g c̄ v_d (eq. 18) and u_d = F_d' + beta F_d (from the jerk);
  3. Σ maps the first move u to (W, Ω_x, Ω_y); the yaw PI gives Ω_z; Ω̇_d comes from Σ along
     the predicted motion with u + u' t, u' from the optimal sequence;
  4. T integrates W over the hold (dynamic extension) within the thrust limits: the integrator
     state itself is clamped, so it cannot wind up.
The setpoint's thrust is the mean of that ramp over the hold, since the autopilot holds one value
for the whole period. It never reads a clock: ``now`` is monotonic seconds from the caller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gateway.control.frames import FloatArray, euler_from_rotation, rotation_from_quaternion
from gateway.control.sigma import (
    SigmaParams,
    SigmaSingular,
    force_state,
    rate_derivative_along_prediction,
    solve_sigma,
)
from gateway.control.trajectory import Reference, ReferencePoint
from gateway.control.tuning import ControlDesign, Tuning, design
from gateway.control.vehicle import VehicleParams
from gateway.control.yaw import YawLoop, body_yaw_rate


@dataclass(frozen=True, slots=True, eq=False)
class Estimate:
    """The vehicle's state as the controller needs it (NED, body->NED quaternion [w, x, y, z])."""

    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    q_wxyz_body_to_ned: FloatArray


@dataclass(frozen=True, slots=True, eq=False)
class Setpoint:
    """What the autopilot's rate loop receives, plus what produced it (for logs and tests).

    body_rates_frd_rad_s and body_rate_accel_frd_rad_s2 are (3,); u_n_s, u_dot_n_s2 and force_n
    are the MPC input, its forward derivative and the force state, NED (3,).
    """

    time_s: float
    body_rates_frd_rad_s: FloatArray
    body_rate_accel_frd_rad_s2: FloatArray
    thrust_n: float
    thrust_norm: float
    u_n_s: FloatArray
    u_dot_n_s2: FloatArray
    force_n: FloatArray
    saturated: bool


class Controller:
    """MPC + Σ for one vehicle. Build once per (vehicle, tuning); the tuning is checked here."""

    def __init__(self, vehicle: VehicleParams, tuning: Tuning) -> None:
        self._design: ControlDesign = design(vehicle, tuning)
        self._sigma = SigmaParams(
            vehicle.mass_kg, self._design.drag_cbar_s_per_m, tuning.beta_per_s, vehicle.gravity_m_s2
        )
        curve = vehicle.thrust_curve
        self._thrust_min_n = curve.thrust_n(tuning.thrust_norm_min)
        self._thrust_max_n = curve.thrust_n(tuning.thrust_norm_max)
        self._yaw = YawLoop(tuning.yaw_kp_per_s, tuning.yaw_ki_per_s2, tuning.yaw_integral_limit_rad_s)
        self._steps = np.arange(tuning.horizon) * tuning.period_s
        self._thrust_n = vehicle.hover_thrust_n
        self._last_time_s: float | None = None

    @property
    def design(self) -> ControlDesign:
        """The checked model, gain and check report this controller flies with."""
        return self._design

    @property
    def thrust_state_n(self) -> float:
        """The dynamic-extension integrator T (N)."""
        return self._thrust_n

    def reset(self, thrust_n: float | None = None) -> None:
        """Engage afresh from ``thrust_n`` (default: hover), so control starts without a thrust jump."""
        vehicle = self._design.vehicle
        start = vehicle.hover_thrust_n if thrust_n is None else thrust_n
        self._thrust_n = min(self._thrust_max_n, max(self._thrust_min_n, start))
        self._yaw.reset()
        self._last_time_s = None

    def update(self, estimate: Estimate, reference: Reference, now: float) -> Setpoint | SigmaSingular:
        """One control tick at time ``now`` (s). A singular Σ state is returned, not raised."""
        tuning = self._design.tuning
        vehicle = self._design.vehicle
        params = self._sigma
        position, velocity = estimate.position_ned_m, estimate.velocity_ned_m_s
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(velocity))):
            raise ValueError(f"estimate is not finite: position {position}, velocity {velocity}")
        r = rotation_from_quaternion(estimate.q_wxyz_body_to_ned)
        period = tuning.period_s
        dt = period if self._last_time_s is None else min(4 * period, max(0.0, now - self._last_time_s))

        force = force_state(r, velocity, self._thrust_n, params)
        x0 = np.concatenate((position, velocity, force))
        x_ref, u_ref, first = self._preview(reference, now)
        sequence = self._design.law.solve(x0, x_ref, u_ref)
        u, u_dot = sequence[0], (sequence[1] - sequence[0]) / period

        solution = solve_sigma(r, velocity, self._thrust_n, force, u, params)
        if isinstance(solution, SigmaSingular):
            return solution
        roll, pitch, yaw = euler_from_rotation(r)
        yaw_rate = self._yaw.yaw_rate(yaw, first.yaw_rad, first.yaw_rate_rad_s, dt)
        tilt_limit = tuning.max_tilt_rate_rad_s
        rate_x = min(tilt_limit, max(-tilt_limit, solution.rate_x_rad_s))
        rate_y = min(tilt_limit, max(-tilt_limit, solution.rate_y_rad_s))
        yaw_limit = tuning.max_yaw_rate_rad_s
        rate_z = min(yaw_limit, max(-yaw_limit, body_yaw_rate(yaw_rate, roll, pitch, rate_y)))
        rates = np.array([rate_x, rate_y, rate_z])
        rate_accel = rate_derivative_along_prediction(
            r,
            velocity,
            self._thrust_n,
            rates,
            solution.thrust_rate_n_s,
            u,
            u_dot,
            params,
            tuning.sigma_derivative_step_s,
        )

        unclamped = self._thrust_n + solution.thrust_rate_n_s * period
        thrust_next = min(self._thrust_max_n, max(self._thrust_min_n, unclamped))
        thrust_cmd = 0.5 * (self._thrust_n + thrust_next)
        saturated = thrust_next != unclamped or rate_x != solution.rate_x_rad_s or rate_y != solution.rate_y_rad_s
        self._thrust_n = thrust_next
        self._last_time_s = now
        return Setpoint(
            time_s=now,
            body_rates_frd_rad_s=rates,
            body_rate_accel_frd_rad_s2=rate_accel,
            thrust_n=thrust_cmd,
            thrust_norm=vehicle.thrust_curve.normalise(thrust_cmd),
            u_n_s=u,
            u_dot_n_s2=u_dot,
            force_n=force,
            saturated=saturated,
        )

    def _preview(self, reference: Reference, now: float) -> tuple[FloatArray, FloatArray, ReferencePoint]:
        m = self._design.vehicle.mass_kg
        g_c = self._design.vehicle.gravity_m_s2 * self._design.drag_cbar_s_per_m
        beta = self._design.tuning.beta_per_s
        n = len(self._steps)
        x_ref = np.empty((n, 9))
        u_ref = np.empty((n, 3))
        samples = [reference.sample(now + step) for step in self._steps]
        for i, point in enumerate(samples):
            force_d = m * (point.acceleration_ned_m_s2 + g_c * point.velocity_ned_m_s)
            x_ref[i, 0:3] = point.position_ned_m
            x_ref[i, 3:6] = point.velocity_ned_m_s
            x_ref[i, 6:9] = force_d
            u_ref[i] = m * (point.jerk_ned_m_s3 + g_c * point.acceleration_ned_m_s2) + beta * force_d
        return x_ref, u_ref, samples[0]
