"""The controller objects: estimate + reference + now in, rate + thrust setpoints out.

``Controller`` flies one vehicle; ``FleetController`` flies B vehicles of one type and tuning
with the same code batched over a leading axis (one matrix product for all MPC solves). Both
are pure: the gateway, the in-process tests and any outside simulator share them. Per tick:
  1. F from (R, v, T) with T the controller's own thrust integrator (eq. 17);
  2. the MPC over the reference previewed on the horizon, with feedforward
     F_d = m a_d + m g c̄ v_d (eq. 18) and u_d = F_d' + beta F_d (from the jerk);
  3. Σ maps the first move u to (W, Ω_x, Ω_y); the yaw PI gives Ω_z; Ω̇_d comes from Σ along
     the predicted motion with u + u' t, u' from the optimal sequence;
  4. T integrates W over the hold (dynamic extension) within the thrust limits: the integrator
     state itself is clamped, so it cannot wind up.
The setpoint's thrust is the mean of that ramp over the hold, since the autopilot holds one value
for the whole period. Nothing here reads a clock: ``now`` is monotonic seconds from the caller.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gateway.control.rotations import BoolArray, FloatArray, euler_from_rotation, rotation_from_quaternion
from gateway.control.sigma import (
    SigmaBatch,
    SigmaParams,
    SigmaSingular,
    force_state,
    rate_derivative_along_prediction,
    solve_sigma_batch,
)
from gateway.control.trajectory import Reference
from gateway.control.tuning import ControlDesign, Tuning, design
from gateway.control.vehicle import VehicleParams
from gateway.control.yaw import YawLoop, body_yaw_rate


@dataclass(frozen=True, slots=True, eq=False)
class Estimate:
    """One vehicle's state as the controller needs it (NED (3,), body->NED quaternion [w, x, y, z])."""

    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    q_wxyz_body_to_ned: FloatArray


@dataclass(frozen=True, slots=True, eq=False)
class FleetEstimate:
    """B vehicles' states: positions and velocities (B, 3) NED, quaternions (B, 4) body->NED."""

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


@dataclass(frozen=True, slots=True, eq=False)
class FleetSetpoints:
    """Setpoints of B vehicles, the fields of ``Setpoint`` stacked; rows where ``sigma.singular``
    is set hold zeros and must not be sent (``sigma.singular_reason(i)`` says why)."""

    time_s: float
    body_rates_frd_rad_s: FloatArray
    body_rate_accel_frd_rad_s2: FloatArray
    thrust_n: FloatArray
    thrust_norm: FloatArray
    u_n_s: FloatArray
    u_dot_n_s2: FloatArray
    force_n: FloatArray
    saturated: BoolArray
    sigma: SigmaBatch


