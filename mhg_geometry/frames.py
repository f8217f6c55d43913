"""Mocap world-frame conventions and their conversions to NED/FRD, batched, without matrices.

Frame ids are the wire's (docs/wire.md): 0 ``ned``; 1 ``z_up`` (Vicon, Qualisys: x forward,
y left, z up; body forward-left-up); 2 ``y_up`` (OptiTrack: x forward, y up, z right); 3 ``enu``
(ROS REP 103: world east-north-up, body forward-left-up). For 0-2 the frame is a fixed proper
rotation C of NED (v_frame = C v_ned, the same C for world and body axes), so a pose converts
as p_frame = C p_ned and R_frame = C R_ned Cᵀ. Conjugating a rotation by C turns its
quaternion's vector part by C and keeps its scalar part: q_frame = (w, C v). Every C here is a
signed permutation, so a conversion is one index and one sign per component, for one body or
any number at once. ``enu`` turns world and body by different rotations (NED -> ENU swaps north
and east and flips down; FRD -> FLU flips y and z), so its attitude converts as
q_enu = q_w ⊗ q_ned ⊗ q_b* with q_w, q_b those rotations' quaternions (as MAVROS converts).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mhg_geometry.rotations import FloatArray, quaternion_multiply

NED_TO_FRAME: dict[int, FloatArray] = {
    0: np.eye(3),
    1: np.diag([1.0, -1.0, -1.0]),
    2: np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
}
"""C per frame id, with v_frame = C @ v_ned; every C is a proper rotation (det +1)."""


def _signed_permutation(c: FloatArray) -> tuple[NDArray[np.intp], FloatArray]:
    """(index, sign) with (c.T @ v) == sign * v[index] for the signed permutation matrix c."""
    index = np.abs(c).argmax(axis=0)
    return index, c[index, np.arange(3)]


_TO_NED = {frame_id: _signed_permutation(c) for frame_id, c in NED_TO_FRAME.items()}
_FROM_NED = {frame_id: _signed_permutation(c.T) for frame_id, c in NED_TO_FRAME.items()}

ENU = 3
KNOWN_FRAMES = frozenset((*NED_TO_FRAME, ENU))
"""Every frame id a pose may carry."""
_ENU_WORLD = np.array([0.0, np.sqrt(0.5), np.sqrt(0.5), 0.0])
"""NED -> ENU: half a turn about (north + east) / sqrt 2."""
_FLU_BODY = np.array([0.0, 1.0, 0.0, 0.0])
"""FRD -> FLU: half a turn about the body's x axis."""
_CONJUGATE = np.array([1.0, -1.0, -1.0, -1.0])


def _sandwich(a: FloatArray, q: FloatArray, b: FloatArray) -> FloatArray:
    """a ⊗ q ⊗ b* for quaternions q (..., 4) and fixed unit a, b; w >= 0."""
    out = quaternion_multiply(quaternion_multiply(a, np.asarray(q, dtype=np.float64)), b * _CONJUGATE)
    if out.ndim == 1:
        return -out if out[0] < 0 else out
    return out * np.where(out[..., :1] < 0, -1.0, 1.0)


def _swap_north_east(p: FloatArray) -> FloatArray:
    """(n, e, d) -> (e, n, -d), its own inverse."""
    p = np.asarray(p, dtype=np.float64)
    return np.stack((p[..., 1], p[..., 0], -p[..., 2]), axis=-1)


def _apply(
    table: dict[int, tuple[NDArray[np.intp], FloatArray]], frame_id: int, p: FloatArray, q: FloatArray
) -> tuple[FloatArray, FloatArray]:
    index, sign = table[frame_id]
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    turned = np.empty(q.shape)
    turned[..., 0] = q[..., 0]
    turned[..., 1:] = q[..., 1 + index] * sign
    if turned.ndim == 1:
        if turned[0] < 0:
            turned = -turned
    else:
        turned *= np.where(turned[..., :1] < 0, -1.0, 1.0)  # w >= 0, as every encoder writes it
    return p[..., index] * sign, turned


def frame_from_ned(
    position_ned_m: FloatArray, q_wxyz_frd_to_ned: FloatArray, frame_id: int
) -> tuple[FloatArray, FloatArray]:
    """NED/FRD poses ((..., 3), (..., 4)) in frame ``frame_id``'s axes (w >= 0); KeyError for an unknown id."""
    if frame_id == ENU:
        return _swap_north_east(position_ned_m), _sandwich(_ENU_WORLD, q_wxyz_frd_to_ned, _FLU_BODY)
    return _apply(_FROM_NED, frame_id, position_ned_m, q_wxyz_frd_to_ned)


def ned_from_frame(position_m: FloatArray, q_wxyz: FloatArray, frame_id: int) -> tuple[FloatArray, FloatArray]:
    """The inverse of ``frame_from_ned``: poses in the frame as NED/FRD (w >= 0); KeyError for an unknown id."""
    if frame_id == ENU:
        return _swap_north_east(position_m), _sandwich(_ENU_WORLD * _CONJUGATE, q_wxyz, _FLU_BODY * _CONJUGATE)
    return _apply(_TO_NED, frame_id, position_m, q_wxyz)
