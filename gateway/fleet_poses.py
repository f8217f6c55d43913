"""The pose half of the fleet core: every vehicle's gate and filter as arrays, a frame in one pass. Pure.

A mocap frame carries every body of one capture; its rows go through the ingest gate
(gateway/ingest.py) and the filter (gateway/estimator.py) for all vehicles at once, so a frame
costs a few numpy passes whatever the fleet's size, not a Python walk per vehicle. Vehicles whose
ingest or filter settings differ are kept in separate groups (one in practice: they all come from
``[mocap]``). Each vehicle's core holds its own rows of them (``ingest[i]``, ``estimator[i]``), so
its single poses, its checks and its counters are the same objects the frame updates.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gateway.estimator import EstimatorSettings, FleetEstimator, PoseEstimator
from gateway.frame_wire import WireFrame
from gateway.frames import MocapAlignment
from gateway.ingest import FleetIngest, IngestSettings, PoseIngest, Samples
from mhg_geometry.rotations import IntArray


@dataclass(frozen=True, slots=True)
class PoseSettings:
    """What one vehicle's pose path needs: its gate, its frame alignment, its filter."""

    ingest: IngestSettings
    alignment: MocapAlignment
    estimator: EstimatorSettings


@dataclass(frozen=True, slots=True, eq=False)
class _Group:
    ingest: FleetIngest
    estimator: FleetEstimator


class FleetPoses:
    """Gates and filters for a fleet (see the module docstring); vehicle ``i`` is ``settings[i]``."""

    def __init__(self, settings: Sequence[PoseSettings]) -> None:
        members: dict[tuple[IngestSettings, EstimatorSettings], list[int]] = {}
        for i, s in enumerate(settings):
            members.setdefault((s.ingest, s.estimator), []).append(i)
        self._groups: list[_Group] = []
        self._group_of = np.zeros(len(settings), dtype=np.int64)
        self._row_of = np.zeros(len(settings), dtype=np.int64)
        self.ingest: list[PoseIngest] = [None] * len(settings)  # type: ignore[list-item]  # filled below
        self.estimator: list[PoseEstimator] = [None] * len(settings)  # type: ignore[list-item]
        for (ingest_settings, estimator_settings), vehicles in members.items():
            group = _Group(
                FleetIngest(ingest_settings, [settings[i].alignment for i in vehicles]),
                FleetEstimator(estimator_settings, len(vehicles)),
            )
            for row, i in enumerate(vehicles):
                self._group_of[i], self._row_of[i] = len(self._groups), row
                self.ingest[i] = PoseIngest(ingest_settings, fleet=group.ingest, row=row)
                self.estimator[i] = PoseEstimator(fleet=group.estimator, row=row)
            self._groups.append(group)

    def set_ros_clock(self, ros_minus_monotonic_ns: int) -> None:
        """ROS time minus the gateway's clock (see ``FleetIngest.ros_minus_monotonic_ns``), for every group."""
        for group in self._groups:
            group.ingest.ros_minus_monotonic_ns = ros_minus_monotonic_ns if group.ingest.settings.ros_time_stamps else 0

    def receive_frame(self, frame: WireFrame, vehicles: IntArray, body_rows: IntArray, now: float) -> None:
        """Vehicle ``vehicles[j]``'s body is row ``body_rows[j]`` of ``frame``, arrived at ``now``:
        gate and filter them all (each rejection is counted on its vehicle's ingest)."""
        for g, group in enumerate(self._groups):
            pick = slice(None) if len(self._groups) == 1 else self._group_of[vehicles] == g
            rows, body = self._row_of[vehicles[pick]], body_rows[pick]
            k = len(rows)
            if k == 0:
                continue
            samples = Samples(
                rows,
                frame.number,
                frame.capture_time_ns,
                frame.frame_id,
                frame.positions_m[body],
                frame.q_wxyz[body],
                frame.valid[body],
                frame.ros_stamped,
            )
            accepted, _ = group.ingest.receive(samples, now)
            group.estimator.update(
                accepted.rows, accepted.capture_s, accepted.position_ned_m, accepted.q_wxyz_frd_to_ned, now
            )
