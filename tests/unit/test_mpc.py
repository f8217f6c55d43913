"""The MPC gain against an independent least-squares solution of the same cost, and its model."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from gateway.control.model import Discretisation, continuous_model, discretise
from gateway.control.mpc import build_mpc, prediction_matrices
from gateway.control.tuning import default_tuning, design, paper_tuning
from gateway.control.vehicle import ThrustCurve, VehicleParams

G = 9.80665


def _vehicle(mass: float, cbar: float = 0.02) -> VehicleParams:
    return VehicleParams("test", mass, cbar, ThrustCurve(3.0 * mass * G, 1.0))


def _rollout(a: np.ndarray, b: np.ndarray, x0: np.ndarray, moves: np.ndarray, horizon: int) -> np.ndarray:
    """States x(k+i|k), i = 0..N-1, by stepping the model (no prediction matrices)."""
    xs = [x0]
    for j in range(horizon - 1):
        xs.append(a @ xs[-1] + b @ moves[j])
    return np.array(xs)


def test_zoh_matches_integrating_the_continuous_model() -> None:
    a, b = continuous_model(0.7, 0.03, 0.4, G)
    model = discretise(a, b, 0.0625, Discretisation.ZOH)
    x0, u = np.arange(9.0), np.array([0.3, -0.2, 0.5])
    steps = 20000
    h = 0.0625 / steps
    x = x0.copy()
    for _ in range(steps):
        x = x + h * (a @ x + b @ u)
    np.testing.assert_allclose(model.a @ x0 + model.b @ u, x, rtol=1e-4, atol=1e-6)


def test_euler_is_remark_1() -> None:
    a, b = continuous_model(0.7, 0.03, 0.4, G)
    model = discretise(a, b, 0.05, Discretisation.EULER)
    np.testing.assert_array_equal(model.a, np.eye(9) + 0.05 * a)
    np.testing.assert_array_equal(model.b, 0.05 * b)


def test_prediction_matrices_match_a_rollout() -> None:
    a, b = continuous_model(0.5, 0.02, 0.1, G)
    model = discretise(a, b, 0.0625, Discretisation.ZOH)
    pred = prediction_matrices(model, 6)
    rng = np.random.default_rng(0)
    x0, moves = rng.normal(size=9), rng.normal(size=(5, 3))
    np.testing.assert_allclose(pred.m @ x0 + pred.c @ moves.ravel(), _rollout(model.a, model.b, x0, moves, 6).ravel())
    np.testing.assert_array_equal(pred.c[:9], 0.0)


@pytest.mark.parametrize("mass", [0.03, 0.5, 1.5])
def test_gain_equals_an_independent_least_squares_solution(mass: float) -> None:
    d = design(_vehicle(mass), default_tuning())
    n = d.tuning.horizon
    scale = np.concatenate((np.ones(6), np.full(3, 1.0 / mass)))
    q = d.tuning.q * np.outer(scale, scale)
    p = d.tuning.p / mass**2
    rng = np.random.default_rng(int(mass * 100))
    x0, x_ref, u_ref = rng.normal(size=9), rng.normal(size=(n, 9)), rng.normal(size=(n, 3))
    # Least squares on the rolled-out cost: columns are the responses to each unit move.
    base = _rollout(d.model.a, d.model.b, x0, np.zeros((n - 1, 3)), n).ravel()
    cols = []
    for k in range(3 * (n - 1)):
        e = np.zeros(3 * (n - 1))
        e[k] = 1.0
        cols.append(_rollout(d.model.a, d.model.b, np.zeros(9), e.reshape(n - 1, 3), n).ravel())
    c = np.array(cols).T
    wq = np.kron(np.eye(n), scipy.linalg.sqrtm(q).real)
    wp = np.kron(np.eye(n - 1), scipy.linalg.sqrtm(p).real)
    lhs = np.vstack((wq @ c, wp))
    rhs = np.concatenate((wq @ (x_ref.ravel() - base), wp @ u_ref[: n - 1].ravel()))
    expected, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
    got = d.law.solve(x0, x_ref, u_ref)
    np.testing.assert_allclose(got[: n - 1].ravel(), expected, rtol=1e-7, atol=1e-9)
    np.testing.assert_array_equal(got[n - 1], u_ref[n - 1])


def test_paper_solution_is_stationary_for_its_indefinite_cost() -> None:
    """Q is indefinite, so no least squares form exists; the gradient of eq. 34 vanishes instead."""
    d = design(_vehicle(0.03, 0.01), paper_tuning())
    n = d.tuning.horizon
    rng = np.random.default_rng(5)
    x0, x_ref, u_ref = rng.normal(size=9), rng.normal(size=(n, 9)), rng.normal(size=(n, 3))

    def cost(moves: np.ndarray) -> float:
        err = _rollout(d.model.a, d.model.b, x0, moves.reshape(n - 1, 3), n) - x_ref
        du = moves.reshape(n - 1, 3) - u_ref[: n - 1]
        return float(sum(e @ d.tuning.q @ e for e in err) + sum(w @ d.tuning.p @ w for w in du))

    best = d.law.solve(x0, x_ref, u_ref)[: n - 1].ravel()
    h = 1e-5
    grad = [(cost(best + h * e) - cost(best - h * e)) / (2 * h) for e in np.eye(best.size)]
    assert np.max(np.abs(grad)) < 1e-5 * max(1.0, abs(cost(best)))


def test_consistent_reference_is_tracked_by_its_own_feedforward() -> None:
    """If the reference obeys the model, the optimal inputs are exactly the reference's."""
    d = design(_vehicle(0.5), default_tuning())
    n = d.tuning.horizon
    rng = np.random.default_rng(2)
    u_ref = rng.normal(size=(n, 3))
    x_ref = _rollout(d.model.a, d.model.b, rng.normal(size=9), u_ref, n)
    np.testing.assert_allclose(d.law.solve(x_ref[0], x_ref, u_ref), u_ref, atol=1e-9)


def test_batch_solve_equals_one_by_one() -> None:
    law = design(_vehicle(1.5), default_tuning()).law
    n = law.horizon
    rng = np.random.default_rng(9)
    x0, x_ref, u_ref = rng.normal(size=(7, 9)), rng.normal(size=(7, n, 9)), rng.normal(size=(7, n, 3))
    batch = law.solve_batch(x0, x_ref, u_ref)
    for i in range(7):
        np.testing.assert_allclose(batch[i], law.solve(x0[i], x_ref[i], u_ref[i]), atol=1e-12)


def test_horizon_of_one_is_refused() -> None:
    a, b = continuous_model(0.5, 0.02, 0.1, G)
    with pytest.raises(ValueError, match="at least 2"):
        build_mpc(discretise(a, b, 0.1, Discretisation.ZOH), np.eye(9), np.eye(3), 1)
