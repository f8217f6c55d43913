"""Σ: the force state F of eq. 17 and the inverse map from the MPC input u to (W, Ω_x, Ω_y).

Derived from eq. 2 and 4 in docs/derivation.md, with the paper's sign slips corrected:
  * eq. 6 is T̄ = T (1 - c̄ V_z), not T (1 + c̄ V_z);
  * eq. 26-28 collapse a vector equation to a scalar η by assuming v ∥ R e3. The exact
    equation has the matrix M = (1 - c̄ V_z) I - c̄ R e3 v^T in its place.
In body axes the 3x3 system for (W, Ω_x, Ω_y) has the closed form used below. Σ is singular when
T = 0 (no thrust to steer) or s = 1 - c̄ V_z <= 0 (drag cancels the thrust's effect); those
states are flagged instead of computed, so no NaN ever leaves this module.

The ``*_batch`` functions take a leading axis of vehicles; the others are one-vehicle views of
the same code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mhg_geometry.rotations import BoolArray, FloatArray

E3 = np.array([0.0, 0.0, 1.0])

MIN_THRUST_N = 1e-6
"""Below this collective thrust the attitude cannot steer the force: Σ is singular."""

MIN_DRAG_FACTOR = 1e-3
"""Below this value of s = 1 - c̄ V_z the effective thrust vanishes: Σ is singular."""


@dataclass(frozen=True, slots=True)
class SigmaParams:
    """The model constants Σ needs: mass, lumped drag c̄, the force filter beta, gravity."""

    mass_kg: float
    drag_cbar_s_per_m: float
    beta_per_s: float
    gravity_m_s2: float


@dataclass(frozen=True, slots=True)
class SigmaSolution:
    """Inputs of eq. 15 that realise F' = -beta F + u: thrust rate W (N/s) and body rates (rad/s, FRD)."""

    thrust_rate_n_s: float
    rate_x_rad_s: float
    rate_y_rad_s: float


@dataclass(frozen=True, slots=True)
class SigmaSingular:
    """The state lies on Σ's singular set; ``reason`` says which condition and by how much."""

    reason: str
    thrust_n: float
    drag_factor: float


@dataclass(frozen=True, slots=True, eq=False)
class SigmaBatch:
    """Σ for B vehicles: W (B,), (Ω_x, Ω_y) (B, 2), and which are singular (B,) with s (B,).

    Singular rows hold zeros, never NaN; ``singular_reason(i)`` explains row i.
    """

    thrust_rate_n_s: FloatArray
    rates_xy_rad_s: FloatArray
    singular: BoolArray
    thrust_n: FloatArray
    drag_factor: FloatArray

    def singular_reason(self, i: int) -> SigmaSingular:
        """Why row i is singular."""
        thrust, s = float(self.thrust_n[i]), float(self.drag_factor[i])
        if thrust < MIN_THRUST_N:
            return SigmaSingular(f"thrust {thrust:.3g} N is below {MIN_THRUST_N:g} N", thrust, s)
        return SigmaSingular(f"1 - c̄ V_z = {s:.3g} is below {MIN_DRAG_FACTOR:g}", thrust, s)


def force_state(
    r_body_to_ned: FloatArray, velocity_ned_m_s: FloatArray, thrust_n: FloatArray | float, params: SigmaParams
) -> FloatArray:
    """F = m g e3 - T̄ R e3 - (T c̄ - m g c̄) v with T̄ = T (1 - c̄ V_z) (eq. 17, corrected eq. 6).

    Shapes broadcast: R (..., 3, 3), v (..., 3), T (...) -> F (..., 3).
    """
    c = params.drag_cbar_s_per_m
    mg = params.mass_kg * params.gravity_m_s2
    thrust = np.asarray(thrust_n, dtype=np.float64)[..., None]
    thrust_axis = r_body_to_ned[..., :, 2]
    vz_body = np.sum(thrust_axis * velocity_ned_m_s, axis=-1, keepdims=True)
    t_bar = thrust * (1.0 - c * vz_body)
    force: FloatArray = mg * E3 - t_bar * thrust_axis - (thrust - mg) * c * velocity_ned_m_s
    return force


def solve_sigma_batch(
    r_body_to_ned: FloatArray,
    velocity_ned_m_s: FloatArray,
    thrust_n: FloatArray,
    force_n: FloatArray,
    u_n_s: FloatArray,
    params: SigmaParams,
) -> SigmaBatch:
    """Solve -W γ - T M R Ω_x e3 = -beta F + u - λ for (W, Ω_x, Ω_y), per vehicle; docs/derivation.md."""
    c = params.drag_cbar_s_per_m
    mg = params.mass_kg * params.gravity_m_s2
    r_t = np.swapaxes(r_body_to_ned, -1, -2)
    v_body = np.einsum("bij,bj->bi", r_t, velocity_ned_m_s)
    s = 1.0 - c * v_body[:, 2]
    singular = (thrust_n < MIN_THRUST_N) | (s < MIN_DRAG_FACTOR)
    thrust = np.where(singular, 1.0, thrust_n)
    s_safe = np.where(singular, 1.0, s)
    accel_body = np.einsum("bij,bj->bi", r_t, (force_n - mg * c * velocity_ned_m_s) / params.mass_kg)
    # λ in body axes: T c̄ (e3·R^T v') e3 - (T - m g) c̄ R^T v'.
    lam_body = -((thrust - mg) * c)[:, None] * accel_body
    lam_body[:, 2] += thrust * c * accel_body[:, 2]
    rhs = np.einsum("bij,bj->bi", r_t, -params.beta_per_s * force_n + u_n_s) - lam_body
    vx, vy = v_body[:, 0], v_body[:, 1]
    w = -(s_safe * rhs[:, 2] + c * (vx * rhs[:, 0] + vy * rhs[:, 1])) / (s_safe + c * c * (vx * vx + vy * vy))
    denom = thrust * s_safe
    rates = np.stack(((rhs[:, 1] + w * c * vy) / denom, -(rhs[:, 0] + w * c * vx) / denom), axis=-1)
    return SigmaBatch(
        thrust_rate_n_s=np.where(singular, 0.0, w),
        rates_xy_rad_s=np.where(singular[:, None], 0.0, rates),
        singular=singular,
        thrust_n=np.asarray(thrust_n, dtype=np.float64),
        drag_factor=s,
    )


def solve_sigma(
    r_body_to_ned: FloatArray,
    velocity_ned_m_s: FloatArray,
    thrust_n: float,
    force_n: FloatArray,
    u_n_s: FloatArray,
    params: SigmaParams,
) -> SigmaSolution | SigmaSingular:
    """Σ for one vehicle: R (3, 3), v, F, u (3,), T scalar."""
    batch = solve_sigma_batch(
        r_body_to_ned[None], velocity_ned_m_s[None], np.array([thrust_n]), force_n[None], u_n_s[None], params
    )
    if batch.singular[0]:
        return batch.singular_reason(0)
    return SigmaSolution(
        float(batch.thrust_rate_n_s[0]), float(batch.rates_xy_rad_s[0, 0]), float(batch.rates_xy_rad_s[0, 1])
    )
