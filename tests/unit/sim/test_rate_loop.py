"""The onboard rate loop (eq. 11-12) tracks commanded rates, and the streamed feedforward helps on ramps."""

from __future__ import annotations

import numpy as np

from vehicle_sim.flight_control import RATE_GAIN_PER_S, FleetRateLoop
from vehicle_sim.model import GRAVITY_M_S2, preset
from vehicle_sim.physics import Environment, FleetParams, FleetState, rk4_step


def _fly_rates(feedforward: bool, ramp_rad_s2: float, seconds: float = 0.6) -> list[float]:
    """Command roll rate = ramp * t at 20 Hz; return the roll-rate error at each 5 ms tick."""
    model = preset("iris")
    params = FleetParams.of([model])
    loop = FleetRateLoop([model], feedforward=feedforward)
    x = FleetState.at_rest(np.array([[0.0, 0.0, -20.0]])).pack()
    hover = float(model.rotor_speed_for(np.array(model.mass_kg * GRAVITY_M_S2 / 4)))
    x[0, 13:17] = hover
    env = Environment(np.zeros((1, 3)), np.zeros((1, 3)))
    thrust_norm = np.sqrt(model.mass_kg * GRAVITY_M_S2 / (4 * model.max_rotor_thrust_n))
    errors = []
    cmd = np.zeros((1, 4))
    for k in range(round(seconds * 1000)):
        t = k * 1e-3
        if k % 50 == 0:
            loop.set_rates(0, np.array([ramp_rad_s2 * t, 0.0, 0.0]), float(thrust_norm), t)
        if k % 5 == 0:
            cmd = loop.rotor_commands(x[:, 10:13], x[:, 13:17], t)
            errors.append(float(x[0, 10] - ramp_rad_s2 * t))
        x = rk4_step(x, cmd, params, env, 1e-3)
    return errors


def test_a_rate_step_settles_with_the_loop_bandwidth() -> None:
    model = preset("iris")
    loop = FleetRateLoop([model])
    params = FleetParams.of([model])
    x = FleetState.at_rest(np.array([[0.0, 0.0, -20.0]])).pack()
    hover = float(model.rotor_speed_for(np.array(model.mass_kg * GRAVITY_M_S2 / 4)))
    x[0, 13:17] = hover
    thrust_norm = float(np.sqrt(model.mass_kg * GRAVITY_M_S2 / (4 * model.max_rotor_thrust_n)))
    loop.set_rates(0, np.array([1.0, 0.0, 0.0]), thrust_norm, 0.0)
    env = Environment(np.zeros((1, 3)), np.zeros((1, 3)))
    cmd = np.zeros((1, 4))
    for k in range(300):
        if k % 5 == 0:
            cmd = loop.rotor_commands(x[:, 10:13], x[:, 13:17], k * 1e-3)
        x = rk4_step(x, cmd, params, env, 1e-3)
    assert abs(x[0, 10] - 1.0) < 0.05  # 0.3 s is about 9 time constants of 1/30 s (plus the motor lag)
    assert RATE_GAIN_PER_S[0] == 30.0


def test_streamed_feedforward_cuts_the_ramp_tracking_error() -> None:
    with_ff = np.abs(_fly_rates(True, 4.0)[40:]).mean()
    without = np.abs(_fly_rates(False, 4.0)[40:]).mean()
    assert with_ff < 0.5 * without


def test_each_row_flies_its_own_command_and_model_as_alone() -> None:
    """The fleet loop at B = 3 (two presets, one vehicle without a command) gives each row what
    a loop of that row alone gives: rows do not leak into each other."""
    models = [preset("iris"), preset("hummingbird"), preset("iris")]
    fleet = FleetRateLoop(models, feedforward=True)
    alone = [FleetRateLoop([m], feedforward=True) for m in models]
    rng = np.random.default_rng(3)
    rates, speed = rng.normal(size=(3, 3)), np.abs(rng.normal(500.0, 50.0, size=(3, 4)))
    for t, scale in ((0.0, 1.0), (0.05, 1.4)):
        for i in (0, 1):
            command = scale * np.array([0.3 * (i + 1), -0.2, 0.1])
            fleet.set_rates(i, command, 0.5 + 0.1 * i, t)
            alone[i].set_rates(0, command, 0.5 + 0.1 * i, t)
    got = fleet.rotor_commands(rates, speed, 0.07)
    for i in range(3):
        want = alone[i].rotor_commands(rates[i : i + 1], speed[i : i + 1], 0.07)
        np.testing.assert_allclose(got[i], want[0], rtol=1e-12)
    assert np.all(got[2] == 0.0) and np.all(got[:2].sum(axis=1) > 0.0)  # no command: rotors stopped
    fleet.clear(0)
    assert np.all(fleet.rotor_commands(rates, speed, 0.08)[0] == 0.0)
