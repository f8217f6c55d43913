"""The compiled inner loops of vehicle_sim: rigid-body derivative, RK4, ground contact, rate loop.

Why compiled: at 400 physics steps a simulated second, a numpy RK4 costs ~250 µs a step for one
vehicle, almost all of it numpy's per-call overhead on arrays of 3 and 4 numbers (about 200 calls
a step); the same arithmetic as a loop over vehicles compiled by numba costs a few µs, for one
vehicle or a hundred. Each function here is one row's scalar arithmetic looped over the rows;
``vehicle_sim.physics`` and ``vehicle_sim.flight_control`` hold the meaning (docstrings, the
equations' sources) and call these with their arrays. Compiled once per machine and cached next to
this file (numba's ``cache=True``, or NUMBA_CACHE_DIR), so a process after the first loads them
instead of compiling (about 3 s on this project's 2-core machine).

Quaternions here are used unnormalised inside a step, as the numpy code did: the rotation's
homogeneous form (w² + x² - y² - z², ...) scales with |q|², and RK4's stages see that scaling,
then the step renormalises.
"""

from __future__ import annotations

import math

import numpy as np

from mhg_common.jit import numba
from vehicle_sim.model import SPIN

_S0, _S1, _S2, _S3 = (float(s) for s in SPIN)

# Signatures are given, so the kernels compile (or load from the cache) at import, never in the
# middle of a flight, and an array of the wrong layout is refused (TypeError) instead of compiled
# for anew: every array is float64 or bool, C-contiguous.
_V = numba.float64[::1]
_M = numba.float64[:, ::1]
_T = numba.float64[:, :, ::1]
_B = numba.boolean[::1]
_F = numba.float64
_CONSTANTS = (
    _V,
    _M,
    _V,
    _V,
    _T,
    _T,
    _V,
    _V,
    _V,
)  # mass, inertia, c_t, c_t0, drag_k, mixer, rotor_inertia, motor_tau, g


