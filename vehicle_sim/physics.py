"""Rigid-body physics of B quadrotors: the paper's eq. 1-4 with motors (eq. 9), fixed-step RK4.

State per vehicle: NED position p and velocity v, attitude quaternion q [w, x, y, z] (FRD->NED),
body rates w (FRD), rotor speeds (4). Forces and torques:
  m v' = m g e3 - T R e3 + R D_T + F_ext,  D_T = -T K_r R^T (v - wind)        (eq. 2a, 4)
  I w' = -w x I w + G_a(w) + tau,  G_a = -I_r (sum_i s_i w_i) (w x e3)      (eq. 2b, 3)
  tau = mixer rows 2-4 applied to the rotor thrusts (eq. 8), rotors w_i' = (cmd_i - w_i) / tau_m
with the rotor commands clipped to [0, w_max]. The ground (z = 0, NED) is a constraint applied
after each step: the vehicle never sinks below it or bounces off it, and while it rests there
(thrust below weight) it stays level and still.

Pure and vectorised over a leading vehicle axis; time is the caller's (``step`` takes dt).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mhg_geometry.rotations import rotation_from_unit_quaternion, yaw_from_quaternion
from vehicle_sim.model import GRAVITY_M_S2, SPIN, BoolArray, FloatArray, VehicleModel

E3 = np.array([0.0, 0.0, 1.0])
CONTACT_TOLERANCE = 1e-9
"""Numerical slack of the ground contact, in metres below the ground and as a fraction of the
weight: a vehicle held exactly on the ground (PX4's Hold entered after touchdown) has its height
and its thrust-minus-weight at rounding level, and must rest, not flicker between states."""


@dataclass(slots=True)
class FleetState:
    """The true state of B vehicles; arrays are (B, 3), (B, 3), (B, 4), (B, 3), (B, 4)."""

    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    q_wxyz: FloatArray
    rates_frd_rad_s: FloatArray
    rotor_speed_rad_s: FloatArray

    @classmethod
    def at_rest(cls, positions_ned_m: FloatArray, yaw_rad: FloatArray | None = None) -> FleetState:
        """Vehicles standing still and level at the given positions, motors stopped."""
        count = positions_ned_m.shape[0]
        yaw = np.zeros(count) if yaw_rad is None else yaw_rad
        q = np.column_stack((np.cos(yaw / 2), np.zeros(count), np.zeros(count), np.sin(yaw / 2)))
        return cls(
            positions_ned_m.astype(float).copy(), np.zeros((count, 3)), q, np.zeros((count, 3)), np.zeros((count, 4))
        )

    def pack(self) -> FloatArray:
        """(B, 17) for the integrator."""
        return np.concatenate(
            (self.position_ned_m, self.velocity_ned_m_s, self.q_wxyz, self.rates_frd_rad_s, self.rotor_speed_rad_s),
            axis=1,
        )

    @classmethod
    def unpack(cls, x: FloatArray) -> FleetState:
        """The inverse of ``pack`` (copies)."""
        return cls(x[:, 0:3].copy(), x[:, 3:6].copy(), x[:, 6:10].copy(), x[:, 10:13].copy(), x[:, 13:17].copy())


@dataclass(slots=True)
class FleetParams:
    """Per-vehicle constants stacked for vectorised evaluation."""

    mass: FloatArray
    inertia: FloatArray
    c_t: FloatArray
    c_t0: FloatArray
    drag_k: FloatArray
    mixer: FloatArray
    rotor_inertia: FloatArray
    motor_tau: FloatArray
    speed_max: FloatArray
    models: list[VehicleModel] = field(default_factory=list)

    @classmethod
    def of(cls, models: list[VehicleModel]) -> FleetParams:
        """Stack the constants of ``models``."""
        k = np.zeros((len(models), 3, 3))
        for i, m in enumerate(models):
            c, b = m.drag_cbar_s_per_m, m.drag_bbar_s_per_m
            k[i] = np.array([[c, -b, 0.0], [b, c, 0.0], [0.0, 0.0, 0.0]])
        return cls(
            mass=np.array([m.mass_kg for m in models]),
            inertia=np.array([m.inertia_kg_m2 for m in models]),
            c_t=np.array([m.thrust_coeff for m in models]),
            c_t0=np.array([m.thrust_coeff_linear for m in models]),
            drag_k=k,
            mixer=np.array([m.mixer() for m in models]),
            rotor_inertia=np.array([m.rotor_inertia_kg_m2 for m in models]),
            motor_tau=np.array([m.motor_time_constant_s for m in models]),
            speed_max=np.array([m.rotor_speed_max_rad_s for m in models]),
            models=list(models),
        )


@dataclass(slots=True)
class Environment:
    """What acts on the vehicles from outside: wind (B, 3) NED m/s, extra force (B, 3) N."""

    wind_ned_m_s: FloatArray
    external_force_n: FloatArray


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
    accel[:, 2] += GRAVITY_M_S2
    q_dot = (q[:, :, None] * w[:, None, :]).reshape(count, 12) @ _QUATERNION_RATE
    momentum = params.rotor_inertia * (speed @ SPIN)
    inertial = (w[:, :, None] * (params.inertia * w)[:, None, :]).reshape(count, 9) @ _CROSS  # w x I w
    w_dot = wrench[:, 1:4] - momentum[:, None] * (w @ _W_CROSS_E3) - inertial  # G_a = -h (w x e3)
    w_dot /= params.inertia
    speed_dot = (cmd - speed) / params.motor_tau[:, None]
    return np.concatenate((v, accel, q_dot, w_dot, speed_dot), axis=1)


def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise cross products of (B, 3) arrays (numpy's cross is slow for small arrays)."""
    return (a[:, :, None] * b[:, None, :]).reshape(len(a), 9) @ _CROSS


def rk4_step(x: FloatArray, rotor_cmd: FloatArray, params: FleetParams, env: Environment, dt: float) -> FloatArray:
    """One classical Runge-Kutta step of ``dt`` with the quaternion renormalised after it."""
    cmd = np.clip(rotor_cmd, 0.0, params.speed_max[:, None])
    k1 = _derivative(x, cmd, params, env)
    k2 = _derivative(x + 0.5 * dt * k1, cmd, params, env)
    k3 = _derivative(x + 0.5 * dt * k2, cmd, params, env)
    k4 = _derivative(x + dt * k3, cmd, params, env)
    out = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    out[:, 6:10] /= np.linalg.norm(out[:, 6:10], axis=1, keepdims=True)
    return out


def total_thrust(x: FloatArray, params: FleetParams) -> FloatArray:
    """(B,) the four rotors' thrust (N) at their present speeds: sum of c_t0·ϖ + c_t·ϖ²."""
    speed = x[:, 13:17]
    thrust: FloatArray = (speed * (params.c_t0[:, None] + params.c_t[:, None] * speed)).sum(axis=1)
    return thrust


def supported(x: FloatArray, params: FleetParams) -> BoolArray:
    """(B,) whether the rotors' thrust is at most the weight (up to CONTACT_TOLERANCE): on the
    ground, such a vehicle rests."""
    held: BoolArray = total_thrust(x, params) <= params.mass * GRAVITY_M_S2 * (1.0 + CONTACT_TOLERANCE)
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
