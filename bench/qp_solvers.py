"""Benchmark QP solvers on the constrained MPC's problem: which one the constrained variant should use.

The problem (gateway/control/constraints.py): the default tuning's horizon (N = 12, 33 moves) on
the iris, the closed form's cost 1/2 (U - U*)^T H (U - U*), and its limits (the thrust floor and
ceiling, a 25 degree tilt, the tuning's tilt rate; how many is printed as ``limits``) as
G U <= h(x0). The problems are the ticks of a closed loop on the prediction model itself: a 2 m
step from hover (the unconstrained law tilts far past 25 degrees), then a 6x-speed figure-8, each
tick flying the reference solver's first move. Every solver then
solves the same sequence, warm-started from its previous answer where its API allows, with the
matrices set up once (only q and h change from tick to tick); DAQP twice, cold (``daqp.solve``) and
through its warm workspace (``daqp-warm``, what the constrained MPC flies).

Prints JSON Lines per solver: solve_us_median, solve_us_p99, distance_to_daqp_ppm (the largest
distance of its U from DAQP's, the reference: an active-set method, exact on the active set it
finds, relative to |U*|, in parts per million), failures (no solution, or a limit exceeded by more
than 1e-4 of its scale), and ratio_median_over_closed_form (its median over the closed form's
matvec, timed in the same run: the baseline). Goal (issue 14): median <= 0.5 ms, p99 <= 2 ms.
Solvers not installed are named on stderr and left out (``pip install -e '.[qp-bench]'``; DAQP is
a dependency of the gateway).
Run: python bench/qp_solvers.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import math
import platform
import sys
import time
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from gateway.config import shipped_vehicle
from gateway.control.constraints import HorizonConstraints, Limits, build_constraints
from gateway.control.trajectory import FigureEight
from gateway.control.tuning import ControlDesign, default_tuning, design
from mhg_geometry.rotations import FloatArray
from stack.bench_output import emitter, time_us

_emit = emitter("qp_solvers")
TILT_MAX_RAD = math.radians(25.0)
INFINITY = 1e20
Solve = Callable[[FloatArray, FloatArray], FloatArray | None]
"""(q, h) -> U, or None when the solver reports no solution."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="passes over the problem sequence per solver")
    args = parser.parse_args(argv)
    d = design(shipped_vehicle("iris"), default_tuning())
    c = build_constraints(d, Limits.of(d, TILT_MAX_RAD))
    h_mat = d.law.hessian
    problems, reference, optima = _closed_loop_problems(d, c)
    context = {
        "horizon": d.tuning.horizon,
        "moves": h_mat.shape[0],
        "limits": c.rows,
        "problems": len(problems),
        "active_problems": int(sum(np.max(c.g @ u - h) > 0 for (_, h), u in zip(problems, optima, strict=True))),
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
    z = np.random.default_rng(0).normal(size=d.law.gain.shape[1])
    closed_form = float(np.median(time_us(lambda: d.law.gain @ z, 2000)))
    _emit("closed_form", "solve_us_median", closed_form, "us", **context)
    for name, factory in SOLVERS.items():
        try:
            solve = factory(h_mat, c)
        except ImportError as err:
            print(f"bench/qp_solvers.py: {name} left out: {err}", file=sys.stderr)
            continue
        times: list[float] = []
        errors: list[float] = []
        failures = 0
        for _ in range(args.repeats):
            for (q, h), want, free in zip(problems, reference, optima, strict=True):
                start = time.perf_counter_ns()
                got = solve(q, h)
                times.append((time.perf_counter_ns() - start) / 1e3)
                if got is None or np.max(c.g @ got - h) > 1e-4 * max(1.0, float(np.max(np.abs(h)))):
                    failures += 1
                    continue
                errors.append(float(np.linalg.norm(got - want) / max(1.0, float(np.linalg.norm(free)))))
        med, p99 = float(np.median(times)), float(np.percentile(times, 99))
        extra = {"solver_version": _version(name), **context}
        _emit(name, "solve_us_median", med, "us", **extra)
        _emit(name, "solve_us_p99", p99, "us", **extra)
        if name != "daqp":
            _emit(name, "distance_to_daqp_ppm", 1e6 * max(errors) if errors else math.nan, "ppm", **extra)
        _emit(name, "failures", float(failures), "problems", **extra)
        _emit(name, "ratio_median_over_closed_form", med / closed_form, "ratio", **extra)
    return 0


def _closed_loop_problems(
    d: ControlDesign, c: HorizonConstraints
) -> tuple[list[tuple[FloatArray, FloatArray]], list[FloatArray], list[FloatArray]]:
    """(q, h) of each tick, the reference solver's U and the closed form's U*, along a closed loop
    on the prediction model: a 2 m step from hover, then a 6x figure-8 about where it ends."""
    n, period = d.tuning.horizon, d.tuning.period_s
    mass, g_c = d.vehicle.mass_kg, d.vehicle.gravity_m_s2 * d.drag_cbar_s_per_m
    reference_solve = _daqp(d.law.hessian, c)
    eight = FigureEight(t0_s=3.0, center_ned_m=np.array([1.4, 0.0, -1.0]), speed=6.0)  # starts where the step ends
    x = np.zeros(9)
    x[2] = -1.0
    problems, answers, optima = [], [], []
    for tick in range(int(8.0 / period)):
        t = tick * period
        x_ref, u_ref = np.zeros((n, 9)), np.zeros((n, 3))
        if t < 3.0:
            x_ref[:, 0], x_ref[:, 2] = 2.0, -1.0
        else:
            window = eight.preview(t + np.arange(n, dtype=np.float64) * period)
            force = mass * (window.acceleration_ned_m_s2 + g_c * window.velocity_ned_m_s)
            x_ref[:, :3], x_ref[:, 3:6], x_ref[:, 6:] = window.position_ned_m, window.velocity_ned_m_s, force
            u_ref = mass * (window.jerk_ned_m_s3 + g_c * window.acceleration_ned_m_s2) + d.tuning.beta_per_s * force
        free = d.law.solve(x, x_ref, u_ref)[: n - 1].ravel()
        q, h = -d.law.hessian @ free, c.bounds(x, np.zeros(3))
        answer = reference_solve(q, h)
        if answer is None:
            raise RuntimeError(f"the reference solver found no solution at tick {tick}")
        problems.append((q, h))
        answers.append(answer)
        optima.append(free)
        x = d.model.a @ x + d.model.b @ answer[:3]
    return problems, answers, optima


def _version(name: str) -> str:
    return importlib.metadata.version(name.split("-", maxsplit=1)[0])


def _daqp(h_mat: FloatArray, c: HorizonConstraints) -> Solve:
    """DAQP: a dual active-set method for small dense QPs; ``daqp.solve`` sets up each time (cold)."""
    daqp = importlib.import_module("daqp")

    lower = np.full(c.rows, -INFINITY)
    h_c = np.ascontiguousarray(h_mat)
    g_c = np.ascontiguousarray(c.g)

    def solve(q: FloatArray, h: FloatArray) -> FloatArray | None:
        x, _, exitflag, _ = daqp.solve(h_c, q, g_c, h, lower)
        return np.asarray(x) if exitflag == 1 else None

    return solve


def _daqp_warm(h_mat: FloatArray, c: HorizonConstraints) -> Solve:
    """DAQP through its workspace (``daqp.Model``), set up once: each solve starts from the last
    active set. What the constrained MPC flies (gateway/control/constrained.py)."""
    daqp = importlib.import_module("daqp")
    model = daqp.Model()
    lower = np.full(c.rows, -INFINITY)
    started = False

    def solve(q: FloatArray, h: FloatArray) -> FloatArray | None:
        nonlocal started
        if started:
            model.update(f=q, bupper=h)
        else:
            model.setup(h_mat, q, c.g, h, lower)
            started = True
        x, _, exitflag, _ = model.solve()
        return np.asarray(x) if exitflag == 1 else None

    return solve


def _osqp(h_mat: FloatArray, c: HorizonConstraints) -> Solve:
    """OSQP: ADMM on a sparse KKT system, warm-started; not polished (its polish step prints to
    stdout, which is this bench's JSON Lines), so its tolerances are tight instead."""
    osqp = importlib.import_module("osqp")

    model = osqp.OSQP()
    model.setup(
        P=sp.csc_matrix(np.triu(h_mat)), q=np.zeros(h_mat.shape[0]), A=sp.csc_matrix(c.g),
        l=np.full(c.rows, -np.inf), u=np.zeros(c.rows), verbose=False, warm_starting=True,
        polishing=False, eps_abs=1e-8, eps_rel=1e-8, max_iter=20000,
    )  # fmt: skip

    def solve(q: FloatArray, h: FloatArray) -> FloatArray | None:
        model.update(q=q, u=h)
        result = model.solve()
        return np.asarray(result.x) if result.info.status_val in (1, 2) else None

    return solve


def _proxsuite(h_mat: FloatArray, c: HorizonConstraints) -> Solve:
    """ProxQP (proxsuite): a proximal augmented Lagrangian, dense backend, warm-started from its
    last answer (from the second problem on: asking for a warm start before any result crashes it)."""
    proxsuite = importlib.import_module("proxsuite")
    n = h_mat.shape[0]
    qp = proxsuite.proxqp.dense.QP(n, 0, c.rows)
    qp.settings.eps_abs = 1e-8
    qp.settings.verbose = False
    lower = np.full(c.rows, -INFINITY)
    started = False

    def solve(q: FloatArray, h: FloatArray) -> FloatArray | None:
        nonlocal started
        if started:
            qp.update(H=None, g=q, A=None, b=None, C=None, l=None, u=h)
        else:
            qp.init(h_mat, q, None, None, c.g, lower, h)
            started = True
        qp.solve()
        qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        solved = qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        return np.array(qp.results.x) if solved else None

    return solve


def _piqp(h_mat: FloatArray, c: HorizonConstraints) -> Solve:
    """PIQP: a proximal interior point method, dense backend (interior point: no warm start)."""
    piqp = importlib.import_module("piqp")

    solver = piqp.DenseSolver()
    solver.settings.verbose = False
    solver.setup(P=np.asfortranarray(h_mat), c=np.zeros(h_mat.shape[0]), G=np.asfortranarray(c.g), h_u=np.zeros(c.rows))

    def solve(q: FloatArray, h: FloatArray) -> FloatArray | None:
        solver.update(c=q, h_u=h)
        status = solver.solve()
        return np.array(solver.result.x) if status == piqp.PIQP_SOLVED else None

    return solve


def _clarabel(h_mat: FloatArray, c: HorizonConstraints) -> Solve:
    """Clarabel: an interior point conic solver; set up afresh each tick (its data are fixed at setup)."""
    clarabel = importlib.import_module("clarabel")

    p = sp.csc_matrix(np.triu(h_mat))
    a = sp.csc_matrix(c.g)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    cones = [clarabel.NonnegativeConeT(c.rows)]

    def solve(q: FloatArray, h: FloatArray) -> FloatArray | None:
        solution = clarabel.DefaultSolver(p, q, a, h, cones, settings).solve()
        return np.array(solution.x) if str(solution.status) == "Solved" else None

    return solve


SOLVERS: dict[str, Callable[[FloatArray, HorizonConstraints], Solve]] = {
    "daqp": _daqp,
    "daqp-warm": _daqp_warm,
    "osqp": _osqp,
    "proxsuite": _proxsuite,
    "piqp": _piqp,
    "clarabel": _clarabel,
}
"""Each solver's setup, by its module's name (the candidates issue 14 names)."""


if __name__ == "__main__":
    sys.exit(main())
