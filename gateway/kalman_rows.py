"""The estimator's update for a frame whose every pose fuses, compiled (gateway/estimator.py).

Why compiled: ``FleetEstimator.update`` on numpy arrays costs some forty array operations per
call, whatever the number of rows, so at 200 Hz a vehicle alone paid about a tenth of a core for
it. Almost every frame is the common case: every body initialised, each pose newer than its last
and inside the gate. ``fuse_rows`` does that case in one loop over rows with numpy's formulas in
numpy's order (so its results are bit for bit the same); as soon as one row is not that case it
says so and writes nothing that counts, and the caller runs the general numpy path, which also
words and counts each outcome. Beside it, one body's prediction (``predict_row``) and a control
tick's look-ahead (``look_ahead_row``: the prediction and the turned attitude together).
Signatures are explicit, so the kernels compile (or load from numba's cache) at import, never in
flight.
"""

from __future__ import annotations

import math

import numpy as np

from gateway.held_motion import held_row, held_turn
from mhg_common.jit import numba

ACCEL_NOISE2, POSITION_NOISE2, GATE_FLOOR2, GATE_CHI2, PREDICT_ON_COMMANDS, MAX_EXTRAPOLATION_S = range(6)
CONSTANTS = 6
"""Positions in the ``constants`` vector: the acceleration noise² ((m/s²)²), the position noise²
(m²), the gate's floor² (m²), the gate's χ² bound, 1.0 to predict on the commanded accelerations
(else 0.0), and how far past the newest acceleration the model is trusted (s)."""


@numba.njit(
    numba.boolean(
        numba.int64[::1],  # rows
        numba.float64[::1],  # capture_s: each row's pose's capture time
        numba.float64[:, ::1],  # position: each row's measured position (NED, m)
        numba.float64[:, ::1],  # state: every body's [p (3), v (3), p00, p01, p11]
        numba.float64[::1],  # last_capture_s: every body's last taken capture time
        numba.boolean[::1],  # initialised: every body's
        numba.float64[:, ::1],  # accel_times: every body's held accelerations' effective times
        numba.float64[:, :, ::1],  # accel_values: and the accelerations (NED, m/s²)
        numba.float64[::1],  # constants (see CONSTANTS)
        numba.float64[:, ::1],  # after_out: each row's state after the update
        numba.float64[::1],  # distance_out: each row's distance from its prediction (m)
        numba.float64[::1],  # dt_out: each row's time since its last pose (s)
    ),
    cache=True,
)
def fuse_rows(
    rows: np.ndarray,
    capture_s: np.ndarray,
    position: np.ndarray,
    state: np.ndarray,
    last_capture_s: np.ndarray,
    initialised: np.ndarray,
    accel_times: np.ndarray,
    accel_values: np.ndarray,
    constants: np.ndarray,
    after_out: np.ndarray,
    distance_out: np.ndarray,
    dt_out: np.ndarray,
) -> bool:
    """True when every row fuses, with its state after the update in ``after_out`` (the caller
    scatters it); False at the first row that does not (not initialised, not newer than its last
    pose, or outside the gate), the outputs then only partly written."""
    noise = constants[ACCEL_NOISE2]
    for j in range(rows.size):
        row = rows[j]
        dt = capture_s[j] - last_capture_s[row]
        if not initialised[row] or not dt > 0.0:
            return False
        p00, p01, p11 = state[row, 6], state[row, 7], state[row, 8]
        a = p00 + dt * (2 * p01 + dt * (p11 + noise * dt / 3))  # F P F' + Q, per axis
        b = p01 + dt * (p11 + noise * dt / 2)
        c = p11 + noise * dt
        px = state[row, 0] + state[row, 3] * dt
        py = state[row, 1] + state[row, 4] * dt
        pz = state[row, 2] + state[row, 5] * dt
        vx, vy, vz = state[row, 3], state[row, 4], state[row, 5]
        if constants[PREDICT_ON_COMMANDS] != 0.0:
            before = last_capture_s[row]
            end = min(capture_s[j], accel_times[row, -1] + constants[MAX_EXTRAPOLATION_S])
            mpx, mpy, mpz, mvx, mvy, mvz = held_row(row, before, end, capture_s[j], accel_times, accel_values)
            px, py, pz = px + mpx, py + mpy, pz + mpz
            vx, vy, vz = vx + mvx, vy + mvy, vz + mvz
        ix, iy, iz = position[j, 0] - px, position[j, 1] - py, position[j, 2] - pz
        variance = a + constants[POSITION_NOISE2]
        squared = ix * ix + iy * iy + iz * iz
        if squared > constants[GATE_CHI2] * variance and squared > constants[GATE_FLOOR2]:
            return False
        gain_p, gain_v = a / variance, b / variance
        after_out[j, 0] = px + gain_p * ix
        after_out[j, 1] = py + gain_p * iy
        after_out[j, 2] = pz + gain_p * iz
        after_out[j, 3] = vx + gain_v * ix
        after_out[j, 4] = vy + gain_v * iy
        after_out[j, 5] = vz + gain_v * iz
        after_out[j, 6] = a - gain_p * a
        after_out[j, 7] = b - gain_p * b
        after_out[j, 8] = c - gain_v * b
        distance_out[j] = math.sqrt(squared)
        dt_out[j] = dt
    return True


