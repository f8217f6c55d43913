"""References with analytic derivatives up to jerk, sampled at absolute times.

The MPC previews the reference over its whole horizon, so a reference is anything with
``sample(t)``; a single ``ReferencePoint`` is a reference that never changes. The full trajectory
library (min-jerk goto, circle, missions) belongs to the gateway; the paper's figure-8 lives here
because the control core's own tests fly it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from gateway.control.frames import FloatArray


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


class Reference(Protocol):
    """Anything the controller can preview: a reference point at any absolute time t (s)."""

    def sample(self, t: float) -> ReferencePoint: ...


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

    def sample(self, t: float) -> ReferencePoint:
        """Position, velocity, acceleration and jerk of the figure-8 at absolute time t."""
        w = self.omega_rad_s * self.speed
        a = self.amplitude_m
        tau = t - self.t0_s
        c1, s1 = math.cos(w * tau), math.sin(w * tau)
        c2, s2 = math.cos(2 * w * tau), math.sin(2 * w * tau)
        return ReferencePoint(
            position_ned_m=self.center_ned_m + np.array([a * c1, a * s2, 0.0]),
            velocity_ned_m_s=np.array([-a * w * s1, 2 * a * w * c2, 0.0]),
            acceleration_ned_m_s2=np.array([-a * w * w * c1, -4 * a * w * w * s2, 0.0]),
            jerk_ned_m_s3=np.array([a * w**3 * s1, -8 * a * w**3 * c2, 0.0]),
            yaw_rad=self.yaw_rad,
        )
