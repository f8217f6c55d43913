"""The trajectory library: hover, quintic (minimum-jerk) moves, the paper's figure-8, circle, missions.

Everything implements the control core's ``Reference`` protocol (``sample`` and ``preview``)
with analytic derivatives up to jerk, in absolute time on the caller's clock. A ``Mission`` is a
named sequence of segments laid end to end; it previews across segment boundaries, so the MPC
sees a change of phase coming.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from gateway.control import law_kernel
from gateway.control.trajectory import (
    FigureEight,
    Reference,
    ReferenceBatch,
    ReferencePoint,
    ReferenceWindow,
    constant_rows,
    held_yaw,
)
from gateway.phases import Phase
from mhg_geometry.rotations import BoolArray, FloatArray

__all__ = [
    "Circle",
    "FigureEight",
    "Hold",
    "Mission",
    "Quintic",
    "Segment",
    "goto_mission",
    "paper_mission",
    "trajectory_mission",
]


@dataclass(frozen=True, slots=True, eq=False)
class Hold:
    """Stay at a point (zero derivatives)."""

    position_ned_m: FloatArray
    yaw_rad: float = 0.0

    def sample(self, t: float) -> ReferencePoint:
        """The hold point."""
        return ReferencePoint(self.position_ned_m.copy(), yaw_rad=self.yaw_rad)

    def preview(self, times_s: FloatArray) -> ReferenceWindow:
        """The hold point at every time."""
        return self.sample(0.0).preview(times_s)

    @classmethod
    def preview_rows(cls, holds: Sequence[Hold], times_s: FloatArray) -> ReferenceBatch:
        """Many hold points, each at its own row of ``times_s`` (k, N)."""
        position = np.array([h.position_ned_m for h in holds], dtype=np.float64)
        zeros = np.zeros_like(position)
        yaw = np.array([h.yaw_rad for h in holds], dtype=np.float64)
        return constant_rows(position, zeros, zeros, zeros, yaw, times_s.shape[1])


_POWERS = np.arange(6, dtype=float)


@dataclass(frozen=True, slots=True, eq=False)
class Quintic:
    """A move from one (p, v, a) to another in ``duration_s``, starting at ``t0_s``: the
    minimum-jerk polynomial when both ends are at rest. Before t0 it holds the start, after the
    end it continues at the end state (constant velocity if the end velocity is not zero)."""

    t0_s: float
    duration_s: float
    start: ReferencePoint
    end: ReferencePoint
    coefficients: FloatArray = field(init=False)
    """(6, 3): position = sum_k c_k tau^k per axis."""
    _derivatives: tuple[FloatArray, FloatArray, FloatArray] = field(init=False, repr=False)
    """The coefficients of velocity (5, 3), acceleration (4, 3) and jerk (3, 3), in tau^0.."""

    def __post_init__(self) -> None:
        if not self.duration_s > 0:
            raise ValueError(f"duration_s must be positive, got {self.duration_s}")
        t = self.duration_s
        m = np.array(
            [
                [1, 0, 0, 0, 0, 0],
                [0, 1, 0, 0, 0, 0],
                [0, 0, 2, 0, 0, 0],
                [1, t, t**2, t**3, t**4, t**5],
                [0, 1, 2 * t, 3 * t**2, 4 * t**3, 5 * t**4],
                [0, 0, 2, 6 * t, 12 * t**2, 20 * t**3],
            ],
            dtype=float,
        )
        b = np.vstack(
            (
                self.start.position_ned_m,
                self.start.velocity_ned_m_s,
                self.start.acceleration_ned_m_s2,
                self.end.position_ned_m,
                self.end.velocity_ned_m_s,
                self.end.acceleration_ned_m_s2,
            )
        )
        c = np.linalg.solve(m, b)  # (6, 3)
        k = np.arange(6, dtype=float)[:, None]
        d1 = (k * c)[1:]
        d2 = (k[:-1] * d1)[1:]
        d3 = (k[:-2] * d2)[1:]
        object.__setattr__(self, "coefficients", c)
        object.__setattr__(self, "_derivatives", (d1, d2, d3))

    @classmethod
    def rest_to_rest(
        cls, t0_s: float, duration_s: float, start_ned_m: FloatArray, end_ned_m: FloatArray, yaw_rad: float = 0.0
    ) -> Quintic:
        """The minimum-jerk move between two points at rest."""
        return cls(
            t0_s, duration_s, ReferencePoint(start_ned_m, yaw_rad=yaw_rad), ReferencePoint(end_ned_m, yaw_rad=yaw_rad)
        )

    def preview(self, times_s: FloatArray) -> ReferenceWindow:
        """Position and derivatives at each time."""
        since = np.asarray(times_s, dtype=float) - self.t0_s
        tau = np.clip(since, 0.0, self.duration_s)
        over = np.maximum(since - self.duration_s, 0.0)
        d1, d2, d3 = self._derivatives
        powers = tau[:, None] ** _POWERS  # (K, 6): tau^0 .. tau^5
        position = powers @ self.coefficients
        velocity = powers[:, :5] @ d1
        accel = powers[:, :4] @ d2
        jerk = powers[:, :3] @ d3
        moving_on = over > 0  # past the end: carry on at the end velocity, no acceleration
        if moving_on.any():
            position += over[:, None] * self.end.velocity_ned_m_s
            accel[moving_on] = 0.0
            jerk[moving_on] = 0.0
        before = since < 0.0
        if before.any():
            velocity[before] = self.start.velocity_ned_m_s
        k = len(tau)
        return ReferenceWindow(position, velocity, accel, jerk, np.full(k, self.end.yaw_rad), np.zeros(k))

    @classmethod
    def preview_rows(cls, moves: Sequence[Quintic], times_s: FloatArray) -> ReferenceBatch:
        """Many quintics, each at its own row of ``times_s`` (k, N): ``preview``'s formulas with
        each one's coefficients as a row, compiled (gateway.control.law_kernel.quintic_rows)."""
        k, steps = times_s.shape
        out = np.empty((4, k, steps, 3))
        law_kernel.quintic_rows(
            np.array([m.t0_s for m in moves], dtype=np.float64),
            np.array([m.duration_s for m in moves], dtype=np.float64),
            np.array([m.coefficients for m in moves], dtype=np.float64),
            np.array([m.start.velocity_ned_m_s for m in moves], dtype=np.float64),
            np.array([m.end.velocity_ned_m_s for m in moves], dtype=np.float64),
            np.ascontiguousarray(times_s, dtype=np.float64),
            out[0],
            out[1],
            out[2],
            out[3],
        )
        yaw = held_yaw(np.array([m.end.yaw_rad for m in moves], dtype=np.float64), steps)
        return ReferenceBatch(out[0], out[1], out[2], out[3], yaw, np.zeros((k, steps)))

    def sample(self, t: float) -> ReferencePoint:
        """The reference at one instant (as ``preview`` would give it, without the window)."""
        since = t - self.t0_s
        tau = min(max(since, 0.0), self.duration_s)
        d1, d2, d3 = self._derivatives
        powers = tau**_POWERS
        position = powers @ self.coefficients
        velocity = self.start.velocity_ned_m_s.copy() if since < 0.0 else powers[:5] @ d1
        if since > self.duration_s:  # carrying on at the end velocity
            position += (since - self.duration_s) * self.end.velocity_ned_m_s
            return ReferencePoint(position, velocity, np.zeros(3), np.zeros(3), self.end.yaw_rad, 0.0)
        return ReferencePoint(position, velocity, powers[:4] @ d2, powers[:3] @ d3, self.end.yaw_rad, 0.0)


