"""The pose gate's checks for a capture whose every sample passes, compiled (gateway/ingest.py).

Why compiled: ``FleetIngest.receive`` on numpy arrays costs some thirty array operations per call,
whatever the number of rows, on every mocap frame (200 a second). Almost every frame passes every
check. ``clean_rows`` runs the checks of that case in one loop over rows, with numpy's formulas in
numpy's order (so what it gives is bit for bit the same), and writes the normalised attitudes and
the capture times on the gateway's clock; it changes none of the gate's state. As soon as one
sample fails a check it says so, and the caller runs the numpy path, which words and counts each
rejection and follows clock restarts. The signature is explicit, so the kernel compiles (or loads
from numba's cache) at import, never in flight.
"""

from __future__ import annotations

import math

import numpy as np

from mhg_common.jit import numba

QUATERNION_TOLERANCE, CLOCK_JUMP_S, FUTURE_TOLERANCE_S, STALE_AFTER_S = range(4)
CONSTANTS = 4
"""Positions in the ``constants`` vector (IngestSettings' values of the same names)."""
_READ_ONLY_MATRIX = numba.types.Array(numba.float64, 2, "C", readonly=True)
"""A decoded frame's rows may be views of its read-only buffer; a writable array passes as well."""


@numba.njit(
    numba.boolean(
        numba.int64[::1],  # rows
        numba.int64,  # capture_ns: the capture's time (on the gateway's clock if shared)
        _READ_ONLY_MATRIX,  # position: each row's sample (k, 3), mocap frame
        _READ_ONLY_MATRIX,  # q: and attitude (k, 4)
        numba.types.Array(numba.boolean, 1, "C", readonly=True),  # valid: tracked in this capture
        numba.float64,  # now: the arrival, gateway clock (s)
        numba.int64[::1],  # last_ns: every vehicle's last accepted capture time
        numba.boolean[::1],  # has_last: whether it has one
        numba.float64[:, ::1],  # offsets: every vehicle's learnt arrival - capture window (s)
        numba.boolean,  # shared_clock
        numba.float64[::1],  # constants (see CONSTANTS)
        numba.float64[:, ::1],  # q_out: each row's attitude, normalised
        numba.float64[::1],  # captured_out: each row's capture time on the gateway's clock (s)
    ),
    cache=True,
)
def clean_rows(
    rows: np.ndarray,
    capture_ns: int,
    position: np.ndarray,
    q: np.ndarray,
    valid: np.ndarray,
    now: float,
    last_ns: np.ndarray,
    has_last: np.ndarray,
    offsets: np.ndarray,
    shared_clock: bool,
    constants: np.ndarray,
    q_out: np.ndarray,
    captured_out: np.ndarray,
) -> bool:
    """True when every sample passes every check (finite, a unit quaternion, tracked, not behind
    its vehicle's last, not ahead of its learnt clock, not in the future, not stale), with the
    outputs written; False at the first that does not (outputs then only partly written)."""
    capture_s = capture_ns * 1e-9
    offset_now = now - capture_s
    jump = constants[CLOCK_JUMP_S]
    for j in range(rows.size):
        row = rows[j]
        if not valid[j]:
            return False
        for a in range(3):
            if not math.isfinite(position[j, a]):
                return False
        largest = 0.0
        for a in range(4):
            if not math.isfinite(q[j, a]):
                return False
            largest = max(largest, abs(q[j, a]))
        if largest > 2.0:
            return False
        norm = math.sqrt(q[j, 0] * q[j, 0] + q[j, 1] * q[j, 1] + q[j, 2] * q[j, 2] + q[j, 3] * q[j, 3])
        if not abs(norm - 1.0) <= constants[QUATERNION_TOLERANCE]:
            return False
        behind = has_last[row] and (float(last_ns[row]) - float(capture_ns)) * 1e-9 > jump
        if behind or (has_last[row] and capture_ns <= last_ns[row]):
            return False
        if shared_clock:
            if capture_s > now + constants[FUTURE_TOLERANCE_S]:
                return False
            captured = capture_s
        else:
            floor = np.inf
            for w in range(offsets.shape[1]):
                floor = min(floor, offsets[row, w])
            if math.isfinite(floor) and offset_now < floor - jump:
                return False
            captured = capture_s + min(floor, offset_now)
        if now - captured > constants[STALE_AFTER_S]:
            return False
        for a in range(4):
            q_out[j, a] = q[j, a] / norm
        captured_out[j] = captured
    return True
