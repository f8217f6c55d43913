"""The constrained MPC (controller = "mpc-constrained"): the closed form where the limits hold, the
limits kept where they would not, and the closed form again, counted, when the QP fails."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from gateway.config import shipped_vehicle
from gateway.control.constrained import ConstrainedMoves, QpOutcome
from gateway.control.constraints import Limits
from gateway.control.controller import Controller, FleetController
from gateway.control.setpoints import Estimate, FleetEstimate, Setpoint
from gateway.control.tuning import default_tuning, design
from gateway.references import Hold
from tests.support.closed_loop import plant_for
from tests.support.plant import PlantState, ReferencePlant

VEHICLE = shipped_vehicle("iris")
TILT_DEG = 35.0
TUNING = replace(default_tuning(), max_tilt_rad=math.radians(TILT_DEG))
DESIGN = design(VEHICLE, TUNING)


def _tilt_deg(q_wxyz: np.ndarray) -> float:
    w, x, y, z = q_wxyz / np.linalg.norm(q_wxyz)
    return math.degrees(math.acos(min(1.0, w * w - x * x - y * y + z * z)))


def test_within_the_limits_it_flies_the_closed_form_without_a_solve() -> None:
    """Near hover no limit binds: every output and all state equal the closed form's, every tick FREE."""
    rng = np.random.default_rng(2)
    constrained = FleetController(VEHICLE, TUNING, 3, constrained=True)
    closed = FleetController(VEHICLE, TUNING, 3)
    references = [Hold(rng.normal(0.0, 0.02, 3) + np.array([0.0, 0.0, -1.0])) for _ in range(3)]
    for tick in range(40):
        estimate = FleetEstimate(
            rng.normal(0.0, 0.01, (3, 3)) + np.array([0.0, 0.0, -1.0]),
            rng.normal(0.0, 0.02, (3, 3)),
            np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)) + np.hstack((np.zeros((3, 1)), rng.normal(0.0, 0.01, (3, 3)))),
        )
        a = constrained.update(estimate, references, 0.0625 * tick)
        b = closed.update(estimate, references, 0.0625 * tick)
        assert a.qp is not None and b.qp is None
        assert set(a.qp.tolist()) == {QpOutcome.FREE}
        for name in ("body_rates_frd_rad_s", "body_rate_accel_frd_rad_s2", "thrust_n", "u_n_s", "u_dot_n_s2"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-9, err_msg=name)
    np.testing.assert_allclose(constrained.thrust_state_n, closed.thrust_state_n, rtol=1e-12)
    np.testing.assert_allclose(constrained.force_bias_n, closed.force_bias_n, rtol=1e-9, atol=1e-12)


def _fly_step(kind: str) -> tuple[float, float, dict[QpOutcome | None, int]]:
    """A true 2 m step (the reference jumps) on the reference plant: the largest tilt (deg), the
    error at the end (m, inf once the plant has left the sky) and the ticks by QP outcome."""
    controller = Controller(VEHICLE, TUNING, kind)
    plant = ReferencePlant(plant_for(VEHICLE), PlantState(np.array([0.0, 0.0, -1.0]), np.zeros(3)))
    target = Hold(np.array([2.0, 0.0, -1.0]))
    max_tilt, outcomes = 0.0, dict[QpOutcome | None, int]()
    for _ in range(round(6.0 / controller.period_s)):
        s = plant.state
        if not np.all(np.abs(s.position_ned_m) < 50.0):
            return max_tilt, math.inf, outcomes
        max_tilt = max(max_tilt, _tilt_deg(s.q_wxyz))
        out = controller.update(Estimate(s.position_ned_m, s.velocity_ned_m_s, s.q_wxyz), target, plant.time_s)
        assert isinstance(out, Setpoint)
        outcomes[out.qp] = outcomes.get(out.qp, 0) + 1
        plant.command(out.body_rates_frd_rad_s, out.body_rate_accel_frd_rad_s2, out.thrust_norm)
        plant.advance(controller.period_s)
    return max_tilt, float(np.linalg.norm(plant.state.position_ned_m - target.position_ned_m)), outcomes


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the closed form's flight overflows as it tumbles
def test_a_true_two_metre_step_tumbles_the_closed_form_and_not_the_constrained_law() -> None:
    """Why the variant exists: the closed form answers a 2 m jump of the reference with a tilt
    far past 90 degrees and loses the vehicle; the constrained law keeps its tilt limit (the plan's
    force, so the plant's tilt within a few degrees of it) and arrives."""
    closed_tilt, closed_error, _ = _fly_step("mpc")
    assert closed_tilt > 90.0 or math.isinf(closed_error), (closed_tilt, closed_error)
    tilt, error, outcomes = _fly_step("mpc-constrained")
    assert tilt < TILT_DEG + 3.0, tilt
    assert error < 0.05, error
    assert outcomes.get(QpOutcome.SOLVED, 0) > 5 and outcomes.get(QpOutcome.FREE, 0) > 5, outcomes
    assert set(outcomes) <= {QpOutcome.SOLVED, QpOutcome.FREE}, outcomes


