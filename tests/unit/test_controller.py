"""The controller object on fixed inputs: equilibrium, feedforward, yaw, limits, bad estimates."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from gateway.control.controller import Controller, FleetController
from gateway.control.setpoints import Estimate, FleetEstimate, Setpoint
from gateway.control.sigma import SigmaParams, SigmaSingular, SigmaSolution, force_state, solve_sigma
from gateway.control.trajectory import FigureEight, ReferencePoint
from gateway.control.tuning import default_tuning
from gateway.control.vehicle import ThrustCurve, VehicleParams
from mhg_geometry.rotations import quaternion_from_rotation, rotation_exp, rotation_from_euler

G = 9.80665
VEHICLE = VehicleParams("test", 0.8, 0.02, ThrustCurve(3.0 * 0.8 * G, 0.6))


def _level(position: list[float], yaw: float = 0.0) -> Estimate:
    q = quaternion_from_rotation(rotation_from_euler(0.0, 0.0, yaw))
    return Estimate(np.array(position), np.zeros(3), q)


def test_hover_is_an_equilibrium() -> None:
    ctl = Controller(VEHICLE, default_tuning())
    hover = ReferencePoint(np.array([1.0, 2.0, -1.5]))
    for k in range(20):
        out = ctl.update(_level([1.0, 2.0, -1.5]), hover, k * 0.0625)
        assert isinstance(out, Setpoint)
        np.testing.assert_allclose(out.body_rates_frd_rad_s, 0.0, atol=1e-12)
        np.testing.assert_allclose(out.u_n_s, 0.0, atol=1e-12)
        assert out.thrust_n == pytest.approx(VEHICLE.hover_thrust_n, rel=1e-12)
        assert out.thrust_norm == pytest.approx(VEHICLE.thrust_curve.normalise(VEHICLE.hover_thrust_n))


def test_below_the_reference_it_climbs_and_beside_it_it_tilts_toward_it() -> None:
    ctl = Controller(VEHICLE, default_tuning())
    out = ctl.update(_level([0.0, 0.0, 0.0]), ReferencePoint(np.array([0.0, 0.5, -0.5])), 0.0)
    assert isinstance(out, Setpoint)
    assert out.thrust_n > VEHICLE.hover_thrust_n  # up is -z: more thrust
    assert out.body_rates_frd_rad_s[0] > 0  # east of us: roll right


def test_yaw_turns_the_short_way_across_the_wrap() -> None:
    ctl = Controller(VEHICLE, default_tuning())
    here = _level([0.0, 0.0, -1.0], yaw=math.radians(179.0))
    ref = ReferencePoint(np.array([0.0, 0.0, -1.0]), yaw_rad=math.radians(-179.0))
    out = ctl.update(here, ref, 0.0)
    assert isinstance(out, Setpoint)
    rate = out.body_rates_frd_rad_s[2]
    assert 0 < rate < 0.2  # +2 degrees, not -358


def test_thrust_integrator_is_clamped_and_reports_saturation() -> None:
    ctl = Controller(VEHICLE, default_tuning())
    far_above = ReferencePoint(np.array([0.0, 0.0, -50.0]))
    out = None
    for k in range(40):
        out = ctl.update(_level([0.0, 0.0, 0.0]), far_above, k * 0.0625)
    assert isinstance(out, Setpoint)
    assert out.saturated
    assert ctl.thrust_state_n == pytest.approx(VEHICLE.thrust_curve.thrust_n(default_tuning().thrust_norm_max))
    assert out.thrust_norm <= default_tuning().thrust_norm_max + 1e-12
    # Anti-windup: the integrator is at the limit, not beyond it, so it leaves it at once.
    back = ctl.update(_level([0.0, 0.0, -60.0]), ReferencePoint(np.array([0.0, 0.0, -50.0])), 3.0)
    assert isinstance(back, Setpoint)
    assert ctl.thrust_state_n < VEHICLE.thrust_curve.thrust_n(default_tuning().thrust_norm_max)


def test_reset_starts_from_the_given_thrust() -> None:
    ctl = Controller(VEHICLE, default_tuning())
    ctl.reset(thrust_n=5.0)
    assert ctl.thrust_state_n == 5.0


def test_a_reset_at_an_autopilots_hover_primes_the_observer_with_what_balances_it() -> None:
    """A vehicle 10% heavier than believed, held at rest by its autopilot with 1.1 m g: the
    prior is a thrust scale of 1/1.1 - 1 and no additive force, so the law holds that thrust at
    once; tilted against a side push, the tilt's horizontal share is the push."""
    law = FleetController(VEHICLE, default_tuning(), 2)
    held = 1.1 * VEHICLE.hover_thrust_n
    tilt = 0.1
    q = np.array([quaternion_from_rotation(np.eye(3)), quaternion_from_rotation(rotation_from_euler(0.0, tilt, 0.0))])
    law.reset(np.array([held, VEHICLE.hover_thrust_n / math.cos(tilt)]), hovering_q_wxyz=q)
    assert law.observer_scale[0] == pytest.approx(1 / 1.1 - 1, abs=1e-12)
    np.testing.assert_allclose(law.observer_additive_n[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(law.force_bias_n[0], [0.0, 0.0, 0.1 * VEHICLE.hover_thrust_n], atol=1e-12)
    # Pitched up, the thrust leans south: it holds against a push north of m g tan(tilt).
    push_n = VEHICLE.hover_thrust_n * math.tan(tilt)
    np.testing.assert_allclose(law.force_bias_n[1], [push_n, 0.0, 0.0], atol=1e-9)
    ctl = Controller(VEHICLE, default_tuning())
    ctl.reset(held, q[0])
    for k in range(3):
        out = ctl.update(_level([0.0, 0.0, -1.0]), ReferencePoint(np.array([0.0, 0.0, -1.0])), k * 0.0625)
        assert isinstance(out, Setpoint)
        assert out.thrust_n == pytest.approx(held, rel=1e-9)  # no thrust jump, and held: it balances
        np.testing.assert_allclose(out.body_rates_frd_rad_s, 0.0, atol=1e-9)


def test_a_reset_at_the_believed_hover_flies_the_prior_once_then_learns_from_the_first_innovation() -> None:
    """Tilted at rest at the believed hover thrust (no autopilot said what it holds): the prior is
    the push the tilt balances, for both rows alike. Then the vehicle is seen drifting (the prior
    was wrong): the row whose thrust is not known takes the first innovation whole, as a fresh
    observer does; the row whose thrust is known (an autopilot's) moves by one fading-memory step."""
    tuning = default_tuning()
    law = FleetController(VEHICLE, tuning, 2)
    tilt = 0.1
    q = np.tile(quaternion_from_rotation(rotation_from_euler(0.0, tilt, 0.0)), (2, 1))
    law.reset(mask=np.array([True, False]), hovering_q_wxyz=q, thrust_known=False)
    law.reset(mask=np.array([False, True]), hovering_q_wxyz=q, thrust_known=True)
    prior = law.force_bias_n
    push_n = VEHICLE.hover_thrust_n * math.sin(tilt)  # pitched up, the thrust leans south
    np.testing.assert_allclose(prior, [[push_n, 0.0, prior[0, 2]]] * 2, atol=1e-12)
    hold = [ReferencePoint(np.array([0.0, 0.0, -1.0]))] * 2
    at = np.array([[0.0, 0.0, -1.0]] * 2)
    law.update(FleetEstimate(at, np.zeros((2, 3)), q), hold, 0.0)
    first = law.force_bias_n
    np.testing.assert_array_equal(first[0], first[1])  # no innovation yet: the prior flew both
    drifting = np.array([[0.05, 0.0, 0.0]] * 2)
    law.update(FleetEstimate(at, drifting, q), hold, tuning.period_s)
    learnt = law.force_bias_n - first
    assert learnt[0, 0] == pytest.approx(VEHICLE.mass_kg * 0.05 / tuning.period_s, rel=0.05)
    step = -math.expm1(-tuning.period_s / tuning.disturbance_time_constant_s)
    # (to 1e-5 N: the prior's thrust scale read at this tick's thrust vector moved both rows alike)
    np.testing.assert_allclose(learnt[1], step * learnt[0], atol=1e-5)


def test_without_an_observer_the_hover_prior_starts_the_integral_and_without_either_changes_nothing() -> None:
    level = np.array([[1.0, 0.0, 0.0, 0.0]])
    integral = replace(default_tuning(), disturbance_time_constant_s=0.0, position_integral_per_s2=2.0)
    law = FleetController(VEHICLE, integral, 1)
    law.reset(1.1 * VEHICLE.hover_thrust_n, hovering_q_wxyz=level)
    np.testing.assert_allclose(law.force_bias_n[0], [0.0, 0.0, 0.1 * VEHICLE.hover_thrust_n], atol=1e-12)
    plain = FleetController(VEHICLE, replace(integral, position_integral_per_s2=0.0), 1)
    plain.reset(1.1 * VEHICLE.hover_thrust_n, hovering_q_wxyz=level)
    np.testing.assert_allclose(plain.force_bias_n, 0.0)
    assert plain.thrust_state_n[0] == pytest.approx(1.1 * VEHICLE.hover_thrust_n)


def test_non_finite_estimate_is_refused() -> None:
    ctl = Controller(VEHICLE, default_tuning())
    bad = Estimate(np.array([np.nan, 0.0, 0.0]), np.zeros(3), np.array([1.0, 0, 0, 0]))
    with pytest.raises(ValueError, match="not finite"):
        ctl.update(bad, ReferencePoint(np.zeros(3)), 0.0)


def test_singular_state_is_returned_not_raised() -> None:
    """Thrust driven to zero: the next tick reports the singular set instead of a NaN setpoint."""
    ctl = Controller(VEHICLE, replace(default_tuning(), thrust_norm_min=0.0))
    ctl.reset(thrust_n=0.0)
    out = ctl.update(_level([0.0, 0.0, -1.0]), ReferencePoint(np.array([0.0, 0.0, -1.0])), 0.0)
    assert isinstance(out, SigmaSingular)


def test_rate_feedforward_is_the_derivative_of_sigma_along_the_motion() -> None:
    """Ω̇_d equals the rate of change of Σ's Ω when state and u move as predicted (no force bias:
    the next test has one)."""
    ctl = Controller(VEHICLE, replace(default_tuning(), position_integral_per_s2=0.0))
    ref = FigureEight(speed=4.0)
    start = ref.sample(0.3)
    r = rotation_from_euler(0.2, -0.1, 0.4)
    est = Estimate(start.position_ned_m + 0.05, start.velocity_ned_m_s, quaternion_from_rotation(r))
    thrust = ctl.thrust_state_n
    out = ctl.update(est, ref, 0.3)
    assert isinstance(out, Setpoint)
    params = SigmaParams(VEHICLE.mass_kg, VEHICLE.drag_cbar_s_per_m, default_tuning().beta_per_s, G)
    w = (ctl.thrust_state_n - thrust) / default_tuning().period_s
    rates = out.body_rates_frd_rad_s

    def omega_at(h: float) -> np.ndarray:
        # Exact small motion: R exp(Ω h), v + v' h, T + W h, with u + u' h.
        accel = (
            force_state(r, est.velocity_ned_m_s, thrust, params) - VEHICLE.mass_kg * G * 0.02 * est.velocity_ned_m_s
        ) / VEHICLE.mass_kg
        r_h = r @ rotation_exp(rates * h)
        v_h = est.velocity_ned_m_s + accel * h
        sol = solve_sigma(
            r_h,
            v_h,
            thrust + w * h,
            force_state(r_h, v_h, thrust + w * h, params),
            out.u_n_s + out.u_dot_n_s2 * h,
            params,
        )
        assert isinstance(sol, SigmaSolution)
        return np.array([sol.rate_x_rad_s, sol.rate_y_rad_s])

    slope = (omega_at(2e-3) - omega_at(-2e-3)) / 4e-3
    np.testing.assert_allclose(out.body_rate_accel_frd_rad_s2[:2], slope, rtol=1e-4, atol=1e-6)
    assert out.body_rate_accel_frd_rad_s2[2] == 0.0


def test_rate_feedforward_moves_and_solves_with_the_force_bias() -> None:
    """With a force bias b, Ω̇_d is Σ differenced along the motion of F + b, the force the Σ
    solve itself used; without b it would be off by about b's share."""
    tuning = replace(default_tuning(), disturbance_time_constant_s=0.0, position_integral_per_s2=2.0)
    law = FleetController(VEHICLE, tuning, 1)
    law._bias_n[0] = [0.3, -0.2, 0.5]  # as a position integral would have built it up
    ctl = Controller(VEHICLE, tuning, law=law)
    ref = FigureEight(speed=4.0)
    r = rotation_from_euler(0.2, -0.1, 0.4)
    now = 0.3
    start = ref.sample(now)
    est = Estimate(start.position_ned_m + 0.05, start.velocity_ned_m_s, quaternion_from_rotation(r))
    thrust = ctl.thrust_state_n
    out = ctl.update(est, ref, now)
    assert isinstance(out, Setpoint) and not out.saturated
    bias = law.force_bias_n[0]  # the bias this tick used (the integral's first step included)
    assert np.linalg.norm(bias) > 0.05 * VEHICLE.hover_thrust_n
    params = SigmaParams(VEHICLE.mass_kg, VEHICLE.drag_cbar_s_per_m, tuning.beta_per_s, G)
    w = (ctl.thrust_state_n - thrust) / tuning.period_s
    rates = out.body_rates_frd_rad_s

    def slope(b: np.ndarray) -> np.ndarray:
        def omega_at(h: float) -> np.ndarray:
            force = force_state(r, est.velocity_ned_m_s, thrust, params) + b
            accel = (force - VEHICLE.mass_kg * G * 0.02 * est.velocity_ned_m_s) / VEHICLE.mass_kg
            r_h = r @ rotation_exp(rates * h)
            v_h = est.velocity_ned_m_s + accel * h
            t_h = thrust + w * h
            sol = solve_sigma(
                r_h, v_h, t_h, force_state(r_h, v_h, t_h, params) + b, out.u_n_s + out.u_dot_n_s2 * h, params
            )
            assert isinstance(sol, SigmaSolution)
            return np.array([sol.rate_x_rad_s, sol.rate_y_rad_s])

        difference: np.ndarray = (omega_at(2e-3) - omega_at(-2e-3)) / 4e-3
        return difference

    np.testing.assert_allclose(out.body_rate_accel_frd_rad_s2[:2], slope(bias), rtol=1e-4, atol=1e-6)
    assert not np.allclose(out.body_rate_accel_frd_rad_s2[:2], slope(np.zeros(3)), rtol=1e-3, atol=1e-4)


def test_the_offset_free_parts_step_on_the_controllers_clock_while_the_reference_clock_stands_still() -> None:
    """A vehicle holding has its mission clock stopped (the gateway reads its reference at
    reference_s); the integral and the observer still step on the controller's own clock."""
    for observer, integral in ((0.0, 2.0), (0.3, 0.0)):
        tuning = replace(default_tuning(), disturbance_time_constant_s=observer, position_integral_per_s2=integral)
        law = FleetController(VEHICLE, tuning, 1)
        ctl = Controller(VEHICLE, tuning, law=law)
        hold = ReferencePoint(np.zeros(3))
        for k in range(16):
            # Below the point and sinking a little more each tick than the model says: both see it.
            est = Estimate(np.array([0.0, 0.0, 0.1]), np.array([0.0, 0.0, 0.01 * k]), np.array([1.0, 0.0, 0.0, 0.0]))
            ctl.update(est, hold, now=k / 16, reference_s=0.0)
        assert law.force_bias_n[0, 2] > 0.01 * VEHICLE.hover_thrust_n, (observer, integral)
