"""Physics of the simulated vehicle against analytic results (eq. 1-4, 9) and the integrator's order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gateway.config import PARAM_UNITS as GATEWAY_PARAM_UNITS
from mhg_geometry.rotations import rotation_from_unit_quaternion
from vehicle_sim.model import GRAVITY_M_S2, PARAM_UNITS, SPIN, VehicleModel, preset
from vehicle_sim.physics import (
    Environment,
    FleetParams,
    FleetState,
    apply_ground,
    derivative,
    rk4_step,
)

G = GRAVITY_M_S2


def _model(**overrides: float) -> VehicleModel:
    values = dict(
        name="test", mass_kg=1.0, inertia_kg_m2=np.array([0.01, 0.012, 0.02]), arm_length_m=0.2, frame="plus",
        thrust_coeff=1e-5, thrust_coeff_linear=1e-4, torque_ratio_m=0.02, rotor_speed_max_rad_s=1200.0,
        motor_time_constant_s=0.02, drag_cbar_s_per_m=0.05, rotor_inertia_kg_m2=3e-5,
    )  # fmt: skip
    values.update(overrides)
    return VehicleModel(**values)  # type: ignore[arg-type]


def _run(
    model: VehicleModel,
    x: np.ndarray,
    cmd: np.ndarray,
    seconds: float,
    dt: float = 1e-3,
    wind: np.ndarray | None = None,
) -> np.ndarray:
    params = FleetParams.of([model])
    env = Environment(np.zeros((1, 3)) if wind is None else wind[None], np.zeros((1, 3)))
    for _ in range(round(seconds / dt)):
        x = rk4_step(x, cmd, params, env, dt)
    return x


def _state(position: list[float], speed: float = 0.0) -> np.ndarray:
    x = FleetState.at_rest(np.array([position], dtype=float)).pack()
    x[:, 13:17] = speed
    return x


def test_presets_share_the_gateway_schema() -> None:
    assert dict(GATEWAY_PARAM_UNITS) == PARAM_UNITS
    for name in ("crazyflie", "hummingbird", "iris"):
        assert preset(name).mass_kg > 0


def test_free_fall_follows_half_g_t_squared() -> None:
    x = _run(_model(), _state([0.0, 0.0, -100.0]), np.zeros((1, 4)), 2.0)
    assert x[0, 2] == pytest.approx(-100.0 + 0.5 * G * 4.0, abs=1e-9)
    assert x[0, 5] == pytest.approx(2.0 * G, abs=1e-9)


def test_hover_at_trim_thrust_holds_altitude() -> None:
    model = _model()
    trim = float(model.rotor_speed_for(np.array(model.mass_kg * G / 4)))
    x = _run(model, _state([0.0, 0.0, -2.0], trim), np.full((1, 4), trim), 10.0)
    np.testing.assert_allclose(x[0, 0:3], [0.0, 0.0, -2.0], atol=1e-9)
    np.testing.assert_allclose(x[0, 10:13], 0.0, atol=1e-9)


def test_motors_off_conserve_energy_and_angular_momentum() -> None:
    """Torque-free tumbling in free fall: m g z + 1/2 m v^2, 1/2 w.I w and |R I w| are invariants."""
    model = _model(rotor_inertia_kg_m2=0.0)
    x = _state([0.0, 0.0, -50.0])
    x[0, 3:6] = [1.0, -2.0, 0.5]
    x[0, 10:13] = [2.0, -1.0, 3.0]  # an asymmetric body spinning about no principal axis
    inertia = model.inertia_kg_m2

    def invariants(s: np.ndarray) -> tuple[float, float, np.ndarray]:
        v, w = s[0, 3:6], s[0, 10:13]
        energy = -model.mass_kg * G * s[0, 2] + 0.5 * model.mass_kg * float(v @ v)
        rotational = 0.5 * float(w @ (inertia * w))
        momentum_world = rotation_from_unit_quaternion(s[:, 6:10])[0] @ (inertia * w)
        return energy, rotational, momentum_world

    before = invariants(x)
    after = invariants(_run(model, x, np.zeros((1, 4)), 3.0))
    assert after[0] == pytest.approx(before[0], rel=1e-10)
    assert after[1] == pytest.approx(before[1], rel=1e-8)
    np.testing.assert_allclose(after[2], before[2], rtol=1e-8, atol=1e-12)


def test_rotor_drag_relaxes_to_the_wind_with_the_analytic_time_constant() -> None:
    """Level hover in a steady wind: m v' = -T c v_rel with T = m g, so v = w (1 - exp(-g c t))."""
    model = _model(motor_time_constant_s=1e-3)
    trim = float(model.rotor_speed_for(np.array(model.mass_kg * G / 4)))
    wind = np.array([3.0, -1.0, 0.0])
    t = 4.0
    x = _run(model, _state([0.0, 0.0, -10.0], trim), np.full((1, 4), trim), t, wind=wind)
    expected = wind * (1.0 - math.exp(-G * model.drag_cbar_s_per_m * t))
    np.testing.assert_allclose(x[0, 3:5], expected[:2], rtol=1e-6)


