"""World and body frame conventions of motion-capture systems, and conversions to NED/FRD.

Mocap systems report poses in their own world frame: Vicon and Qualisys are Z-up, OptiTrack is
Y-up. This module is mocap's one conversion point (DESIGN.md section 3), tested both ways:
  * ``Z_UP``: x forward, y left, z up (world); rigid-body axes forward-left-up.
    NED = (x, -y, -z), FRD = (x, -y, -z).
  * ``Y_UP``: x forward, y up, z right (world and body), OptiTrack's default.
    Z-up = (x, -z, y), hence NED = (x, z, -y).
  * ``NED``: already NED/FRD.
"Forward" is whatever direction the lab calls north; the gateway's ingest may add a yaw offset.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class WorldFrame(IntEnum):
    """The world-axis convention a pose is expressed in (its wire id is the value)."""

    NED = 0
    Z_UP = 1
    Y_UP = 2

    @property
    def label(self) -> str:
        """Lower-case name used in JSON and config files."""
        return self.name.lower()

    @classmethod
    def from_label(cls, label: str) -> WorldFrame:
        """Parse 'ned', 'z_up' or 'y_up'."""
        try:
            return cls[label.upper()]
        except KeyError:
            raise ValueError(f"unknown frame {label!r}; known: {[f.label for f in cls]}") from None


_NED_TO_FRAME: dict[WorldFrame, FloatArray] = {
    WorldFrame.NED: np.eye(3),
    WorldFrame.Z_UP: np.diag([1.0, -1.0, -1.0]),
    WorldFrame.Y_UP: np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
}
"""C_f with v_frame = C_f v_ned; the same matrix maps FRD body vectors to the frame's body axes."""


def ned_to_frame_matrix(frame: WorldFrame) -> FloatArray:
    """The rotation C with v_frame = C @ v_ned (also FRD -> the frame's body axes)."""
    return _NED_TO_FRAME[frame].copy()


def quat_from_matrix(r: FloatArray) -> FloatArray:
    """Unit quaternion [w, x, y, z] with w >= 0 of a rotation matrix (Shepperd's method)."""
    trace = float(np.trace(r))
    if trace > 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = np.array([0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s])
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = np.array([(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s])
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = np.array([(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = np.array([(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s])
    q = q / np.linalg.norm(q)
    result: FloatArray = -q if q[0] < 0 else q
    return result


def quat_to_matrix(q_wxyz: FloatArray) -> FloatArray:
    """Rotation matrix of a unit quaternion [w, x, y, z] (body -> world)."""
    w, x, y, z = np.asarray(q_wxyz, dtype=np.float64) / np.linalg.norm(q_wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def pose_from_ned(
    position_ned_m: FloatArray, q_wxyz_frd_to_ned: FloatArray, frame: WorldFrame
) -> tuple[FloatArray, FloatArray]:
    """A NED/FRD pose expressed in ``frame``: (position, body->world quaternion in that frame)."""
    c = _NED_TO_FRAME[frame]
    rotation = c @ quat_to_matrix(q_wxyz_frd_to_ned) @ c.T
    return c @ np.asarray(position_ned_m, dtype=np.float64), quat_from_matrix(rotation)


def pose_to_ned(position_m: FloatArray, q_wxyz: FloatArray, frame: WorldFrame) -> tuple[FloatArray, FloatArray]:
    """A pose in ``frame`` expressed in NED/FRD: (position_ned_m, q_wxyz_frd_to_ned)."""
    c = _NED_TO_FRAME[frame]
    rotation = c.T @ quat_to_matrix(q_wxyz) @ c
    return c.T @ np.asarray(position_m, dtype=np.float64), quat_from_matrix(rotation)
