"""The MPC tick's arithmetic after the reference preview, compiled: one loop over the vehicles due
(``mpc_rows``), or the same tick in two halves with the moves chosen between them (``prepare_rows``,
``finish_rows``: the constrained MPC's QP, gateway.control.constrained); beside them the preview
windows of the figure-8 (``figure_eight_rows``) and the quintic (``quintic_rows``). All three tick
entry points run the same row helpers
(``_prepare_row``, ``_finish_row``), so the closed form and the constrained law share every line.

Why compiled: a tick is a few hundred small numpy operations (Σ three times, the force state,
the rotation exponential, the yaw loop, the clamps), each costing a microsecond or more of numpy's
per-call overhead whatever the number of vehicles; one vehicle's tick cost ~600 µs of which the
arithmetic is a few. Compiled by numba as a loop over rows, the same arithmetic costs a few µs
per vehicle at B = 1 and at B = 100 (``bench/control_tick.py``), through the same code path.

``FleetController.update`` (gateway.control.controller) owns the meaning and the state; this
module is its inner loop, row for row the numpy formulation that tests/support/numpy_controller.py
keeps as the oracle (tests/unit/test_law_kernel.py): Σ as in ``gateway.control.sigma``, the yaw
loop as ``gateway.control.yaw``, the feedforward Ω̇_d as Σ differenced along the predicted motion.
Signatures are explicit, so the kernel compiles (or loads from numba's cache) at import, never in
flight; arrays are float64 (bool for flags, int64 for rows), C-contiguous.
"""

from __future__ import annotations

import math

import numpy as np

from gateway.control.sigma import MIN_DRAG_FACTOR, MIN_THRUST_N
from gateway.control.yaw import MIN_COS_ROLL
from mhg_common.jit import numba

# Positions in the constants vector ``k`` the kernel takes (FleetController builds it once).
PERIOD, MASS, DRAG, BETA, GRAVITY, THRUST_MIN, THRUST_MAX, BIAS_LIMIT, BIAS_GAIN = range(9)
MAX_TILT_RATE, MAX_YAW_RATE, YAW_KP, YAW_KI, YAW_LIMIT, SIGMA_STEP, MAX_THRUST, CURVE_FACTOR = range(9, 17)
OBSERVER_TAU = 17
CONSTANTS = 18
OBSERVED = 11
"""Columns of the observer's state per vehicle: the additive part of b̂ (3), the previous tick's v
(3) and F (3), how many innovations it has taken since it was reset, and the thrust-scale part σ:
b̂ = σ (F − m g e3) + the additive part, at the tick's own F."""

_V = numba.float64[::1]
_M = numba.float64[:, ::1]
_T = numba.float64[:, :, ::1]
_B = numba.boolean[::1]


@numba.njit(cache=True)
def _force(r: np.ndarray, v: np.ndarray, thrust: float, mg: float, c: float, out: np.ndarray) -> None:
    """F = m g e3 - T (1 - c̄ V_z) R e3 - (T - m g) c̄ v (eq. 17 with the corrected eq. 6)."""
    ax, ay, az = r[0, 2], r[1, 2], r[2, 2]
    t_bar = thrust * (1.0 - c * (ax * v[0] + ay * v[1] + az * v[2]))
    k = (thrust - mg) * c
    out[0] = -t_bar * ax - k * v[0]
    out[1] = -t_bar * ay - k * v[1]
    out[2] = mg - t_bar * az - k * v[2]


