"""The compiled physics and rate loop against the numpy code they replaced (tests/support/
numpy_physics.py), over random states of a mixed fleet: the same numbers, row for row."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.support import numpy_physics as reference
from vehicle_sim.flight_control import FleetRateLoop
from vehicle_sim.model import preset
from vehicle_sim.physics import Environment, FleetParams, apply_ground, derivative, rk4_step, step

MODELS = [preset(name) for name in ("crazyflie", "hummingbird", "iris", "iris", "hummingbird", "crazyflie", "iris")]
MODELS[3] = replace(MODELS[3], gravity_m_s2=3.72)  # one vehicle on Mars: gravity is per vehicle too


def _states(rng: np.random.Generator, count: int) -> np.ndarray:
    """Random flying states: positions, velocities, attitudes, rates, rotor speeds up to ~max."""
    q = rng.normal(size=(count, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    speed_max = np.array([m.rotor_speed_max_rad_s for m in MODELS[:count]])
    return np.concatenate(
        (
            rng.normal(0.0, 2.0, (count, 3)),
            rng.normal(0.0, 3.0, (count, 3)),
            q,
            rng.normal(0.0, 4.0, (count, 3)),
            rng.uniform(0.2, 1.0, (count, 4)) * speed_max[:, None],
        ),
        axis=1,
    )


def _environment(rng: np.random.Generator, count: int) -> Environment:
    return Environment(rng.normal(0.0, 2.0, (count, 3)), rng.normal(0.0, 0.5, (count, 3)))


@pytest.mark.parametrize("seed", range(5))
def test_derivative_and_rk4_match_numpy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    count = len(MODELS)
    params = FleetParams.of(MODELS)
    x = _states(rng, count)
    env = _environment(rng, count)
    cmd = rng.uniform(-100.0, 1.2, (count, 4)) * params.speed_max[:, None]  # some clipped at 0 and at max
    expected = reference.derivative(x, cmd, params, env)
    np.testing.assert_allclose(derivative(x, cmd, params, env), expected, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(
        rk4_step(x, cmd, params, env, 2.5e-3), reference.rk4_step(x, cmd, params, env, 2.5e-3), rtol=1e-12, atol=1e-12
    )


def test_ground_matches_numpy_touching_resting_and_flying() -> None:
    rng = np.random.default_rng(7)
    count = len(MODELS)
    params = FleetParams.of(MODELS)
    x = _states(rng, count)
    x[:3, 2] = [1e-3, 0.0, -1e-12]  # below the ground, on it, within the tolerance
    x[3, 2] = -0.5  # flying
    x[:2, 13:17] = 1.0  # thrust far below weight: these rest
    expected = x.copy()
    touching_expected = reference.apply_ground(expected, params)
    touching = apply_ground(x, params)
    np.testing.assert_array_equal(touching, touching_expected)
    np.testing.assert_allclose(x, expected, rtol=1e-13, atol=1e-15)
    assert touching[:3].all() and not touching[3]


def test_step_is_rk4_then_ground() -> None:
    rng = np.random.default_rng(11)
    count = len(MODELS)
    params = FleetParams.of(MODELS)
    x = _states(rng, count)
    x[:, 2] = 0.0
    x[:4, 3:6], x[:4, 13:17] = 0.0, 0.0  # still, rotors stopped, on the ground: these rest
    env = _environment(rng, count)
    cmd = np.zeros((count, 4))
    expected = reference.rk4_step(x, cmd, params, env, 2.5e-3)
    touching_expected = reference.apply_ground(expected, params)
    resting_expected = touching_expected & reference.supported(expected, params)
    touching, resting = step(x, cmd, params, env, 2.5e-3)
    np.testing.assert_allclose(x, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(touching, touching_expected)
    np.testing.assert_array_equal(resting, resting_expected)
    assert resting[:4].all()


@pytest.mark.parametrize("feedforward", [False, True])
def test_rate_loop_matches_numpy(feedforward: bool) -> None:
    rng = np.random.default_rng(3)
    count = len(MODELS)
    loop = FleetRateLoop(MODELS, feedforward=feedforward)
    for i in range(count - 1):  # the last vehicle has no command: its rotors stop
        loop.set_rates(i, rng.normal(0.0, 1.0, 3), 0.5, 0.0)
        loop.set_rates(i, rng.normal(0.0, 1.0, 3), float(rng.uniform(0.1, 0.9)), 0.02)
    rates = rng.normal(0.0, 2.0, (count, 3))
    speeds = rng.uniform(100.0, 1000.0, (count, 4))
    for now in (0.021, 0.03, 0.05):  # within the hold, at its end, after it
        np.testing.assert_allclose(
            loop.rotor_commands(rates, speeds, now),
            reference.rotor_commands(loop, rates, speeds, now),
            rtol=1e-12,
            atol=1e-9,
        )
    assert not loop.rotor_commands(rates, speeds, 0.05)[-1].any()