@dataclass(frozen=True, slots=True, eq=False)
class Circle:
    """A level circle of ``radius_m`` about ``center_ned_m`` at ``omega_rad_s``, starting at t0_s on +x."""

    t0_s: float
    center_ned_m: FloatArray
    radius_m: float = 0.5
    omega_rad_s: float = 0.5

    def preview(self, times_s: FloatArray) -> ReferenceWindow:
        """Position and derivatives at each time."""
        w, r = self.omega_rad_s, self.radius_m
        phase = w * (np.asarray(times_s, dtype=float) - self.t0_s)
        c, s = np.cos(phase), np.sin(phase)
        zero = np.zeros_like(phase)
        out = np.zeros((4, phase.size, 3))
        out[0, :, 0], out[0, :, 1] = r * c, r * s
        out[1, :, 0], out[1, :, 1] = -r * w * s, r * w * c
        out[2, :, 0], out[2, :, 1] = -r * w * w * c, -r * w * w * s
        out[3, :, 0], out[3, :, 1] = r * w**3 * s, -r * w**3 * c
        out[0] += self.center_ned_m
        return ReferenceWindow(out[0], out[1], out[2], out[3], zero, zero.copy())

    def sample(self, t: float) -> ReferencePoint:
        """The reference at one instant."""
        return self.preview(np.array([t])).point()


@dataclass(frozen=True, slots=True, eq=False)
class Segment:
    """One named phase of a mission, valid on [start_s, end_s)."""

    name: Phase
    start_s: float
    end_s: float
    reference: Reference