@numba.njit(cache=True)
def _sigma(
    r: np.ndarray, v: np.ndarray, thrust_n: float, force: np.ndarray, u: np.ndarray, k: np.ndarray
) -> tuple[float, float, float, bool, float]:
    """Σ of one vehicle: (W, Ω_x, Ω_y, singular, s = 1 - c̄ V_z), zeros where singular."""
    mass, c, beta = k[MASS], k[DRAG], k[BETA]
    mg = mass * k[GRAVITY]
    vbx = r[0, 0] * v[0] + r[1, 0] * v[1] + r[2, 0] * v[2]
    vby = r[0, 1] * v[0] + r[1, 1] * v[1] + r[2, 1] * v[2]
    vbz = r[0, 2] * v[0] + r[1, 2] * v[1] + r[2, 2] * v[2]
    s = 1.0 - c * vbz
    singular = thrust_n < MIN_THRUST_N or s < MIN_DRAG_FACTOR
    thrust = 1.0 if singular else thrust_n
    s_safe = 1.0 if singular else s
    ex = (force[0] - mg * c * v[0]) / mass
    ey = (force[1] - mg * c * v[1]) / mass
    ez = (force[2] - mg * c * v[2]) / mass
    abx = r[0, 0] * ex + r[1, 0] * ey + r[2, 0] * ez
    aby = r[0, 1] * ex + r[1, 1] * ey + r[2, 1] * ez
    abz = r[0, 2] * ex + r[1, 2] * ey + r[2, 2] * ez
    lam = -((thrust - mg) * c)
    gx, gy, gz = -beta * force[0] + u[0], -beta * force[1] + u[1], -beta * force[2] + u[2]
    rx = r[0, 0] * gx + r[1, 0] * gy + r[2, 0] * gz - lam * abx
    ry = r[0, 1] * gx + r[1, 1] * gy + r[2, 1] * gz - lam * aby
    rz = r[0, 2] * gx + r[1, 2] * gy + r[2, 2] * gz - (lam * abz + thrust * c * abz)
    w = -(s_safe * rz + c * (vbx * rx + vby * ry)) / (s_safe + c * c * (vbx * vbx + vby * vby))
    denom = thrust * s_safe
    if singular:
        return 0.0, 0.0, 0.0, True, s
    return w, (ry + w * c * vby) / denom, -(rx + w * c * vbx) / denom, False, s


@numba.njit(cache=True)
def _turned(r: np.ndarray, wx: float, wy: float, wz: float, out: np.ndarray) -> None:
    """out = r exp([w]_x) by Rodrigues' formula (``mhg_geometry.rotations.rotation_exp``)."""
    angle = math.sqrt(wx * wx + wy * wy + wz * wz)
    if angle < 1e-6:
        a, b = 1.0 - angle * angle / 6.0, 0.5 - angle * angle / 24.0
    else:
        a, b = math.sin(angle) / angle, (1.0 - math.cos(angle)) / (angle * angle)
    e = np.empty((3, 3))
    e[0, 0] = 1.0 + b * (-wz * wz - wy * wy)
    e[0, 1] = -a * wz + b * (wx * wy)
    e[0, 2] = a * wy + b * (wx * wz)
    e[1, 0] = a * wz + b * (wx * wy)
    e[1, 1] = 1.0 + b * (-wz * wz - wx * wx)
    e[1, 2] = -a * wx + b * (wy * wz)
    e[2, 0] = -a * wy + b * (wx * wz)
    e[2, 1] = a * wx + b * (wy * wz)
    e[2, 2] = 1.0 + b * (-wy * wy - wx * wx)
    for i in range(3):
        for j in range(3):
            out[i, j] = r[i, 0] * e[0, j] + r[i, 1] * e[1, j] + r[i, 2] * e[2, j]


@numba.njit(cache=True)
def _normalised(thrust_n: float, max_thrust_n: float, f: float) -> float:
    """The thrust curve's inverse (``ThrustCurve.normalise``): the command in [0, 1] for a thrust."""
    ratio = min(max(thrust_n / max_thrust_n, 0.0), 1.0)
    if f < 1e-9:
        return ratio
    return 2.0 * ratio / max((1.0 - f) + math.sqrt((1.0 - f) ** 2 + 4.0 * f * ratio), 1e-300)


INPUTS_OK, INPUTS_NOT_FINITE, INPUTS_NO_DIRECTION = range(3)


@numba.njit(numba.int64(_M, _M, _M), cache=True)
def check_inputs(position: np.ndarray, velocity: np.ndarray, q_wxyz: np.ndarray) -> int:
    """What ``FleetController.update`` refuses, in one pass over the rows: INPUTS_NOT_FINITE when
    a position or velocity is not finite, INPUTS_NO_DIRECTION when a quaternion's squared norm is
    zero or not finite; else INPUTS_OK. Why compiled: as numpy the two checks are five reductions,
    about 10 µs a tick whatever the number of vehicles."""
    for j in range(position.shape[0]):
        for a in range(3):
            if not (math.isfinite(position[j, a]) and math.isfinite(velocity[j, a])):
                return INPUTS_NOT_FINITE
    for j in range(q_wxyz.shape[0]):
        n = q_wxyz[j, 0] ** 2 + q_wxyz[j, 1] ** 2 + q_wxyz[j, 2] ** 2 + q_wxyz[j, 3] ** 2
        if not (n > 0.0 and math.isfinite(n)):
            return INPUTS_NO_DIRECTION
    return INPUTS_OK


