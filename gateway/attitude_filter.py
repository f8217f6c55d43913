"""The attitude filter's step (gateway/estimator.py) over the rows of one update, compiled.

Why compiled: the step is a quaternion exponential, a product, a blend and a normalisation per
body, about fifteen small numpy operations whose per-call overhead (~120 µs a pose for one
vehicle) would triple the estimator's cost per pose; as a loop over rows it costs a few µs at
any fleet size, through one code path. The signature is explicit, so the kernel compiles (or loads
from numba's cache) at import, never in flight.
"""

from __future__ import annotations

import math

import numpy as np

from mhg_common.jit import numba


@numba.njit(
    numba.void(
        numba.int64[::1],  # rows
        numba.float64[::1],  # capture_s: the new poses' capture times
        numba.float64[::1],  # previous_capture_s: every body's newest capture so far
        numba.float64[:, ::1],  # q_filtered: every body's filtered attitude (edited)
        numba.float64[:, ::1],  # q_pose: the new poses' attitudes
        numba.float64[:, ::1],  # rate_times: every body's rate history, oldest first
        numba.float64[:, :, ::1],  # rate_values
        numba.boolean[::1],  # smooth: the rows that follow on from their previous pose
        numba.float64,  # tau: the time constant (s); 0 takes the poses as they are
    ),
    cache=True,
)
def filter_rows(
    rows: np.ndarray,
    capture_s: np.ndarray,
    previous_capture_s: np.ndarray,
    q_filtered: np.ndarray,
    q_pose: np.ndarray,
    rate_times: np.ndarray,
    rate_values: np.ndarray,
    smooth: np.ndarray,
    tau: float,
) -> None:
    """Each row's filtered attitude: the previous turned in body axes by the commanded rate in
    effect at the interval's middle, then moved towards the pose by 1 - exp(-dt / tau)."""
    for j in range(rows.size):
        row = rows[j]
        pw, px, py, pz = q_pose[j, 0], q_pose[j, 1], q_pose[j, 2], q_pose[j, 3]
        if not smooth[j] or tau <= 0.0:
            q_filtered[row, 0], q_filtered[row, 1], q_filtered[row, 2], q_filtered[row, 3] = pw, px, py, pz
            continue
        dt = capture_s[j] - previous_capture_s[row]
        middle = previous_capture_s[row] + 0.5 * dt
        k = rate_times.shape[1] - 1
        while k > 0 and rate_times[row, k] > middle:
            k -= 1
        if rate_times[row, k] > middle:  # nothing commanded by then: no turn
            ex, ey, ez = 0.0, 0.0, 0.0
        else:
            ex, ey, ez = rate_values[row, k, 0] * dt, rate_values[row, k, 1] * dt, rate_values[row, k, 2] * dt
        half = 0.5 * math.sqrt(ex * ex + ey * ey + ez * ez)
        s = 0.5 if half < 5e-13 else math.sin(half) / (2.0 * half)
        bw, bx, by, bz = math.cos(half), ex * s, ey * s, ez * s
        aw, ax, ay, az = q_filtered[row, 0], q_filtered[row, 1], q_filtered[row, 2], q_filtered[row, 3]
        qw = aw * bw - ax * bx - ay * by - az * bz
        qx = aw * bx + ax * bw + ay * bz - az * by
        qy = aw * by - ax * bz + ay * bw + az * bx
        qz = aw * bz + ax * by - ay * bx + az * bw
        if qw * pw + qx * px + qy * py + qz * pz < 0.0:  # into the pose's hemisphere
            qw, qx, qy, qz = -qw, -qx, -qy, -qz
        alpha = -math.expm1(-dt / tau)
        qw += alpha * (pw - qw)
        qx += alpha * (px - qx)
        qy += alpha * (py - qy)
        qz += alpha * (pz - qz)
        norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        q_filtered[row, 0], q_filtered[row, 1], q_filtered[row, 2], q_filtered[row, 3] = (
            qw / norm,
            qx / norm,
            qy / norm,
            qz / norm,
        )
