"""The fleet core: every vehicle's core on shared pose arrays and shared control laws. Pure.

One gateway process flies many vehicles, and a single vehicle is a fleet of one, so this is the
only core the daemon drives. Per vehicle stay what is per vehicle: the supervisor, the MAVLink
session, the mission (``GatewayCore``). Batched over vehicles are the pose path and the law:
  * a mocap frame's rows are gated and filtered for every vehicle in one pass (gateway/fleet_poses.py);
  * vehicles with the same controller, vehicle model and tuning are rows of one ``FleetLaw``, so
    the ticks a frame makes due run as one law update per group (``tick_together``), whatever
    each vehicle's mission clock; a tick nothing batches (a timer's, an estop's) updates its one row.
Ticks are spread over the period in up to TICK_PHASES evenly spaced phases: a fleet of N
vehicles ticks in min(N, TICK_PHASES) phases, ceil(N / TICK_PHASES) vehicles at most in each, and
those of one phase tick on the same frames as one law update per group. The ticks of one frame run
and leave one after another, so a fleet ticked all in phase would make its last vehicle wait for
every other's tick (a wait that grows with N); spread, each frame carries the smallest share the
period allows, and the CPU is spent evenly over the period rather than in one burst. A vehicle
keeps its phase: a tick that runs late skips whole periods (``GatewayCore.begin_tick``), so a
stall (the daemon's start, a loaded host) does not pull the fleet into one phase. A tick no pose
ran in time is run by the core's timer alone (``ticks_on_timer``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import fields

import numpy as np

from gateway.control.controller import Controller, FleetLaw, fleet_law, setpoint_of
from gateway.control.setpoints import FleetEstimate, Setpoint
from gateway.control.sigma import SigmaSingular
from gateway.core import ControlDue, GatewayCore, GatewaySettings
from gateway.fleet_poses import FleetPoses, PoseSettings
from gateway.frame_wire import WireFrame
from mhg_geometry.rotations import IntArray

TICK_PHASES = 12
"""The most phases a fleet's ticks are spread over: 12 of 5.2 ms at 16 Hz, so with 200 Hz mocap
(a frame every 5 ms) each phase has its own frame (see the module docstring)."""


def _law_key(settings: GatewaySettings) -> tuple[object, ...]:
    """Vehicles fly rows of one law when this is equal: the controller, the model, every tuning value."""
    tuning = tuple(
        (f.name, value.tobytes() if isinstance(value, np.ndarray) else value)
        for f in fields(settings.tuning)
        for value in (getattr(settings.tuning, f.name),)
    )
    return settings.controller, settings.vehicle, tuning


class GatewayFleet:
    """The cores of ``settings`` (vehicle i is ``cores[i]``) on shared poses and laws."""

    def __init__(
        self,
        settings: Sequence[GatewaySettings],
        now: float,
        wall_clock_10us: Callable[[], int] | None = None,
        tick_phases: int = TICK_PHASES,
    ) -> None:
        """``tick_phases``: the most phases the ticks are spread over (1: every vehicle in phase,
        one law update for the fleet on each tick's frame)."""
        self.poses = FleetPoses([PoseSettings(s.ingest, s.alignment, s.estimator) for s in settings])
        members: dict[tuple[object, ...], list[int]] = {}
        for i, s in enumerate(settings):
            members.setdefault(_law_key(s), []).append(i)
        controllers: list[Controller | None] = [None] * len(settings)
        for vehicles in members.values():
            first = settings[vehicles[0]]
            law = fleet_law(first.controller, first.vehicle, first.tuning, len(vehicles))
            for row, i in enumerate(vehicles):
                controllers[i] = Controller(first.vehicle, first.tuning, first.controller, law=law, row=row)
        self.laws = len(members)
        """How many law groups the fleet's ticks batch into."""
        self.cores = [
            GatewayCore(
                s,
                now,
                wall_clock_10us,
                ingest=self.poses.ingest[i],
                estimator=self.poses.estimator[i],
                controller=controllers[i],
            )
            for i, s in enumerate(settings)
        ]
        periods = [1.0 / s.vision_hz for s in settings if s.vision_hz > 0]
        self._vision_period_s = min(periods) if periods else math.inf
        self._vision_due_s = -math.inf  # on the mocap's capture clock, one schedule for the fleet
        phases = max(1, min(len(self.cores), tick_phases))
        for i, core in enumerate(self.cores):
            core.shift_ticks((i % phases) / phases)

    def receive_frame(
        self,
        frame: WireFrame,
        vehicles: IntArray,
        body_rows: IntArray,
        now: float,
        streamed: Callable[[int], None] | None = None,
    ) -> list[int]:
        """Vehicle ``vehicles[j]``'s body is row ``body_rows[j]`` of ``frame``, arrived at ``now``:
        gate and filter them all, hand the autopilots their external vision when it is due, then
        run the ticks this made due together. Returns the vehicles with something to send now
        (a tick's setpoint, a vision pose that leaves alone). Vision is due by one schedule for
        the fleet on the frame's capture time (a frame has one), so most frames cost no call per
        vehicle; a pose that waits for its vehicle's next setpoint (``vision_waits``) names no
        vehicle, so a vision frame does not flush the whole fleet. ``streamed(i)``: called as
        vehicle i's setpoint is queued, before any tick's bookkeeping (``tick_together``)."""
        self.poses.receive_frame(frame, vehicles, body_rows, now)
        listed = vehicles.tolist()
        sending = set()
        capture_s = frame.capture_time_ns * 1e-9
        if capture_s >= self._vision_due_s:
            period, late = self._vision_period_s, capture_s - self._vision_due_s
            self._vision_due_s = (self._vision_due_s if late < period else capture_s) + period
            sending = {
                i
                for i in listed
                if self.cores[i].forward_vision(on_schedule=True) and not self.cores[i].session.vision_waits(now)
            }
        due = [i for i in listed if self.cores[i].tick_due(now)]
        tell = None if streamed is None else (lambda j: streamed(due[j]))
        tick_together([self.cores[i] for i in due], now, tell)
        return due + sorted(sending.difference(due))


def tick_together(cores: Sequence[GatewayCore], now: float, streamed: Callable[[int], None] | None = None) -> None:
    """Tick ``cores`` at ``now``: each decides alone, the controlling ones of a law are updated in
    one call, each finishes alone. A vehicle whose inputs the batch cannot take (a non-finite
    estimate), or a batch that fails, is finished row by row, so one vehicle's fault is its own.

    The batch's setpoints are all queued (``GatewayCore.stream_tick``) before any vehicle's
    bookkeeping (``book_tick``: the estimator's expectations, the log record), and
    ``streamed(j)`` is called as ``cores[j]``'s is: a daemon puts each on the wire then, so a
    vehicle's setpoint waits for the others' setpoints only, not for their bookkeeping."""
    groups: dict[int, tuple[FleetLaw, list[tuple[int, GatewayCore, ControlDue]]]] = {}
    for j, core in enumerate(cores):
        due = core.begin_tick(now)
        if due is not None:
            law = core.controller.law
            groups.setdefault(id(law), (law, []))[1].append((j, core, due))
    booked: list[tuple[GatewayCore, ControlDue, Setpoint | SigmaSingular]] = []
    for law, members in groups.values():
        position = np.array([d.estimate.position_ned_m for _, _, d in members])
        velocity = np.array([d.estimate.velocity_ned_m_s for _, _, d in members])
        finite = np.isfinite(position).all(axis=1) & np.isfinite(velocity).all(axis=1)
        batch = members
        if not finite.all():
            batch = [m for m, ok in zip(members, finite.tolist(), strict=True) if ok]
            for (_, core, due), ok in zip(members, finite.tolist(), strict=True):
                if not ok:
                    core.finish_alone(due)  # refused by the law, and counted as this vehicle's fault
            position, velocity = position[finite], velocity[finite]
        if not batch:
            continue
        estimate = FleetEstimate(position, velocity, np.array([d.estimate.q_wxyz_body_to_ned for _, _, d in batch]))
        rows = np.array([c.controller.row for _, c, _ in batch])
        clock = np.array([d.now for _, _, d in batch])
        times = np.array([d.t_ref for _, _, d in batch])
        try:
            out = law.update(estimate, [d.reference for _, _, d in batch], clock, rows, times)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            for _, core, due in batch:
                core.counters["tick_batch_failed"] += 1
                core.finish_alone(due)  # each row again alone: its own error, if any, is its own fault
            continue
        for k, (j, core, due) in enumerate(batch):
            setpoint = setpoint_of(out, k)
            if core.stream_tick(due, setpoint):
                booked.append((core, due, setpoint))
                if streamed is not None:
                    streamed(j)
    for core, due, setpoint in booked:
        core.book_tick(due, setpoint)
