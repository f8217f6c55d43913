"""The pose sample: what one mocap frame says about one rigid body, and the checks it must pass.

A sample is published only if ``check_sample`` finds nothing wrong with it; the reasons it
returns are the counter names used in logs and metrics, so a reader can match one to the other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mhg_geometry.rotations import FloatArray
from mocap.frames import WorldFrame

QUATERNION_NORM_TOLERANCE = 1e-3
"""A driver quaternion whose norm is further than this from 1 is refused, not renormalised."""


@dataclass(frozen=True, slots=True, eq=False)
class PoseSample:
    """One rigid body in one frame, in the mocap system's own world frame.

    capture_time_ns is the mocap system's clock at capture (or the host's on arrival, when
    ``host_stamped``); position_m (3,) and q_wxyz (4,) body->world are in ``frame``.
    quality is 0..255, 255 best, 0 unknown.
    """

    body: str
    seq: int
    capture_time_ns: int
    position_m: FloatArray
    q_wxyz: FloatArray
    frame: WorldFrame
    valid: bool = True
    host_stamped: bool = False
    quality: int = 255

    def same_as(self, other: PoseSample) -> bool:
        """Field-by-field equality (arrays compared exactly)."""
        return (
            self.body == other.body
            and self.seq == other.seq
            and self.capture_time_ns == other.capture_time_ns
            and bool(np.array_equal(self.position_m, other.position_m))
            and bool(np.array_equal(self.q_wxyz, other.q_wxyz))
            and self.frame == other.frame
            and self.valid == other.valid
            and self.host_stamped == other.host_stamped
            and self.quality == other.quality
        )


def check_sample(sample: PoseSample, last_capture_time_ns: int | None) -> str | None:
    """Why this sample must not be published, or None. Invalid (untracked) frames pass through as such."""
    if len(sample.position_m) != 3 or len(sample.q_wxyz) != 4:
        return "malformed"
    if not (np.all(np.isfinite(sample.position_m)) and np.all(np.isfinite(sample.q_wxyz))):
        return "non_finite"
    # A component above 2 is no unit quaternion; checked first so a huge one cannot overflow the norm.
    if float(np.max(np.abs(sample.q_wxyz))) > 2.0 or (
        abs(math.sqrt(float(np.dot(sample.q_wxyz, sample.q_wxyz))) - 1.0) > QUATERNION_NORM_TOLERANCE
    ):
        return "non_unit_quaternion"
    if last_capture_time_ns is not None and sample.capture_time_ns <= last_capture_time_ns:
        return "time_not_increasing"
    return None
