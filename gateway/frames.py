"""The gateway's one frame-conversion module: mocap world frames to NED/FRD (and back, for tests).

A pose arrives in its mocap system's convention (the frame id on the wire, docs/wire.md):
  * ``ned`` (0): already NED/FRD;
  * ``z_up`` (1, Vicon, Qualisys): x forward, y left, z up, body forward-left-up;
  * ``y_up`` (2, OptiTrack): x forward, y up, z right, body forward-up-right.
The axes conversion is mhg_geometry.frames' (a signed permutation of components, no matrices).
The lab's "forward" need not be north and its origin need not be the flight origin, so a
``MocapAlignment`` adds a yaw about down and an origin offset, applied after the axes; its
rotation and quaternion are computed once, not per pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mhg_geometry.frames import frame_from_ned, ned_from_frame
from mhg_geometry.rotations import FloatArray, quaternion_multiply

FRAME_IDS = {"ned": 0, "z_up": 1, "y_up": 2, "enu": 3}
"""Wire frame ids by label (docs/wire.md): the one map the gateway's decoders and config use."""


@dataclass(frozen=True, slots=True, eq=False)
class MocapAlignment:
    """Where the mocap world sits in the flight NED frame: a yaw (deg, about down) and an origin (m)."""

    yaw_offset_deg: float = 0.0
    origin_ned_m: FloatArray = field(default_factory=lambda: np.zeros(3))
    _rotation: FloatArray = field(init=False, repr=False)
    _quaternion: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        half = math.radians(self.yaw_offset_deg) / 2
        c, s = math.cos(2 * half), math.sin(2 * half)
        object.__setattr__(self, "_rotation", np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
        object.__setattr__(self, "_quaternion", np.array([math.cos(half), 0.0, 0.0, math.sin(half)]))

    def rotation(self) -> FloatArray:
        """The yaw rotation (mocap-aligned NED -> flight NED)."""
        return self._rotation

    def quaternion(self) -> FloatArray:
        """The same yaw as a unit quaternion [w, x, y, z]."""
        return self._quaternion


def to_ned(
    position_m: FloatArray, q_wxyz: FloatArray, frame_id: int, alignment: MocapAlignment | None = None
) -> tuple[FloatArray, FloatArray]:
    """A mocap pose as (position_ned_m, q_wxyz_frd_to_ned, w >= 0); ``q_wxyz`` must be unit (the
    ingest normalises it after its norm check). Raises KeyError for an unknown frame id."""
    position, q = ned_from_frame(position_m, q_wxyz, frame_id)
    if alignment is None or alignment.yaw_offset_deg == 0.0:
        return position + (0.0 if alignment is None else alignment.origin_ned_m), q
    q = quaternion_multiply(alignment.quaternion(), q)
    return alignment.rotation() @ position + alignment.origin_ned_m, q if q[0] >= 0 else -q


def from_ned(
    position_ned_m: FloatArray, q_wxyz_frd_to_ned: FloatArray, frame_id: int, alignment: MocapAlignment | None = None
) -> tuple[FloatArray, FloatArray]:
    """The inverse of ``to_ned`` (for tests and tools)."""
    align = alignment or MocapAlignment()
    inverse = align.quaternion() * np.array([1.0, -1.0, -1.0, -1.0])
    q = quaternion_multiply(inverse, np.asarray(q_wxyz_frd_to_ned, dtype=np.float64))
    return frame_from_ned(align.rotation().T @ (position_ned_m - align.origin_ned_m), q, frame_id)
