"""What every control law takes and returns: estimates in, rate + thrust setpoints out.

Shared by the MPC (``FleetController``) and the PX4-style cascade (``FleetCascade``), so the
gateway, the tests and the benchmarks handle either the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gateway.control.constrained import QpOutcome
from gateway.control.sigma import SigmaBatch
from mhg_geometry.rotations import BoolArray, FloatArray, IntArray


@dataclass(frozen=True, slots=True, eq=False)
class Estimate:
    """One vehicle's state as the controller needs it (NED (3,), body->NED quaternion [w, x, y, z])."""

    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    q_wxyz_body_to_ned: FloatArray


@dataclass(frozen=True, slots=True, eq=False)
class FleetEstimate:
    """B vehicles' states: positions and velocities (B, 3) NED, quaternions (B, 4) body->NED."""

    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    q_wxyz_body_to_ned: FloatArray


@dataclass(frozen=True, slots=True, eq=False)
class Setpoint:
    """What the autopilot's rate loop receives, plus what produced it (for logs and tests).

    body_rates_frd_rad_s and body_rate_accel_frd_rad_s2 are (3,); u_n_s, u_dot_n_s2 and force_n
    are the MPC input, its forward derivative and the force state, NED (3,).
    """

    time_s: float
    body_rates_frd_rad_s: FloatArray
    body_rate_accel_frd_rad_s2: FloatArray
    thrust_n: float
    thrust_norm: float
    u_n_s: FloatArray
    u_dot_n_s2: FloatArray
    force_n: FloatArray
    saturated: bool
    qp: QpOutcome | None = None
    """Where the constrained MPC's moves came from (None for the other laws)."""


@dataclass(frozen=True, slots=True, eq=False)
class FleetSetpoints:
    """Setpoints of B vehicles, the fields of ``Setpoint`` stacked. For the MPC, rows where
    ``sigma.singular`` is set hold zeros and must not be sent (``sigma.singular_reason(i)`` says
    why); the cascade has no Σ and leaves ``sigma`` None. ``time_s`` is the tick's time, one for
    all rows or one per row. ``qp`` holds the constrained MPC's ``QpOutcome`` per row (None for
    the other laws)."""

    time_s: float | FloatArray
    body_rates_frd_rad_s: FloatArray
    body_rate_accel_frd_rad_s2: FloatArray
    thrust_n: FloatArray
    thrust_norm: FloatArray
    u_n_s: FloatArray
    u_dot_n_s2: FloatArray
    force_n: FloatArray
    saturated: BoolArray
    sigma: SigmaBatch | None
    qp: IntArray | None = None


def check_fleet_shapes(estimate: FleetEstimate, references: int, count: int) -> None:
    """What every fleet law refuses first: shapes that are not ``count`` vehicles."""
    position, velocity = estimate.position_ned_m, estimate.velocity_ned_m_s
    if position.shape != (count, 3) or velocity.shape != (count, 3) or references != count:
        raise ValueError(
            f"expected {count} vehicles, got positions {position.shape}, velocities {velocity.shape}, "
            f"{references} references"
        )


def check_fleet_inputs(estimate: FleetEstimate, references: int, count: int) -> None:
    """What every fleet law refuses: shapes that are not ``count`` vehicles, or a non-finite
    estimate (the MPC checks the same, compiled: gateway.control.law_kernel.check_inputs)."""
    check_fleet_shapes(estimate, references, count)
    position, velocity = estimate.position_ned_m, estimate.velocity_ned_m_s
    # A sum is finite only if every term is (NaN and inf propagate); only when it is not are the
    # elements looked at, so an overflowing sum of finite values is not refused.
    if not math.isfinite(float(position.sum()) + float(velocity.sum())) and not (
        np.isfinite(position).all() and np.isfinite(velocity).all()
    ):
        raise ValueError(f"estimate is not finite: position {position}, velocity {velocity}")


def selection(mask: BoolArray | None, count: int) -> BoolArray:
    """The vehicles a reset applies to: all of them, or those set in ``mask`` (B,)."""
    return np.ones(count, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
