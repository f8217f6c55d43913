"""Unconstrained linear MPC of the paper's eq. 32-35, solved in closed form once per tuning.

The prediction follows the printed matrices: over a horizon of N the cost sums the predicted
errors x_e(k+i|k) for i = 0..N-1 and the inputs that move them, u(k+i|k) for i = 0..N-2
(the printed C has N block rows, the first zero, and N-1 block columns). The input u(k+N-1|k)
that eq. 33 also sums moves no predicted state, so its optimum is its reference value; it is
returned as such so the optimal sequence always has N entries.

Departure from the printed cost, for tracking: the input is penalised as (u - u_d)^T P (u - u_d)
with u_d the feedforward of the reference (u_d = F_d' + beta F_d), and the reference x_d may
change over the horizon (preview). With x_d = 0 and u_d = 0 this is eq. 34 exactly, and the
first move is eq. 35's u = -H^-1 S x_e.

Minimising J = (X - X_d)^T Qbar (X - X_d) + (U - U_d)^T Pbar (U - U_d) with X = M x0 + C U:
    H U = Pbar U_d + C^T Qbar (X_d - M x0),   H = C^T Qbar C + Pbar,
so U = K z for the stacked vector z = [x0, X_d, U_d] and one gain K computed here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gateway.control.model import DiscreteModel
from mhg_geometry.rotations import FloatArray


@dataclass(frozen=True, slots=True)
class PredictionMatrices:
    """X = m @ x0 + c @ U with X stacking x(k+i|k), i = 0..N-1, and U stacking u(k+j|k), j = 0..N-2.

    m: (9N, 9); c: (9N, 3(N-1)).
    """

    m: FloatArray
    c: FloatArray


def prediction_matrices(model: DiscreteModel, horizon: int) -> PredictionMatrices:
    """The printed M and C of Section 4 for ``horizon`` N >= 2."""
    if horizon < 2:
        raise ValueError(f"horizon must be at least 2 (one input that moves a state), got {horizon}")
    n, m_in = model.b.shape
    powers = [np.eye(n)]
    for _ in range(1, horizon):
        powers.append(model.a @ powers[-1])
    m_stack = np.vstack(powers)
    c = np.zeros((n * horizon, m_in * (horizon - 1)))
    for i in range(1, horizon):
        for j in range(i):
            c[n * i : n * (i + 1), m_in * j : m_in * (j + 1)] = powers[i - 1 - j] @ model.b
    return PredictionMatrices(m_stack, c)


@dataclass(frozen=True, slots=True)
class MpcLaw:
    """The closed-form MPC: U = gain @ [x0, X_d.ravel(), U_d[:N-1].ravel()].

    gain: (3(N-1), 9 + 9N + 3(N-1)); hessian: H of eq. 34, (3(N-1), 3(N-1)).
    """

    horizon: int
    period_s: float
    gain: FloatArray
    hessian: FloatArray

    @property
    def feedback_gain(self) -> FloatArray:
        """The (3, 9) state feedback of the first move: u0 = -feedback_gain @ x0 when references are 0."""
        return -self.gain[:3, :9]

    def solve(self, x0: FloatArray, x_ref: FloatArray, u_ref: FloatArray) -> FloatArray:
        """Optimal input sequence (N, 3) from the state x0 (9,), references x_ref (N, 9) and u_ref (N, 3)."""
        sequence: FloatArray = self.solve_batch(x0[None, :], x_ref[None, :, :], u_ref[None, :, :])[0]
        return sequence

    def solve_batch(self, x0: FloatArray, x_ref: FloatArray, u_ref: FloatArray) -> FloatArray:
        """Many independent problems with the same law: x0 (B, 9), x_ref (B, N, 9), u_ref (B, N, 3) -> (B, N, 3)."""
        batch = x0.shape[0]
        n = self.horizon
        z = np.concatenate((x0, x_ref.reshape(batch, 9 * n), u_ref[:, : n - 1, :].reshape(batch, 3 * (n - 1))), axis=1)
        moves = (z @ self.gain.T).reshape(batch, n - 1, 3)
        return np.concatenate((moves, u_ref[:, n - 1 :, :]), axis=1)


def build_mpc(model: DiscreteModel, q: FloatArray, p: FloatArray, horizon: int) -> MpcLaw:
    """Compute the gain once. Raises numpy.linalg.LinAlgError when H is singular."""
    pred = prediction_matrices(model, horizon)
    q_bar = np.kron(np.eye(horizon), q)
    p_bar = np.kron(np.eye(horizon - 1), p)
    ctq = pred.c.T @ q_bar
    hessian = ctq @ pred.c + p_bar
    hessian = 0.5 * (hessian + hessian.T)
    rhs = np.hstack((-ctq @ pred.m, ctq, p_bar))
    gain = np.linalg.solve(hessian, rhs)
    return MpcLaw(horizon, model.period_s, gain, hessian)
