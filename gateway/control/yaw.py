"""The yaw loop: Ω_z, the one degree of freedom Σ leaves free, from a PI loop on the yaw angle.

The PI acts on the wrapped yaw error, so a reference of +179° seen from -179° turns 2°, not 358°.
Its output is a yaw-angle rate, converted to the body rate Ω_z through the ZYX kinematics
psi' = (sin(phi) Ω_y + cos(phi) Ω_z) / cos(theta), so tilting does not disturb the yaw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gateway.control.frames import wrap_angle


@dataclass(slots=True)
class YawLoop:
    """PI on the yaw angle with a clamped integral (anti-windup)."""

    kp_per_s: float
    ki_per_s2: float
    integral_limit_rad_s: float
    integral_rad_s: float = 0.0

    def reset(self) -> None:
        """Forget the integral (at engagement)."""
        self.integral_rad_s = 0.0

    def yaw_rate(self, yaw_rad: float, yaw_ref_rad: float, yaw_rate_ref_rad_s: float, dt_s: float) -> float:
        """Desired yaw-angle rate psi' (rad/s): feedforward + P + I on the wrapped error."""
        error = wrap_angle(yaw_ref_rad - yaw_rad)
        limit = self.integral_limit_rad_s
        self.integral_rad_s = max(-limit, min(limit, self.integral_rad_s + self.ki_per_s2 * error * dt_s))
        return yaw_rate_ref_rad_s + self.kp_per_s * error + self.integral_rad_s


def body_yaw_rate(yaw_rate_rad_s: float, roll_rad: float, pitch_rad: float, rate_y_rad_s: float) -> float:
    """Ω_z that produces the yaw-angle rate psi' given roll, pitch and Ω_y (ZYX kinematics)."""
    cos_roll = math.cos(roll_rad)
    if abs(cos_roll) < 0.2:
        return yaw_rate_rad_s
    return (yaw_rate_rad_s * math.cos(pitch_rad) - math.sin(roll_rad) * rate_y_rad_s) / cos_roll