@dataclass(frozen=True, slots=True, eq=False)
class Mission:
    """Segments end to end; before the first it holds the first's start, after the last the last."""

    segments: tuple[Segment, ...]
    _ends: FloatArray = field(init=False, repr=False)
    """Each segment's end time, for finding the segment of many times in one search."""
    _end_list: list[float] = field(init=False, repr=False)
    """The same as floats, for one time (a bisection costs less than a numpy call)."""

    def __post_init__(self) -> None:
        if not self.segments:
            raise ValueError("a mission needs at least one segment")
        for a, b in zip(self.segments, self.segments[1:], strict=False):
            if not math.isclose(a.end_s, b.start_s, abs_tol=1e-9):
                raise ValueError(f"segment {b.name!r} starts at {b.start_s} s, not where {a.name!r} ends ({a.end_s} s)")
        object.__setattr__(self, "_end_list", [segment.end_s for segment in self.segments])
        object.__setattr__(self, "_ends", np.array(self._end_list))

    @property
    def end_s(self) -> float:
        """When the last segment ends."""
        return self.segments[-1].end_s

    def segment_at(self, t: float) -> Segment:
        """The segment active at ``t`` (the first before the start, the last after the end)."""
        return self.segments[self._index_at(t)]

    def covering(self, times_s: FloatArray) -> Reference:
        """The segment's reference when every one of ``times_s`` (ascending, as a preview's are)
        lies in that one segment (a fleet previews it with its kind), else the mission itself.
        Ascending, the first and the last time say it: two bisections, no array operation."""
        first = self._index_at(float(times_s[0]))
        return self.segments[first].reference if self._index_at(float(times_s[-1])) == first else self

    def pieces(self, times_s: FloatArray) -> list[tuple[Reference, BoolArray]]:
        """Each segment ``times_s`` touch, as its reference and the instants it owns (a mask),
        in time order: what ``preview`` joins, for a fleet to batch with their kinds."""
        times = np.asarray(times_s, dtype=float)
        owner = np.minimum(np.searchsorted(self._ends, times, side="right"), len(self.segments) - 1)
        return [(self.segments[int(k)].reference, owner == k) for k in np.unique(owner)]

    def preview(self, times_s: FloatArray) -> ReferenceWindow:
        """Each time from its own segment, so the preview crosses phase changes."""
        times = np.asarray(times_s, dtype=float)
        owner = np.minimum(np.searchsorted(self._ends, times, side="right"), len(self.segments) - 1)
        if (owner == owner[0]).all():  # the whole window in one segment (most ticks)
            return self.segments[int(owner[0])].reference.preview(times)
        fields = (
            "position_ned_m",
            "velocity_ned_m_s",
            "acceleration_ned_m_s2",
            "jerk_ned_m_s3",
            "yaw_rad",
            "yaw_rate_rad_s",
        )
        out: dict[str, FloatArray] = {}
        for k in np.unique(owner):
            part = self.segments[int(k)].reference.preview(times)
            mask = owner == k
            for name in fields:
                values = getattr(part, name)
                if name not in out:
                    out[name] = np.array(values, dtype=float)
                out[name][mask] = values[mask]
        return ReferenceWindow(*(out[name] for name in fields))

    def _index_at(self, t: float) -> int:
        return min(bisect.bisect_right(self._end_list, t), len(self.segments) - 1)

    def sample(self, t: float) -> ReferencePoint:
        """The reference at one instant."""
        return self.segment_at(t).reference.sample(t)


def goto_mission(
    t0_s: float, start_ned_m: FloatArray, target_ned_m: FloatArray, speed_m_s: float, yaw_rad: float
) -> Mission:
    """A minimum-jerk move to ``target_ned_m`` whose average speed is ``speed_m_s``, then a hold there."""
    if not speed_m_s > 0:
        raise ValueError(f"speed_m_s must be positive, got {speed_m_s}")
    distance = float(np.linalg.norm(np.asarray(target_ned_m) - np.asarray(start_ned_m)))
    duration = max(1.0, distance / speed_m_s)
    move = Quintic.rest_to_rest(
        t0_s, duration, np.asarray(start_ned_m, float), np.asarray(target_ned_m, float), yaw_rad
    )
    end = t0_s + duration
    return Mission(
        (
            Segment(Phase.GOTO, t0_s, end, move),
            Segment(Phase.HOLD, end, end + 1e9, Hold(np.asarray(target_ned_m, float), yaw_rad)),
        )
    )


