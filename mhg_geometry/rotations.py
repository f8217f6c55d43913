"""Rotations: quaternions [w, x, y, z] body->world, rotation matrices, ZYX Euler angles.

Conventions: a rotation matrix ``r_body_to_ned`` takes a body (FRD) vector to the world (NED)
frame; quaternions are Hamilton, scalar first, body->world; Euler angles are the aerospace ZYX
convention PX4 uses. The gateway's control core, mocap and vehicle_sim all use this module, so
no process re-derives quaternion algebra on its own.

Batches: every function but ``quaternion_from_rotation`` and ``rotation_from_euler`` broadcasts
over leading axes (``quaternion_vectors`` takes one batch axis), so one vehicle and a fleet go
through the same code. Numpy's per-call overhead dominates on a single quaternion (tens of µs
for the generic path), so the functions a pose pays for once per sample —
``rotation_from_quaternion``, ``yaw_from_quaternion``, ``quaternion_multiply`` — take a
plain-float path for shape (4,).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]


def _unit(w: float, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not (math.isfinite(norm) and norm > 0.0):
        raise ValueError(f"quaternion {[w, x, y, z]} has no direction (norm {norm})")
    return w / norm, x / norm, y / norm, z / norm


def rotation_from_quaternion(q_wxyz_body_to_ned: FloatArray) -> FloatArray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) [w, x, y, z]; each is normalised here."""
    q = np.asarray(q_wxyz_body_to_ned, dtype=np.float64)
    if q.shape == (4,):
        w, x, y, z = _unit(*q.tolist())
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(norm)) or np.any(norm == 0.0):
        raise ValueError(f"quaternion {q!r} has no direction (norm {norm.ravel()})")
    return rotation_from_unit_quaternion(q / norm)


def _bilinear_rotation() -> FloatArray:
    """M (16, 9) with vec(R) = vec(q qᵀ) M: every entry of R is a quadratic form of q."""
    m = np.zeros((4, 4, 3, 3))
    w, x, y, z = range(4)
    entries = {
        (0, 0): ((1, w, w), (1, x, x), (-1, y, y), (-1, z, z)),
        (0, 1): ((2, x, y), (-2, w, z)),
        (0, 2): ((2, x, z), (2, w, y)),
        (1, 0): ((2, x, y), (2, w, z)),
        (1, 1): ((1, w, w), (-1, x, x), (1, y, y), (-1, z, z)),
        (1, 2): ((2, y, z), (-2, w, x)),
        (2, 0): ((2, x, z), (-2, w, y)),
        (2, 1): ((2, y, z), (2, w, x)),
        (2, 2): ((1, w, w), (-1, x, x), (-1, y, y), (1, z, z)),
    }
    for (a, b), terms in entries.items():
        for c, i, j in terms:
            m[i, j, a, b] += c
    return m.reshape(16, 9)


_ROTATION_OF_QQ = _bilinear_rotation()