def test_gyroscopic_torque_is_minus_omega_cross_rotor_momentum() -> None:
    """G_a = -w x h with h = I_r sum(s_i w_i) e3, s_i the spin directions that also give eq. 8's yaw row."""
    model = _model()
    params = FleetParams.of([model])
    x = _state([0.0, 0.0, -5.0], 0.0)
    x[0, 13:17] = [900.0, 0.0, 900.0, 0.0]  # only rotors 1 and 3 (spinning about -e3) turn
    x[0, 10:13] = [1.5, 0.0, 0.0]
    with_gyro = derivative(x, x[:, 13:17], params, Environment(np.zeros((1, 3)), np.zeros((1, 3))))
    without = derivative(
        x,
        x[:, 13:17],
        FleetParams.of([_model(rotor_inertia_kg_m2=0.0)]),
        Environment(np.zeros((1, 3)), np.zeros((1, 3))),
    )
    gyro_torque = (with_gyro[0, 10:13] - without[0, 10:13]) * model.inertia_kg_m2
    h = model.rotor_inertia_kg_m2 * float(x[0, 13:17] @ SPIN) * np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(gyro_torque, -np.cross(x[0, 10:13], h), rtol=1e-12)
    # The same spin directions make those rotors' drag yaw the body positive: eq. 8's kappa (T1 - T2 + T3 - T4).
    yaw_torque = model.mixer()[3] @ model.rotor_thrust_n(x[0, 13:17])
    assert yaw_torque > 0 and SPIN[0] < 0


def test_rk4_converges_at_fourth_order() -> None:
    model = _model()
    x0 = _state([0.0, 0.0, -5.0], 600.0)
    x0[0, 10:13] = [1.0, -0.5, 0.3]
    cmd = np.array([[700.0, 500.0, 650.0, 550.0]])
    reference = _run(model, x0, cmd, 0.4, dt=1e-4)
    errors = [
        float(np.linalg.norm(_run(model, x0, cmd, 0.4, dt=dt)[0, :13] - reference[0, :13])) for dt in (8e-3, 4e-3, 2e-3)
    ]
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    assert all(3.5 < order < 4.6 for order in orders), orders


def test_ground_holds_a_resting_vehicle_without_sinking_or_bouncing() -> None:
    model = _model()
    params = FleetParams.of([model])
    x = _state([0.0, 0.0, -0.5])
    x[0, 10:13] = [0.5, 0.2, 0.1]
    env = Environment(np.zeros((1, 3)), np.zeros((1, 3)))
    heights = []
    for _ in range(2000):
        x = rk4_step(x, np.zeros((1, 4)), params, env, 1e-3)
        apply_ground(x, params)
        heights.append(x[0, 2])
    assert max(heights) <= 0.0
    assert heights[-1] == 0.0 and np.all(x[0, 3:6] == 0.0)
    np.testing.assert_allclose(rotation_from_unit_quaternion(x[:, 6:10])[0][:, 2], [0.0, 0.0, 1.0], atol=1e-12)  # level
    assert all(h <= heights[i + 1] + 1e-15 or h == 0.0 for i, h in enumerate(heights[:-1]))  # no bounce up


def test_thrust_above_weight_lifts_off_the_ground() -> None:
    model = _model()
    params = FleetParams.of([model])
    climb = float(model.rotor_speed_for(np.array(1.5 * model.mass_kg * G / 4)))
    x = _state([0.0, 0.0, 0.0], climb)
    env = Environment(np.zeros((1, 3)), np.zeros((1, 3)))
    for _ in range(500):
        x = rk4_step(x, np.full((1, 4), climb), params, env, 1e-3)
        apply_ground(x, params)
    assert x[0, 2] < -0.1


def test_mixer_is_eq_8_for_the_plus_layout() -> None:
    arm, k = 0.2, 0.02
    expected = np.array([[1, 1, 1, 1], [arm, 0, -arm, 0], [0, -arm, 0, arm], [k, -k, k, -k]], dtype=float)
    np.testing.assert_allclose(_model().mixer(), expected, atol=1e-15)
