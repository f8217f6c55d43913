"""The compiled MPC tick (gateway.control.law_kernel through FleetController.update) against the
numpy formulation it replaced (tests/support/numpy_controller.py): two controllers, one stepped by
each, over many ticks of random flight with mixed references, row subsets, per-row times, clamps,
yaw wraps and singular states. Every output and every piece of state agrees."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest

from gateway.config import shipped_vehicle
from gateway.control.controller import FleetController
from gateway.control.setpoints import FleetEstimate, FleetSetpoints
from gateway.control.trajectory import FigureEight, Reference
from gateway.control.tuning import default_tuning
from gateway.references import Hold
from mhg_geometry.rotations import quaternion_from_rotation, rotation_exp, rotation_from_euler
from tests.support import numpy_controller

COUNT = 9


def _references(rng: np.random.Generator) -> list[Reference]:
    out: list[Reference] = []
    for i in range(COUNT):
        if i % 3 == 0:
            out.append(Hold(rng.normal(0.0, 1.0, 3), yaw_rad=float(rng.uniform(-np.pi, np.pi))))
        else:
            out.append(FigureEight(t0_s=float(rng.uniform(0.0, 20.0)), speed=float(rng.choice([1.0, 4.0, 8.0]))))
    return out


def _estimate(rng: np.random.Generator, count: int) -> FleetEstimate:
    quats = []
    for _ in range(count):
        tilt = rng.normal(0.0, 0.4, 3) * np.array([1.0, 1.0, 0.0])
        r = rotation_from_euler(0.0, 0.0, float(rng.uniform(-np.pi, np.pi))) @ rotation_exp(tilt)
        quats.append(quaternion_from_rotation(r) * rng.uniform(0.5, 2.0))  # not unit: the law normalises
    return FleetEstimate(rng.normal(0.0, 1.0, (count, 3)), rng.normal(0.0, 2.0, (count, 3)), np.array(quats))


def _assert_same(a: FleetSetpoints, b: FleetSetpoints) -> None:
    for name in ("body_rates_frd_rad_s", "body_rate_accel_frd_rad_s2", "thrust_n", "thrust_norm", "u_n_s",
                 "u_dot_n_s2", "force_n"):  # fmt: skip
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-9, err_msg=name)
    np.testing.assert_array_equal(a.saturated, b.saturated)
    assert a.sigma is not None and b.sigma is not None
    np.testing.assert_array_equal(a.sigma.singular, b.sigma.singular)
    for name in ("thrust_rate_n_s", "rates_xy_rad_s", "thrust_n", "drag_factor"):
        np.testing.assert_allclose(getattr(a.sigma, name), getattr(b.sigma, name), rtol=1e-9, atol=1e-9, err_msg=name)


def _assert_same_state(a: FleetController, b: FleetController) -> None:
    np.testing.assert_allclose(a.thrust_state_n, b.thrust_state_n, rtol=1e-12)
    np.testing.assert_allclose(a.force_bias_n, b.force_bias_n, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(a._last_time_s, b._last_time_s)
    np.testing.assert_allclose(a._observer, b._observer, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(a._yaw.integral_rad_s, b._yaw.integral_rad_s, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("observer_s", [0.0, 0.3])
@pytest.mark.parametrize("seed", range(4))
def test_kernel_matches_numpy_over_many_ticks(seed: int, observer_s: float) -> None:
    """With and without the disturbance observer (and the position integral on in both)."""
    rng = np.random.default_rng(seed)
    tuning = replace(default_tuning(), disturbance_time_constant_s=observer_s, position_integral_per_s2=2.0)
    compiled = FleetController(shipped_vehicle("iris"), tuning, COUNT)
    compiled.reset(rng.uniform(2.0, 30.0, COUNT))  # some thrusts at the clamps
    oracle = copy.deepcopy(compiled)
    references = _references(rng)
    saturated = singular = 0
    for tick in range(60):
        now = 0.0625 * tick
        if tick % 4 == 3:  # a subset of rows, each at its own time
            rows = np.sort(rng.choice(COUNT, size=4, replace=False))
            times: float | np.ndarray = now + rng.uniform(-0.01, 0.01, 4)
        else:
            rows, times = None, now
        count = COUNT if rows is None else len(rows)
        estimate = _estimate(rng, count)
        if tick == 10:
            # Level and sinking at 2 / c̄: 1 - c̄ V_z = -1 is below its bound, Σ is singular.
            estimate.q_wxyz_body_to_ned[0] = [1.0, 0.0, 0.0, 0.0]
            estimate.velocity_ned_m_s[0] = [0.0, 0.0, 2.0 / compiled.drag_cbar_s_per_m]
        picked = references if rows is None else [references[i] for i in rows]
        a = compiled.update(estimate, picked, times, rows)
        b = numpy_controller.update(oracle, estimate, picked, times, rows)
        _assert_same(a, b)
        _assert_same_state(compiled, oracle)
        saturated += int(a.saturated.sum())
        assert a.sigma is not None
        singular += int(a.sigma.singular.sum())
    assert saturated > 0 and singular > 0  # the clamps and the singular branch were exercised
    assert (np.abs(compiled.force_bias_n - compiled._bias_n).max() > 0.1) == (observer_s > 0)  # b̂ moved


@pytest.mark.parametrize("second", [[0.0] * 4, [np.nan, 0.0, 0.0, 1.0], [np.inf, 0.0, 0.0, 0.0]])
def test_a_quaternion_without_direction_is_refused(second: list[float]) -> None:
    law = FleetController(shipped_vehicle("iris"), default_tuning(), 2)
    estimate = FleetEstimate(np.zeros((2, 3)), np.zeros((2, 3)), np.array([[1.0, 0.0, 0.0, 0.0], second]))
    with pytest.raises(ValueError, match="no direction"):
        law.update(estimate, [Hold(np.zeros(3)), Hold(np.zeros(3))], 0.0)


@pytest.mark.parametrize("field", ["position", "velocity"])
def test_a_non_finite_row_of_the_batch_is_refused(field: str) -> None:
    law = FleetController(shipped_vehicle("iris"), default_tuning(), 3)
    position, velocity = np.zeros((3, 3)), np.zeros((3, 3))
    (position if field == "position" else velocity)[2, 1] = np.inf
    estimate = FleetEstimate(position, velocity, np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)))
    with pytest.raises(ValueError, match="not finite"):
        law.update(estimate, [Hold(np.zeros(3))] * 3, 0.0)