def rotation_from_unit_quaternion(q_wxyz: FloatArray) -> FloatArray:
    """``rotation_from_quaternion`` without the normalisation and its checks, for inner loops
    that keep their quaternions unit themselves (vehicle_sim's RK4 stages). One outer product and
    one matrix product (the homogeneous form w² + x² - y² - z² ... of each entry), so a batch
    costs three numpy calls whatever its size."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    lead = q.shape[:-1]
    outer = (q[..., :, None] * q[..., None, :]).reshape(*lead, 16)
    r: FloatArray = (outer @ _ROTATION_OF_QQ).reshape(*lead, 3, 3)
    return r


def quaternion_from_rotation(r_body_to_ned: FloatArray) -> FloatArray:
    """Unit quaternion [w, x, y, z] with w >= 0 of a rotation matrix (Shepperd's method)."""
    r = np.asarray(r_body_to_ned, dtype=np.float64)
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = np.array([0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s])
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = np.array([(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s])
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = np.array([(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = np.array([(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def quaternion_vectors(r_body_to_ned: FloatArray) -> FloatArray:
    """The vector parts (B, 3) of rotations (B, 3, 3) as quaternions with w >= 0 (batched;
    near a half turn, where w vanishes, each row falls back to ``quaternion_from_rotation``)."""
    r = np.asarray(r_body_to_ned, dtype=np.float64)
    w = 0.5 * np.sqrt(np.maximum(1.0 + r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2], 0.0))
    vee = np.column_stack((r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]))
    well_posed = w > 1e-3
    out: FloatArray = vee / (4.0 * np.where(well_posed, w, 1.0))[:, None]
    for i in np.flatnonzero(~well_posed):
        out[i] = quaternion_from_rotation(r[i])[1:]
    return out


def rotation_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> FloatArray:
    """R = Rz(yaw) Ry(pitch) Rx(roll): the aerospace ZYX convention PX4 uses."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def euler_from_rotation(r_body_to_ned: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(roll, pitch, yaw) in radians, each of shape (...), of rotations (..., 3, 3) in the ZYX convention."""
    r = np.asarray(r_body_to_ned, dtype=np.float64)
    pitch = -np.arcsin(np.clip(r[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    yaw = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    return roll, pitch, yaw


def wrap_angle(angle_rad: FloatArray | float) -> FloatArray:
    """The same angle(s) in [-pi, pi)."""
    return np.asarray((np.asarray(angle_rad) + math.pi) % (2.0 * math.pi) - math.pi, dtype=np.float64)


def skew(w: FloatArray) -> FloatArray:
    """The matrices w_x (..., 3, 3) with w_x @ a == cross(w, a), for vectors w (..., 3)."""
    w = np.asarray(w, dtype=np.float64)
    k = np.zeros((*w.shape[:-1], 3, 3))
    k[..., 0, 1], k[..., 0, 2] = -w[..., 2], w[..., 1]
    k[..., 1, 0], k[..., 1, 2] = w[..., 2], -w[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -w[..., 1], w[..., 0]
    return k


def rotation_exp(rotation_vector: FloatArray) -> FloatArray:
    """exp(phi_x) (..., 3, 3) by Rodrigues' formula: the rotation about phi (..., 3) by |phi| radians."""
    phi = np.asarray(rotation_vector, dtype=np.float64)
    angle = np.linalg.norm(phi, axis=-1)[..., None, None]
    k = skew(phi)
    small = angle < 1e-6
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0 - angle**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - angle**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    rotation: FloatArray = np.eye(3) + a * k + b * (k @ k)
    return rotation


def quaternion_multiply(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton products a ⊗ b of quaternions (..., 4), broadcast: the rotation b, then a."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape == b.shape == (4,):
        (aw, ax, ay, az), (bw, bx, by, bz) = a.tolist(), b.tolist()
        return np.array(
            [
                aw * bw - ax * bx - ay * by - az * bz,
                aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx,
                aw * bz + ax * by - ay * bx + az * bw,
            ]
        )
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quaternion_from_rotation_vector(rotation_vector: FloatArray) -> FloatArray:
    """Unit quaternions (..., 4) of rotations about phi (..., 3) by |phi| radians (plain floats for
    shape (3,))."""
    phi = np.asarray(rotation_vector, dtype=np.float64)
    if phi.shape == (3,):
        x, y, z = phi.tolist()
        half = 0.5 * math.sqrt(x * x + y * y + z * z)
        factor = 0.5 if half < 5e-13 else math.sin(half) / (2.0 * half)
        return np.array([math.cos(half), x * factor, y * factor, z * factor])
    angle = np.linalg.norm(phi, axis=-1, keepdims=True)
    small = angle < 1e-12
    scale = np.where(small, 0.5, np.sin(0.5 * angle) / np.where(small, 1.0, angle))
    return np.concatenate([np.cos(0.5 * angle), phi * scale], axis=-1)


def yaw_of(w: float, x: float, y: float, z: float) -> float:
    """ZYX yaw of one quaternion given as plain floats (not necessarily unit): the per-tick path's
    form, with no array built."""
    return math.atan2(2 * (w * z + x * y), w * w + x * x - y * y - z * z)


def yaw_from_quaternion(q_wxyz_body_to_ned: FloatArray) -> FloatArray:
    """ZYX yaw (...) of quaternions (..., 4), without building the matrix (plain floats for shape (4,))."""
    q = np.asarray(q_wxyz_body_to_ned, dtype=np.float64)
    if q.shape == (4,):
        return np.asarray(yaw_of(*q.tolist()))
    w, x, y, z = np.moveaxis(q, -1, 0)
    yaw: FloatArray = np.arctan2(2 * (w * z + x * y), w * w + x * x - y * y - z * z)
    return yaw


def euler_from_quaternion(q_wxyz_body_to_ned: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(roll, pitch, yaw) in radians of quaternions (..., 4), ZYX: ``euler_from_rotation`` of their matrices."""
    return euler_from_rotation(rotation_from_quaternion(q_wxyz_body_to_ned))
