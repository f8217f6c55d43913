"""What an autopilot personality sees of its vehicle and what it asks the onboard controllers to fly.

The simulator hands every endpoint a ``VehicleView`` after each physics step and flies the
``Demand`` the endpoint returns; both are frozen so one instance can be shared without copying.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from vehicle_sim.model import FloatArray


@dataclass(frozen=True, slots=True, eq=False)
class VehicleView:
    """What the autopilot's estimator knows (the simulator passes the truth)."""

    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    q_wxyz: FloatArray
    rates_frd_rad_s: FloatArray
    accel_frd_m_s2: FloatArray
    landed: bool

    @classmethod
    def at_rest(cls, gravity_m_s2: float) -> VehicleView:
        """Level on the ground at the origin: what the IMU reads before the first physics step."""
        return cls(
            np.zeros(3), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), np.array([0, 0, -gravity_m_s2]), True
        )


class DemandKind(StrEnum):
    """What sort of thing the onboard controllers must fly."""

    OFF = "off"
    """Motors stopped."""
    RATES = "rates"
    """Body rates + normalised thrust, from setpoint number ``setpoint_seq``."""
    ATTITUDE = "attitude"
    """q + thrust + yaw rate."""
    POSITION = "position"
    """Hold target_ned_m at yaw_rad."""
    DESCEND = "descend"
    """Level, down at descent_m_s, holding target_ned_m's x-y unless it is None."""


@dataclass(frozen=True, slots=True, eq=False)
class Demand:
    """What the onboard controllers must fly now (see DemandKind for what each field means)."""

    kind: DemandKind
    rates_frd_rad_s: FloatArray = field(default_factory=lambda: np.zeros(3))
    thrust_norm: float = 0.0
    q_wxyz: FloatArray = field(default_factory=lambda: np.array([1.0, 0, 0, 0]))
    target_ned_m: FloatArray | None = None
    yaw_rad: float = 0.0
    descent_m_s: float = 0.0
    setpoint_seq: int = 0
    climb_m_s: float | None = None
    """When set (RATES or ATTITUDE), the thrust comes from a vertical-speed loop to this climb rate
    (m/s, up) instead of ``thrust_norm``: ArduCopter's GUIDED with thrust as a climb rate."""


OFF = Demand(DemandKind.OFF)
"""Motors stopped (one shared instance: a demand is never changed)."""


def return_to_home(
    phase: str, position_ned_m: FloatArray, home_ned_m: FloatArray, return_alt_m: float, yaw_rad: float, land_m_s: float
) -> tuple[str, Demand]:
    """A return to home as PX4's RTL and ArduCopter's RTL fly it: climb to ``return_alt_m`` above
    home (or stay higher), fly there, land on it. Returns the phase it is in now ("climb",
    "return" or "land") and what to fly."""
    p, home = position_ned_m, home_ned_m
    altitude = home[2] - max(return_alt_m, home[2] - p[2])
    if phase == "climb" and p[2] <= altitude + 0.5:
        phase = "return"
    if phase == "return" and np.linalg.norm(p[:2] - home[:2]) < 0.5:
        phase = "land"
    if phase == "climb":
        return phase, Demand(DemandKind.POSITION, target_ned_m=np.array([p[0], p[1], altitude]), yaw_rad=yaw_rad)
    if phase == "return":
        return phase, Demand(DemandKind.POSITION, target_ned_m=np.array([home[0], home[1], altitude]), yaw_rad=yaw_rad)
    return phase, Demand(DemandKind.DESCEND, target_ned_m=home, yaw_rad=yaw_rad, descent_m_s=land_m_s)
