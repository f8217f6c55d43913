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
from typing import Protocol

import numpy as np

from gateway.control.cascade import CascadeGains, FleetCascade
from gateway.control.setpoints import (
    Estimate,
    FleetEstimate,
    FleetSetpoints,
    Setpoint,
    check_fleet_inputs,
    selection,
)
from gateway.control.sigma import (
    SigmaParams,
    SigmaSingular,
    force_state,
    rate_derivative_along_prediction,
    solve_sigma_batch,
)
from gateway.control.trajectory import Reference, preview_many
from gateway.control.tuning import ControlDesign, Tuning, design
from gateway.control.vehicle import VehicleParams
from gateway.control.yaw import YawLoop, body_yaw_rate
from mhg_geometry.rotations import BoolArray, FloatArray, IntArray, euler_from_rotation, rotation_from_quaternion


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
        self._bias_n = np.zeros((count, 3))
        self._bias_limit_n = tuning.position_integral_limit * vehicle.hover_thrust_n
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
    def period_s(self) -> float:
        """The control period (the tuning's)."""
        return self._design.tuning.period_s

    @property
    def drag_cbar_s_per_m(self) -> float:
        """The lumped drag the model is built with (the tuning may override the vehicle's)."""
        return self._design.drag_cbar_s_per_m

    @property
    def thrust_state_n(self) -> FloatArray:
        """The dynamic-extension integrators T (B,) in newtons (a copy)."""
        return self._thrust_n.copy()

    @property
    def force_bias_n(self) -> FloatArray:
        """The integrated force bias b (B, 3), NED newtons, that makes tracking offset-free (a copy)."""
        return self._bias_n.copy()

    def reset(self, thrust_n: FloatArray | float | None = None, mask: BoolArray | None = None) -> None:
        """Engage afresh from ``thrust_n`` (default: hover) so control starts without a thrust jump;
        for all vehicles, or those selected by the boolean ``mask`` (B,)."""
        start = self._design.vehicle.hover_thrust_n if thrust_n is None else thrust_n
        selected = selection(mask, self._count)
        start_n = np.broadcast_to(np.clip(start, self._thrust_min_n, self._thrust_max_n), (self._count,))
        self._thrust_n[selected] = start_n[selected]
        self._last_time_s[selected] = -np.inf
        self._bias_n[selected] = 0.0
        self._yaw.reset(selected)

    def update(
        self,
        estimate: FleetEstimate,
        references: Sequence[Reference],
        now: float | FloatArray,
        rows: IntArray | None = None,
    ) -> FleetSetpoints:
        """One control tick at time ``now`` (s; one for all, or one per row) for every vehicle, or
        for the vehicles ``rows`` (distinct), whose estimates and references come in that order.
        Singular rows are flagged, not raised."""
        tuning = self._design.tuning
        params = self._sigma
        position, velocity = estimate.position_ned_m, estimate.velocity_ned_m_s
        picked = rows if rows is not None else slice(None)
        check_fleet_inputs(estimate, len(references), self._count if rows is None else len(rows))
        r = rotation_from_quaternion(estimate.q_wxyz_body_to_ned)
        period = tuning.period_s
        last_time = self._last_time_s[picked]
        dt = np.where(np.isfinite(last_time), np.clip(now - last_time, 0.0, 4 * period), period)

        thrust = self._thrust_n[picked]
        x_ref, u_ref, yaw_ref, yaw_rate_ref = self._preview(references, now)
        # Offset-free: a force bias b, integrated from the position error, joins the force state, so
        # an unmodelled force (a mass error, a payload, a weak battery) is cancelled, not tracked off.
        gain = self._design.vehicle.mass_kg * tuning.position_integral_per_s2
        bias_before = self._bias_n[picked]
        bias = np.clip(
            bias_before + gain * (position - x_ref[:, 0, :3]) * dt[:, None], -self._bias_limit_n, self._bias_limit_n
        )
        force = force_state(r, velocity, thrust, params) + bias
        sequence = self._design.law.solve_batch(np.concatenate((position, velocity, force), axis=1), x_ref, u_ref)
        u, u_dot = sequence[:, 0], (sequence[:, 1] - sequence[:, 0]) / period

        sigma = solve_sigma_batch(r, velocity, thrust, force, u, params)
        ok = ~sigma.singular
        roll, pitch, yaw = euler_from_rotation(r)
        yaw_rate = self._yaw.yaw_rate(yaw, yaw_ref, yaw_rate_ref, np.where(ok, dt, 0.0), rows)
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
        self._thrust_n[picked] = np.where(ok, thrust_next, thrust)
        self._bias_n[picked] = np.where((saturated | ~ok)[:, None], bias_before, bias)  # anti-windup
        self._last_time_s[picked] = np.where(ok, now, last_time)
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
        self, references: Sequence[Reference], now: float | FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Stacked x_ref (B, N, 9), u_ref (B, N, 3) and the present yaw and yaw rate (B,)."""
        vehicle = self._design.vehicle
        m = vehicle.mass_kg
        g_c = vehicle.gravity_m_s2 * self._design.drag_cbar_s_per_m
        beta = self._design.tuning.beta_per_s
        starts = np.broadcast_to(np.asarray(now, dtype=np.float64), (len(references),))
        window = preview_many(references, starts[:, None] + self._steps)
        vel, acc = window.velocity_ned_m_s, window.acceleration_ned_m_s2
        force_d = m * (acc + g_c * vel)
        u_ref = m * (window.jerk_ned_m_s3 + g_c * acc) + beta * force_d
        x_ref = np.concatenate((window.position_ned_m, vel, force_d), axis=2)
        return x_ref, u_ref, window.yaw_rad[:, 0].copy(), window.yaw_rate_rad_s[:, 0].copy()


CONTROLLER_KINDS = ("mpc", "cascade")
"""The control laws a gateway config may choose (``[control] controller``)."""


class FleetLaw(Protocol):
    """What the gateway needs of a batched control law: the MPC and the cascade both are one."""

    @property
    def count(self) -> int:
        """How many vehicles it flies."""

    @property
    def period_s(self) -> float:
        """The control period (s)."""

    @property
    def drag_cbar_s_per_m(self) -> float:
        """The lumped drag c̄ its force state uses (s/m)."""

    @property
    def thrust_state_n(self) -> FloatArray:
        """The thrust it holds per vehicle (B,), newtons."""

    def reset(self, thrust_n: FloatArray | float | None = None, mask: BoolArray | None = None) -> None:
        """Engage afresh from ``thrust_n`` (default: hover), for all vehicles or those in ``mask``."""

    def update(
        self,
        estimate: FleetEstimate,
        references: Sequence[Reference],
        now: float | FloatArray,
        rows: IntArray | None = None,
    ) -> FleetSetpoints:
        """One tick at ``now`` (s; scalar or per row) for every vehicle, or for those in ``rows``."""


def fleet_law(kind: str, vehicle: VehicleParams, tuning: Tuning, count: int) -> FleetLaw:
    """The control law ``kind`` (one of CONTROLLER_KINDS) for ``count`` vehicles at the tuning's rate.

    The cascade takes only the rate from the tuning; its gains are PX4's defaults.
    """
    if kind == "mpc":
        return FleetController(vehicle, tuning, count)
    if kind == "cascade":
        return FleetCascade(vehicle, CascadeGains(rate_hz=tuning.rate_hz), count)
    raise ValueError(f"controller must be one of {', '.join(CONTROLLER_KINDS)}, got {kind!r}")


class Controller:
    """One vehicle: row ``row`` of a ``FleetLaw``; by default its own fleet of one (the MPC unless
    ``kind`` says otherwise). A fleet's vehicles share one law, so a tick of many is one update."""

    def __init__(
        self, vehicle: VehicleParams, tuning: Tuning, kind: str = "mpc", *, law: FleetLaw | None = None, row: int = 0
    ) -> None:
        self.law = law if law is not None else fleet_law(kind, vehicle, tuning, 1)
        if not 0 <= row < self.law.count:
            raise ValueError(f"row {row} outside a law of {self.law.count} vehicles")
        self.row = row
        self._rows = np.array([row])

    @property
    def design(self) -> ControlDesign:
        """The checked model, gain and check report the MPC flies with (TypeError for the cascade)."""
        if not isinstance(self.law, FleetController):
            raise TypeError(f"{type(self.law).__name__} has no MPC design")
        return self.law.design

    @property
    def period_s(self) -> float:
        """The control period (s)."""
        return self.law.period_s

    @property
    def drag_cbar_s_per_m(self) -> float:
        """The lumped drag c̄ its force state uses (s/m)."""
        return self.law.drag_cbar_s_per_m

    @property
    def thrust_state_n(self) -> float:
        """The dynamic-extension integrator T (N)."""
        return float(self.law.thrust_state_n[self.row])

    def reset(self, thrust_n: float | None = None) -> None:
        """Engage afresh from ``thrust_n`` (default: hover), so control starts without a thrust jump."""
        mask = np.zeros(self.law.count, dtype=np.bool_)
        mask[self.row] = True
        self.law.reset(thrust_n, mask)

    def update(self, estimate: Estimate, reference: Reference, now: float) -> Setpoint | SigmaSingular:
        """One control tick at time ``now`` (s). A singular Σ state is returned, not raised."""
        fleet = FleetEstimate(
            estimate.position_ned_m[None], estimate.velocity_ned_m_s[None], estimate.q_wxyz_body_to_ned[None]
        )
        return setpoint_of(self.law.update(fleet, (reference,), now, self._rows), 0)


def setpoint_of(out: FleetSetpoints, j: int) -> Setpoint | SigmaSingular:
    """Row ``j`` of a fleet update as one vehicle's setpoint, or why its Σ was singular."""
    if out.sigma is not None and out.sigma.singular[j]:
        return out.sigma.singular_reason(j)
    return Setpoint(
        time_s=float(np.broadcast_to(out.time_s, out.thrust_n.shape)[j]),
        body_rates_frd_rad_s=out.body_rates_frd_rad_s[j],
        body_rate_accel_frd_rad_s2=out.body_rate_accel_frd_rad_s2[j],
        thrust_n=float(out.thrust_n[j]),
        thrust_norm=float(out.thrust_norm[j]),
        u_n_s=out.u_n_s[j],
        u_dot_n_s2=out.u_dot_n_s2[j],
        force_n=out.force_n[j],
        saturated=bool(out.saturated[j]),
    )