@numba.njit(numba.void(_V, _V, _V, _M, _M, _T, _T, _T, _T), cache=True)
def figure_eight_rows(
    omega: np.ndarray,
    amplitude: np.ndarray,
    t0: np.ndarray,
    center: np.ndarray,
    times: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    jerk: np.ndarray,
) -> None:
    """``FigureEight.preview_rows``' formulas: row i's figure-8 (its ω·speed, amplitude, start,
    centre) at its times (k, N), into the four (k, N, 3) windows; z's derivatives are zero."""
    for i in range(times.shape[0]):
        w, a = omega[i], amplitude[i]
        for n in range(times.shape[1]):
            tau = times[i, n] - t0[i]
            c1, s1 = math.cos(w * tau), math.sin(w * tau)
            c2, s2 = math.cos(2.0 * w * tau), math.sin(2.0 * w * tau)
            position[i, n, 0] = a * c1 + center[i, 0]
            position[i, n, 1] = a * s2 + center[i, 1]
            position[i, n, 2] = center[i, 2]
            velocity[i, n, 0], velocity[i, n, 1], velocity[i, n, 2] = -a * w * s1, 2.0 * a * w * c2, 0.0
            acceleration[i, n, 0] = -a * w * w * c1
            acceleration[i, n, 1] = -4.0 * a * w * w * s2
            acceleration[i, n, 2] = 0.0
            jerk[i, n, 0], jerk[i, n, 1], jerk[i, n, 2] = a * w**3 * s1, -8.0 * a * w**3 * c2, 0.0


@numba.njit(numba.void(_V, _V, _T, _M, _M, _M, _T, _T, _T, _T), cache=True)
def quintic_rows(
    t0: np.ndarray,
    duration: np.ndarray,
    coefficients: np.ndarray,
    start_velocity: np.ndarray,
    end_velocity: np.ndarray,
    times: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    jerk: np.ndarray,
) -> None:
    """``Quintic.preview_rows``' formulas: row i's polynomial (its start, duration, (6, 3)
    position coefficients, start and end velocities) at its times (k, N), into the four
    (k, N, 3) windows. Before the start the start holds at the start velocity; past the end the
    move carries on at the end velocity, with no acceleration or jerk."""
    for i in range(times.shape[0]):
        for n in range(times.shape[1]):
            since = times[i, n] - t0[i]
            tau = min(max(since, 0.0), duration[i])
            over = max(since - duration[i], 0.0)
            t2 = tau * tau
            t3 = t2 * tau
            t4 = t3 * tau
            t5 = t4 * tau
            for d in range(3):
                c0, c1, c2 = coefficients[i, 0, d], coefficients[i, 1, d], coefficients[i, 2, d]
                c3, c4, c5 = coefficients[i, 3, d], coefficients[i, 4, d], coefficients[i, 5, d]
                position[i, n, d] = c0 + c1 * tau + c2 * t2 + c3 * t3 + c4 * t4 + c5 * t5
                velocity[i, n, d] = c1 + 2.0 * c2 * tau + 3.0 * c3 * t2 + 4.0 * c4 * t3 + 5.0 * c5 * t4
                acceleration[i, n, d] = 2.0 * c2 + 6.0 * c3 * tau + 12.0 * c4 * t2 + 20.0 * c5 * t3
                jerk[i, n, d] = 6.0 * c3 + 24.0 * c4 * tau + 60.0 * c5 * t2
                if over > 0.0:
                    position[i, n, d] += over * end_velocity[i, d]
                    acceleration[i, n, d] = 0.0
                    jerk[i, n, d] = 0.0
                if since < 0.0:
                    velocity[i, n, d] = start_velocity[i, d]


