"""Rigid-body physics of B quadrotors: the paper's eq. 1-4 with motors (eq. 9), fixed-step RK4.

State per vehicle: NED position p and velocity v, attitude quaternion q [w, x, y, z] (FRD->NED),
body rates w (FRD), rotor speeds (4). Forces and torques:
  m v' = m g e3 - T R e3 + R D_T + F_ext,  D_T = -T K_r R^T (v - wind)        (eq. 2a, 4)
  I w' = -w x I w + G_a(w) + tau,  G_a = -I_r (sum_i s_i w_i) (w x e3)      (eq. 2b, 3)
  tau = mixer rows 2-4 applied to the rotor thrusts (eq. 8), rotors w_i' = (cmd_i - w_i) / tau_m
with the rotor commands clipped to [0, w_max]. The ground (z = 0, NED) is a constraint applied
after each step: the vehicle never sinks below it or bounces off it, and while it rests there
(thrust below weight) it stays level and still.

Pure and vectorised over a leading vehicle axis; time is the caller's (``step`` takes dt). The
arithmetic itself is compiled, one loop over vehicles (vehicle_sim.physics_kernels); this module
holds the state, the constants and the calls.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vehicle_sim import physics_kernels as kernels
from vehicle_sim.model import BoolArray, FloatArray, VehicleModel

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
    gravity: FloatArray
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
            gravity=np.array([m.gravity_m_s2 for m in models]),
            speed_max=np.array([m.rotor_speed_max_rad_s for m in models]),
            models=list(models),
        )


@dataclass(slots=True)
class Environment:
    """What acts on the vehicles from outside: wind (B, 3) NED m/s, extra force (B, 3) N."""

    wind_ned_m_s: FloatArray
    external_force_n: FloatArray


def _params_args(params: FleetParams) -> tuple[FloatArray, ...]:
    return (
        params.mass,
        params.inertia,
        params.c_t,
        params.c_t0,
        params.drag_k,
        params.mixer,
        params.rotor_inertia,
        params.motor_tau,
        params.gravity,
    )


def _env_args(env: Environment, count: int) -> tuple[FloatArray, FloatArray]:
    return _rows(env.wind_ned_m_s, count), _rows(env.external_force_n, count)


def _rows(a: FloatArray, count: int) -> FloatArray:
    """``a`` as a C-contiguous float64 (count, 3) array: itself when it already is one."""
    if a.shape == (count, 3) and a.dtype == np.float64 and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(np.broadcast_to(a, (count, 3)), dtype=np.float64)


def derivative(x: FloatArray, rotor_cmd: FloatArray, params: FleetParams, env: Environment) -> FloatArray:
    """dx/dt (B, 17) of packed states under held rotor speed commands (B, 4)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    cmd = np.ascontiguousarray(np.clip(rotor_cmd, 0.0, params.speed_max[:, None]), dtype=np.float64)
    out = np.empty_like(x)
    for i in range(len(x)):
        kernels.derivative_row(x[i], cmd[i], i, *_params_args(params), *_env_args(env, len(x)), out[i])
    return out


def rk4_step(x: FloatArray, rotor_cmd: FloatArray, params: FleetParams, env: Environment, dt: float) -> FloatArray:
    """One classical Runge-Kutta step of ``dt`` with the quaternion renormalised after it (a new array)."""
    out = np.array(x, dtype=np.float64)
    cmd = np.ascontiguousarray(rotor_cmd, dtype=np.float64)
    kernels.rk4_rows(out, cmd, params.speed_max, *_params_args(params), *_env_args(env, len(out)), dt)
    return out


def step(
    x: FloatArray, rotor_cmd: FloatArray, params: FleetParams, env: Environment, dt: float, ground_z_m: float = 0.0
) -> tuple[BoolArray, BoolArray]:
    """One physics step of every vehicle in place: ``rk4_step`` then ``apply_ground``, in one
    compiled pass (what vehicle_sim runs 400 times a simulated second). Returns which vehicles
    touch the ground and which of those rest on it (thrust at most the weight), each (B,)."""
    cmd = np.ascontiguousarray(rotor_cmd, dtype=np.float64)
    touching = np.empty(len(x), dtype=np.bool_)
    resting = np.empty(len(x), dtype=np.bool_)
    kernels.step_rows(
        x,
        cmd,
        params.speed_max,
        *_params_args(params),
        *_env_args(env, len(x)),
        dt,
        ground_z_m,
        CONTACT_TOLERANCE,
        touching,
        resting,
    )
    return touching, resting


def total_thrust(x: FloatArray, params: FleetParams) -> FloatArray:
    """(B,) the four rotors' thrust (N) at their present speeds: sum of c_t0·ϖ + c_t·ϖ²."""
    speed = x[:, 13:17]
    thrust: FloatArray = (speed * (params.c_t0[:, None] + params.c_t[:, None] * speed)).sum(axis=1)
    return thrust


def apply_ground(x: FloatArray, params: FleetParams, ground_z_m: float = 0.0) -> BoolArray:
    """The ground constraint (returns which vehicles touch it, (B,) bool, and edits x in place).

    Below the ground: put back on it and stop the downward motion. Resting on it (thrust along
    -z below weight): no motion at all, level, yaw kept.
    """
    touching = np.empty(len(x), dtype=np.bool_)
    resting = np.empty(len(x), dtype=np.bool_)
    kernels.ground_rows(
        x, params.mass, params.c_t, params.c_t0, params.gravity, ground_z_m, CONTACT_TOLERANCE, touching, resting
    )
    return touching
