"""The MPC's limits over its horizon as linear inequalities on the input sequence. Pure.

The constrained variant of the MPC (issue 14, docs/control.md) keeps the closed form's cost and
adds what the closed form ignores until Σ's clamps cut it: thrust bounds, tilt and tilt rate.
Along the horizon the prediction X = M x0 + C U (gateway.control.mpc) makes every predicted force
F(k+i) affine in U. The thrust vector that realises a force is t = m g e3 - (F - b) (NED, the
drag term neglected; b the bias the law adds to F, which no thrust pays for), so with the
vertical thrust t_v = m g - (F_z - b_z):

* thrust floor: ``thrust_min_n <= t_v``;
* tilt: ``|F_x - b_x|, |F_y - b_y| <= tan(tilt_max) / sqrt(2) t_v`` (a square inside the cone
  of half-angle tilt_max, so any corner it allows is within the limit);
* thrust ceiling: ``t_v + kappa |F_a - b_a| <= thrust_max_n`` for a = x, y, kappa = (1 - cos) /
  (sin / sqrt(2)) of tilt_max: with the square above, the convex hull of the level thrust
  (0, 0, T) and the square's corners at |t| = T, so every thrust it allows is within |t| <= T and
  a level vehicle keeps all of it (a flat t_v <= T cos(tilt_max) would give away 29% at 45°);
* tilt rate: ``|Ḟ_x|, |Ḟ_y| <= tilt_rate_max t_v``, Ḟ = u - beta F the model's force rate (a
  small-angle bound: t sin(theta) changes at t_v theta' near level).

for the predicted forces F(k+1)..F(k+N-1) and the moves u(k)..u(k+N-2). That is G U <= h, with G
fixed for a design and h = h0 + h_x @ x0 + h_b @ b. The constrained optimum minimises
1/2 (U - U*)^T H (U - U*) over that set, U* the closed form's: the same cost, shifted by a
constant. bench/qp_solvers.py times the solvers that could take it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gateway.control.model import INPUT_DIM, STATE_DIM
from gateway.control.mpc import prediction_matrices
from gateway.control.tuning import ControlDesign
from mhg_geometry.rotations import FloatArray

FORCE_ROWS = slice(6, 9)
"""Where F sits in the 9-state [zeta_xyz, v_xyz, F_xyz]."""


@dataclass(frozen=True, slots=True)
class Limits:
    """What the vehicle may do: thrust (N), tilt (rad) and tilt rate (rad/s)."""

    thrust_min_n: float
    thrust_max_n: float
    tilt_max_rad: float
    tilt_rate_max_rad_s: float

    def __post_init__(self) -> None:
        if not 0.0 <= self.thrust_min_n < self.thrust_max_n:
            raise ValueError(f"need 0 <= thrust_min_n < thrust_max_n, got {self.thrust_min_n}, {self.thrust_max_n}")
        if not 0.0 < self.tilt_max_rad < math.pi / 2:
            raise ValueError(f"tilt_max_rad must lie in (0, pi/2), got {self.tilt_max_rad}")
        if not self.tilt_rate_max_rad_s > 0.0:
            raise ValueError(f"tilt_rate_max_rad_s must be positive, got {self.tilt_rate_max_rad_s}")

    @classmethod
    def of(cls, design: ControlDesign, tilt_max_rad: float) -> Limits:
        """The tuning's thrust range (through the vehicle's thrust curve) and tilt-rate clamp."""
        curve, tuning = design.vehicle.thrust_curve, design.tuning
        return cls(
            curve.thrust_n(tuning.thrust_norm_min),
            curve.thrust_n(tuning.thrust_norm_max),
            tilt_max_rad,
            tuning.max_tilt_rate_rad_s,
        )


@dataclass(frozen=True, slots=True)
class HorizonConstraints:
    """G U <= h0 + h_x @ x0 + h_b @ b over one horizon (see the module docstring).

    g: (rows, 3(N-1)); h0: (rows,); h_x: (rows, 9); h_b: (rows, 3)."""

    g: FloatArray
    h0: FloatArray
    h_x: FloatArray
    h_b: FloatArray

    @property
    def rows(self) -> int:
        return int(self.g.shape[0])

    def bounds(self, x0: FloatArray, bias_n: FloatArray) -> FloatArray:
        """h for the state x0 (9,) and the bias b (3,) of this tick."""
        h: FloatArray = self.h0 + self.h_x @ x0 + self.h_b @ bias_n
        return h

    def violation(self, moves: FloatArray, x0: FloatArray, bias_n: FloatArray) -> float:
        """The largest excess of G U over h (<= 0: every limit holds), for moves U (N-1, 3) or (3(N-1),)."""
        return float(np.max(self.g @ np.ravel(moves) - self.bounds(x0, bias_n)))


def build_constraints(design: ControlDesign, limits: Limits) -> HorizonConstraints:
    """The rows of G U <= h for the design's model and horizon, built once per design."""
    model, horizon = design.model, design.tuning.horizon
    mass, g0, beta = design.vehicle.mass_kg, design.vehicle.gravity_m_s2, design.tuning.beta_per_s
    pred = prediction_matrices(model, horizon)
    moves = INPUT_DIM * (horizon - 1)
    tan_box = math.tan(limits.tilt_max_rad) / math.sqrt(2.0)
    kappa = (1.0 - math.cos(limits.tilt_max_rad)) / (math.sin(limits.tilt_max_rad) / math.sqrt(2.0))
    rate = limits.tilt_rate_max_rad_s
    rows_g: list[FloatArray] = []
    rows_h0: list[float] = []
    rows_hx: list[FloatArray] = []
    rows_hb: list[FloatArray] = []

    def add(coeff_f: FloatArray, coeff_u: FloatArray, step: int, const: float, coeff_b: FloatArray) -> None:
        """coeff_f . F(k+step) + coeff_u . u(k+step) <= const + coeff_b . b, as a row of G U <= h."""
        f_rows = pred.c[STATE_DIM * step + 6 : STATE_DIM * step + 9]  # F(k+step) = m_f x0 + c_f U
        f_free = pred.m[STATE_DIM * step + 6 : STATE_DIM * step + 9]
        g_row = coeff_f @ f_rows
        if step < horizon - 1:
            g_row = g_row.copy()
            g_row[INPUT_DIM * step : INPUT_DIM * (step + 1)] += coeff_u
        rows_g.append(g_row)
        rows_h0.append(const)
        rows_hx.append(-(coeff_f @ f_free))
        rows_hb.append(coeff_b)

    zero3 = np.zeros(3)
    ez = np.array([0.0, 0.0, 1.0])
    mg = mass * g0
    for step in range(1, horizon):
        # t_v = mg - F_z + b_z >= thrust_min: F_z - b_z <= mg - thrust_min.
        add(ez, zero3, step, mg - limits.thrust_min_n, ez)
        for axis in (0, 1):
            e = np.zeros(3)
            e[axis] = 1.0
            for sign in (1.0, -1.0):
                # sign (F_a - b_a) <= tan_box (mg - F_z + b_z)
                add(sign * e + tan_box * ez, zero3, step, tan_box * mg, sign * e + tan_box * ez)
                # mg - (F_z - b_z) + kappa sign (F_a - b_a) <= thrust_max
                add(kappa * sign * e - ez, zero3, step, limits.thrust_max_n - mg, kappa * sign * e - ez)
    for step in range(horizon - 1):
        for axis in (0, 1):
            e = np.zeros(3)
            e[axis] = 1.0
            for sign in (1.0, -1.0):
                # sign (u_a - beta F_a) <= rate (mg - F_z + b_z)
                add(-sign * beta * e + rate * ez, sign * e, step, rate * mg, rate * ez)
    return HorizonConstraints(
        np.array(rows_g).reshape(-1, moves), np.array(rows_h0), np.array(rows_hx), np.array(rows_hb)
    )
