"""vehicle_sim's physics and rate loop as plain numpy, as they were before they were compiled
(vehicle_sim.physics_kernels): the oracle the compiled loops are checked against, row for row.
Slow (numpy's per-call overhead on 3- and 4-vectors); the arithmetic is the same."""

from __future__ import annotations

import numpy as np

from mhg_geometry.rotations import BoolArray, FloatArray, rotation_from_unit_quaternion, yaw_from_quaternion
from vehicle_sim.flight_control import RATE_GAIN_PER_S, FleetRateLoop
from vehicle_sim.model import SPIN
from vehicle_sim.physics import CONTACT_TOLERANCE, Environment, FleetParams, total_thrust

__all__ = ["apply_ground", "derivative", "rk4_step", "rotor_commands", "supported"]


def _bilinear(entries: dict[int, tuple[tuple[float, int, int], ...]], left: int, right: int) -> FloatArray:
    """N (left * right, len(entries)) with out_k = sum c a_i b_j over entries[k] = vec(a bᵀ) N."""
    n = np.zeros((left, right, len(entries)))
    for k, terms in entries.items():
        for c, i, j in terms:
            n[i, j, k] += c
    return n.reshape(left * right, len(entries))


_CROSS = _bilinear({0: ((1, 1, 2), (-1, 2, 1)), 1: ((1, 2, 0), (-1, 0, 2)), 2: ((1, 0, 1), (-1, 1, 0))}, 3, 3)
"""a x b = vec(a bᵀ) _CROSS."""
_QUATERNION_RATE = _bilinear(
    {
        0: ((-0.5, 1, 0), (-0.5, 2, 1), (-0.5, 3, 2)),
        1: ((0.5, 0, 0), (0.5, 2, 2), (-0.5, 3, 1)),
        2: ((0.5, 0, 1), (-0.5, 1, 2), (0.5, 3, 0)),
        3: ((0.5, 0, 2), (0.5, 1, 1), (-0.5, 2, 0)),
    },
    4,
    3,
)
"""q' = 0.5 q (x) [0, w] = vec(q wᵀ) _QUATERNION_RATE."""
_W_CROSS_E3 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
"""w x e3 = w @ _W_CROSS_E3 = (w_y, -w_x, 0)."""


def derivative(x: FloatArray, rotor_cmd: FloatArray, params: FleetParams, env: Environment) -> FloatArray:
    """dx/dt (B, 17) of packed states under held rotor speed commands (B, 4)."""
    return _derivative(x, np.clip(rotor_cmd, 0.0, params.speed_max[:, None]), params, env)


def _derivative(x: FloatArray, cmd: FloatArray, params: FleetParams, env: Environment) -> FloatArray:
    """``derivative`` with the rotor commands already clipped to [0, w_max]. Written for few numpy
    calls (the bilinear maps above), since at small B their overhead is the cost."""
    count = len(x)
    v, q, w, speed = x[:, 3:6], x[:, 6:10], x[:, 10:13], x[:, 13:17]
    r = rotation_from_unit_quaternion(q)
    rotor_thrust = speed * (params.c_t0[:, None] + params.c_t[:, None] * speed)
    wrench = (params.mixer @ rotor_thrust[:, :, None])[:, :, 0]  # [T, tau_x, tau_y, tau_z]
    thrust = wrench[:, 0:1]
    v_body = ((v - env.wind_ned_m_s)[:, None, :] @ r)[:, 0, :]
    force_body = (params.drag_k @ v_body[:, :, None])[:, :, 0]
    force_body[:, 2] += 1.0
    force_body *= -thrust
    accel = (r @ force_body[:, :, None])[:, :, 0]
    accel += env.external_force_n
    accel /= params.mass[:, None]
    accel[:, 2] += params.gravity
    q_dot = (q[:, :, None] * w[:, None, :]).reshape(count, 12) @ _QUATERNION_RATE
    momentum = params.rotor_inertia * (speed @ SPIN)
    inertial = (w[:, :, None] * (params.inertia * w)[:, None, :]).reshape(count, 9) @ _CROSS  # w x I w
    w_dot = wrench[:, 1:4] - momentum[:, None] * (w @ _W_CROSS_E3) - inertial  # G_a = -h (w x e3)
    w_dot /= params.inertia
    speed_dot = (cmd - speed) / params.motor_tau[:, None]
    return np.concatenate((v, accel, q_dot, w_dot, speed_dot), axis=1)


