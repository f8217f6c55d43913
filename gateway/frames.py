"""The gateway's one frame-conversion module: mocap world frames to NED/FRD (and back, for tests).

A pose arrives in its mocap system's convention (the frame id on the wire, docs/wire.md):
  * ``ned`` (0): already NED/FRD;
  * ``z_up`` (1, Vicon, Qualisys): x forward, y left, z up, body forward-left-up;
  * ``y_up`` (2, OptiTrack): x forward, y up, z right, body forward-up-right.
C maps NED (and FRD) vectors into the mocap axes; positions go through Cᵀ, rotations through
Cᵀ R C. The lab's "forward" need not be north and its origin need not be the flight origin, so
a ``MocapAlignment`` adds a yaw about down and an origin offset, applied after the axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gateway.control.rotations import FloatArray, quaternion_from_rotation, rotation_from_quaternion

FRAME_IDS = {"ned": 0, "z_up": 1, "y_up": 2}

_NED_TO_FRAME: dict[int, FloatArray] = {
    0: np.eye(3),
    1: np.diag([1.0, -1.0, -1.0]),
    2: np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
}


@dataclass(frozen=True, slots=True, eq=False)
class MocapAlignment:
    """Where the mocap world sits in the flight NED frame: a yaw (deg, about down) and an origin (m)."""

    yaw_offset_deg: float = 0.0
    origin_ned_m: FloatArray = field(default_factory=lambda: np.zeros(3))

    def rotation(self) -> FloatArray:
        """The yaw rotation (mocap-aligned NED -> flight NED)."""
        c, s = math.cos(math.radians(self.yaw_offset_deg)), math.sin(math.radians(self.yaw_offset_deg))
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def to_ned(
    position_m: FloatArray, q_wxyz: FloatArray, frame_id: int, alignment: MocapAlignment | None = None
) -> tuple[FloatArray, FloatArray]:
    """A mocap pose as (position_ned_m, q_wxyz_frd_to_ned). Raises KeyError for an unknown frame id."""
    c = _NED_TO_FRAME[frame_id]
    align = alignment or MocapAlignment()
    yaw = align.rotation()
    rotation = yaw @ c.T @ rotation_from_quaternion(q_wxyz) @ c
    return yaw @ (c.T @ position_m) + align.origin_ned_m, quaternion_from_rotation(rotation)


def from_ned(
    position_ned_m: FloatArray, q_wxyz_frd_to_ned: FloatArray, frame_id: int, alignment: MocapAlignment | None = None
) -> tuple[FloatArray, FloatArray]:
    """The inverse of ``to_ned`` (for tests and tools)."""
    c = _NED_TO_FRAME[frame_id]
    align = alignment or MocapAlignment()
    yaw = align.rotation()
    rotation = c @ yaw.T @ rotation_from_quaternion(q_wxyz_frd_to_ned) @ c.T
    return c @ (yaw.T @ (position_ned_m - align.origin_ned_m)), quaternion_from_rotation(rotation)
