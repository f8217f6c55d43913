"""Benchmark the constrained MPC against the closed form where the closed form saturates.

Two cases, flown in memory on a virtual clock (stack/in_memory.py: vehicle_sim's physics with its
rate loop and motors, the simulated lab mocap, the gateway's estimator and law; an ideal link, the
true mass), each by ``controller = "mpc"`` and ``"mpc-constrained"`` with the same seeds:
  * step_2m: from a hover at (0, 0, -1), a goto 2 m north at the fastest speed a goto takes
    (3 m/s: a minimum-jerk move in 1 s, whose reference asks for ~11 m/s² and so ~50° of tilt);
  * figure8_6x: the paper's figure-8 at 6x speed (the closed form tilts to 40° to follow it, inside
    every limit), 2 laps;
  * figure8_8x: the same at 8x, where the closed form's asks pass the thrust ceiling and the tilt
    rate and Σ's clamps cut them, tick after tick: the case the constrained law is for.
Then what the QP costs: the constrained law's ticks along the 8x figure-8 replayed through a fresh law of
each kind, each tick timed; the difference is the QP stage (the goal: 0.5 ms median, 2 ms p99).

Prints JSON Lines (DESIGN.md section 7):
  max_error_m, rms_error_m, max_tilt_deg, settle_s (step only: the time after the goto's end until
  the error stays below 5 cm), clamped_ticks (ticks whose thrust sat on a bound of the tuning's
  range or whose roll or pitch rate on the tilt-rate clamp: where Σ cut what the law asked),
  qp_<outcome> (ticks by QpOutcome)                                 case <controller>/<case>
  ratio_max_error_constrained_over_closed_form                      case <case>
  tick_us_median, tick_us_p99                                       case <controller>/figure8_8x
  qp_us_median, qp_us_p99 (constrained minus closed form, tick by tick: the QP stage, solves and
  free ticks alike)                                                 case qp/figure8_8x
Run: python bench/constrained.py
"""

from __future__ import annotations

import argparse
import math
import time
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from gateway.config import shipped_vehicle
from gateway.control.controller import fleet_law
from gateway.control.setpoints import FleetSetpoints
from gateway.control.tuning import Tuning, default_tuning
from gateway.core import GatewaySettings, TickRecord
from gateway.fleet import GatewayFleet
from gateway.supervisor import State
from mocap.sim_source import SimSourceParams, SimulatedMocap
from stack.bench_output import emitter
from stack.in_memory import StackInMemory
from vehicle_sim.config import load_link_profiles
from vehicle_sim.model import preset
from vehicle_sim.sim import SimSettings, Simulation, VehicleSpec

_emit = emitter("constrained", digits=6)
ROOT = Path(__file__).resolve().parent.parent
CONTROLLERS = ("mpc", "mpc-constrained")
FIGURE8_SPEEDS = {"figure8_6x": 6.0, "figure8_8x": 8.0}
TIMED = "figure8_8x"
"""The case whose ticks are replayed to time the QP stage."""
SETTLED_M = 0.05
REPLAYS = 3


@dataclass
class Flight:
    """One case's record: per control tick the error (m) and its time; the largest tilt (deg)."""

    times_s: np.ndarray
    errors_m: np.ndarray
    max_tilt_deg: float
    qp: Counter[str]
    move_end_s: float
    clamped_ticks: int


def _stack(controller: str, tuning: Tuning) -> StackInMemory:
    up, down = load_link_profiles("ideal", ROOT)
    spec = VehicleSpec("vehicle1", preset("iris"), np.zeros(3), 1, 14580, ("127.0.0.1", 14540))
    sim = Simulation([spec], SimSettings(uplink=up, downlink=down, seed=7), 0.0)
    settings = GatewaySettings(shipped_vehicle("iris"), tuning, controller=controller)
    mocap = SimulatedMocap(SimSourceParams(), ["vehicle1"], np.random.default_rng(3))
    return StackInMemory(sim, GatewayFleet([settings], 0.0), mocap=mocap)


def _tilt_deg(q_wxyz: np.ndarray) -> float:
    w, x, y, z = q_wxyz / np.linalg.norm(q_wxyz)
    return math.degrees(math.acos(min(1.0, max(-1.0, w * w - x * x - y * y + z * z))))


def fly(controller: str, case: str, tuning: Tuning) -> Flight:
    """Take off, hover, fly ``case``; the errors from its command to the case's end."""
    s = _stack(controller, tuning)
    s.take_off_and_hover()
    if (
        case == "step_2m"
    ):  # from 1 m south to 1 m north: the fence, shrunk by the stopping margin at 3.75 m/s, allows that
        s.command("goto", {"position_ned_m": [-1.0, 0.0, -1.0], "speed_m_s": 0.5})
        s.run(8.0)
        start = s.t
        s.command("goto", {"position_ned_m": [1.0, 0.0, -1.0], "speed_m_s": 3.0})
        duration, move_end = 7.0, start + 1.0
    else:
        s.run(2.0)
        start = s.t
        s.command("trajectory", {"name": "figure8", "laps": 2, "speed": FIGURE8_SPEEDS[case]})
        duration, move_end = 12.0, math.nan
    max_tilt = 0.0
    end = s.t + duration
    while s.t < end and s.gateway.supervisor.state not in (State.DESCENDING, State.LANDED, State.STOPPED):
        s.run(0.01)
        max_tilt = max(max_tilt, _tilt_deg(s.sim.truth(0).q_wxyz))
    rows = [r for r in s.log if r.time_s >= start and r.reference_ned_m is not None]
    times = np.array([r.time_s for r in rows])
    errors = np.array([np.linalg.norm(s.truth_at(r.time_s) - r.reference_ned_m) for r in rows])
    qp = Counter({k.removeprefix("qp:"): v for k, v in s.gateway.counters.items() if k.startswith("qp:")})
    if s.gateway.supervisor.state is not State.TRACKING and s.gateway.supervisor.state is not State.HOLD:
        qp["ended_" + s.gateway.supervisor.state.value] += 1
    return Flight(times, errors, max_tilt, qp, move_end, _clamped(rows, tuning))