class FleetController:
    """MPC + Σ for ``count`` vehicles sharing one vehicle model and tuning, checked here."""

    def __init__(self, vehicle: VehicleParams, tuning: Tuning, count: int) -> None:
        if count < 1:
            raise ValueError(f"count must be at least 1, got {count}")
        self._design: ControlDesign = design(vehicle, tuning)
        self._count = count
        self._sigma = SigmaParams(
            vehicle.mass_kg, self._design.drag_cbar_s_per_m, tuning.beta_per_s, vehicle.gravity_m_s2
        )
        curve = vehicle.thrust_curve
        self._thrust_min_n = curve.thrust_n(tuning.thrust_norm_min)
        self._thrust_max_n = curve.thrust_n(tuning.thrust_norm_max)
        self._yaw = YawLoop(tuning.yaw_kp_per_s, tuning.yaw_ki_per_s2, tuning.yaw_integral_limit_rad_s, count)
        self._steps: FloatArray = np.arange(tuning.horizon, dtype=np.float64) * tuning.period_s
        self._thrust_n = np.full(count, vehicle.hover_thrust_n)
        self._last_time_s = np.full(count, -np.inf)

    @property
    def design(self) -> ControlDesign:
        """The checked model, gain and check report this controller flies with."""
        return self._design

    @property
    def count(self) -> int:
        """How many vehicles this controller flies."""
        return self._count

    @property
    def thrust_state_n(self) -> FloatArray:
        """The dynamic-extension integrators T (B,) in newtons (a copy)."""
        return self._thrust_n.copy()

    def reset(self, thrust_n: FloatArray | float | None = None, mask: BoolArray | None = None) -> None:
        """Engage afresh from ``thrust_n`` (default: hover) so control starts without a thrust jump;
        for all vehicles, or those selected by the boolean ``mask`` (B,)."""
        start = self._design.vehicle.hover_thrust_n if thrust_n is None else thrust_n
        selected = np.ones(self._count, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        start_n = np.broadcast_to(np.clip(start, self._thrust_min_n, self._thrust_max_n), (self._count,))
        self._thrust_n[selected] = start_n[selected]
        self._last_time_s[selected] = -np.inf
        self._yaw.reset(selected)

    def update(self, estimate: FleetEstimate, references: Sequence[Reference], now: float) -> FleetSetpoints:
        """One control tick for every vehicle at time ``now`` (s). Singular rows are flagged, not raised."""
        tuning = self._design.tuning
        params = self._sigma
        position, velocity = estimate.position_ned_m, estimate.velocity_ned_m_s
        if position.shape != (self._count, 3) or velocity.shape != (self._count, 3) or len(references) != self._count:
            raise ValueError(
                f"expected {self._count} vehicles, got positions {position.shape}, velocities {velocity.shape}, "
                f"{len(references)} references"
            )
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(velocity))):
            raise ValueError(f"estimate is not finite: position {position}, velocity {velocity}")
        r = rotation_from_quaternion(estimate.q_wxyz_body_to_ned)
        period = tuning.period_s
        dt = np.where(np.isfinite(self._last_time_s), np.clip(now - self._last_time_s, 0.0, 4 * period), period)

        thrust = self._thrust_n
        force = force_state(r, velocity, thrust, params)
        x_ref, u_ref, yaw_ref, yaw_rate_ref = self._preview(references, now)
        sequence = self._design.law.solve_batch(np.concatenate((position, velocity, force), axis=1), x_ref, u_ref)
        u, u_dot = sequence[:, 0], (sequence[:, 1] - sequence[:, 0]) / period

        sigma = solve_sigma_batch(r, velocity, thrust, force, u, params)
        ok = ~sigma.singular
        roll, pitch, yaw = euler_from_rotation(r)
        yaw_rate = self._yaw.yaw_rate(yaw, yaw_ref, yaw_rate_ref, np.where(ok, dt, 0.0))
        tilt = np.clip(sigma.rates_xy_rad_s, -tuning.max_tilt_rate_rad_s, tuning.max_tilt_rate_rad_s)
        rate_z = np.clip(
            body_yaw_rate(yaw_rate, roll, pitch, tilt[:, 1]), -tuning.max_yaw_rate_rad_s, tuning.max_yaw_rate_rad_s
        )
        rates = np.where(ok[:, None], np.column_stack((tilt, rate_z)), 0.0)
        rate_accel = rate_derivative_along_prediction(
            r, velocity, thrust, rates, sigma.thrust_rate_n_s, u, u_dot, params, tuning.sigma_derivative_step_s
        )

        unclamped = thrust + sigma.thrust_rate_n_s * period
        thrust_next = np.clip(unclamped, self._thrust_min_n, self._thrust_max_n)
        thrust_cmd = np.where(ok, 0.5 * (thrust + thrust_next), 0.0)
        saturated = ok & ((thrust_next != unclamped) | np.any(tilt != sigma.rates_xy_rad_s, axis=1))
        self._thrust_n = np.where(ok, thrust_next, thrust)
        self._last_time_s = np.where(ok, now, self._last_time_s)
        return FleetSetpoints(
            time_s=now,
            body_rates_frd_rad_s=rates,
            body_rate_accel_frd_rad_s2=np.where(ok[:, None], rate_accel, 0.0),
            thrust_n=thrust_cmd,
            thrust_norm=np.where(ok, self._design.vehicle.thrust_curve.normalise_many(thrust_cmd), 0.0),
            u_n_s=u,
            u_dot_n_s2=u_dot,
            force_n=force,
            saturated=saturated,
            sigma=sigma,
        )

    def _preview(
        self, references: Sequence[Reference], now: float
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Stacked x_ref (B, N, 9), u_ref (B, N, 3) and the present yaw and yaw rate (B,)."""
        vehicle = self._design.vehicle
        m = vehicle.mass_kg
        g_c = vehicle.gravity_m_s2 * self._design.drag_cbar_s_per_m
        beta = self._design.tuning.beta_per_s
        times = self._steps + now
        windows = [reference.preview(times) for reference in references]
        pos = np.stack([w.position_ned_m for w in windows])
        vel = np.stack([w.velocity_ned_m_s for w in windows])
        acc = np.stack([w.acceleration_ned_m_s2 for w in windows])
        jerk = np.stack([w.jerk_ned_m_s3 for w in windows])
        force_d = m * (acc + g_c * vel)
        u_ref = m * (jerk + g_c * acc) + beta * force_d
        yaw = np.array([w.yaw_rad[0] for w in windows])
        yaw_rate = np.array([w.yaw_rate_rad_s[0] for w in windows])
        return np.concatenate((pos, vel, force_d), axis=2), u_ref, yaw, yaw_rate


class Controller:
    """MPC + Σ for one vehicle: the one-row view of ``FleetController``."""

    def __init__(self, vehicle: VehicleParams, tuning: Tuning) -> None:
        self._fleet = FleetController(vehicle, tuning, 1)

    @property
    def design(self) -> ControlDesign:
        """The checked model, gain and check report this controller flies with."""
        return self._fleet.design

    @property
    def thrust_state_n(self) -> float:
        """The dynamic-extension integrator T (N)."""
        return float(self._fleet.thrust_state_n[0])

    def reset(self, thrust_n: float | None = None) -> None:
        """Engage afresh from ``thrust_n`` (default: hover), so control starts without a thrust jump."""
        self._fleet.reset(thrust_n)

    def update(self, estimate: Estimate, reference: Reference, now: float) -> Setpoint | SigmaSingular:
        """One control tick at time ``now`` (s). A singular Σ state is returned, not raised."""
        fleet = FleetEstimate(
            estimate.position_ned_m[None], estimate.velocity_ned_m_s[None], estimate.q_wxyz_body_to_ned[None]
        )
        out = self._fleet.update(fleet, (reference,), now)
        if out.sigma.singular[0]:
            return out.sigma.singular_reason(0)
        return Setpoint(
            time_s=now,
            body_rates_frd_rad_s=out.body_rates_frd_rad_s[0],
            body_rate_accel_frd_rad_s2=out.body_rate_accel_frd_rad_s2[0],
            thrust_n=float(out.thrust_n[0]),
            thrust_norm=float(out.thrust_norm[0]),
            u_n_s=out.u_n_s[0],
            u_dot_n_s2=out.u_dot_n_s2[0],
            force_n=out.force_n[0],
            saturated=bool(out.saturated[0]),
        )