@numba.njit(
    numba.void(
        numba.int64,  # row
        numba.float64,  # t: the time predicted to (s)
        numba.float64[:, ::1],  # state: every body's [p (3), v (3), p00, p01, p11]
        numba.float64[::1],  # capture_s: every body's last taken capture time
        numba.float64[:, ::1],  # accel_times: every body's held accelerations' effective times
        numba.float64[:, :, ::1],  # accel_values: and the accelerations (NED, m/s²)
        numba.float64,  # max_extrapolation_s: how far past its pose the model is trusted (s)
        numba.float64[::1],  # out: position (3), velocity (3) at t
    ),
    cache=True,
)
def predict_row(
    row: int,
    t: float,
    state: np.ndarray,
    capture_s: np.ndarray,
    accel_times: np.ndarray,
    accel_values: np.ndarray,
    max_extrapolation_s: float,
    out: np.ndarray,
) -> None:
    """``FleetEstimator.predict``'s arithmetic for one body, in its order (so bit for bit the same):
    the state at its pose carried to ``t`` at constant velocity plus what the held accelerations
    add up to ``max_extrapolation_s`` past the pose. Why compiled: a tick predicts twice (for the
    law, at the moment its setpoint acts, and for the log), which as numpy on one row cost about
    8 µs each, mostly building small arrays."""
    t_pose = capture_s[row]
    lead = min(t - t_pose, max_extrapolation_s)
    mpx, mpy, mpz, mvx, mvy, mvz = held_row(row, t_pose, t_pose + lead, t, accel_times, accel_values)
    dt = t - t_pose
    out[0] = state[row, 0] + state[row, 3] * dt + mpx
    out[1] = state[row, 1] + state[row, 4] * dt + mpy
    out[2] = state[row, 2] + state[row, 5] * dt + mpz
    out[3] = state[row, 3] + mvx
    out[4] = state[row, 4] + mvy
    out[5] = state[row, 5] + mvz


@numba.njit(
    numba.void(
        numba.int64,  # row
        numba.float64,  # t: the time predicted to (s)
        numba.float64,  # turn_until_s: the attitude is turned by the commanded rates from its pose until then
        numba.float64[:, ::1],  # state
        numba.float64[::1],  # capture_s
        numba.float64[:, ::1],  # accel_times
        numba.float64[:, :, ::1],  # accel_values
        numba.float64,  # max_extrapolation_s
        numba.float64[:, ::1],  # q_filtered: every body's filtered attitude at its pose (w, x, y, z)
        numba.float64[:, ::1],  # rate_times: every body's commanded rates' effective times
        numba.float64[:, :, ::1],  # rate_values: and the rates (FRD, rad/s)
        numba.float64[::1],  # out: position (3), velocity (3) at t, the attitude (4), unit, w >= 0
    ),
    cache=True,
)
def look_ahead_row(
    row: int,
    t: float,
    turn_until_s: float,
    state: np.ndarray,
    capture_s: np.ndarray,
    accel_times: np.ndarray,
    accel_values: np.ndarray,
    max_extrapolation_s: float,
    q_filtered: np.ndarray,
    rate_times: np.ndarray,
    rate_values: np.ndarray,
    out: np.ndarray,
) -> None:
    """The control tick's estimate of body ``row`` in one call: ``predict_row`` at ``t``, and the
    filtered attitude turned by the rates commanded from the pose until ``turn_until_s``
    (``held_turn``), normalised with w >= 0. Why one kernel: as three calls with numpy between
    them (the copy, the norm, the sign) it cost about three times as much, on every vehicle's tick
    before its setpoint can leave."""
    predict_row(row, t, state, capture_s, accel_times, accel_values, max_extrapolation_s, out[0:6])
    q = out[6:10]
    held_turn(q_filtered[row], rate_times[row], rate_values[row], capture_s[row], turn_until_s, q)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    sign = 1.0 if q[0] / n >= 0.0 else -1.0
    for a in range(4):
        q[a] = sign * (q[a] / n)
