"""World and body frame conventions of motion-capture systems, and conversions to NED/FRD.

Mocap systems report poses in their own world frame: Vicon and Qualisys are Z-up, OptiTrack is
Y-up. The conversions themselves are mhg_geometry.frames' (the gateway's ingest uses the same);
this module names the conventions for mocap (DESIGN.md section 3), tested both ways:
  * ``Z_UP``: x forward, y left, z up (world); rigid-body axes forward-left-up.
    NED = (x, -y, -z), FRD = (x, -y, -z).
  * ``Y_UP``: x forward, y up, z right (world and body), OptiTrack's default.
    Z-up = (x, -z, y), hence NED = (x, z, -y).
  * ``NED``: already NED/FRD.
"Forward" is whatever direction the lab calls north; the gateway's ingest may add a yaw offset.
"""

from __future__ import annotations

from enum import IntEnum

from mhg_geometry.frames import frame_from_ned, ned_from_frame
from mhg_geometry.rotations import FloatArray


class WorldFrame(IntEnum):
    """The world-axis convention a pose is expressed in (its wire id is the value)."""

    NED = 0
    Z_UP = 1
    Y_UP = 2
    ENU = 3
    """ROS REP 103: world east-north-up, body forward-left-up (ROS consumers' convention)."""

    @property
    def label(self) -> str:
        """Lower-case name used in JSON and config files."""
        return self.name.lower()

    @classmethod
    def from_label(cls, label: str) -> WorldFrame:
        """Parse 'ned', 'z_up', 'y_up' or 'enu'."""
        try:
            return cls[label.upper()]
        except KeyError:
            raise ValueError(f"unknown frame {label!r}; known: {[f.label for f in cls]}") from None


def pose_from_ned(
    position_ned_m: FloatArray, q_wxyz_frd_to_ned: FloatArray, frame: WorldFrame
) -> tuple[FloatArray, FloatArray]:
    """NED/FRD poses ((..., 3), (..., 4)) expressed in ``frame``: (position, body->world quaternion, w >= 0)."""
    return frame_from_ned(position_ned_m, q_wxyz_frd_to_ned, int(frame))


def pose_to_ned(position_m: FloatArray, q_wxyz: FloatArray, frame: WorldFrame) -> tuple[FloatArray, FloatArray]:
    """Poses in ``frame`` expressed in NED/FRD: (position_ned_m, q_wxyz_frd_to_ned, w >= 0)."""
    return ned_from_frame(position_m, q_wxyz, int(frame))