# The half-tick hand-over (``prepare_rows`` -> ``finish_rows``): per row, what the first half
# derived that the second needs. Columns of the (B, WORK) array.
WORK_DT, WORK_BIAS, WORK_OBSERVED, WORK_TAKEN, WORK_F0, WORK_FORCE, WORK_SECOND_REF = 0, 1, 4, 7, 8, 11, 14
WORK_SCALE, WORK_ADDED = 17, 18
WORK = 21
SCRATCH = 9


@numba.njit(cache=True, inline="always")
def _rotation(q: np.ndarray, r: np.ndarray) -> None:
    """r = R(q) for a quaternion [w, x, y, z] of any non-zero norm."""
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw, qx, qy, qz = qw / norm, qx / norm, qy / norm, qz / norm
    r[0, 0] = qw * qw + qx * qx - qy * qy - qz * qz
    r[0, 1] = 2.0 * (qx * qy - qw * qz)
    r[0, 2] = 2.0 * (qx * qz + qw * qy)
    r[1, 0] = 2.0 * (qx * qy + qw * qz)
    r[1, 1] = qw * qw - qx * qx + qy * qy - qz * qz
    r[1, 2] = 2.0 * (qy * qz - qw * qx)
    r[2, 0] = 2.0 * (qx * qz - qw * qy)
    r[2, 1] = 2.0 * (qy * qz + qw * qx)
    r[2, 2] = qw * qw - qx * qx - qy * qy + qz * qz