@numba.njit(numba.void(_V, _V, numba.int64, *_CONSTANTS, _M, _M, _V), cache=True)
def derivative_row(
    x: np.ndarray,
    cmd: np.ndarray,
    i: int,
    mass: np.ndarray,
    inertia: np.ndarray,
    c_t: np.ndarray,
    c_t0: np.ndarray,
    drag_k: np.ndarray,
    mixer: np.ndarray,
    rotor_inertia: np.ndarray,
    motor_tau: np.ndarray,
    gravity: np.ndarray,
    wind: np.ndarray,
    ext: np.ndarray,
    out: np.ndarray,
) -> None:
    """dx/dt (17,) of vehicle ``i``'s packed state ``x`` (17,) under clipped rotor commands (4,)."""
    vx, vy, vz = x[3], x[4], x[5]
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    # R (body -> NED) in the homogeneous form, row-major r00..r22.
    r00 = qw * qw + qx * qx - qy * qy - qz * qz
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = qw * qw - qx * qx + qy * qy - qz * qz
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = qw * qw - qx * qx - qy * qy + qz * qz
    # Rotor thrusts and the wrench [T, tau_x, tau_y, tau_z] through the mixer.
    rotor = np.empty(4)
    for j in range(4):
        s = x[13 + j]
        rotor[j] = s * (c_t0[i] + c_t[i] * s)
    wrench = np.zeros(4)
    for a in range(4):
        for j in range(4):
            wrench[a] += mixer[i, a, j] * rotor[j]
    thrust = wrench[0]
    # Drag D_T = -T K_r R^T (v - wind), in body axes, beside the thrust -T e3.
    ax, ay, az = vx - wind[i, 0], vy - wind[i, 1], vz - wind[i, 2]
    bx = r00 * ax + r10 * ay + r20 * az
    by = r01 * ax + r11 * ay + r21 * az
    bz = r02 * ax + r12 * ay + r22 * az
    k = drag_k[i]
    fx = -thrust * (k[0, 0] * bx + k[0, 1] * by + k[0, 2] * bz)
    fy = -thrust * (k[1, 0] * bx + k[1, 1] * by + k[1, 2] * bz)
    fz = -thrust * (k[2, 0] * bx + k[2, 1] * by + k[2, 2] * bz + 1.0)
    m = mass[i]
    out[0], out[1], out[2] = vx, vy, vz
    out[3] = (r00 * fx + r01 * fy + r02 * fz + ext[i, 0]) / m
    out[4] = (r10 * fx + r11 * fy + r12 * fz + ext[i, 1]) / m
    out[5] = (r20 * fx + r21 * fy + r22 * fz + ext[i, 2]) / m + gravity[i]
    # q' = 0.5 q (x) [0, w].
    out[6] = -0.5 * (qx * wx + qy * wy + qz * wz)
    out[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    out[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    # I w' = tau - h (w x e3) - w x I w, h the rotors' net angular momentum along the body z.
    h = rotor_inertia[i] * (_S0 * x[13] + _S1 * x[14] + _S2 * x[15] + _S3 * x[16])
    ix, iy, iz = inertia[i, 0], inertia[i, 1], inertia[i, 2]
    hx, hy, hz = ix * wx, iy * wy, iz * wz
    out[10] = (wrench[1] - h * wy - (wy * hz - wz * hy)) / ix
    out[11] = (wrench[2] + h * wx - (wz * hx - wx * hz)) / iy
    out[12] = (wrench[3] - (wx * hy - wy * hx)) / iz
    for j in range(4):
        out[13 + j] = (cmd[j] - x[13 + j]) / motor_tau[i]


@numba.njit(numba.void(_M, _M, _V, *_CONSTANTS, _M, _M, _F), cache=True)
def rk4_rows(
    x: np.ndarray,
    cmd: np.ndarray,
    speed_max: np.ndarray,
    mass: np.ndarray,
    inertia: np.ndarray,
    c_t: np.ndarray,
    c_t0: np.ndarray,
    drag_k: np.ndarray,
    mixer: np.ndarray,
    rotor_inertia: np.ndarray,
    motor_tau: np.ndarray,
    gravity: np.ndarray,
    wind: np.ndarray,
    ext: np.ndarray,
    dt: float,
) -> None:
    """One classical RK4 step of ``dt`` for every row of ``x`` (B, 17), in place, under the rotor
    speed commands ``cmd`` (B, 4) clipped to [0, speed_max]; quaternions renormalised after it."""
    c = np.empty(4)
    k1 = np.empty(17)
    k2 = np.empty(17)
    k3 = np.empty(17)
    k4 = np.empty(17)
    stage = np.empty(17)
    for i in range(x.shape[0]):
        row = x[i]
        for j in range(4):
            c[j] = min(max(cmd[i, j], 0.0), speed_max[i])
        derivative_row(
            row, c, i, mass, inertia, c_t, c_t0, drag_k, mixer, rotor_inertia, motor_tau, gravity, wind, ext, k1
        )
        for n in range(17):
            stage[n] = row[n] + 0.5 * dt * k1[n]
        derivative_row(
            stage, c, i, mass, inertia, c_t, c_t0, drag_k, mixer, rotor_inertia, motor_tau, gravity, wind, ext, k2
        )
        for n in range(17):
            stage[n] = row[n] + 0.5 * dt * k2[n]
        derivative_row(
            stage, c, i, mass, inertia, c_t, c_t0, drag_k, mixer, rotor_inertia, motor_tau, gravity, wind, ext, k3
        )
        for n in range(17):
            stage[n] = row[n] + dt * k3[n]
        derivative_row(
            stage, c, i, mass, inertia, c_t, c_t0, drag_k, mixer, rotor_inertia, motor_tau, gravity, wind, ext, k4
        )
        for n in range(17):
            row[n] = row[n] + dt / 6.0 * (k1[n] + 2.0 * k2[n] + 2.0 * k3[n] + k4[n])
        norm = math.sqrt(row[6] * row[6] + row[7] * row[7] + row[8] * row[8] + row[9] * row[9])
        for n in range(6, 10):
            row[n] /= norm


@numba.njit(numba.void(_M, _V, _V, _V, _V, _F, _F, _B, _B), cache=True)
def ground_rows(
    x: np.ndarray,
    mass: np.ndarray,
    c_t: np.ndarray,
    c_t0: np.ndarray,
    gravity: np.ndarray,
    ground_z: float,
    tolerance: float,
    touching: np.ndarray,
    resting: np.ndarray,
) -> None:
    """The ground constraint on every row of ``x`` in place; ``touching``/``resting`` (B,) filled."""
    for i in range(x.shape[0]):
        row = x[i]
        touching[i] = row[2] >= ground_z - tolerance
        resting[i] = False
        if not touching[i]:
            continue
        row[2] = ground_z
        row[5] = min(row[5], 0.0)
        thrust = 0.0
        for j in range(4):
            s = row[13 + j]
            thrust += s * (c_t0[i] + c_t[i] * s)
        if thrust > mass[i] * gravity[i] * (1.0 + tolerance):
            continue
        resting[i] = True
        w, qx, qy, qz = row[6], row[7], row[8], row[9]
        yaw = math.atan2(2.0 * (w * qz + qx * qy), w * w + qx * qx - qy * qy - qz * qz)
        row[3] = row[4] = row[5] = 0.0
        row[6], row[7], row[8], row[9] = math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)
        row[10] = row[11] = row[12] = 0.0


@numba.njit(numba.void(_M, _M, _V, *_CONSTANTS, _M, _M, _F, _F, _F, _B, _B), cache=True)
def step_rows(
    x: np.ndarray,
    cmd: np.ndarray,
    speed_max: np.ndarray,
    mass: np.ndarray,
    inertia: np.ndarray,
    c_t: np.ndarray,
    c_t0: np.ndarray,
    drag_k: np.ndarray,
    mixer: np.ndarray,
    rotor_inertia: np.ndarray,
    motor_tau: np.ndarray,
    gravity: np.ndarray,
    wind: np.ndarray,
    ext: np.ndarray,
    dt: float,
    ground_z: float,
    tolerance: float,
    touching: np.ndarray,
    resting: np.ndarray,
) -> None:
    """``rk4_rows`` then ``ground_rows``: one physics step of the fleet in one call."""
    rk4_rows(
        x, cmd, speed_max, mass, inertia, c_t, c_t0, drag_k, mixer, rotor_inertia, motor_tau, gravity, wind, ext, dt
    )
    ground_rows(x, mass, c_t, c_t0, gravity, ground_z, tolerance, touching, resting)


@numba.njit(numba.void(_M, _M, _F, _B, _M, _M, _V, _V, _V, _M, _V, _V, _T, _V, _V, _V, _M), cache=True)
def rate_loop_rows(
    rates: np.ndarray,
    speeds: np.ndarray,
    now: float,
    active: np.ndarray,
    rates_cmd: np.ndarray,
    accel_cmd: np.ndarray,
    time_s: np.ndarray,
    hold_s: np.ndarray,
    thrust_n: np.ndarray,
    inertia: np.ndarray,
    rotor_inertia: np.ndarray,
    gain: np.ndarray,
    inverse_mixer: np.ndarray,
    max_rotor_thrust: np.ndarray,
    coeff: np.ndarray,
    coeff_linear: np.ndarray,
    out: np.ndarray,
) -> None:
    """Rotor speed commands (B, 4) into ``out`` from eq. 11-12 for body rates (B, 3) and rotor
    speeds (B, 4): the commanded rates ramp along their slope for the hold, then hold."""
    wrench = np.empty(4)
    for i in range(rates.shape[0]):
        if not active[i]:
            out[i, :] = 0.0
            continue
        since = now - time_s[i]
        ramp = min(max(since, 0.0), hold_s[i])
        feedforward = 1.0 if since <= hold_s[i] else 0.0
        dx = rates_cmd[i, 0] + accel_cmd[i, 0] * ramp
        dy = rates_cmd[i, 1] + accel_cmd[i, 1] * ramp
        dz = rates_cmd[i, 2] + accel_cmd[i, 2] * ramp
        wx, wy, wz = rates[i, 0], rates[i, 1], rates[i, 2]
        ix, iy, iz = inertia[i, 0], inertia[i, 1], inertia[i, 2]
        h = rotor_inertia[i] * (_S0 * speeds[i, 0] + _S1 * speeds[i, 1] + _S2 * speeds[i, 2] + _S3 * speeds[i, 3])
        lx, ly, lz = ix * wx, iy * wy, iz * wz
        # tau_d = I W_d' + W_d x I W - G_a(W_d), G_a(W) = -h (W_y, -W_x, 0); tau = tau_d - K (W - W_d).
        wrench[0] = thrust_n[i]
        wrench[1] = ix * accel_cmd[i, 0] * feedforward + (dy * lz - dz * ly) + h * dy - ix * gain[0] * (wx - dx)
        wrench[2] = iy * accel_cmd[i, 1] * feedforward + (dz * lx - dx * lz) - h * dx - iy * gain[1] * (wy - dy)
        wrench[3] = iz * accel_cmd[i, 2] * feedforward + (dx * ly - dy * lx) - iz * gain[2] * (wz - dz)
        a, b = coeff[i], coeff_linear[i]
        for j in range(4):
            t = 0.0
            for n in range(4):
                t += inverse_mixer[i, j, n] * wrench[n]
            t = min(max(t, 0.0), max_rotor_thrust[i])
            out[i, j] = 2.0 * t / (b + math.sqrt(b * b + 4.0 * a * t) + 1e-300)  # eq. 9 inverted
