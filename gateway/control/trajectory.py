"""References with analytic derivatives up to jerk, sampled at absolute times.

The MPC previews the reference over its whole horizon, so a reference answers ``preview(times)``
with every derivative at once, and ``sample(t)`` for one instant. A fleet previews every vehicle's
reference at once (``preview_many``): references of one kind that offer ``preview_rows`` (a
classmethod over many of them, each at its own row of times) are evaluated together, and a
reference made of pieces (a mission) may name the one piece that covers a window (``covering``).
A single ``ReferencePoint`` is a reference that never changes. The full trajectory
library (min-jerk goto, circle, missions) belongs to the gateway; the paper's figure-8 lives here
because the control core's own tests fly it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from gateway.control import law_kernel
from mhg_geometry.rotations import FloatArray


@dataclass(frozen=True, slots=True, eq=False)
class ReferenceWindow:
    """A reference at K instants: NED position/velocity/acceleration/jerk (K, 3), yaw and yaw rate (K,)."""

    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    acceleration_ned_m_s2: FloatArray
    jerk_ned_m_s3: FloatArray
    yaw_rad: FloatArray
    yaw_rate_rad_s: FloatArray

    def point(self, i: int = 0) -> ReferencePoint:
        """Instant ``i`` of the window as a ReferencePoint."""
        return ReferencePoint(
            self.position_ned_m[i],
            self.velocity_ned_m_s[i],
            self.acceleration_ned_m_s2[i],
            self.jerk_ned_m_s3[i],
            float(self.yaw_rad[i]),
            float(self.yaw_rate_rad_s[i]),
        )


@dataclass(frozen=True, slots=True, eq=False)
class ReferencePoint:
    """Desired flat outputs at one instant: NED position and its derivatives, yaw and yaw rate."""

    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray = field(default_factory=lambda: np.zeros(3))
    acceleration_ned_m_s2: FloatArray = field(default_factory=lambda: np.zeros(3))
    jerk_ned_m_s3: FloatArray = field(default_factory=lambda: np.zeros(3))
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0

    def sample(self, t: float) -> ReferencePoint:
        """A fixed point is its own sample at every time."""
        return self

    def preview(self, times_s: FloatArray) -> ReferenceWindow:
        """The same point at every requested time."""
        k = len(times_s)
        out = np.empty((4, k, 3))
        out[0], out[1], out[2], out[3] = (
            self.position_ned_m,
            self.velocity_ned_m_s,
            self.acceleration_ned_m_s2,
            self.jerk_ned_m_s3,
        )
        return ReferenceWindow(
            out[0], out[1], out[2], out[3], np.full(k, self.yaw_rad), np.full(k, self.yaw_rate_rad_s)
        )


@dataclass(frozen=True, slots=True, eq=False)
class ReferenceBatch:
    """B references at N instants each: NED position/velocity/acceleration/jerk (B, N, 3), yaw and
    yaw rate (B, N)."""

    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    acceleration_ned_m_s2: FloatArray
    jerk_ned_m_s3: FloatArray
    yaw_rad: FloatArray
    yaw_rate_rad_s: FloatArray

    @staticmethod
    def empty(count: int, steps: int) -> ReferenceBatch:
        """Uninitialised arrays to fill row by row."""
        return ReferenceBatch(
            np.empty((count, steps, 3)),
            np.empty((count, steps, 3)),
            np.empty((count, steps, 3)),
            np.empty((count, steps, 3)),
            np.empty((count, steps)),
            np.empty((count, steps)),
        )

    def fill(self, rows: Any, part: ReferenceBatch | ReferenceWindow) -> None:
        """Write ``part`` (a batch of len(rows), or one window) into ``rows``."""
        self.position_ned_m[rows] = part.position_ned_m
        self.velocity_ned_m_s[rows] = part.velocity_ned_m_s
        self.acceleration_ned_m_s2[rows] = part.acceleration_ned_m_s2
        self.jerk_ned_m_s3[rows] = part.jerk_ned_m_s3
        self.yaw_rad[rows] = part.yaw_rad
        self.yaw_rate_rad_s[rows] = part.yaw_rate_rad_s

    def fill_instants(self, row: int, instants: Any, part: ReferenceBatch, part_row: int) -> None:
        """Write row ``part_row`` of ``part`` at ``instants`` (a mask or indices over N) into ``row``."""
        self.position_ned_m[row, instants] = part.position_ned_m[part_row, instants]
        self.velocity_ned_m_s[row, instants] = part.velocity_ned_m_s[part_row, instants]
        self.acceleration_ned_m_s2[row, instants] = part.acceleration_ned_m_s2[part_row, instants]
        self.jerk_ned_m_s3[row, instants] = part.jerk_ned_m_s3[part_row, instants]
        self.yaw_rad[row, instants] = part.yaw_rad[part_row, instants]
        self.yaw_rate_rad_s[row, instants] = part.yaw_rate_rad_s[part_row, instants]


def held_yaw(yaw: FloatArray, steps: int) -> FloatArray:
    """(k, steps): yaw ``i`` (k,) at each of a window's instants (np.repeat costs three times this,
    and a tick previews a window per reference kind)."""
    out = np.empty((len(yaw), steps))
    out[:] = yaw[:, None]
    return out


def constant_rows(
    position: FloatArray, velocity: FloatArray, acceleration: FloatArray, jerk: FloatArray, yaw: FloatArray, steps: int
) -> ReferenceBatch:
    """Fixed points (k, 3) / yaws (k,) held over ``steps`` instants, zero yaw rate."""
    k = len(position)
    out = np.empty((4, k, steps, 3))
    out[0], out[1], out[2], out[3] = (
        position[:, None, :],
        velocity[:, None, :],
        acceleration[:, None, :],
        jerk[:, None, :],
    )
    return ReferenceBatch(out[0], out[1], out[2], out[3], held_yaw(yaw, steps), np.zeros((k, steps)))


def preview_many(references: Sequence[Reference], times_s: FloatArray) -> ReferenceBatch:
    """Reference ``i`` at the times ``times_s[i]`` (B, N), for every i: equal to each reference's
    own ``preview``, with the references of one kind that offer ``preview_rows`` done together. A
    reference made of pieces (a mission) gives the piece that covers the window (``covering``),
    or, for a window across pieces, each piece with the instants it owns (``pieces``): those are
    batched with their kinds too, and each fills its own instants."""
    count, steps = times_s.shape
    kinds: dict[type, list[tuple[int, Any, Any]]] = {}  # kind -> (row, leaf, its instants or None: all)
    alone: list[tuple[int, Any, Any]] = []
    split = False
    for i, reference in enumerate(references):
        covering = getattr(reference, "covering", None)
        leaf = covering(times_s[i]) if covering is not None else reference
        parts = [(leaf, None)]
        if leaf is reference and hasattr(reference, "pieces"):  # across its pieces
            parts, split = reference.pieces(times_s[i]), True
        for part, instants in parts:
            if hasattr(type(part), "preview_rows"):
                kinds.setdefault(type(part), []).append((i, part, instants))
            else:
                alone.append((i, part, instants))
    if not alone and not split and len(kinds) == 1:  # one kind for every row, in order: its batch is the answer
        ((kind, entries),) = kinds.items()
        batch: ReferenceBatch = kind.preview_rows([leaf for _, leaf, _ in entries], times_s)  # type: ignore[attr-defined]
        return batch
    out = ReferenceBatch.empty(count, steps)
    for i, leaf, instants in alone:
        window = leaf.preview(times_s[i])
        if instants is None:
            out.fill(i, window)
        else:
            out.fill_instants(i, instants, _as_batch(window), 0)
    for kind, entries in kinds.items():
        rows = np.array([i for i, _, _ in entries])
        batch = kind.preview_rows([leaf for _, leaf, _ in entries], times_s[rows])  # type: ignore[attr-defined]
        if all(instants is None for _, _, instants in entries):
            out.fill(rows, batch)
            continue
        for j, (i, _, instants) in enumerate(entries):
            out.fill_instants(i, slice(None) if instants is None else instants, batch, j)
    return out


def _as_batch(window: ReferenceWindow) -> ReferenceBatch:
    """One window as a batch of one row."""
    return ReferenceBatch(
        window.position_ned_m[None],
        window.velocity_ned_m_s[None],
        window.acceleration_ned_m_s2[None],
        window.jerk_ned_m_s3[None],
        window.yaw_rad[None],
        window.yaw_rate_rad_s[None],
    )


class Reference(Protocol):
    """Anything the controller can preview; times are absolute seconds on the caller's clock."""

    def sample(self, t: float) -> ReferencePoint:
        """The reference at one instant."""
        ...

    def preview(self, times_s: FloatArray) -> ReferenceWindow:
        """The reference at each of ``times_s`` (K,)."""
        ...