@numba.njit(cache=True, inline="always")
def _prepare_row(
    j: int,
    i: int,
    r: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    now: np.ndarray,
    pos_ref: np.ndarray,
    vel_ref: np.ndarray,
    acc_ref: np.ndarray,
    jerk_ref: np.ndarray,
    thrust_state: np.ndarray,
    bias_state: np.ndarray,
    observer_state: np.ndarray,
    last_time: np.ndarray,
    k: np.ndarray,
    z: np.ndarray,
    work: np.ndarray,
) -> None:
    """The tick up to the MPC for input row j (state row i, attitude r): the force state F + b, the
    offset-free parts' candidates, and the MPC's stacked input z = [x0, X_d, U_d[:N-1]]. Reads the
    law's state, edits none of it (``_finish_row`` commits)."""
    period, mass, c, beta = k[PERIOD], k[MASS], k[DRAG], k[BETA]
    mg = mass * k[GRAVITY]
    g_c = k[GRAVITY] * c
    horizon = pos_ref.shape[1]
    p, v = position[j], velocity[j]
    t_now, last = now[j], last_time[i]
    dt = min(max(t_now - last, 0.0), 4.0 * period) if math.isfinite(last) else period
    work[WORK_DT] = dt
    f0 = work[WORK_F0 : WORK_F0 + 3]
    # Offset-free: the force bias integrates the position error (anti-windup in _finish_row).
    for a in range(3):
        b = bias_state[i, a] + k[BIAS_GAIN] * (p[a] - pos_ref[j, 0, a]) * dt
        work[WORK_BIAS + a] = min(max(b, -k[BIAS_LIMIT]), k[BIAS_LIMIT])
    _force(r, v, thrust_state[i], mg, c, f0)
    # The disturbance observer: the velocity the model predicted from the last tick (its v,
    # the mean of its F and this one's, b̂, drag) against the one measured; the innovation moves
    # b̂ by 1 - exp(-dt/tau) of the force that explains it; not across a gap of 4 periods
    # or more (the model's mean force no longer describes it: the next tick starts afresh).
    tau = k[OBSERVER_TAU]
    if tau > 0.0 and math.isfinite(last) and 0.0 < t_now - last < 4.0 * period:
        # The mean of the innovations so far until that weighs less than the fading memory
        # (the best estimate of a constant in white noise): a fresh engagement learns a mass
        # error from its first innovations instead of over several time constants.
        taken = observer_state[i, 9] + 1.0
        blend = max(1.0 - math.exp(-dt / tau), 1.0 / taken)
        scale = observer_state[i, 10]
        thrust_mean = work[WORK_ADDED : WORK_ADDED + 3]  # the mean thrust vector F − m g e3 (scratch)
        norm2 = 0.0
        for a in range(3):
            thrust_mean[a] = 0.5 * (observer_state[i, 6 + a] + f0[a]) - (mg if a == 2 else 0.0)
            norm2 += thrust_mean[a] * thrust_mean[a]
        moved = work[WORK_OBSERVED : WORK_OBSERVED + 3]  # the innovation's force (scratch)
        along = 0.0
        for a in range(3):
            added, v_before, f_before = observer_state[i, a], observer_state[i, 3 + a], observer_state[i, 6 + a]
            drift = 0.5 * (f_before + f0[a]) + scale * thrust_mean[a] + added - mg * c * 0.5 * (v_before + v[a])
            innovation = v[a] - (v_before + dt / mass * drift)
            moved[a] = blend * mass / dt * innovation
            along += moved[a] * thrust_mean[a]
        along = along / norm2 if norm2 > 0.0 else 0.0  # the share a thrust scale explains
        limit = k[BIAS_LIMIT] / mg
        work[WORK_SCALE] = min(max(scale + along, -limit), limit)
        for a in range(3):
            added = observer_state[i, a] + moved[a] - along * thrust_mean[a]
            work[WORK_ADDED + a] = min(max(added, -k[BIAS_LIMIT]), k[BIAS_LIMIT])
    else:
        taken = observer_state[i, 9]
        work[WORK_SCALE] = observer_state[i, 10]
        for a in range(3):
            work[WORK_ADDED + a] = observer_state[i, a]
    for a in range(3):  # b̂ at this tick's thrust vector
        b_hat = work[WORK_SCALE] * (f0[a] - (mg if a == 2 else 0.0)) + work[WORK_ADDED + a]
        work[WORK_OBSERVED + a] = min(max(b_hat, -k[BIAS_LIMIT]), k[BIAS_LIMIT])
    work[WORK_TAKEN] = taken
    for a in range(3):
        work[WORK_FORCE + a] = f0[a] + work[WORK_BIAS + a] + work[WORK_OBSERVED + a]
    # z for the MPC's moves, with the feedforward of eq. 18: F_d = m a_d + m g c̄ v_d,
    # u_d = F_d' + beta F_d (from the jerk).
    for a in range(3):
        z[a], z[3 + a], z[6 + a] = p[a], v[a], work[WORK_FORCE + a]
    n = 9
    for s in range(horizon):
        for a in range(3):
            z[n + a] = pos_ref[j, s, a]
            z[n + 3 + a] = vel_ref[j, s, a]
            z[n + 6 + a] = mass * (acc_ref[j, s, a] + g_c * vel_ref[j, s, a])
        n += 9
    for s in range(horizon - 1):
        for a in range(3):
            force_d = mass * (acc_ref[j, s, a] + g_c * vel_ref[j, s, a])
            z[n + a] = mass * (jerk_ref[j, s, a] + g_c * acc_ref[j, s, a]) + beta * force_d
        n += 3
    # u_d(k+1): the second move when N = 2 (it moves no state, so its optimum is its reference).
    for a in range(3):
        force_d = mass * (acc_ref[j, 1, a] + g_c * vel_ref[j, 1, a])
        work[WORK_SECOND_REF + a] = mass * (jerk_ref[j, 1, a] + g_c * acc_ref[j, 1, a]) + beta * force_d


