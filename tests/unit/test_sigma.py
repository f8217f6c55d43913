"""Σ verified against the nonlinear model: F' = -beta F + u along eq. 15 with Σ's inputs."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.control.sigma import SigmaParams, SigmaSingular, SigmaSolution, force_state, solve_sigma
from mhg_geometry.rotations import rotation_from_euler
from tests.support.plant import Array
from tests.support.random_states import FlightState, random_states

G = 9.80665
E3 = np.array([0.0, 0.0, 1.0])


def _hat(w: Array) -> Array:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _accel(r: Array, v: Array, thrust: float, mass: float, cbar: float) -> Array:
    """Eq. 2a with the drag of eq. 4 (b̄ = 0), written from the paper, not from gateway code."""
    k_r = np.diag([cbar, cbar, 0.0])
    accel: Array = G * E3 + (-thrust * r @ E3 + r @ (-thrust * k_r @ r.T @ v)) / mass
    return accel


def _force(r: Array, v: Array, thrust: float, mass: float, cbar: float) -> Array:
    """F by its definition in eq. 18: m v' = F - m g c̄ v."""
    return mass * _accel(r, v, thrust, mass, cbar) + mass * G * cbar * v


def _simulate(s: FlightState, rates: Array, thrust_rate: float, h: float) -> tuple[Array, Array, float]:
    """One RK4 step of eq. 15 (R' = R Ω_x, m v' from eq. 2a, T' = W) over h (may be negative)."""

    def deriv(x: tuple[Array, Array, float]) -> tuple[Array, Array, float]:
        r, v, t = x
        return r @ _hat(rates), _accel(r, v, t, s.mass_kg, s.cbar), thrust_rate

    def add(x: tuple[Array, Array, float], k: tuple[Array, Array, float], a: float) -> tuple[Array, Array, float]:
        return x[0] + a * k[0], x[1] + a * k[1], x[2] + a * k[2]

    x0 = (s.r, s.v, s.thrust_n)
    k1 = deriv(x0)
    k2 = deriv(add(x0, k1, h / 2))
    k3 = deriv(add(x0, k2, h / 2))
    k4 = deriv(add(x0, k3, h))
    return (
        x0[0] + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
        x0[1] + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]),
        x0[2] + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2]),
    )


def test_force_state_matches_its_definition_in_eq_18() -> None:
    for s in random_states(200, seed=3, g=G):
        params = SigmaParams(s.mass_kg, s.cbar, s.beta, G)
        np.testing.assert_allclose(
            force_state(s.r, s.v, s.thrust_n, params), _force(s.r, s.v, s.thrust_n, s.mass_kg, s.cbar), atol=1e-9
        )


def test_sigma_realises_the_linear_force_dynamics_on_1000_random_states() -> None:
    h = 1e-4
    rng = np.random.default_rng(11)
    worst = 0.0
    for s in random_states(1200, seed=7, g=G):
        params = SigmaParams(s.mass_kg, s.cbar, s.beta, G)
        force = force_state(s.r, s.v, s.thrust_n, params)
        sol = solve_sigma(s.r, s.v, s.thrust_n, force, s.u, params)
        assert isinstance(sol, SigmaSolution)
        # Ω_z is free: any value must do, so draw one.
        rates = np.array([sol.rate_x_rad_s, sol.rate_y_rad_s, rng.normal() * 3.0])
        ahead = _force(*_simulate(s, rates, sol.thrust_rate_n_s, h), s.mass_kg, s.cbar)
        behind = _force(*_simulate(s, rates, sol.thrust_rate_n_s, -h), s.mass_kg, s.cbar)
        f_dot = (ahead - behind) / (2 * h)
        want = -s.beta * force + s.u
        worst = max(worst, float(np.linalg.norm(f_dot - want) / np.linalg.norm(want)))
    assert worst <= 1e-6, f"worst relative residual {worst:.3g}"


def test_hover_needs_no_rates_and_no_thrust_change() -> None:
    params = SigmaParams(1.5, 0.02, 0.1, G)
    r = np.eye(3)
    force = force_state(r, np.zeros(3), 1.5 * G, params)
    np.testing.assert_allclose(force, 0.0, atol=1e-12)
    sol = solve_sigma(r, np.zeros(3), 1.5 * G, force, np.zeros(3), params)
    assert sol == SigmaSolution(0.0, 0.0, 0.0)


