"""What the controller is told about the vehicle: mass, lumped drag and the thrust curve.

These are the gateway's beliefs, not the truth: vehicle_sim keeps its own parameters, and a
robustness test makes the two disagree on purpose. The thrust curve maps collective thrust in
newtons to the normalised 0..1 command PX4 expects, the same way a PX4 airframe's thrust model
(THR_MDL_FAC) maps its actuator command to thrust: ``T / T_max = (1 - f) s + f s**2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

GRAVITY_M_S2 = 9.80665
"""Standard gravity; the NED z axis points down, so gravity is +g along e3."""


@dataclass(frozen=True, slots=True)
class ThrustCurve:
    """Collective thrust of the normalised command s in [0, 1]: T = T_max ((1 - f) s + f s^2).

    With per-rotor thrust C_T0 w + C_T w^2 (the paper's eq. 9) and rotor speed proportional to
    the command, f = C_T w_max^2 / (C_T0 w_max + C_T w_max^2).
    """

    max_thrust_n: float
    model_factor: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_thrust_n) and self.max_thrust_n > 0):
            raise ValueError(f"max_thrust_n must be a positive finite number, got {self.max_thrust_n}")
        if not 0.0 <= self.model_factor <= 1.0:
            raise ValueError(f"model_factor must lie in [0, 1], got {self.model_factor}")

    def thrust_n(self, thrust_norm: float) -> float:
        """Collective thrust in newtons for a normalised command (clipped to [0, 1])."""
        s = min(1.0, max(0.0, thrust_norm))
        f = self.model_factor
        return self.max_thrust_n * ((1.0 - f) * s + f * s * s)

    def normalise(self, thrust_n: float) -> float:
        """The normalised command in [0, 1] that produces ``thrust_n`` (clipped)."""
        return float(self.normalise_many(np.array([thrust_n]))[0])

    def normalise_many(self, thrust_n: FloatArray) -> FloatArray:
        """``normalise`` for an array of thrusts."""
        ratio = np.clip(np.asarray(thrust_n, dtype=np.float64) / self.max_thrust_n, 0.0, 1.0)
        f = self.model_factor
        if f < 1e-9:
            return ratio
        # Root of f s^2 + (1 - f) s - ratio = 0 in [0, 1], written to avoid cancellation.
        # The denominator vanishes only at ratio = 0 with f = 1, where the root is 0.
        denominator = np.maximum((1.0 - f) + np.sqrt((1.0 - f) ** 2 + 4.0 * f * ratio), 1e-300)
        root: FloatArray = 2.0 * ratio / denominator
        return root


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """The controller's model of one vehicle.

    drag_cbar_s_per_m is the paper's c̄ (eq. 4): lateral rotor drag T c̄ v per newton of thrust.
    """

    name: str
    mass_kg: float
    drag_cbar_s_per_m: float
    thrust_curve: ThrustCurve
    gravity_m_s2: float = GRAVITY_M_S2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass_kg) and self.mass_kg > 0):
            raise ValueError(f"vehicle {self.name!r}: mass_kg must be positive, got {self.mass_kg}")
        if not (math.isfinite(self.drag_cbar_s_per_m) and self.drag_cbar_s_per_m >= 0):
            raise ValueError(f"vehicle {self.name!r}: drag_cbar_s_per_m must be >= 0, got {self.drag_cbar_s_per_m}")
        if self.thrust_curve.max_thrust_n <= self.mass_kg * self.gravity_m_s2:
            raise ValueError(
                f"vehicle {self.name!r}: max thrust {self.thrust_curve.max_thrust_n:.3f} N cannot lift "
                f"its weight {self.mass_kg * self.gravity_m_s2:.3f} N"
            )

    @property
    def hover_thrust_n(self) -> float:
        """Collective thrust that balances gravity at rest."""
        return self.mass_kg * self.gravity_m_s2