@numba.njit(cache=True, inline="always")
def _finish_row(
    j: int,
    i: int,
    r: np.ndarray,
    velocity: np.ndarray,
    now: np.ndarray,
    yaw_ref: np.ndarray,
    yaw_rate_ref: np.ndarray,
    first: np.ndarray,
    second: np.ndarray,
    limited: bool,
    work: np.ndarray,
    thrust_state: np.ndarray,
    bias_state: np.ndarray,
    observer_state: np.ndarray,
    last_time: np.ndarray,
    yaw_integral: np.ndarray,
    k: np.ndarray,
    scratch: np.ndarray,
    rates_out: np.ndarray,
    rate_accel_out: np.ndarray,
    u_out: np.ndarray,
    u_dot_out: np.ndarray,
    force_out: np.ndarray,
    thrust_cmd_out: np.ndarray,
    thrust_norm_out: np.ndarray,
    saturated_out: np.ndarray,
    thrust_rate_out: np.ndarray,
    rates_xy_out: np.ndarray,
    singular_out: np.ndarray,
    drag_factor_out: np.ndarray,
) -> None:
    """The tick after the MPC for input row j (state row i): the MPC's first two moves ``first``
    and ``second`` through Σ, the yaw loop, Ω̇_d and the thrust integrator; commits the state.
    ``limited``: the moves were held to limits (the constrained MPC's QP), which, like Σ's clamps,
    counts as saturated and freezes the position integral.
    ``scratch`` (SCRATCH, 3) is working memory, allocated once per call of the kernel."""
    period, mass, c = k[PERIOD], k[MASS], k[DRAG]
    mg = mass * k[GRAVITY]
    v = velocity[j]
    t_now, last, dt = now[j], last_time[i], work[WORK_DT]
    thrust = thrust_state[i]
    f0 = work[WORK_F0 : WORK_F0 + 3]
    force = work[WORK_FORCE : WORK_FORCE + 3]
    r_h, u, u_dot, accel = scratch[0:3], scratch[3], scratch[4], scratch[5]
    f_h, v_h, u_h = scratch[6], scratch[7], scratch[8]
    for a in range(3):
        u[a] = first[a]
        u_dot[a] = (second[a] - first[a]) / period
    thrust_rate, ox, oy, singular, s_drag = _sigma(r, v, thrust, force, u, k)
    ok = not singular
    roll = math.atan2(r[2, 1], r[2, 2])
    pitch = -math.asin(min(max(r[2, 0], -1.0), 1.0))
    yaw = math.atan2(r[1, 0], r[0, 0])
    # The yaw PI on the wrapped error; psi' to Ω_z through the ZYX kinematics.
    error = (yaw_ref[j, 0] - yaw + math.pi) % (2.0 * math.pi) - math.pi
    integral = yaw_integral[i] + k[YAW_KI] * error * (dt if ok else 0.0)
    integral = min(max(integral, -k[YAW_LIMIT]), k[YAW_LIMIT])
    yaw_integral[i] = integral
    yaw_rate = yaw_rate_ref[j, 0] + k[YAW_KP] * error + integral
    tx = min(max(ox, -k[MAX_TILT_RATE]), k[MAX_TILT_RATE])
    ty = min(max(oy, -k[MAX_TILT_RATE]), k[MAX_TILT_RATE])
    cos_roll = math.cos(roll)
    if abs(cos_roll) >= MIN_COS_ROLL:
        yaw_rate = (yaw_rate * math.cos(pitch) - math.sin(roll) * ty) / cos_roll
    tz = min(max(yaw_rate, -k[MAX_YAW_RATE]), k[MAX_YAW_RATE])
    if not ok:
        tx, ty, tz = 0.0, 0.0, 0.0
    # Ω̇_d: Σ a small step ahead and behind along the predicted motion, differenced; the
    # force of the motion and of Σ is F + b on each side, as in the solve above.
    for a in range(3):
        accel[a] = (force[a] - mg * c * v[a]) / mass
    h = k[SIGMA_STEP]
    ahead_x, ahead_y, behind_x, behind_y, either_singular = 0.0, 0.0, 0.0, 0.0, False
    for side in range(2):
        step = h if side == 0 else -h
        _turned(r, tx * step, ty * step, tz * step, r_h)
        for a in range(3):
            v_h[a] = v[a] + accel[a] * step
            u_h[a] = u[a] + u_dot[a] * step
        t_h = thrust + thrust_rate * step
        _force(r_h, v_h, t_h, mg, c, f_h)
        for a in range(3):
            f_h[a] += force[a] - f0[a]
        _, hx, hy, side_singular, _ = _sigma(r_h, v_h, t_h, f_h, u_h, k)
        either_singular = either_singular or side_singular
        if side == 0:
            ahead_x, ahead_y = hx, hy
        else:
            behind_x, behind_y = hx, hy
    feedforward = ok and not either_singular
    rate_accel_out[j, 0] = (ahead_x - behind_x) / (2.0 * h) if feedforward else 0.0
    rate_accel_out[j, 1] = (ahead_y - behind_y) / (2.0 * h) if feedforward else 0.0
    rate_accel_out[j, 2] = 0.0
    # The thrust integrator over the hold, clamped; the setpoint is the ramp's mean.
    unclamped = thrust + thrust_rate * period
    thrust_next = min(max(unclamped, k[THRUST_MIN]), k[THRUST_MAX])
    saturated = ok and (limited or thrust_next != unclamped or tx != ox or ty != oy)
    thrust_cmd = 0.5 * (thrust + thrust_next) if ok else 0.0
    thrust_cmd_out[j] = thrust_cmd
    thrust_norm_out[j] = _normalised(thrust_cmd, k[MAX_THRUST], k[CURVE_FACTOR]) if ok else 0.0
    thrust_state[i] = thrust_next if ok else thrust
    if ok and not saturated:
        for a in range(3):
            bias_state[i, a] = work[WORK_BIAS + a]
    if ok:  # the observer's model holds when saturated too: F is what the vehicle was sent
        for a in range(3):
            observer_state[i, a] = work[WORK_ADDED + a]
            observer_state[i, 3 + a], observer_state[i, 6 + a] = v[a], f0[a]
        observer_state[i, 9] = work[WORK_TAKEN]
        observer_state[i, 10] = work[WORK_SCALE]
    last_time[i] = t_now if ok else last
    rates_out[j, 0], rates_out[j, 1], rates_out[j, 2] = tx, ty, tz
    for a in range(3):
        u_out[j, a], u_dot_out[j, a], force_out[j, a] = u[a], u_dot[a], force[a]
    saturated_out[j] = saturated
    thrust_rate_out[j] = thrust_rate
    rates_xy_out[j, 0], rates_xy_out[j, 1] = ox, oy
    singular_out[j] = singular
    drag_factor_out[j] = s_drag