def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise cross products of (B, 3) arrays (numpy's cross is slow for small arrays)."""
    product: FloatArray = (a[:, :, None] * b[:, None, :]).reshape(len(a), 9) @ _CROSS
    return product


def rk4_step(x: FloatArray, rotor_cmd: FloatArray, params: FleetParams, env: Environment, dt: float) -> FloatArray:
    """One classical Runge-Kutta step of ``dt`` with the quaternion renormalised after it."""
    cmd = np.clip(rotor_cmd, 0.0, params.speed_max[:, None])
    k1 = _derivative(x, cmd, params, env)
    k2 = _derivative(x + 0.5 * dt * k1, cmd, params, env)
    k3 = _derivative(x + 0.5 * dt * k2, cmd, params, env)
    k4 = _derivative(x + dt * k3, cmd, params, env)
    out: FloatArray = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    out[:, 6:10] /= np.linalg.norm(out[:, 6:10], axis=1, keepdims=True)
    return out


def supported(x: FloatArray, params: FleetParams) -> BoolArray:
    """(B,) whether the rotors' thrust is at most the weight (up to CONTACT_TOLERANCE): on the
    ground, such a vehicle rests."""
    held: BoolArray = total_thrust(x, params) <= params.mass * params.gravity * (1.0 + CONTACT_TOLERANCE)
    return held


def apply_ground(x: FloatArray, params: FleetParams, ground_z_m: float = 0.0) -> BoolArray:
    """The ground constraint (returns which vehicles touch it, (B,) bool, and edits x in place).

    Below the ground: put back on it and stop the downward motion. Resting on it (thrust along
    -z below weight): no motion at all, level, yaw kept.
    """
    touching = x[:, 2] >= ground_z_m - CONTACT_TOLERANCE
    if not np.any(touching):
        return touching
    x[touching, 2] = ground_z_m
    x[touching, 5] = np.minimum(x[touching, 5], 0.0)
    resting = touching & supported(x, params)
    if np.any(resting):
        yaw = yaw_from_quaternion(x[resting, 6:10])
        x[resting, 3:6] = 0.0
        x[resting, 6:10] = np.column_stack((np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)))
        x[resting, 10:13] = 0.0
    return touching


def rotor_commands(
    loop: FleetRateLoop, rates_frd_rad_s: FloatArray, rotor_speed_rad_s: FloatArray, now: float
) -> FloatArray:
    """Rotor speed commands (B, 4) for the present body rates (B, 3) and rotor speeds (B, 4)."""
    since = now - loop._time_s
    ramp = np.clip(since, 0.0, loop._hold_s)
    rates_d = loop._rates + loop._accel * ramp[:, None]
    accel_d = np.where((since <= loop._hold_s)[:, None], loop._accel, 0.0)
    inertia = loop._inertia
    momentum = loop._rotor_inertia * (rotor_speed_rad_s @ SPIN)
    # tau_d = I W_d' + W_d x I W - G_a(W_d), with G_a(W) = -h (W x e3) = -h (W_y, -W_x, 0)
    gyro_d = -momentum[:, None] * np.column_stack((rates_d[:, 1], -rates_d[:, 0], np.zeros(len(rates_d))))
    tau = (
        inertia * accel_d
        + cross(rates_d, inertia * rates_frd_rad_s)
        - gyro_d
        - inertia * RATE_GAIN_PER_S * (rates_frd_rad_s - rates_d)
    )
    wrench = np.column_stack((loop._thrust_n, tau))
    thrusts = np.einsum("bij,bj->bi", loop._inverse_mixer, wrench)
    thrusts = np.clip(thrusts, 0.0, loop._max_rotor_thrust[:, None])
    a, b = loop._coeff[:, None], loop._coeff_linear[:, None]
    speed = 2.0 * thrusts / (b + np.sqrt(b * b + 4.0 * a * thrusts) + 1e-300)  # eq. 9 inverted
    return np.where(loop._active[:, None], speed, 0.0)
