"""The constrained MPC's moves (``controller = "mpc-constrained"``): the closed form's optimum
projected onto the limits by a QP, one warm-started DAQP workspace per vehicle. Pure (no clock).

Per tick and vehicle the closed form gives U* = K z (gateway.control.mpc); when U* keeps every
limit of gateway.control.constraints (G U* <= h), it is the constrained optimum as well and no QP
runs (``QpOutcome.FREE``, most ticks of a gentle flight). Otherwise DAQP minimises
1/2 (U - U*)^T H (U - U*) subject to G U <= h(x0, b). DAQP was chosen by bench/qp_solvers.py (a
dual active-set method, exact on its active set); its workspace keeps the last active set, so the
next tick starts from it: 12 µs a solve (median) against 62 µs from scratch (bench/qp_solvers.py).

When DAQP finds no solution the tick flies the closed form's moves instead, whose excess Σ's
clamps cut as they do for the unconstrained law, and says why:
  * INFEASIBLE: no moves keep every limit (the vehicle is already outside them, e.g. tilted past
    the limit by a gust, and the tilt rate cannot bring it back within one step);
  * LATE: more than ``iteration_limit`` active-set iterations (the closed loops of the bench take
    at most 10). An iteration count bounds the solve's time on any load and keeps the control
    logic free of a clock (DAQP's own ``time_limit`` did not stop a continuous QP in our check);
  * FAILED: any other failure DAQP reports (its exit flag is kept in ``last_exit_flag``).
A failed workspace is set up afresh at the next solve, so one bad tick does not poison the next.
"""

from __future__ import annotations

import enum
from typing import Any

import daqp
import numpy as np

from gateway.control.constraints import HorizonConstraints, Limits, build_constraints
from gateway.control.tuning import ControlDesign
from mhg_geometry.rotations import BoolArray, FloatArray, IntArray

ITERATION_LIMIT = 100
"""Active-set iterations before a solve counts as late (10x the most the bench's loops take)."""
_NO_LOWER_BOUND = -1e30
_DAQP_OPTIMAL, _DAQP_SOFT_OPTIMAL, _DAQP_INFEASIBLE, _DAQP_ITERATION_LIMIT = 1, 2, -1, -4


class QpOutcome(enum.IntEnum):
    """What a constrained tick's moves came from (gateway metrics count each, ``qp:<name>``)."""

    FREE = 0
    """The closed form's moves keep every limit: they are the constrained optimum, no QP ran."""
    SOLVED = 1
    """DAQP's optimum within the limits."""
    INFEASIBLE = 2
    """No moves keep every limit: the closed form's flew (Σ's clamps cut them)."""
    LATE = 3
    """DAQP took more than the iteration limit: the closed form's flew."""
    FAILED = 4
    """DAQP failed otherwise: the closed form's flew."""


class ConstrainedMoves:
    """The QP of ``count`` vehicles flying one design within ``limits``; row i is vehicle i."""

    def __init__(
        self, design: ControlDesign, limits: Limits, count: int, iteration_limit: int = ITERATION_LIMIT
    ) -> None:
        if iteration_limit < 1:
            raise ValueError(f"iteration_limit must be at least 1, got {iteration_limit}")
        self.constraints: HorizonConstraints = build_constraints(design, limits)
        hover = self.constraints.h0
        if hover.min() <= 0.0:
            raise ValueError(
                f"the limits leave the vehicle no hover (a limit row's margin at hover is {hover.min():.3g}): "
                f"the thrust range must hold the weight, thrust_min < m g < thrust_max ({limits})"
            )
        self._gain = np.ascontiguousarray(design.law.gain)
        self._hessian = np.ascontiguousarray(design.law.hessian)
        self._g = np.ascontiguousarray(self.constraints.g)
        self._lower = np.full(self.constraints.rows, _NO_LOWER_BOUND)
        self._iteration_limit = iteration_limit
        self._models: list[Any] = [None] * count
        self.last_exit_flag = np.zeros(count, dtype=np.int64)
        """DAQP's exit flag at each vehicle's last solve (0 until one ran; 1 optimal)."""

    def reset(self, selected: BoolArray) -> None:
        """Forget the warm start of the vehicles set in the mask ``selected`` (B,)."""
        for i in np.flatnonzero(selected).tolist():
            self._models[i] = None

    def moves(self, rows: IntArray, z: FloatArray, bias_n: FloatArray) -> tuple[FloatArray, IntArray]:
        """The move sequences (B, 3(N-1)) for vehicles ``rows`` from their MPC inputs z (B, 9 + 9N +
        3(N-1)) and force biases b (B, 3), and each one's ``QpOutcome`` (B,)."""
        c = self.constraints
        free = z @ self._gain.T
        bounds = c.h0 + z[:, :9] @ c.h_x.T + bias_n @ c.h_b.T  # (B, rows): every vehicle's h at once
        breaking = np.flatnonzero(np.max(free @ self._g.T - bounds, axis=1) > 0.0)
        out = free.copy()
        outcome = np.full(len(rows), QpOutcome.FREE, dtype=np.int64)
        for j in breaking.tolist():
            solved, outcome[j] = self._solve(int(rows[j]), -self._hessian @ free[j], bounds[j])
            if solved is not None:
                out[j] = solved
        return out, outcome

    def _solve(self, i: int, f: FloatArray, h: FloatArray) -> tuple[FloatArray | None, QpOutcome]:
        model = self._models[i]
        if model is None:
            model = daqp.Model()
            model.settings = {"iter_limit": self._iteration_limit}
            flag = model.setup(self._hessian, f, self._g, h, self._lower)[0]
            if flag < 0:
                self.last_exit_flag[i] = flag
                return None, QpOutcome.FAILED
            self._models[i] = model
        else:
            model.update(f=f, bupper=h)
        x, _, flag, _ = model.solve()
        self.last_exit_flag[i] = flag
        if flag in (_DAQP_OPTIMAL, _DAQP_SOFT_OPTIMAL):
            return np.asarray(x, dtype=np.float64), QpOutcome.SOLVED
        self._models[i] = None  # the next solve starts from a fresh workspace
        if flag == _DAQP_INFEASIBLE:
            return None, QpOutcome.INFEASIBLE
        if flag == _DAQP_ITERATION_LIMIT:
            return None, QpOutcome.LATE
        return None, QpOutcome.FAILED
