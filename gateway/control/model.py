"""The feedback-linearised translational model of the paper's eq. 31, and its discretisations.

Per axis the state is [zeta, v, F] (position m, velocity m/s, exogenous force N) with input u
(N/s): zeta' = v, v' = F/m - g c̄ v, F' = -beta F + u. The 9-state system stacks the three axes
in the paper's order [zeta_xyz, v_xyz, F_xyz] with the 3-vector u.

Two discretisations: the exact zero-order hold (what a setpoint held for one period really does)
and the paper's Euler form of Remark 1 (A_d = I + A dt, B_d = B dt), kept for fidelity to the
paper's preset.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
import scipy.linalg

from mhg_geometry.rotations import FloatArray

STATE_DIM = 9
INPUT_DIM = 3


class Discretisation(Enum):
    """How the continuous model becomes the MPC's prediction model."""

    ZOH = "zoh"
    EULER = "euler"


@dataclass(frozen=True, slots=True)
class DiscreteModel:
    """x[k+1] = a @ x[k] + b @ u[k] for a period of period_s seconds (a: 9x9, b: 9x3)."""

    a: FloatArray
    b: FloatArray
    period_s: float


def axis_matrices(
    mass_kg: float, drag_cbar_s_per_m: float, beta_per_s: float, gravity_m_s2: float
) -> tuple[FloatArray, FloatArray]:
    """Continuous (A, B) of one axis, shapes (3, 3) and (3, 1): eq. 31."""
    a = np.array(
        [
            [0.0, 1.0, 0.0],
            [0.0, -gravity_m_s2 * drag_cbar_s_per_m, 1.0 / mass_kg],
            [0.0, 0.0, -beta_per_s],
        ]
    )
    b = np.array([[0.0], [0.0], [1.0]])
    return a, b


def continuous_model(
    mass_kg: float, drag_cbar_s_per_m: float, beta_per_s: float, gravity_m_s2: float
) -> tuple[FloatArray, FloatArray]:
    """Continuous (A, B) of the 9-state system, shapes (9, 9) and (9, 3)."""
    a_axis, b_axis = axis_matrices(mass_kg, drag_cbar_s_per_m, beta_per_s, gravity_m_s2)
    return np.kron(a_axis, np.eye(3)).astype(np.float64), np.kron(b_axis, np.eye(3)).astype(np.float64)


def discretise(a: FloatArray, b: FloatArray, period_s: float, method: Discretisation) -> DiscreteModel:
    """Discretise (A, B) for a hold of ``period_s``."""
    if not period_s > 0:
        raise ValueError(f"period_s must be positive, got {period_s}")
    n, m = b.shape
    if method is Discretisation.EULER:
        return DiscreteModel(np.eye(n) + a * period_s, b * period_s, period_s)
    augmented = np.zeros((n + m, n + m))
    augmented[:n, :n] = a
    augmented[:n, n:] = b
    phi = scipy.linalg.expm(augmented * period_s)
    return DiscreteModel(phi[:n, :n], phi[:n, n:], period_s)
