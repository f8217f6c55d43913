"""The MPC's limits over its horizon as linear inequalities on the input sequence. Pure.

The constrained variant of the MPC (issue 14, docs/control.md) keeps the closed form's cost and
adds what the closed form ignores until Σ's clamps cut it: thrust bounds, tilt and tilt rate.
Along the horizon the prediction X = M x0 + C U (gateway.control.mpc) makes every predicted force
F(k+i) affine in U. The thrust vector that realises a force is t = m g e3 - (F - b) (NED, the
drag term neglected; b the bias the law adds to F, which no thrust pays for), so with the
vertical thrust t_v = m g - (F_z - b_z):

* thrust floor: ``thrust_min_n <= t_v``;
* tilt: ``n_k . (b_h - F_h) <= tan(tilt_max) cos(pi/S) t_v`` for the S = TILT_SIDES outward
  normals n_k of a regular polygon inside the cone of half-angle tilt_max (F_h, b_h: the
  horizontal parts; the thrust's horizontal part is b_h - F_h), its corners on the cone, so any
  tilt it allows is within the limit and none it refuses is more than a factor cos(pi/S) short of
  it in tangent (an octagon: 42.7° of 45° where a face's middle is, where a square gave 35.3°);
* thrust ceiling: ``t_v + kappa n_k . (b_h - F_h) <= thrust_max_n``, kappa = (1 - cos) /
  (sin cos(pi/S)) of tilt_max: with the polygon above, the convex hull of the level thrust
  (0, 0, T) and the polygon's corners at |t| = T, so every thrust it allows is within |t| <= T and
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

TILT_SIDES = 8
"""Sides of the polygon the tilt cone and the thrust ceiling are cut to (see the module docstring).
A square (4) refused 35.3° where a face's middle is of a 45° limit, the direction a figure-8 along
an axis tilts, and bound the 6x figure-8 in a third of its ticks while the closed form, unlimited,
never tilted past 40°; 8 sides keep 42.7°, at 8 more rows per predicted step."""


def tilt_normals() -> FloatArray:
    """The polygon's outward unit normals (TILT_SIDES, 2) in the horizontal plane, the first along +x."""
    angles = 2.0 * math.pi * np.arange(TILT_SIDES) / TILT_SIDES
    normals: FloatArray = np.stack((np.cos(angles), np.sin(angles)), axis=1)
    return normals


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
    apothem = math.cos(math.pi / TILT_SIDES)
    tan_face = math.tan(limits.tilt_max_rad) * apothem
    kappa = (1.0 - math.cos(limits.tilt_max_rad)) / (math.sin(limits.tilt_max_rad) * apothem)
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
        for nx, ny in tilt_normals():
            n = np.array([-nx, -ny, 0.0])  # n_k . (b_h - F_h) = n . (F - b)
            # n . (F - b) <= tan_face (mg - F_z + b_z)
            add(n + tan_face * ez, zero3, step, tan_face * mg, n + tan_face * ez)
            # mg - (F_z - b_z) + kappa n . (F - b) <= thrust_max
            add(kappa * n - ez, zero3, step, limits.thrust_max_n - mg, kappa * n - ez)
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
