"""The MPC's limits over the horizon (gateway/control/constraints.py) against a direct rollout."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gateway.config import shipped_vehicle
from gateway.control.constraints import Limits, build_constraints
from gateway.control.tuning import default_tuning, design

DESIGN = design(shipped_vehicle("iris"), default_tuning())
LIMITS = Limits.of(DESIGN, math.radians(25.0))
KAPPA = (1.0 - math.cos(LIMITS.tilt_max_rad)) / (math.sin(LIMITS.tilt_max_rad) / math.sqrt(2.0))


def _direct_slacks(x0: np.ndarray, moves: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """Each limit's left side minus its right, in build_constraints' order, from a rollout of the model."""
    a, b = DESIGN.model.a, DESIGN.model.b
    mass, g0, beta = DESIGN.vehicle.mass_kg, DESIGN.vehicle.gravity_m_s2, DESIGN.tuning.beta_per_s
    mg, horizon = mass * g0, DESIGN.tuning.horizon
    states = [x0]
    for u in moves:
        states.append(a @ states[-1] + b @ u)
    tan_box = math.tan(LIMITS.tilt_max_rad) / math.sqrt(2.0)
    out = []
    for step in range(1, horizon):
        f = states[step][6:9] - bias
        vertical = mg - f[2]
        out += [LIMITS.thrust_min_n - vertical]
        for axis in (0, 1):
            for sign in (1.0, -1.0):
                out += [sign * f[axis] - tan_box * vertical, vertical + KAPPA * sign * f[axis] - LIMITS.thrust_max_n]
    for step in range(horizon - 1):
        f_dot = moves[step] - beta * states[step][6:9]
        vertical = mg - (states[step][8] - bias[2])
        for axis in (0, 1):
            out += [
                f_dot[axis] - LIMITS.tilt_rate_max_rad_s * vertical,
                -f_dot[axis] - LIMITS.tilt_rate_max_rad_s * vertical,
            ]
    return np.array(out)


def test_each_row_is_its_limit_on_the_rolled_out_prediction() -> None:
    c = build_constraints(DESIGN, LIMITS)
    rng = np.random.default_rng(4)
    for _ in range(5):
        x0, bias = rng.normal(size=9), rng.normal(size=3)
        moves = rng.normal(scale=3.0, size=(DESIGN.tuning.horizon - 1, 3))
        np.testing.assert_allclose(c.g @ moves.ravel() - c.bounds(x0, bias), _direct_slacks(x0, moves, bias), atol=1e-9)


def test_hover_is_inside_and_a_two_metre_step_of_the_closed_form_is_not() -> None:
    c = build_constraints(DESIGN, LIMITS)
    horizon = DESIGN.tuning.horizon
    hover = np.zeros(9)
    assert c.violation(np.zeros((horizon - 1, 3)), hover, np.zeros(3)) < 0.0
    x_ref = np.zeros((horizon, 9))
    x_ref[:, 0] = 2.0  # two metres north, at rest
    step = DESIGN.law.solve(hover, x_ref, np.zeros((horizon, 3)))[: horizon - 1]
    assert c.violation(step, hover, np.zeros(3)) > 0.0, "the closed form's answer to a 2 m step tilts past 25 degrees"


def test_every_thrust_the_rows_allow_is_within_the_largest_and_the_tilt() -> None:
    """The geometry the rows stand for (the rows themselves are checked against the rollout above):
    the ceiling's facets and the tilt square lie inside the ball |t| <= T and the tilt cone; the
    square's corners reach the ball."""
    mg, t_max = DESIGN.vehicle.mass_kg * DESIGN.vehicle.gravity_m_s2, LIMITS.thrust_max_n
    tan_box = math.tan(LIMITS.tilt_max_rad) / math.sqrt(2.0)
    rng = np.random.default_rng(7)
    allowed = 0
    for _ in range(4000):
        thrust = rng.uniform([-t_max, -t_max, 0.0], [t_max, t_max, t_max])
        f = np.array([-thrust[0], -thrust[1], mg - thrust[2]])
        vertical = thrust[2]
        inside = vertical >= LIMITS.thrust_min_n and all(
            s * f[a] <= tan_box * vertical and vertical + KAPPA * s * f[a] <= t_max for a in (0, 1) for s in (1, -1)
        )
        if inside:
            allowed += 1
            assert np.linalg.norm(thrust) <= t_max * (1 + 1e-12)
            assert math.atan2(math.hypot(thrust[0], thrust[1]), thrust[2]) <= LIMITS.tilt_max_rad + 1e-12
    assert allowed > 100
    corner = t_max * np.array([math.sin(LIMITS.tilt_max_rad) / math.sqrt(2.0)] * 2 + [math.cos(LIMITS.tilt_max_rad)])
    assert np.linalg.norm(corner) == pytest.approx(t_max)
    assert corner[2] + KAPPA * corner[0] == pytest.approx(t_max)  # the facet passes through the corner


def test_limits_refuse_what_no_vehicle_can_fly() -> None:
    with pytest.raises(ValueError, match="tilt_max_rad"):
        Limits(1.0, 20.0, math.radians(95.0), 6.0)
    with pytest.raises(ValueError, match="thrust_min_n < thrust_max_n"):
        Limits(5.0, 5.0, 0.3, 6.0)