# rows, p, v, q, now; the reference window: position, velocity, acceleration, jerk (yaw, yaw rate)
_INPUTS = (numba.int64[::1], _M, _M, _M, _V, _T, _T, _T, _T)
_YAW = (_M, _M)
_STATE = (_V, _M, _M, _V)  # thrust, bias, observer, last time (the yaw integral is the finish's alone)
_OUTPUTS = (_M, _M, _M, _M, _M, _V, _V, _B, _V, _M, _B, _V)


@numba.njit(numba.void(*_INPUTS, *_YAW, *_STATE, _V, _M, _V, *_OUTPUTS), cache=True)
def mpc_rows(  # the arrays of one tick: inputs, the law's state (edited), outputs
    rows: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    q_wxyz: np.ndarray,
    now: np.ndarray,
    pos_ref: np.ndarray,
    vel_ref: np.ndarray,
    acc_ref: np.ndarray,
    jerk_ref: np.ndarray,
    yaw_ref: np.ndarray,
    yaw_rate_ref: np.ndarray,
    thrust_state: np.ndarray,
    bias_state: np.ndarray,
    observer_state: np.ndarray,
    last_time: np.ndarray,
    yaw_integral: np.ndarray,
    gain: np.ndarray,
    k: np.ndarray,
    rates_out: np.ndarray,
    rate_accel_out: np.ndarray,
    u_out: np.ndarray,
    u_dot_out: np.ndarray,
    force_out: np.ndarray,
    thrust_cmd_out: np.ndarray,
    thrust_norm_out: np.ndarray,
    saturated_out: np.ndarray,
    thrust_rate_out: np.ndarray,
    rates_xy_out: np.ndarray,
    singular_out: np.ndarray,
    drag_factor_out: np.ndarray,
) -> None:
    """One closed-form MPC tick for the vehicles ``rows`` (state rows), inputs j = 0..len(rows)-1 in
    order, the reference previewed over the horizon (B, N, 3) / (B, N): ``_prepare_row``, the
    first two moves as gain @ z, ``_finish_row``; docs/control.md and ``FleetController.update``
    say what each step is."""
    moves = gain.shape[0]
    z = np.empty(gain.shape[1])
    r = np.empty((3, 3))
    work = np.empty(WORK)
    first = np.empty(3)
    second = np.empty(3)
    scratch = np.empty((SCRATCH, 3))
    for j in range(rows.shape[0]):
        i = rows[j]
        _rotation(q_wxyz[j], r)
        _prepare_row(
            j, i, r, position, velocity, now, pos_ref, vel_ref, acc_ref, jerk_ref,
            thrust_state, bias_state, observer_state, last_time, k, z, work,
        )  # fmt: skip
        for a in range(3):
            acc_first, acc_second = 0.0, 0.0
            for m in range(z.shape[0]):
                acc_first += gain[a, m] * z[m]
            if moves > 3:
                for m in range(z.shape[0]):
                    acc_second += gain[3 + a, m] * z[m]
            else:
                acc_second = work[WORK_SECOND_REF + a]
            first[a], second[a] = acc_first, acc_second
        _finish_row(
            j, i, r, velocity, now, yaw_ref, yaw_rate_ref, first, second, False, work,
            thrust_state, bias_state, observer_state, last_time, yaw_integral, k, scratch,
            rates_out, rate_accel_out, u_out, u_dot_out, force_out, thrust_cmd_out, thrust_norm_out,
            saturated_out, thrust_rate_out, rates_xy_out, singular_out, drag_factor_out,
        )  # fmt: skip