def _clamped(rows: list[TickRecord], tuning: Tuning) -> int:
    """How many of these ticks Σ clamped: the thrust on a bound of the tuning's range (to rounding),
    or a roll or pitch rate on the tilt-rate clamp."""
    margin = 1e-6
    clamped = 0
    for r in rows:
        if r.thrust_norm is None or r.rates_frd_rad_s is None:
            continue
        thrust = not tuning.thrust_norm_min + margin < r.thrust_norm < tuning.thrust_norm_max - margin
        rate = float(np.max(np.abs(r.rates_frd_rad_s[:2]))) >= tuning.max_tilt_rate_rad_s - margin
        clamped += thrust or rate
    return clamped


def _settle_s(flight: Flight) -> float:
    """Seconds after the move's end until the error stays below SETTLED_M (inf if it never does)."""
    above = np.flatnonzero(flight.errors_m >= SETTLED_M)
    if above.size == 0:
        return 0.0
    last = above[-1]
    if last == flight.errors_m.size - 1:
        return math.inf
    return max(0.0, float(flight.times_s[last + 1] - flight.move_end_s))


def tick_timing(tuning: Tuning) -> dict[str, list[float]]:
    """A tick's cost (µs) for each law along the 8x figure-8 (where the QP binds in a third of the
    ticks): the constrained law's ticks in memory recorded (estimates, references, clocks) and
    replayed REPLAYS times through a fresh law of each kind, each tick's least time kept; the
    difference is the QP stage's."""
    s = _stack("mpc-constrained", tuning)
    law = s.gateway.controller.law
    recorded: list[tuple[Any, ...]] = []
    flown = law.update

    def record(*args: Any) -> FleetSetpoints:
        recorded.append(args)
        return flown(*args)

    law.update = record  # type: ignore[method-assign, assignment]
    s.take_off_and_hover()
    s.command("trajectory", {"name": "figure8", "laps": 2, "speed": FIGURE8_SPEEDS[TIMED]})
    s.run(12.0)
    out: dict[str, list[float]] = {}
    for controller in CONTROLLERS:
        passes = []
        for _ in range(REPLAYS):
            replay = fleet_law(controller, shipped_vehicle("iris"), tuning, 1)
            times = []
            for args in recorded:
                start = time.perf_counter_ns()
                replay.update(*args)
                times.append((time.perf_counter_ns() - start) / 1e3)
            passes.append(times)
        out[controller] = np.min(passes, axis=0).tolist()  # each tick's least: what the machine's noise left
    return out


def main(argv: list[str] | None = None) -> int:
    """Fly both cases with both laws, then time the QP."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--tilt-deg", type=float, default=math.degrees(default_tuning().max_tilt_rad),
                        help="the constrained law's tilt limit (default: the tuning's)")  # fmt: skip
    args = parser.parse_args(argv)
    tuning = replace(default_tuning(), max_tilt_rad=math.radians(args.tilt_deg))
    context = {"tilt_limit_deg": round(args.tilt_deg, 3), "vehicle": "iris"}
    for case in ("step_2m", *FIGURE8_SPEEDS):
        worst: dict[str, float] = {}
        for controller in CONTROLLERS:
            f = fly(controller, case, tuning)
            name = f"{controller}/{case}"
            worst[controller] = float(f.errors_m.max())
            _emit(name, "max_error_m", worst[controller], "m", ticks=int(f.errors_m.size), **context)
            _emit(name, "rms_error_m", float(np.sqrt(np.mean(f.errors_m**2))), "m", **context)
            _emit(name, "max_tilt_deg", f.max_tilt_deg, "deg", **context)
            if case == "step_2m":
                _emit(name, "settle_s", _settle_s(f), "s", within_m=SETTLED_M, **context)
            _emit(name, "clamped_ticks", float(f.clamped_ticks), "ticks", **context)
            for outcome, n in sorted(f.qp.items()):
                _emit(name, f"qp_{outcome}", float(n), "ticks", **context)
        ratio = worst["mpc-constrained"] / worst["mpc"]
        _emit(case, "ratio_max_error_constrained_over_closed_form", ratio, "ratio", **context)
    ticks = tick_timing(tuning)
    for controller, times in ticks.items():
        case = f"{controller}/{TIMED}"
        _emit(case, "tick_us_median", float(np.median(times)), "us", ticks=len(times), **context)
        _emit(case, "tick_us_p99", float(np.percentile(times, 99)), "us", ticks=len(times), **context)
    extra = np.array(ticks["mpc-constrained"]) - np.array(ticks["mpc"])
    _emit(f"qp/{TIMED}", "qp_us_median", float(np.median(extra)), "us", **context)
    _emit(f"qp/{TIMED}", "qp_us_p99", float(np.percentile(extra, 99)), "us", **context)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
