"""The yaw loop: Ω_z, the one degree of freedom Σ leaves free, from a PI loop on the yaw angle.

The PI acts on the wrapped yaw error, so a reference of +179° seen from -179° turns 2°, not 358°.
Its output is a yaw-angle rate, converted to the body rate Ω_z through the ZYX kinematics
psi' = (sin(phi) Ω_y + cos(phi) Ω_z) / cos(theta), so tilting does not disturb the yaw; the
MPC's compiled tick (gateway/control/law_kernel.py) does that conversion, the yaw rate used as is
below MIN_COS_ROLL. The loop works on arrays of vehicles.
"""

from __future__ import annotations

import numpy as np

from mhg_geometry.rotations import BoolArray, FloatArray, IntArray, wrap_angle

MIN_COS_ROLL = 0.2
"""Below this |cos(roll)| the kinematic conversion is ill-conditioned; the yaw rate is used as is."""


class YawLoop:
    """PI on the yaw angle of B vehicles with a clamped integral (anti-windup)."""

    def __init__(self, kp_per_s: float, ki_per_s2: float, integral_limit_rad_s: float, count: int) -> None:
        self.kp_per_s = kp_per_s
        self.ki_per_s2 = ki_per_s2
        self.integral_limit_rad_s = integral_limit_rad_s
        self.integral_rad_s = np.zeros(count)

    def reset(self, mask: BoolArray | None = None) -> None:
        """Forget the integral (at engagement), for all vehicles or those in ``mask``."""
        if mask is None:
            self.integral_rad_s[:] = 0.0
        else:
            self.integral_rad_s[mask] = 0.0

    def yaw_rate(
        self,
        yaw_rad: FloatArray,
        yaw_ref_rad: FloatArray,
        yaw_rate_ref_rad_s: FloatArray,
        dt_s: FloatArray,
        rows: IntArray | None = None,
    ) -> FloatArray:
        """Desired yaw-angle rates psi' (rad/s): feedforward + P + I on the wrapped error, for every
        vehicle or for those in ``rows`` (the inputs in that order)."""
        error = wrap_angle(yaw_ref_rad - yaw_rad)
        limit = self.integral_limit_rad_s
        picked = rows if rows is not None else slice(None)
        integral = np.clip(self.integral_rad_s[picked] + self.ki_per_s2 * error * dt_s, -limit, limit)
        self.integral_rad_s[picked] = integral
        rate: FloatArray = yaw_rate_ref_rad_s + self.kp_per_s * error + integral
        return rate
