"""Benchmark one control tick (MPC + Σ + Ω̇_d) per vehicle, against a same-size matvec baseline.

Prints JSON Lines (DESIGN.md section 7), one record per figure:
  update_us_median, update_us_p99  per vehicle, cases n=1 (Controller) and n=100 (FleetController)
  baseline_us_median               the MPC gain times the stacked state/reference vector(s) alone,
                                   as one numpy matvec of the same size, timed in the same run
  ratio_update_over_baseline       update_us_median / baseline_us_median
Run: python bench/control_tick.py [--repeats N] [--fleet N]
"""

from __future__ import annotations

import argparse
import functools
import platform
import sys
from collections.abc import Callable

import numpy as np

from gateway.config import shipped_vehicle
from gateway.control.controller import Controller, FleetController
from gateway.control.setpoints import Estimate, FleetEstimate
from gateway.control.trajectory import FigureEight
from gateway.control.tuning import default_tuning
from mhg_geometry.rotations import FloatArray
from stack.bench_output import emitter, time_us

_emit = emitter("control_tick")


def _tick_function(count: int, rng: np.random.Generator) -> tuple[Callable[[], object], FloatArray]:
    """A closure running one control tick for ``count`` vehicles, and the MPC gain it uses."""
    vehicle = shipped_vehicle("iris")
    tuning = default_tuning()
    references = [FigureEight(t0_s=float(rng.uniform(0, 20))) for _ in range(count)]
    starts = [ref.sample(0.0) for ref in references]
    positions = np.array([s.position_ned_m for s in starts]) + rng.normal(0, 0.01, (count, 3))
    velocities = np.array([s.velocity_ned_m_s for s in starts])
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (count, 1))
    clock = iter(np.arange(10**7) * tuning.period_s)
    if count == 1:
        single = Controller(vehicle, tuning)
        estimate = Estimate(positions[0], velocities[0], quats[0])
        return (lambda: single.update(estimate, references[0], next(clock))), single.design.law.gain
    fleet = FleetController(vehicle, tuning, count)
    fleet_estimate = FleetEstimate(positions, velocities, quats)
    return (lambda: fleet.update(fleet_estimate, references, next(clock))), fleet.design.law.gain


def main(argv: list[str] | None = None) -> int:
    """Run both cases and print their records."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2000, help="timed ticks for n=1 (n=N uses a tenth)")
    parser.add_argument("--fleet", type=int, default=100, help="vehicles in the batched case")
    args = parser.parse_args(argv)
    tuning = default_tuning()
    context = {
        "vehicle": "iris",
        "tuning": tuning.name,
        "horizon": tuning.horizon,
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
    rng = np.random.default_rng(0)
    for count in (1, args.fleet):
        tick, gain = _tick_function(count, rng)
        z = rng.normal(size=(gain.shape[1], count))
        repeats = args.repeats if count == 1 else max(20, args.repeats // 10)
        updates = time_us(tick, repeats, count)
        base = time_us(functools.partial(np.matmul, gain, z), repeats, count)
        case = f"n={count}"
        _emit(case, "update_us_median", float(np.median(updates)), "us", repeats=repeats, **context)
        _emit(case, "update_us_p99", float(np.percentile(updates, 99)), "us", repeats=repeats, **context)
        _emit(case, "baseline_us_median", float(np.median(base)), "us", baseline="gain @ z matvec", **context)
        _emit(case, "ratio_update_over_baseline", float(np.median(updates) / np.median(base)), "ratio", **context)
    return 0


if __name__ == "__main__":
    sys.exit(main())
