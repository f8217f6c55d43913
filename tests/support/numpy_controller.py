"""The MPC tick as plain numpy over arrays of vehicles, as FleetController.update ran it before its
arithmetic was compiled (gateway.control.law_kernel): the oracle the kernel is checked against.
It drives a real FleetController's state (its private arrays), so one controller can be stepped
by either and the two compared tick by tick."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gateway.control.controller import FleetController
from gateway.control.setpoints import FleetEstimate, FleetSetpoints, check_fleet_inputs
from gateway.control.sigma import SigmaParams, force_state, solve_sigma_batch
from gateway.control.trajectory import Reference, preview_many
from gateway.control.yaw import MIN_COS_ROLL
from mhg_geometry.rotations import FloatArray, IntArray, euler_from_rotation, rotation_exp, rotation_from_quaternion


def rate_derivative_along_prediction(
    r_body_to_ned: FloatArray,
    velocity_ned_m_s: FloatArray,
    thrust_n: FloatArray,
    bias_n: FloatArray,
    body_rates_frd_rad_s: FloatArray,
    thrust_rate_n_s: FloatArray,
    u_n_s: FloatArray,
    u_dot_n_s2: FloatArray,
    params: SigmaParams,
    step_s: float,
) -> FloatArray:
    """Ω̇_d (B, 3) for the rate loop's feedforward, z = 0: an equivalent of eq. 30.

    Σ is evaluated a small ``step_s`` ahead of and behind the present along the predicted motion
    of eq. 15 (R' = R Ω_x, v' from eq. 18, T' = W) with the MPC input moving as u + u' t, and
    differenced centrally. A vehicle for which either side is singular gets no feedforward (zeros).
    The force of the motion and of Σ on each side is F + b, the bias ``bias_n`` (B, 3) included.
    """
    mg_c = params.mass_kg * params.gravity_m_s2 * params.drag_cbar_s_per_m
    force = force_state(r_body_to_ned, velocity_ned_m_s, thrust_n, params) + bias_n
    accel = (force - mg_c * velocity_ned_m_s) / params.mass_kg
    # Both sides in one batch of 2B: rows [0, B) step ahead, rows [B, 2B) step behind.
    count = len(thrust_n)
    h = np.repeat([step_s, -step_s], count)
    twice = np.concatenate
    r_h = twice((r_body_to_ned, r_body_to_ned)) @ rotation_exp(twice((body_rates_frd_rad_s,) * 2) * h[:, None])
    v_h = twice((velocity_ned_m_s, velocity_ned_m_s)) + twice((accel, accel)) * h[:, None]
    t_h = twice((thrust_n, thrust_n)) + twice((thrust_rate_n_s, thrust_rate_n_s)) * h
    u_h = twice((u_n_s, u_n_s)) + twice((u_dot_n_s2, u_dot_n_s2)) * h[:, None]
    sides = solve_sigma_batch(r_h, v_h, t_h, force_state(r_h, v_h, t_h, params) + twice((bias_n, bias_n)), u_h, params)
    rate_accel = np.zeros_like(body_rates_frd_rad_s)
    rate_accel[:, :2] = (sides.rates_xy_rad_s[:count] - sides.rates_xy_rad_s[count:]) / (2.0 * step_s)
    rate_accel[sides.singular[:count] | sides.singular[count:]] = 0.0
    return rate_accel


def _preview(
    self: FleetController, references: Sequence[Reference], now: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Stacked x_ref (B, N, 9), u_ref (B, N, 3) and the present yaw and yaw rate (B,)."""
    vehicle = self._design.vehicle
    m = vehicle.mass_kg
    g_c = vehicle.gravity_m_s2 * self._design.drag_cbar_s_per_m
    beta = self._design.tuning.beta_per_s
    window = preview_many(references, now[:, None] + self._steps)
    vel, acc = window.velocity_ned_m_s, window.acceleration_ned_m_s2
    force_d = m * (acc + g_c * vel)
    u_ref = m * (window.jerk_ned_m_s3 + g_c * acc) + beta * force_d
    x_ref = np.concatenate((window.position_ned_m, vel, force_d), axis=2)
    return x_ref, u_ref, window.yaw_rad[:, 0].copy(), window.yaw_rate_rad_s[:, 0].copy()


def update(
    self: FleetController,
    estimate: FleetEstimate,
    references: Sequence[Reference],
    now: float | FloatArray,
    rows: IntArray | None = None,
    reference_s: float | FloatArray | None = None,
) -> FleetSetpoints:
    """One control tick at time ``now`` (s; one for all, or one per row) for every vehicle, or
    for the vehicles ``rows`` (distinct), whose estimates and references come in that order.
    Singular rows are flagged, not raised."""
    tuning = self._design.tuning
    vehicle = self._design.vehicle
    params = SigmaParams(vehicle.mass_kg, self._design.drag_cbar_s_per_m, tuning.beta_per_s, vehicle.gravity_m_s2)
    position, velocity = estimate.position_ned_m, estimate.velocity_ned_m_s
    picked = rows if rows is not None else slice(None)
    check_fleet_inputs(estimate, len(references), self._count if rows is None else len(rows))
    r = rotation_from_quaternion(estimate.q_wxyz_body_to_ned)
    period = tuning.period_s
    last_time = self._last_time_s[picked]
    dt = np.where(np.isfinite(last_time), np.clip(now - last_time, 0.0, 4 * period), period)

    thrust = self._thrust_n[picked].copy()  # (was a view for all rows: Σ then reported the updated T)
    times = np.broadcast_to(
        np.asarray(now if reference_s is None else reference_s, dtype=np.float64), (len(references),)
    )
    x_ref, u_ref, yaw_ref, yaw_rate_ref = _preview(self, references, times)
    # Offset-free: a force bias b, integrated from the position error, joins the force state, so
    # an unmodelled force (a mass error, a payload, a weak battery) is cancelled, not tracked off.
    gain = self._design.vehicle.mass_kg * tuning.position_integral_per_s2
    bias_before = self._bias_n[picked]
    bias = np.clip(
        bias_before + gain * (position - x_ref[:, 0, :3]) * dt[:, None], -self._bias_limit_n, self._bias_limit_n
    )
    f0 = force_state(r, velocity, thrust, params)
    # The disturbance observer: the velocity predicted from the last tick against the one measured.
    # b̂ = σ (F − m g e3) + an additive part: a mass or thrust-curve error scales with the thrust.
    observer = self._observer[picked]
    added, scale = observer[:, :3], observer[:, 10]
    weight = np.array([0.0, 0.0, params.mass_kg * params.gravity_m_s2])
    tau = tuning.disturbance_time_constant_s
    elapsed = now - last_time
    fresh = np.isfinite(last_time) & (elapsed > 0.0) & (elapsed < 4 * period)
    if tau > 0.0:
        step = np.where(fresh, elapsed, 1.0)[:, None]
        thrust_mean = 0.5 * (observer[:, 6:9] + f0) - weight
        drift = (
            0.5 * (observer[:, 6:9] + f0)
            + scale[:, None] * thrust_mean
            + added
            - params.mass_kg * params.gravity_m_s2 * params.drag_cbar_s_per_m * 0.5 * (observer[:, 3:6] + velocity)
        )
        innovation = velocity - (observer[:, 3:6] + step / params.mass_kg * drift)
        taken = observer[:, 9] + fresh
        blend = np.maximum(1.0 - np.exp(-step / tau), 1.0 / np.maximum(taken, 1.0)[:, None])
        moved = blend * params.mass_kg / step * innovation
        norm2 = np.einsum("ij,ij->i", thrust_mean, thrust_mean)
        along = np.where(norm2 > 0.0, np.einsum("ij,ij->i", moved, thrust_mean) / np.where(norm2 > 0, norm2, 1.0), 0.0)
        limit = self._bias_limit_n / (params.mass_kg * params.gravity_m_s2)
        scale = np.where(fresh, np.clip(scale + along, -limit, limit), scale)
        added = np.where(
            fresh[:, None],
            np.clip(added + moved - along[:, None] * thrust_mean, -self._bias_limit_n, self._bias_limit_n),
            added,
        )
    b_hat = np.clip(scale[:, None] * (f0 - weight) + added, -self._bias_limit_n, self._bias_limit_n)
    force = f0 + bias + b_hat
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
        r, velocity, thrust, force - f0, rates, sigma.thrust_rate_n_s, u, u_dot, params, tuning.sigma_derivative_step_s
    )

    unclamped = thrust + sigma.thrust_rate_n_s * period
    thrust_next = np.clip(unclamped, self._thrust_min_n, self._thrust_max_n)
    thrust_cmd = np.where(ok, 0.5 * (thrust + thrust_next), 0.0)
    saturated = ok & ((thrust_next != unclamped) | np.any(tilt != sigma.rates_xy_rad_s, axis=1))
    self._thrust_n[picked] = np.where(ok, thrust_next, thrust)
    self._bias_n[picked] = np.where((saturated | ~ok)[:, None], bias_before, bias)  # anti-windup
    count = observer[:, 9:10] + (fresh & (tau > 0.0))[:, None]
    committed = np.concatenate((added, velocity, f0, count, scale[:, None]), axis=1)
    self._observer[picked] = np.where(ok[:, None], committed, observer)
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


def body_yaw_rate(
    yaw_rate_rad_s: FloatArray, roll_rad: FloatArray, pitch_rad: FloatArray, rate_y_rad_s: FloatArray
) -> FloatArray:
    """Ω_z that produces the yaw-angle rate psi' given roll, pitch and Ω_y (ZYX kinematics)."""
    cos_roll = np.cos(roll_rad)
    well_posed = np.abs(cos_roll) >= MIN_COS_ROLL
    safe = np.where(well_posed, cos_roll, 1.0)
    exact = (yaw_rate_rad_s * np.cos(pitch_rad) - np.sin(roll_rad) * rate_y_rad_s) / safe
    result: FloatArray = np.where(well_posed, exact, yaw_rate_rad_s)
    return result