@dataclass(frozen=True, slots=True, eq=False)
class FigureEight:
    """The paper's Section 5 figure-8, started at t0_s: x = A cos(wt), y = A sin(2wt), z = z0.

    Printed values: A = 0.6 m, w = pi/10 rad/s, z = -0.4 m (NED, so 0.4 m up). ``speed`` scales
    w, so 4.0 flies the same shape four times faster.
    """

    t0_s: float = 0.0
    amplitude_m: float = 0.6
    omega_rad_s: float = math.pi / 10.0
    center_ned_m: FloatArray = field(default_factory=lambda: np.array([0.0, 0.0, -0.4]))
    speed: float = 1.0
    yaw_rad: float = 0.0

    @property
    def period_s(self) -> float:
        """Time for one full figure-8."""
        return 2.0 * math.pi / (self.omega_rad_s * self.speed)

    def preview(self, times_s: FloatArray) -> ReferenceWindow:
        """Position, velocity, acceleration and jerk of the figure-8 at each absolute time."""
        w = self.omega_rad_s * self.speed
        a = self.amplitude_m
        tau = np.asarray(times_s, dtype=np.float64) - self.t0_s
        c1, s1 = np.cos(w * tau), np.sin(w * tau)
        c2, s2 = np.cos(2 * w * tau), np.sin(2 * w * tau)
        # One (4, K, 3) block: position, velocity, acceleration, jerk; z derivatives stay 0.
        out = np.zeros((4, tau.size, 3))
        out[0, :, 0], out[0, :, 1] = a * c1, a * s2
        out[1, :, 0], out[1, :, 1] = -a * w * s1, 2 * a * w * c2
        out[2, :, 0], out[2, :, 1] = -a * w * w * c1, -4 * a * w * w * s2
        out[3, :, 0], out[3, :, 1] = a * w**3 * s1, -8 * a * w**3 * c2
        out[0] += self.center_ned_m
        return ReferenceWindow(out[0], out[1], out[2], out[3], np.full(tau.size, self.yaw_rad), np.zeros(tau.size))

    @classmethod
    def preview_rows(cls, eights: Sequence[FigureEight], times_s: FloatArray) -> ReferenceBatch:
        """Many figure-8s, each at its own row of ``times_s`` (k, N): ``preview``'s formulas with
        each one's parameters as a column, compiled (gateway.control.law_kernel.figure_eight_rows)."""
        k, steps = times_s.shape
        out = np.empty((4, k, steps, 3))
        law_kernel.figure_eight_rows(
            np.array([e.omega_rad_s * e.speed for e in eights]),
            np.array([e.amplitude_m for e in eights], dtype=np.float64),
            np.array([e.t0_s for e in eights], dtype=np.float64),
            np.array([e.center_ned_m for e in eights], dtype=np.float64),
            np.ascontiguousarray(times_s, dtype=np.float64),
            out[0],
            out[1],
            out[2],
            out[3],
        )
        yaw = held_yaw(np.array([e.yaw_rad for e in eights], dtype=np.float64), steps)
        return ReferenceBatch(out[0], out[1], out[2], out[3], yaw, np.zeros((k, steps)))

    def sample(self, t: float) -> ReferencePoint:
        """The figure-8 at one instant (``preview``'s formulas on floats: one instant is logged
        every tick, and numpy's per-call overhead would be most of its cost)."""
        w = self.omega_rad_s * self.speed
        a = self.amplitude_m
        tau = t - self.t0_s
        c1, s1 = math.cos(w * tau), math.sin(w * tau)
        c2, s2 = math.cos(2 * w * tau), math.sin(2 * w * tau)
        cx, cy, cz = self.center_ned_m.tolist()
        return ReferencePoint(
            np.array([a * c1 + cx, a * s2 + cy, cz]),
            np.array([-a * w * s1, 2 * a * w * c2, 0.0]),
            np.array([-a * w * w * c1, -4 * a * w * w * s2, 0.0]),
            np.array([a * w**3 * s1, -8 * a * w**3 * c2, 0.0]),
            self.yaw_rad,
            0.0,
        )