def trajectory_mission(
    t0_s: float, start_ned_m: FloatArray, name: str, laps: int, speed: float, yaw_rad: float
) -> Mission:
    """Fly ``name`` ('figure8' or 'circle') centred on the start point: a quintic lead-in onto it at
    its own velocity and acceleration, ``laps`` laps, a lead-out to rest at the centre, a hold."""
    center = np.asarray(start_ned_m, dtype=float)
    lead = 4.0
    reference: FigureEight | Circle
    if name == Phase.FIGURE8:
        reference = FigureEight(t0_s=t0_s + lead, center_ned_m=center, speed=speed, yaw_rad=yaw_rad)
        period = reference.period_s
    elif name == Phase.CIRCLE:
        omega = 0.5 * speed
        reference = Circle(t0_s + lead, center, 0.5, omega)
        period = 2 * math.pi / omega
    else:
        raise ValueError(f"unknown trajectory {name!r}; known: figure8, circle")
    if not 1 <= laps <= 20:
        raise ValueError(f"laps must be 1..20, got {laps}")
    t1 = t0_s + lead
    t2 = t1 + laps * period
    return Mission(
        (
            Segment(
                Phase.LEAD_IN,
                t0_s,
                t1,
                Quintic(t0_s, lead, ReferencePoint(center, yaw_rad=yaw_rad), reference.sample(t1)),
            ),
            Segment(Phase(name), t1, t2, reference),
            Segment(
                Phase.LEAD_OUT,
                t2,
                t2 + lead,
                Quintic(t2, lead, reference.sample(t2), ReferencePoint(center, yaw_rad=yaw_rad)),
            ),
            Segment(Phase.HOLD, t2 + lead, t2 + lead + 1e9, Hold(center, yaw_rad)),
        )
    )


def paper_mission(
    t0_s: float,
    start_ned_m: FloatArray,
    altitude_m: float = 0.4,
    laps: int = 2,
    yaw_rad: float = 0.0,
    step_test: bool = True,
) -> Mission:
    """The paper's sequence from a vehicle on the ground: take-off, hover, step, figure-8 (twice), hover, land.
    Without ``step_test`` the 0.3 m step and its hold are left out (5 s less; the lead-in starts
    from the hover): for runs that are about the figure-8, such as the fault matrix.

    The figure-8 is the printed one (0.6 m, pi/10 rad/s) centred above the start; quintic lead-in
    and lead-out segments join it at its own velocity and acceleration, so no phase has a jump.
    """
    ground = np.asarray(start_ned_m, dtype=float)
    hover = ground + np.array([0.0, 0.0, -altitude_m])
    step = hover + np.array([0.3, 0.0, 0.0])
    figure = FigureEight(center_ned_m=hover)
    segments: list[Segment] = []
    t = t0_s

    def add(name: Phase, duration: float, reference: Reference) -> None:
        nonlocal t
        segments.append(Segment(name, t, t + duration, reference))
        t += duration

    add(Phase.TAKEOFF, 4.0, Quintic.rest_to_rest(t, 4.0, ground, hover, yaw_rad))
    add(Phase.HOVER, 3.0, Hold(hover, yaw_rad))
    if step_test:
        add(Phase.STEP, 3.0, Quintic.rest_to_rest(t, 3.0, hover, step, yaw_rad))
        add(Phase.HOLD_STEP, 2.0, Hold(step, yaw_rad))
    lead_in_from = step if step_test else hover
    lead_in_end = t + 4.0
    eight = FigureEight(t0_s=lead_in_end, center_ned_m=hover, yaw_rad=yaw_rad)
    entry = eight.sample(lead_in_end)
    add(Phase.LEAD_IN, 4.0, Quintic(t, 4.0, ReferencePoint(lead_in_from, yaw_rad=yaw_rad), entry))
    add(Phase.FIGURE8, laps * figure.period_s, eight)
    exit_point = eight.sample(t)
    add(Phase.LEAD_OUT, 4.0, Quintic(t, 4.0, exit_point, ReferencePoint(hover, yaw_rad=yaw_rad)))
    add(Phase.HOVER_END, 3.0, Hold(hover, yaw_rad))
    above_ground = ground + np.array([0.0, 0.0, -0.03])
    add(Phase.LAND, 5.0, Quintic.rest_to_rest(t, 5.0, hover, above_ground, yaw_rad))
    # Touchdown asks for 30 cm below the ground: thrust winds down, PX4 sees the landing and disarms.
    add(Phase.TOUCHDOWN, 3.0, Quintic.rest_to_rest(t, 3.0, above_ground, ground + np.array([0.0, 0.0, 0.3]), yaw_rad))
    return Mission(tuple(segments))