def _step_inputs() -> tuple[np.ndarray, np.ndarray]:
    """z and b of the first tick of a 2 m step from hover (the closed form breaks the limits)."""
    n = DESIGN.tuning.horizon
    x_ref = np.zeros((n, 9))
    x_ref[:, 0] = 2.0
    z = np.concatenate((np.zeros(9), x_ref.ravel(), np.zeros(3 * (n - 1))))
    return z[None, :], np.zeros((1, 3))


def test_a_solve_that_runs_late_flies_the_closed_form_and_says_so() -> None:
    z, bias = _step_inputs()
    late = ConstrainedMoves(DESIGN, Limits.of(DESIGN, TUNING.max_tilt_rad), 1, iteration_limit=1)
    moves, outcome = late.moves(np.array([0]), z, bias)
    assert outcome.tolist() == [QpOutcome.LATE]
    np.testing.assert_allclose(moves[0], DESIGN.law.gain @ z[0])
    good = ConstrainedMoves(DESIGN, Limits.of(DESIGN, TUNING.max_tilt_rad), 1)
    solved, outcome = good.moves(np.array([0]), z, bias)
    assert outcome.tolist() == [QpOutcome.SOLVED]
    assert good.constraints.violation(solved[0], z[0, :9], bias[0]) < 1e-5
    assert good.constraints.violation(moves[0], z[0, :9], bias[0]) > 1.0


def test_no_moves_within_the_limits_is_infeasible_and_flies_the_closed_form() -> None:
    """A force state far past the tilt limit (a vehicle thrown over) cannot be brought inside it at
    the next step at the limited tilt rate."""
    z, bias = _step_inputs()
    z = z.copy()
    z[0, 6] = 3.0 * VEHICLE.mass_kg * VEHICLE.gravity_m_s2  # F_x: three weights sideways
    qp = ConstrainedMoves(DESIGN, Limits.of(DESIGN, TUNING.max_tilt_rad), 1)
    moves, outcome = qp.moves(np.array([0]), z, bias)
    assert outcome.tolist() == [QpOutcome.INFEASIBLE]
    assert qp.last_exit_flag.tolist() == [-1]
    np.testing.assert_allclose(moves[0], DESIGN.law.gain @ z[0])


def test_limits_without_a_hover_are_refused() -> None:
    weak = design(VEHICLE, replace(TUNING, thrust_norm_max=0.2))  # the largest thrust below the weight
    assert Limits.of(weak, TUNING.max_tilt_rad).thrust_max_n < VEHICLE.hover_thrust_n
    with pytest.raises(ValueError, match="no hover"):
        ConstrainedMoves(weak, Limits.of(weak, TUNING.max_tilt_rad), 1)


def test_in_a_fleet_only_the_vehicles_past_a_limit_are_solved() -> None:
    """Rows are independent: the one asked for a 2 m jump is held to the limits, the two hovering
    ones fly their closed form, row for row as a fleet of one would."""
    hover = np.array([0.0, 0.0, -1.0])
    references = [Hold(hover), Hold(hover + np.array([2.0, 0.0, 0.0])), Hold(hover)]
    estimate = FleetEstimate(np.tile(hover, (3, 1)), np.zeros((3, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)))
    fleet = FleetController(VEHICLE, TUNING, 3, constrained=True)
    out = fleet.update(estimate, references, 0.0)
    assert out.qp is not None and out.qp.tolist() == [QpOutcome.FREE, QpOutcome.SOLVED, QpOutcome.FREE]
    for j in range(3):
        alone = FleetController(VEHICLE, TUNING, 1, constrained=True)
        one = FleetEstimate(estimate.position_ned_m[j : j + 1], estimate.velocity_ned_m_s[j : j + 1],
                            estimate.q_wxyz_body_to_ned[j : j + 1])  # fmt: skip
        single = alone.update(one, references[j : j + 1], 0.0)
        np.testing.assert_allclose(out.u_n_s[j], single.u_n_s[0], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(out.body_rates_frd_rad_s[j], single.body_rates_frd_rad_s[0], rtol=1e-9, atol=1e-9)
