"""What the held commanded accelerations add to a body's motion over a window, and what the held
commanded rates turn its attitude by, compiled.

The estimator keeps, per body, the accelerations the controller expects, each held from the moment
its setpoint reaches the vehicle until the next one does (gateway/estimator.py). Its filter's
prediction between two poses and its extrapolation past the newest both integrate that history
over a window. Why compiled: per pose it is a walk over at most ``COMMAND_HISTORY`` entries, which
as numpy operations on one row costs more than the rest of the update; as a loop over rows it
costs about a microsecond at any fleet size, through one code path. The same holds for a tick's
attitude look-ahead (``held_turn``): a quaternion product per piece of the rate history, about
35 µs per tick as numpy on one vehicle. The signature is explicit, so
the kernel compiles (or loads from numba's cache) at import, never in flight.
"""

from __future__ import annotations

import math

import numpy as np

from mhg_common.jit import numba


@numba.njit(cache=True, inline="always")
def held_row(
    row: int, t0: float, t1: float, at: float, times: np.ndarray, values: np.ndarray
) -> tuple[float, float, float, float, float, float]:
    """``held_motion`` for one body: the position change at ``at`` and the velocity change (NED)."""
    last = times.shape[1] - 1
    px, py, pz, vx, vy, vz = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for k in range(last, -1, -1):  # newest first: the window is usually in the last few
        held_from = times[row, k]
        held_to = times[row, k + 1] if k < last else np.inf
        if held_to <= t0:
            break
        s = max(held_from, t0)
        e = min(held_to, t1)
        if e <= s:
            continue
        d = e - s
        lever = d * (at - 0.5 * (s + e))
        ax, ay, az = values[row, k, 0], values[row, k, 1], values[row, k, 2]
        vx += ax * d
        vy += ay * d
        vz += az * d
        px += ax * lever
        py += ay * lever
        pz += az * lever
    return px, py, pz, vx, vy, vz


@numba.njit(
    numba.void(
        numba.int64[::1],  # rows
        numba.float64[::1],  # start_s: each row's window opens
        numba.float64[::1],  # end_s: and closes
        numba.float64[::1],  # at_s: the moment the position change is taken at (>= end_s)
        numba.float64[:, ::1],  # times: every body's effective times, oldest first (-inf: none)
        numba.float64[:, :, ::1],  # values: the accelerations beside them (NED, m/s²)
        numba.float64[:, ::1],  # position_out: per row, the position change at at_s (m)
        numba.float64[:, ::1],  # velocity_out: per row, the velocity change (m/s)
    ),
    cache=True,
)
def held_motion(
    rows: np.ndarray,
    start_s: np.ndarray,
    end_s: np.ndarray,
    at_s: np.ndarray,
    times: np.ndarray,
    values: np.ndarray,
    position_out: np.ndarray,
    velocity_out: np.ndarray,
) -> None:
    """Per row j (body ``rows[j]``): each acceleration held over its part of [start, end], the
    velocity it adds, and the position it adds by ``at_s`` (the body coasting after ``end_s``).
    An entry holds from its time until the next entry's; nothing holds before the first known one,
    and an empty window (end <= start) adds nothing."""
    for j in range(rows.size):
        px, py, pz, vx, vy, vz = held_row(rows[j], start_s[j], end_s[j], at_s[j], times, values)
        position_out[j, 0], position_out[j, 1], position_out[j, 2] = px, py, pz
        velocity_out[j, 0], velocity_out[j, 1], velocity_out[j, 2] = vx, vy, vz


@numba.njit(
    numba.void(
        numba.float64[::1],  # q: the attitude at t0 (w, x, y, z), body to NED
        numba.float64[::1],  # times: one body's effective times, oldest first (-inf: none)
        numba.float64[:, ::1],  # values: the body rates beside them (FRD, rad/s)
        numba.float64,  # t0: the window opens
        numba.float64,  # t1: and closes
        numba.float64[::1],  # out: q turned by the rates held over [t0, t1] (not normalised)
    ),
    cache=True,
)
def held_turn(q: np.ndarray, times: np.ndarray, values: np.ndarray, t0: float, t1: float, out: np.ndarray) -> None:
    """``q`` turned in body axes by each rate of the history over its part of [t0, t1], in time
    order: an entry holds from its time until the next one's, and the oldest known one also before
    its time (nothing older is known). Each piece is the exact rotation of a constant rate, so the
    order of pieces is kept; nothing turns when t1 <= t0 or no entry is known."""
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    n = times.size
    first = 0
    while first < n and not math.isfinite(times[first]):
        first += 1
    if t1 > t0 and first < n:
        i = first
        for k in range(first + 1, n):  # the last to take effect by t0 (or the oldest known)
            if times[k] <= t0:
                i = k
        t = t0
        while t < t1:
            end = min(times[i + 1] if i + 1 < n else np.inf, t1)
            if end > t:
                d = end - t
                x, y, z = values[i, 0] * d, values[i, 1] * d, values[i, 2] * d
                half = 0.5 * math.sqrt(x * x + y * y + z * z)
                f = 0.5 if half < 5e-13 else math.sin(half) / (2.0 * half)
                bw, bx, by, bz = math.cos(half), x * f, y * f, z * f
                qw, qx, qy, qz = (
                    qw * bw - qx * bx - qy * by - qz * bz,
                    qw * bx + qx * bw + qy * bz - qz * by,
                    qw * by - qx * bz + qy * bw + qz * bx,
                    qw * bz + qx * by - qy * bx + qz * bw,
                )
            t = end
            i += 1
            if i >= n:
                break
    out[0], out[1], out[2], out[3] = qw, qx, qy, qz