def test_signs_at_hover_push_force_the_right_way() -> None:
    """East force (u_y > 0) rolls right (Ω_x > 0); north force pitches down (Ω_y < 0); down force cuts thrust."""
    params = SigmaParams(1.0, 0.0, 0.1, G)
    r = np.eye(3)
    f0 = np.zeros(3)
    east = solve_sigma(r, np.zeros(3), G, f0, np.array([0.0, 1.0, 0.0]), params)
    north = solve_sigma(r, np.zeros(3), G, f0, np.array([1.0, 0.0, 0.0]), params)
    down = solve_sigma(r, np.zeros(3), G, f0, np.array([0.0, 0.0, 1.0]), params)
    assert isinstance(east, SigmaSolution) and east.rate_x_rad_s > 0
    assert isinstance(north, SigmaSolution) and north.rate_y_rad_s < 0
    assert isinstance(down, SigmaSolution) and down.thrust_rate_n_s < 0


def test_zero_thrust_is_singular_not_nan() -> None:
    params = SigmaParams(1.0, 0.01, 0.1, G)
    r = np.eye(3)
    result = solve_sigma(r, np.zeros(3), 0.0, force_state(r, np.zeros(3), 0.0, params), np.ones(3), params)
    assert isinstance(result, SigmaSingular)
    assert "thrust" in result.reason


def test_drag_cancelling_thrust_is_singular_not_nan() -> None:
    """1 - c̄ V_z = 0 when the body-z speed is 1/c̄ (here 10 m/s down the thrust axis)."""
    params = SigmaParams(1.0, 0.1, 0.1, G)
    r = np.eye(3)
    v = np.array([0.0, 0.0, 10.0])
    result = solve_sigma(r, v, G, force_state(r, v, G, params), np.ones(3), params)
    assert isinstance(result, SigmaSingular)
    assert "c̄ V_z" in result.reason


@settings(max_examples=300, deadline=None)
@given(
    roll=st.floats(-3.2, 3.2),
    pitch=st.floats(-1.6, 1.6),
    yaw=st.floats(-3.2, 3.2),
    v=st.lists(st.floats(-50, 50), min_size=3, max_size=3),
    thrust=st.floats(0.0, 100.0),
    cbar=st.floats(0.0, 0.5),
    u=st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3),
)
def test_sigma_never_returns_a_non_finite_number(
    roll: float, pitch: float, yaw: float, v: list[float], thrust: float, cbar: float, u: list[float]
) -> None:
    params = SigmaParams(1.0, cbar, 0.5, G)
    r = rotation_from_euler(roll, pitch, yaw)
    vel = np.array(v)
    result = solve_sigma(r, vel, thrust, force_state(r, vel, thrust, params), np.array(u), params)
    if isinstance(result, SigmaSolution):
        assert np.all(np.isfinite([result.thrust_rate_n_s, result.rate_x_rad_s, result.rate_y_rad_s]))
    else:
        assert isinstance(result, SigmaSingular)


def _printed_sigma(s: FlightState, force: Array) -> tuple[float, float, float]:
    """Eq. 28 exactly as printed (γ, η, λ with the paper's signs), solved as a 3x3 system."""
    c, m = s.cbar, s.mass_kg
    vz = float(E3 @ s.r.T @ s.v)
    gamma = (1 + c * vz) * s.r @ E3 + c * s.v
    eta = -c * float(s.v @ s.r @ E3) + (1 + c * vz)
    v_dot = (force - m * G * c * s.v) / m
    lam = -(s.thrust_n * c - m * G * c) / m * (force - m * G * c * s.v) - s.thrust_n * c * float(E3 @ s.r.T @ v_dot) * (
        s.r @ E3
    )
    # R Ω_x e3 = Ω_y r1 - Ω_x r2, so the unknowns (W, Ω_x, Ω_y) enter linearly.
    a = np.column_stack((-gamma, s.thrust_n * eta * s.r[:, 1], -s.thrust_n * eta * s.r[:, 0]))
    w, ox, oy = np.linalg.solve(a, -s.beta * force + s.u - lam)
    return float(w), float(ox), float(oy)


def test_the_check_rejects_the_printed_algebra() -> None:
    """The same finite-difference check fails for eq. 26-28 as printed: it can tell right from wrong."""
    h = 1e-4
    worst = 0.0
    for s in random_states(50, seed=7, g=G):
        force = _force(s.r, s.v, s.thrust_n, s.mass_kg, s.cbar)
        w, ox, oy = _printed_sigma(s, force)
        rates = np.array([ox, oy, 0.0])
        f_dot = (
            _force(*_simulate(s, rates, w, h), s.mass_kg, s.cbar)
            - _force(*_simulate(s, rates, w, -h), s.mass_kg, s.cbar)
        ) / (2 * h)
        want = -s.beta * force + s.u
        worst = max(worst, float(np.linalg.norm(f_dot - want) / np.linalg.norm(want)))
    assert worst > 1e-2
