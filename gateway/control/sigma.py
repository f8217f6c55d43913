"""Σ: the force state F of eq. 17 and the inverse map from the MPC input u to (W, Ω_x, Ω_y).

Derived from eq. 2 and 4 in docs/derivation.md, with the paper's sign slips corrected:
  * eq. 6 is T̄ = T (1 - c̄ V_z), not T (1 + c̄ V_z);
  * eq. 26-28 collapse a vector equation to a scalar η by assuming v ∥ R e3. The exact
    equation has the matrix M = (1 - c̄ V_z) I - c̄ R e3 v^T in its place.
In body axes the 3x3 system for (W, Ω_x, Ω_y) has the closed form used below. Σ is singular when
T = 0 (no thrust to steer) or s = 1 - c̄ V_z <= 0 (drag cancels the thrust's effect); those
states return ``SigmaSingular`` instead of a number, so no NaN ever leaves this module.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gateway.control.frames import FloatArray, rotation_exp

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


def force_state(
    r_body_to_ned: FloatArray, velocity_ned_m_s: FloatArray, thrust_n: float, params: SigmaParams
) -> FloatArray:
    """F = m g e3 - T̄ R e3 - (T c̄ - m g c̄) v with T̄ = T (1 - c̄ V_z) (eq. 17, corrected eq. 6)."""
    c = params.drag_cbar_s_per_m
    mg = params.mass_kg * params.gravity_m_s2
    thrust_axis = r_body_to_ned[:, 2]
    vz_body = float(thrust_axis @ velocity_ned_m_s)
    t_bar = thrust_n * (1.0 - c * vz_body)
    return mg * E3 - t_bar * thrust_axis - (thrust_n - mg) * c * velocity_ned_m_s


def solve_sigma(
    r_body_to_ned: FloatArray,
    velocity_ned_m_s: FloatArray,
    thrust_n: float,
    force_n: FloatArray,
    u_n_s: FloatArray,
    params: SigmaParams,
) -> SigmaSolution | SigmaSingular:
    """Solve -W γ - T M R Ω_x e3 = -beta F + u - λ for (W, Ω_x, Ω_y); see docs/derivation.md."""
    c = params.drag_cbar_s_per_m
    v_body = r_body_to_ned.T @ velocity_ned_m_s
    s = 1.0 - c * float(v_body[2])
    if thrust_n < MIN_THRUST_N:
        return SigmaSingular(f"thrust {thrust_n:.3g} N is below {MIN_THRUST_N:g} N", thrust_n, s)
    if s < MIN_DRAG_FACTOR:
        return SigmaSingular(
            f"1 - c̄ V_z = {s:.3g} is below {MIN_DRAG_FACTOR:g} (body-z speed {v_body[2]:.3g} m/s)",
            thrust_n,
            s,
        )
    mg = params.mass_kg * params.gravity_m_s2
    accel_body = r_body_to_ned.T @ ((force_n - mg * c * velocity_ned_m_s) / params.mass_kg)
    # λ in body axes: T c̄ (e3·R^T v') e3 - (T - m g) c̄ R^T v'.
    lam_body = -(thrust_n - mg) * c * accel_body
    lam_body[2] += thrust_n * c * float(accel_body[2])
    rhs = r_body_to_ned.T @ (-params.beta_per_s * force_n + u_n_s) - lam_body
    vx, vy = float(v_body[0]), float(v_body[1])
    w = -(s * rhs[2] + c * (vx * rhs[0] + vy * rhs[1])) / (s + c * c * (vx * vx + vy * vy))
    denom = thrust_n * s
    return SigmaSolution(
        thrust_rate_n_s=float(w),
        rate_x_rad_s=float((rhs[1] + w * c * vy) / denom),
        rate_y_rad_s=float(-(rhs[0] + w * c * vx) / denom),
    )


def rate_derivative_along_prediction(
    r_body_to_ned: FloatArray,
    velocity_ned_m_s: FloatArray,
    thrust_n: float,
    body_rates_frd_rad_s: FloatArray,
    thrust_rate_n_s: float,
    u_n_s: FloatArray,
    u_dot_n_s2: FloatArray,
    params: SigmaParams,
    step_s: float,
) -> FloatArray:
    """Ω̇_d (x, y; z = 0) for the rate loop's feedforward: an equivalent of eq. 30.

    Σ is evaluated a small ``step_s`` ahead of and behind the present along the predicted motion
    of eq. 15 (R' = R Ω_x, v' from eq. 18, T' = W) with the MPC input moving as u + u' t, and
    differenced centrally. If either side is singular there is no feedforward (zeros).
    """
    accel = (
        force_state(r_body_to_ned, velocity_ned_m_s, thrust_n, params)
        - params.mass_kg * params.gravity_m_s2 * params.drag_cbar_s_per_m * velocity_ned_m_s
    ) / params.mass_kg
    rates = []
    for h in (step_s, -step_s):
        r_h = r_body_to_ned @ rotation_exp(body_rates_frd_rad_s * h)
        v_h = velocity_ned_m_s + accel * h
        t_h = thrust_n + thrust_rate_n_s * h
        sol = solve_sigma(r_h, v_h, t_h, force_state(r_h, v_h, t_h, params), u_n_s + u_dot_n_s2 * h, params)
        if isinstance(sol, SigmaSingular):
            return np.zeros(3)
        rates.append(np.array([sol.rate_x_rad_s, sol.rate_y_rad_s]))
    return np.array([*((rates[0] - rates[1]) / (2.0 * step_s)), 0.0])