@numba.njit(numba.void(*_INPUTS, *_STATE, _V, _M, _M), cache=True)
def prepare_rows(
    rows: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    q_wxyz: np.ndarray,
    now: np.ndarray,
    pos_ref: np.ndarray,
    vel_ref: np.ndarray,
    acc_ref: np.ndarray,
    jerk_ref: np.ndarray,
    thrust_state: np.ndarray,
    bias_state: np.ndarray,
    observer_state: np.ndarray,
    last_time: np.ndarray,
    k: np.ndarray,
    z_out: np.ndarray,
    work_out: np.ndarray,
) -> None:
    """The first half of a tick whose moves come from elsewhere (the constrained MPC's QP): z (B,
    9 + 9N + 3(N-1)) and the hand-over (B, WORK) per row, the law's state untouched."""
    r = np.empty((3, 3))
    for j in range(rows.shape[0]):
        _rotation(q_wxyz[j], r)
        _prepare_row(
            j, rows[j], r, position, velocity, now, pos_ref, vel_ref, acc_ref, jerk_ref,
            thrust_state, bias_state, observer_state, last_time, k, z_out[j], work_out[j],
        )  # fmt: skip


@numba.njit(numba.void(numba.int64[::1], _M, _M, _V, *_YAW, _M, _B, _M, *_STATE, _V, _V, *_OUTPUTS), cache=True)
def finish_rows(
    rows: np.ndarray,
    velocity: np.ndarray,
    q_wxyz: np.ndarray,
    now: np.ndarray,
    yaw_ref: np.ndarray,
    yaw_rate_ref: np.ndarray,
    moves: np.ndarray,
    limited: np.ndarray,
    work: np.ndarray,
    thrust_state: np.ndarray,
    bias_state: np.ndarray,
    observer_state: np.ndarray,
    last_time: np.ndarray,
    yaw_integral: np.ndarray,
    k: np.ndarray,
    rates_out: np.ndarray,
    rate_accel_out: np.ndarray,
    u_out: np.ndarray,
    u_dot_out: np.ndarray,
    force_out: np.ndarray,
    thrust_cmd_out: np.ndarray,
    thrust_norm_out: np.ndarray,
    saturated_out: np.ndarray,
    thrust_rate_out: np.ndarray,
    rates_xy_out: np.ndarray,
    singular_out: np.ndarray,
    drag_factor_out: np.ndarray,
) -> None:
    """The second half after ``prepare_rows``: each row's move sequence (B, 3(N-1)) through Σ and
    the rest, committing the state as ``mpc_rows`` does; ``limited`` (B,) marks the rows whose
    moves a limit held (saturated, as a clamp is)."""
    r = np.empty((3, 3))
    second = np.empty(3)
    scratch = np.empty((SCRATCH, 3))
    for j in range(rows.shape[0]):
        _rotation(q_wxyz[j], r)
        row_work = work[j]
        for a in range(3):
            second[a] = moves[j, 3 + a] if moves.shape[1] > 3 else row_work[WORK_SECOND_REF + a]
        _finish_row(
            j, rows[j], r, velocity, now, yaw_ref, yaw_rate_ref, moves[j, :3], second, limited[j], row_work,
            thrust_state, bias_state, observer_state, last_time, yaw_integral, k, scratch,
            rates_out, rate_accel_out, u_out, u_dot_out, force_out, thrust_cmd_out, thrust_norm_out,
            saturated_out, thrust_rate_out, rates_xy_out, singular_out, drag_factor_out,
        )  # fmt: skip
