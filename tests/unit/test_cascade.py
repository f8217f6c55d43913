"""The PX4-style cascade: each stage's sign and gain, its limits, batching, and a closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gateway.config import shipped_vehicle
from gateway.control.cascade import CascadeGains, FleetCascade
from gateway.control.controller import Controller
from gateway.control.setpoints import Estimate, FleetEstimate, Setpoint
from gateway.control.trajectory import FigureEight, ReferencePoint
from gateway.control.tuning import default_tuning
from mhg_geometry.rotations import quaternion_from_rotation, rotation_from_euler
from tests.support.closed_loop import fly, plant_for
from tests.support.plant import PlantState, ReferencePlant

VEHICLE = shipped_vehicle("iris")
HERE = np.array([0.0, 0.0, -1.0])


def _tick(reference: ReferencePoint, position: np.ndarray = HERE, yaw: float = 0.0) -> Setpoint:
    ctl = Controller(VEHICLE, default_tuning(), "cascade")
    q = quaternion_from_rotation(rotation_from_euler(0.0, 0.0, yaw))
    out = ctl.update(Estimate(position, np.zeros(3), q), reference, 0.0)
    assert isinstance(out, Setpoint)
    return out


def test_on_the_reference_it_commands_hover_thrust_and_no_rates() -> None:
    out = _tick(ReferencePoint(HERE))
    assert np.allclose(out.body_rates_frd_rad_s, 0.0, atol=1e-12)
    assert out.thrust_n == pytest.approx(VEHICLE.hover_thrust_n)
    assert out.thrust_norm == pytest.approx(VEHICLE.thrust_curve.normalise(VEHICLE.hover_thrust_n))


def test_a_target_to_the_north_pitches_the_nose_down_and_one_above_adds_thrust() -> None:
    north = _tick(ReferencePoint(HERE + np.array([0.1, 0.0, 0.0])))
    assert north.body_rates_frd_rad_s[1] < 0.0 and abs(north.body_rates_frd_rad_s[0]) < 1e-12
    east = _tick(ReferencePoint(HERE + np.array([0.0, 0.1, 0.0])))
    assert east.body_rates_frd_rad_s[0] > 0.0  # roll right
    up = _tick(ReferencePoint(HERE + np.array([0.0, 0.0, -0.1])))
    # a_z = -K_vp K_p 0.1 = -0.4 m/s^2: T = m (g + 0.4)
    assert up.thrust_n == pytest.approx(VEHICLE.mass_kg * (VEHICLE.gravity_m_s2 + 0.4))


def test_the_attitude_stage_applies_px4_gains_and_the_tilt_limit() -> None:
    gains = CascadeGains()
    far = _tick(ReferencePoint(HERE + np.array([100.0, 0.0, 0.0])))
    assert far.body_rates_frd_rad_s[1] == pytest.approx(-gains.max_rate_roll_pitch_rad_s)  # MC_PITCHRATE_MAX
    assert far.saturated
    unlimited = FleetCascade(VEHICLE, CascadeGains(max_rate_roll_pitch_rad_s=100.0), 1)
    level = FleetEstimate(HERE[None], np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]))
    tilt = unlimited.update(level, [ReferencePoint(HERE + np.array([100.0, 0.0, 0.0]))], 0.0)  # the tilt stops at 45°
    assert tilt.body_rates_frd_rad_s[0, 1] == pytest.approx(-2 * math.sin(gains.max_tilt_rad / 2) * 6.5)
    yaw_error = 0.2
    turn = _tick(ReferencePoint(HERE, yaw_rad=yaw_error))
    expected = 2 * math.sin(gains.yaw_weight * yaw_error / 2) * gains.attitude_p_yaw_per_s / gains.yaw_weight
    assert turn.body_rates_frd_rad_s[2] == pytest.approx(expected)
    assert expected == pytest.approx(2.8 * yaw_error, rel=0.01)
    spin = _tick(ReferencePoint(HERE, yaw_rate_rad_s=100.0))
    assert spin.body_rates_frd_rad_s[2] == pytest.approx(gains.max_rate_yaw_rad_s)


def test_a_batch_equals_vehicles_flown_one_by_one() -> None:
    rng = np.random.default_rng(5)
    count = 4
    references = [FigureEight(t0_s=float(rng.uniform(0, 10))) for _ in range(count)]
    fleet = FleetCascade(VEHICLE, CascadeGains(), count)
    singles = [Controller(VEHICLE, default_tuning(), "cascade") for _ in range(count)]
    for k in range(5):
        now = k * 0.0625
        positions = np.array([r.sample(now).position_ned_m for r in references]) + rng.normal(0, 0.05, (count, 3))
        velocities = rng.normal(0, 0.2, (count, 3))
        quats = np.array([quaternion_from_rotation(rotation_from_euler(*rng.normal(0, 0.1, 3))) for _ in range(count)])
        batch = fleet.update(FleetEstimate(positions, velocities, quats), references, now)
        for i, single in enumerate(singles):
            one = single.update(Estimate(positions[i], velocities[i], quats[i]), references[i], now)
            assert isinstance(one, Setpoint)
            assert np.allclose(one.body_rates_frd_rad_s, batch.body_rates_frd_rad_s[i], atol=1e-12)
            assert one.thrust_n == pytest.approx(float(batch.thrust_n[i]))


def test_the_vertical_integral_stops_while_the_thrust_is_at_its_limit() -> None:
    fleet = FleetCascade(VEHICLE, CascadeGains(), 1)
    climb = [ReferencePoint(HERE + np.array([0.0, 0.0, -50.0]))]
    estimate = FleetEstimate(HERE[None], np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]))
    first = fleet.update(estimate, climb, 0.0)
    for k in range(1, 40):
        out = fleet.update(estimate, climb, k * 0.0625)
    assert first.saturated[0] and out.saturated[0]
    assert out.thrust_n[0] == pytest.approx(VEHICLE.thrust_curve.thrust_n(1.0))
    fleet_after = fleet.update(estimate, [ReferencePoint(HERE)], 40 * 0.0625)
    assert fleet_after.thrust_n[0] == pytest.approx(VEHICLE.hover_thrust_n, rel=0.05)  # no wound-up integral


def test_reset_clears_the_integrals_as_px4_does_on_engagement() -> None:
    fleet = FleetCascade(VEHICLE, CascadeGains(), 1)
    estimate = FleetEstimate(HERE[None], np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]))
    below = [ReferencePoint(HERE + np.array([0.0, 0.0, -0.5]))]
    for k in range(20):
        fleet.update(estimate, below, k * 0.0625)  # winds the vertical integral up
    fleet.reset(thrust_n=0.0)  # on the ground, motors idle
    out = fleet.update(estimate, [ReferencePoint(HERE)], 2.0)
    assert out.thrust_n[0] == pytest.approx(VEHICLE.hover_thrust_n)  # hover thrust, no wound-up integral
    assert fleet.thrust_state_n[0] == pytest.approx(VEHICLE.hover_thrust_n)


def test_a_reset_at_an_autopilots_hover_holds_its_thrust_vector_from_the_first_command() -> None:
    """Heavier than believed and pitched against a push: the integral starts where the first
    command at rest on the reference is the thrust vector the autopilot held."""
    law = FleetCascade(VEHICLE, CascadeGains(), 1)
    held, tilt = 1.1 * VEHICLE.hover_thrust_n, 0.1
    q = quaternion_from_rotation(rotation_from_euler(0.0, tilt, 0.0))
    law.reset(held, hovering_q_wxyz=q[None])
    here = FleetEstimate(HERE[None], np.zeros((1, 3)), q[None])
    out = law.update(here, [ReferencePoint(HERE)], 0.0)
    assert out.thrust_n[0] == pytest.approx(held, rel=1e-9)
    np.testing.assert_allclose(out.body_rates_frd_rad_s[0], 0.0, atol=1e-9)  # it is where it wants to be


def test_bad_gains_and_estimates_are_refused() -> None:
    with pytest.raises(ValueError, match="thrust limits"):
        CascadeGains(thrust_norm_min=0.9, thrust_norm_max=0.5)
    with pytest.raises(ValueError, match="controller must be one of mpc, mpc-constrained, cascade"):
        Controller(VEHICLE, default_tuning(), "pid")
    fleet = FleetCascade(VEHICLE, CascadeGains(), 1)
    nan = FleetEstimate(np.full((1, 3), np.nan), np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]))
    with pytest.raises(ValueError, match="not finite"):
        fleet.update(nan, [ReferencePoint(HERE)], 0.0)
    with pytest.raises(TypeError, match="no MPC design"):
        _ = Controller(VEHICLE, default_tuning(), "cascade").design


@pytest.mark.parametrize("mass_factor", [1.0, 1.1])
def test_the_cascade_flies_the_figure_eight_and_its_integral_absorbs_a_mass_error(mass_factor: float) -> None:
    ref = FigureEight()
    start = ref.sample(0.0)
    truth = plant_for(VEHICLE, mass_scale=mass_factor, rate_feedforward=False)
    plant = ReferencePlant(truth, PlantState(start.position_ned_m.copy(), start.velocity_ned_m_s.copy()))
    record = fly(Controller(VEHICLE, default_tuning(), "cascade"), plant, ref, 2 * ref.period_s)
    assert record.rms_error_m(after_s=ref.period_s) <= 0.05  # measured ~3 cm: P-PID lags a moving reference
    assert record.max_error_m() <= 0.15


def test_the_reported_force_includes_what_the_integral_learnt() -> None:
    """A vehicle 10% heavier than believed hovers on 1.1 times the believed hover thrust, which
    the integral learnt; the force it reports (the estimator's expected acceleration times m) is
    then the one the vehicle really feels, about zero, not the model's 0.1 m g upwards."""
    truth = plant_for(VEHICLE, mass_scale=1.1, rate_feedforward=False)
    plant = ReferencePlant(truth, PlantState(HERE.copy(), np.zeros(3)))
    ctl = Controller(VEHICLE, default_tuning(), "cascade")
    record = fly(ctl, plant, ReferencePoint(HERE), 30.0)
    assert record.max_error_m(after_s=25.0) < 0.005  # settled
    out = ctl.update(
        Estimate(plant.state.position_ned_m, plant.state.velocity_ned_m_s, plant.state.q_wxyz),
        ReferencePoint(HERE),
        30.0,
    )
    assert isinstance(out, Setpoint)
    assert np.linalg.norm(out.force_n) < 0.01 * VEHICLE.mass_kg * VEHICLE.gravity_m_s2


def test_the_integrators_step_on_the_clock_whatever_time_the_reference_is_read_at() -> None:
    """The gateway reads a mission at its mission clock (ahead by the look-ahead, or stopped in a
    hold); a fixed point read at any time is the same point, so the outputs must not change."""
    point = ReferencePoint(np.array([0.2, -0.1, -1.0]))
    plain, offset = FleetCascade(VEHICLE, CascadeGains(), 1), FleetCascade(VEHICLE, CascadeGains(), 1)
    for k in range(24):
        estimate = FleetEstimate(
            np.array([[0.0, 0.0, -1.0 + 0.01 * k]]), np.array([[0.05, 0.0, 0.02]]), np.array([[1.0, 0.0, 0.0, 0.0]])
        )
        a = plain.update(estimate, [point], k / 16)
        b = offset.update(estimate, [point], k / 16, reference_s=k / 16 + 0.131 if k % 5 else 3.0)
        np.testing.assert_allclose(a.body_rates_frd_rad_s, b.body_rates_frd_rad_s, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a.thrust_n, b.thrust_n, rtol=1e-12)
