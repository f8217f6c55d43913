"""The MPC's limits over the horizon (gateway/control/constraints.py) against a direct rollout."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gateway.config import shipped_vehicle
from gateway.control.constraints import TILT_SIDES, Limits, build_constraints, tilt_normals
from gateway.control.tuning import default_tuning, design

DESIGN = design(shipped_vehicle("iris"), default_tuning())
LIMITS = Limits.of(DESIGN, math.radians(25.0))
APOTHEM = math.cos(math.pi / TILT_SIDES)
TAN_FACE = math.tan(LIMITS.tilt_max_rad) * APOTHEM
KAPPA = (1.0 - math.cos(LIMITS.tilt_max_rad)) / (math.sin(LIMITS.tilt_max_rad) * APOTHEM)


def _tilt_and_ceiling(thrust: np.ndarray) -> list[float]:
    """Each tilt face's and ceiling facet's left side minus its right for a thrust vector (NED
    x, y; up z), in build_constraints' order."""
    out = []
    for normal in tilt_normals():
        along = float(normal @ thrust[:2])
        out += [along - TAN_FACE * thrust[2], thrust[2] + KAPPA * along - LIMITS.thrust_max_n]
    return out


def _direct_slacks(x0: np.ndarray, moves: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """Each limit's left side minus its right, in build_constraints' order, from a rollout of the model."""
    a, b = DESIGN.model.a, DESIGN.model.b
    mass, g0, beta = DESIGN.vehicle.mass_kg, DESIGN.vehicle.gravity_m_s2, DESIGN.tuning.beta_per_s
    mg, horizon = mass * g0, DESIGN.tuning.horizon
    states = [x0]
    for u in moves:
        states.append(a @ states[-1] + b @ u)
    out = []
    for step in range(1, horizon):
        f = states[step][6:9] - bias
        vertical = mg - f[2]
        out += [LIMITS.thrust_min_n - vertical]
        out += _tilt_and_ceiling(np.array([-f[0], -f[1], vertical]))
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
    the ceiling's facets and the tilt polygon lie inside the ball |t| <= T and the tilt cone; the
    polygon's corners reach the ball."""
    t_max = LIMITS.thrust_max_n
    rng = np.random.default_rng(7)
    allowed = 0
    for _ in range(4000):
        thrust = rng.uniform([-t_max, -t_max, 0.0], [t_max, t_max, t_max])
        inside = thrust[2] >= LIMITS.thrust_min_n and max(_tilt_and_ceiling(thrust)) <= 0.0
        if inside:
            allowed += 1
            assert np.linalg.norm(thrust) <= t_max * (1 + 1e-12)
            assert math.atan2(math.hypot(thrust[0], thrust[1]), thrust[2]) <= LIMITS.tilt_max_rad + 1e-12
    assert allowed > 100
    half = math.pi / TILT_SIDES  # between the first two faces' normals
    sin_t, cos_t = math.sin(LIMITS.tilt_max_rad), math.cos(LIMITS.tilt_max_rad)
    corner = t_max * np.array([sin_t * math.cos(half), sin_t * math.sin(half), cos_t])
    assert np.linalg.norm(corner) == pytest.approx(t_max)
    assert max(_tilt_and_ceiling(corner)) == pytest.approx(0.0, abs=1e-9)  # on a face and a facet


@pytest.mark.parametrize("direction_deg", [0.0, 10.0, 22.5, 45.0, 100.0, 200.0, 333.0])
def test_in_every_direction_the_polygon_keeps_all_but_a_sliver_of_the_tilt(direction_deg: float) -> None:
    """At the hover thrust, tilted towards any direction: allowed up to the polygon's worst case
    (tan(tilt_max) cos(pi/S) where a face's middle is: 23.3° of 25° for the octagon, 18.3° for a
    square), refused just past the limit itself."""
    hover = DESIGN.vehicle.mass_kg * DESIGN.vehicle.gravity_m_s2
    phi = math.radians(direction_deg)

    def thrust_at(tilt: float) -> np.ndarray:
        direction = np.array([math.sin(tilt) * math.cos(phi), math.sin(tilt) * math.sin(phi), math.cos(tilt)])
        thrust: np.ndarray = hover * direction
        return thrust

    kept = math.atan(TAN_FACE)
    assert max(_tilt_and_ceiling(thrust_at(kept - 1e-9))) <= 0.0
    assert max(_tilt_and_ceiling(thrust_at(LIMITS.tilt_max_rad + 1e-9))) > 0.0
    assert math.degrees(kept) > 23.2


def test_limits_refuse_what_no_vehicle_can_fly() -> None:
    with pytest.raises(ValueError, match="tilt_max_rad"):
        Limits(1.0, 20.0, math.radians(95.0), 6.0)
    with pytest.raises(ValueError, match="thrust_min_n < thrust_max_n"):
        Limits(5.0, 5.0, 0.3, 6.0)
