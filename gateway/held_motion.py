"""What the held commanded accelerations add to a body's motion over a window, compiled.

The estimator keeps, per body, the accelerations the controller expects, each held from the moment
its setpoint reaches the vehicle until the next one does (gateway/estimator.py). Its filter's
prediction between two poses and its extrapolation past the newest both integrate that history
over a window. Why compiled: per pose it is a walk over at most ``COMMAND_HISTORY`` entries, which
as numpy operations on one row costs more than the rest of the update; as a loop over rows it
costs about a microsecond at any fleet size, through one code path. The signature is explicit, so
the kernel compiles (or loads from numba's cache) at import, never in flight.
"""

from __future__ import annotations

import numpy as np

from mhg_common.jit import numba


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
    last = times.shape[1] - 1
    for j in range(rows.size):
        row = rows[j]
        t0, t1, at = start_s[j], end_s[j], at_s[j]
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
        position_out[j, 0], position_out[j, 1], position_out[j, 2] = px, py, pz
        velocity_out[j, 0], velocity_out[j, 1], velocity_out[j, 2] = vx, vy, vz
