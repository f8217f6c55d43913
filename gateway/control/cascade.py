"""The baseline to beat: PX4's multicopter cascade, run off-board at the gateway's rate.

What a user would otherwise fly: PX4's position controller (mc_pos_control's PositionControl)
and attitude controller (mc_att_control's AttitudeControl) with their default gains, computed
here and sent as the same SET_ATTITUDE_TARGET rates + thrust as the MPC. Per tick, per vehicle:

  1. position P:  v_sp = v_ff + K_p (p_ref - p), limited like MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_*;
  2. velocity PID: a_sp = a_ff + K_vp (v_sp - v) + I - K_vd v̇ (D on the measured velocity's
     derivative, low-passed like MPC_VELD_LP), the integral clamped and frozen while the thrust
     saturates (anti-windup);
  3. acceleration to thrust and attitude (PX4's ``_accelerationControl``): the thrust axis from
     (-a_x, -a_y, g), tilt limited to MPC_TILTMAX_AIR, collective thrust m (g - a_z) / cos(tilt)
     and the yaw setpoint make the attitude setpoint;
  4. attitude P (PX4's ``AttitudeControl::update``): reduced attitude first, yaw weighted by
     MC_YAW_WEIGHT, rates = 2 sign(q_e,w) q_e,xyz K_att plus the yaw-rate feedforward, limited
     like MC_*RATE_MAX.

"Scaled to the vehicle": PX4's velocity gains are accelerations per m/s since v1.12, so they carry
across masses; the vehicle enters through its mass and thrust curve, which turn the acceleration
setpoint into newtons and then into the normalised command (PX4 uses MPC_THR_HOVER for that).
Not modelled: PX4's trajectory smoothing (the reference already is smooth), horizontal-thrust
margin (MPC_THR_XY_MARGIN) and the onboard rate loop (the vehicle runs its own). Batched over B
vehicles like ``FleetController`` and returning the same ``FleetSetpoints``; pure, no clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gateway.control.setpoints import FleetEstimate, FleetSetpoints, check_fleet_inputs, selection
from gateway.control.sigma import SigmaParams, force_state
from gateway.control.trajectory import Reference
from gateway.control.vehicle import VehicleParams
from mhg_geometry.rotations import (
    BoolArray,
    FloatArray,
    IntArray,
    quaternion_vectors,
    rotation_from_quaternion,
    skew,
)


@dataclass(frozen=True, slots=True)
class CascadeGains:
    """PX4's default gains and limits (parameter names as in PX4's parameter reference)."""

    rate_hz: float = 16.0
    position_p_xy_per_s: float = 0.95  # MPC_XY_P
    position_p_z_per_s: float = 1.0  # MPC_Z_P
    velocity_p_xy_per_s: float = 1.8  # MPC_XY_VEL_P_ACC
    velocity_i_xy_per_s2: float = 0.4  # MPC_XY_VEL_I_ACC
    velocity_d_xy: float = 0.2  # MPC_XY_VEL_D_ACC
    velocity_p_z_per_s: float = 4.0  # MPC_Z_VEL_P_ACC
    velocity_i_z_per_s2: float = 2.0  # MPC_Z_VEL_I_ACC
    velocity_d_z: float = 0.0  # MPC_Z_VEL_D_ACC
    velocity_derivative_cutoff_hz: float = 5.0  # MPC_VELD_LP
    max_speed_xy_m_s: float = 12.0  # MPC_XY_VEL_MAX
    max_speed_up_m_s: float = 3.0  # MPC_Z_VEL_MAX_UP
    max_speed_down_m_s: float = 1.0  # MPC_Z_VEL_MAX_DN
    max_tilt_rad: float = math.radians(45.0)  # MPC_TILTMAX_AIR
    thrust_norm_min: float = 0.12  # MPC_THR_MIN
    thrust_norm_max: float = 1.0  # MPC_THR_MAX
    attitude_p_roll_per_s: float = 6.5  # MC_ROLL_P
    attitude_p_pitch_per_s: float = 6.5  # MC_PITCH_P
    attitude_p_yaw_per_s: float = 2.8  # MC_YAW_P
    yaw_weight: float = 0.4  # MC_YAW_WEIGHT
    max_rate_roll_pitch_rad_s: float = math.radians(220.0)  # MC_ROLLRATE_MAX, MC_PITCHRATE_MAX
    max_rate_yaw_rad_s: float = math.radians(200.0)  # MC_YAWRATE_MAX

    def __post_init__(self) -> None:
        if not (0.0 < self.yaw_weight <= 1.0 and 0.0 < self.max_tilt_rad < math.pi / 2 and self.rate_hz > 0):
            raise ValueError(f"cascade gains out of range: {self}")
        if not 0.0 <= self.thrust_norm_min < self.thrust_norm_max <= 1.0:
            raise ValueError(f"cascade thrust limits must satisfy 0 <= min < max <= 1: {self}")

    @property
    def period_s(self) -> float:
        """The control period."""
        return 1.0 / self.rate_hz


class FleetCascade:
    """PX4's cascade for ``count`` vehicles of one type (see the module docstring)."""

    def __init__(self, vehicle: VehicleParams, gains: CascadeGains, count: int) -> None:
        if count < 1:
            raise ValueError(f"count must be at least 1, got {count}")
        self.vehicle, self.gains, self._count = vehicle, gains, count
        self._sigma = SigmaParams(vehicle.mass_kg, vehicle.drag_cbar_s_per_m, 0.0, vehicle.gravity_m_s2)
        curve = vehicle.thrust_curve
        self._thrust_min_n = curve.thrust_n(gains.thrust_norm_min)
        self._thrust_max_n = curve.thrust_n(gains.thrust_norm_max)
        g = gains
        self._kp = np.array([g.position_p_xy_per_s, g.position_p_xy_per_s, g.position_p_z_per_s])
        self._kv = np.array([g.velocity_p_xy_per_s, g.velocity_p_xy_per_s, g.velocity_p_z_per_s])
        self._ki = np.array([g.velocity_i_xy_per_s2, g.velocity_i_xy_per_s2, g.velocity_i_z_per_s2])
        self._kd = np.array([g.velocity_d_xy, g.velocity_d_xy, g.velocity_d_z])
        self._katt = np.array(
            [g.attitude_p_roll_per_s, g.attitude_p_pitch_per_s, g.attitude_p_yaw_per_s / g.yaw_weight]
        )
        self._max_rate = np.array([g.max_rate_roll_pitch_rad_s, g.max_rate_roll_pitch_rad_s, g.max_rate_yaw_rad_s])
        self._integral = np.zeros((count, 3))
        self._velocity_dot = np.zeros((count, 3))
        self._last_velocity = np.zeros((count, 3))
        self._thrust_n = np.full(count, vehicle.hover_thrust_n)
        self._last_time_s = np.full(count, -np.inf)

    @property
    def count(self) -> int:
        """How many vehicles this controller flies."""
        return self._count

    @property
    def period_s(self) -> float:
        """The control period."""
        return self.gains.period_s

    @property
    def drag_cbar_s_per_m(self) -> float:
        """The lumped drag the force state is computed with (the vehicle's)."""
        return self.vehicle.drag_cbar_s_per_m

    @property
    def thrust_state_n(self) -> FloatArray:
        """The thrust last commanded (B,), newtons (a copy)."""
        return self._thrust_n.copy()

    def reset(
        self,
        thrust_n: FloatArray | float | None = None,
        mask: BoolArray | None = None,
        hovering_q_wxyz: FloatArray | None = None,
        thrust_known: bool = True,
    ) -> None:
        """Engage afresh as PX4 does: the integrators and the derivative filter cleared, so the first
        command is hover thrust plus the PID; ``thrust_n`` (default: hover) is the thrust the vehicle
        holds now, which the force state reports until the first command acts. With
        ``hovering_q_wxyz`` (B, 4) the vehicles hold that thrust at rest at those attitudes, and the
        velocity integral starts where it commands that same thrust vector (as PX4's hover-thrust
        estimate would), clamped as the integral is. ``thrust_known`` changes nothing here: the
        integral has no memory to weigh the prior in, and learns on at its one rate either way."""
        start = self.vehicle.hover_thrust_n if thrust_n is None else thrust_n
        selected = selection(mask, self._count)
        start_n = np.broadcast_to(np.asarray(start, dtype=np.float64), (self._count,))
        self._integral[selected] = (
            0.0 if hovering_q_wxyz is None else self._hover_integral(start_n, hovering_q_wxyz)[selected]
        )
        self._velocity_dot[selected] = 0.0
        self._thrust_n[selected] = start_n[selected]
        self._last_time_s[selected] = -np.inf

    def _hover_integral(self, thrust_n: FloatArray, q_wxyz: FloatArray) -> FloatArray:
        """The integral (B, 3) whose acceleration setpoint at rest makes the thrust vector -T R e3:
        step 3 of ``update`` inverted (a_z = g + t_z / m, a_xy = g t_xy / -t_z)."""
        g, m = self.vehicle.gravity_m_s2, self.vehicle.mass_kg
        t = -thrust_n[:, None] * rotation_from_quaternion(np.asarray(q_wxyz, dtype=np.float64))[:, :, 2]
        up = np.maximum(-t[:, 2], 1e-6)
        integral = np.column_stack((g * t[:, 0] / up, g * t[:, 1] / up, g + t[:, 2] / m))
        integral[:, :2] = np.clip(integral[:, :2], -0.5 * g, 0.5 * g)
        integral[:, 2] = np.clip(integral[:, 2], -g, g)
        return integral

    def update(
        self,
        estimate: FleetEstimate,
        references: Sequence[Reference],
        now: float | FloatArray,
        rows: IntArray | None = None,
        reference_s: float | FloatArray | None = None,
    ) -> FleetSetpoints:
        """One tick at ``now`` (s; scalar or per row; the integrators' clock) for every vehicle, or
        for those in ``rows`` (distinct; the estimates and references in that order), the
        references read at ``reference_s`` (default ``now``)."""
        position, velocity = estimate.position_ned_m, estimate.velocity_ned_m_s
        count = self._count if rows is None else len(rows)
        picked = rows if rows is not None else slice(None)
        check_fleet_inputs(estimate, len(references), count)
        g_ = self.gains
        vehicle = self.vehicle
        g, m = vehicle.gravity_m_s2, vehicle.mass_kg
        r = rotation_from_quaternion(estimate.q_wxyz_body_to_ned)
        last_time = self._last_time_s[picked]
        fresh = np.isfinite(last_time)
        dt = np.where(fresh, np.clip(now - last_time, 1e-3, 4 * g_.period_s), g_.period_s)
        integral, velocity_dot = self._integral[picked], self._velocity_dot[picked]

        times = np.broadcast_to(np.asarray(now if reference_s is None else reference_s, dtype=np.float64), (count,))
        points = [reference.sample(float(t)) for reference, t in zip(references, times, strict=True)]
        p_ref = np.array([p.position_ned_m for p in points])
        v_ff = np.array([p.velocity_ned_m_s for p in points])
        a_ff = np.array([p.acceleration_ned_m_s2 for p in points])
        yaw_ref = np.array([p.yaw_rad for p in points])
        yaw_rate_ref = np.array([p.yaw_rate_rad_s for p in points])

        # 1. position P, velocity limits
        v_sp = v_ff + self._kp * (p_ref - position)
        horizontal = np.linalg.norm(v_sp[:, :2], axis=1, keepdims=True)
        v_sp[:, :2] *= np.minimum(1.0, g_.max_speed_xy_m_s / np.maximum(horizontal, 1e-9))
        v_sp[:, 2] = np.clip(v_sp[:, 2], -g_.max_speed_up_m_s, g_.max_speed_down_m_s)

        # 2. velocity PID (D on the low-passed derivative of the measured velocity)
        alpha = (dt / (dt + 1.0 / (2 * math.pi * g_.velocity_derivative_cutoff_hz)))[:, None]
        raw_dot = np.where(fresh[:, None], (velocity - self._last_velocity[picked]) / dt[:, None], 0.0)
        velocity_dot = np.where(fresh[:, None], velocity_dot + alpha * (raw_dot - velocity_dot), 0.0)
        self._velocity_dot[picked] = velocity_dot
        self._last_velocity[picked] = velocity
        error = v_sp - velocity
        a_sp = a_ff + self._kv * error + integral - self._kd * velocity_dot

        # 3. acceleration -> thrust axis (tilt limited) and collective thrust
        # The body z axis (FRD, down) opposes the specific force a - g e3; PX4 keeps g for its z part.
        axis = np.column_stack((-a_sp[:, 0], -a_sp[:, 1], np.full(count, g)))
        b3 = axis / np.linalg.norm(axis, axis=1, keepdims=True)
        cos_tilt = b3[:, 2]
        too_steep = cos_tilt < math.cos(g_.max_tilt_rad)
        if np.any(too_steep):
            horizontal_dir = b3[:, :2] / np.maximum(np.linalg.norm(b3[:, :2], axis=1, keepdims=True), 1e-12)
            limited = np.column_stack(
                (math.sin(g_.max_tilt_rad) * horizontal_dir, np.full(count, math.cos(g_.max_tilt_rad)))
            )
            b3 = np.where(too_steep[:, None], limited, b3)
            cos_tilt = b3[:, 2]
        thrust_unclamped = m * (g - a_sp[:, 2]) / cos_tilt
        thrust = np.clip(thrust_unclamped, self._thrust_min_n, self._thrust_max_n)
        saturated = (thrust != thrust_unclamped) | too_steep
        # Anti-windup: integrate only where the thrust is not saturated in the direction of the error.
        pushing_up = (thrust_unclamped > self._thrust_max_n) & (error[:, 2] < 0)
        pushing_down = (thrust_unclamped < self._thrust_min_n) & (error[:, 2] > 0)
        freeze = np.column_stack((too_steep, too_steep, pushing_up | pushing_down))
        integral = np.where(freeze, integral, integral + self._ki * error * dt[:, None])
        integral[:, :2] = np.clip(integral[:, :2], -0.5 * g, 0.5 * g)
        integral[:, 2] = np.clip(integral[:, 2], -g, g)
        self._integral[picked] = integral

        # Attitude setpoint: body z = b3, x from the yaw setpoint (PX4's bodyzToAttitude).
        z_d = b3
        y_c = np.column_stack((-np.sin(yaw_ref), np.cos(yaw_ref), np.zeros(count)))
        x_d = np.cross(y_c, z_d)
        x_d /= np.linalg.norm(x_d, axis=1, keepdims=True)
        y_d = np.cross(z_d, x_d)
        r_d = np.stack((x_d, y_d, z_d), axis=2)

        # 4. attitude P
        # Yaw-rate feedforward about the world's z axis seen from the body (R^T e3, the third row of R).
        rates = self._attitude_rates(r, r_d) + r[:, 2, :] * yaw_rate_ref[:, None]
        rates = np.clip(rates, -self._max_rate, self._max_rate)

        # What acts now by the model, as the MPC reports its F + b: the force state of the thrust
        # in effect, and the integral's unmodelled acceleration (-integral, which a_sp cancels).
        force = force_state(r, velocity, self._thrust_n[picked], self._sigma) - m * integral
        self._thrust_n[picked] = thrust
        self._last_time_s[picked] = np.broadcast_to(np.asarray(now, dtype=np.float64), (count,))  # dt's clock
        zeros = np.zeros((count, 3))
        return FleetSetpoints(
            time_s=now,
            body_rates_frd_rad_s=rates,
            body_rate_accel_frd_rad_s2=zeros,
            thrust_n=thrust,
            thrust_norm=vehicle.thrust_curve.normalise_many(thrust),
            u_n_s=zeros,
            u_dot_n_s2=zeros,
            force_n=force,
            saturated=saturated,
            sigma=None,
        )

    def _attitude_rates(self, r: FloatArray, r_d: FloatArray) -> FloatArray:
        """PX4's attitude P: tilt (reduced attitude) at full gain, yaw mixed in by MC_YAW_WEIGHT."""
        e_z, e_z_d = r[:, :, 2], r_d[:, :, 2]
        axis = np.cross(e_z, e_z_d)
        cos_angle = np.sum(e_z * e_z_d, axis=1)
        degenerate = cos_angle < -0.99999  # opposite thrust axes: PX4 falls back to the full attitude
        k = skew(axis)
        shortest = np.eye(3) + k + (k @ k) / np.where(degenerate, 1.0, 1.0 + cos_angle)[:, None, None]
        r_red = np.where(degenerate[:, None, None], r_d, shortest @ r)
        mix = np.swapaxes(r_red, 1, 2) @ r_d  # a rotation about body z
        yaw_mix = self.gains.yaw_weight * np.arctan2(mix[:, 1, 0], mix[:, 0, 0])
        c, s = np.cos(yaw_mix), np.sin(yaw_mix)
        rz = np.zeros((len(r), 3, 3))
        rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
        error = np.swapaxes(r, 1, 2) @ (r_red @ rz)
        rates: FloatArray = 2.0 * quaternion_vectors(error) * self._katt
        return rates
