"""A mocap frame: every body one capture saw, as arrays, in the mocap system's own world frame.

A real system (Vicon, OptiTrack, Qualisys) delivers one frame per capture instant with every
tracked body in it; a fleet of N bodies at 200 Hz is 200 frames a second, not 200·N poses. A
``MocapFrame`` is that unit: the publisher sends it as one ``mocap/frame`` message, or splits it
into per-body ``PoseSample``s for the per-body forms (single vehicle, ROS PoseStamped).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mhg_geometry.rotations import FloatArray
from mocap.frames import WorldFrame
from mocap.pose import PoseSample


@dataclass(frozen=True, slots=True, eq=False)
class MocapFrame:
    """One capture: ``names[i]`` is at ``positions_m[i]`` (n, 3) with attitude ``q_wxyz[i]`` (n, 4).

    ``number`` is the system's frame number (u32, wrapping, counting lost frames too), the per-body
    ``seq`` of the samples it splits into; ``capture_time_ns`` the capture instant on the mocap
    clock (the host's monotonic clock on arrival when ``host_stamped``). ``valid[i]`` is false for
    a body the system did not track in this frame; ``quality[i]`` is 0..255, 255 best, 0 unknown.
    """

    number: int
    capture_time_ns: int
    frame: WorldFrame
    names: tuple[str, ...]
    positions_m: FloatArray
    q_wxyz: FloatArray
    valid: NDArray[np.bool_]
    quality: NDArray[np.uint8]
    host_stamped: bool = False

    def __len__(self) -> int:
        return len(self.names)

    def samples(self) -> list[PoseSample]:
        """The frame as one PoseSample per body (what the per-body wire forms carry)."""
        return [
            PoseSample(
                body=name,
                seq=self.number,
                capture_time_ns=self.capture_time_ns,
                position_m=self.positions_m[i],
                q_wxyz=self.q_wxyz[i],
                frame=self.frame,
                valid=bool(self.valid[i]),
                host_stamped=self.host_stamped,
                quality=int(self.quality[i]),
            )
            for i, name in enumerate(self.names)
        ]

    @classmethod
    def of_samples(cls, samples: Sequence[PoseSample]) -> MocapFrame:
        """One frame from per-body samples of one capture (same seq, time, frame and stamping).

        Raises ValueError if they are not one capture: a source that hands over per-body samples
        (a replay, an SDK) groups them first."""
        if not samples:
            raise ValueError("a frame needs at least one body")
        first = samples[0]
        for s in samples[1:]:
            if (s.seq, s.capture_time_ns, s.frame, s.host_stamped) != (
                first.seq,
                first.capture_time_ns,
                first.frame,
                first.host_stamped,
            ):
                raise ValueError(
                    f"{s.body!r} (seq {s.seq}, t {s.capture_time_ns} ns) is not of the capture of "
                    f"{first.body!r} (seq {first.seq}, t {first.capture_time_ns} ns)"
                )
        return cls(
            number=first.seq,
            capture_time_ns=first.capture_time_ns,
            frame=first.frame,
            names=tuple(s.body for s in samples),
            positions_m=np.array([s.position_m for s in samples], dtype=np.float64).reshape(-1, 3),
            q_wxyz=np.array([s.q_wxyz for s in samples], dtype=np.float64).reshape(-1, 4),
            valid=np.array([s.valid for s in samples], dtype=np.bool_),
            quality=np.array([s.quality for s in samples], dtype=np.uint8),
            host_stamped=first.host_stamped,
        )


def frames_of(samples: Sequence[PoseSample]) -> list[MocapFrame]:
    """Per-body samples grouped into frames: each run of consecutive samples of one capture (same
    seq, capture time, world frame and stamping) becomes one frame, in order."""
    frames: list[MocapFrame] = []
    run: list[PoseSample] = []
    for sample in samples:
        if run and (sample.seq, sample.capture_time_ns, sample.frame, sample.host_stamped) != (
            run[0].seq,
            run[0].capture_time_ns,
            run[0].frame,
            run[0].host_stamped,
        ):
            frames.append(MocapFrame.of_samples(run))
            run = []
        run.append(sample)
    if run:
        frames.append(MocapFrame.of_samples(run))
    return frames
