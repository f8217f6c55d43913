"""Benchmark what the gateway's fleet core costs per vehicle tick and per mocap frame, in memory.

bench/control_tick.py times the law alone. A tick in the daemon also decides (supervisor,
commands), predicts the estimate to the moment the setpoint acts, turns the attitude by the rates
in flight, streams and logs: this times all of it, as the daemon runs it. A fleet of N vehicles
flies the paper's figure-8 in memory (vehicle_sim's core and the simulated mocap, 200 Hz, link
emulation off), spread over the core's tick phases (gateway/fleet.py), so a frame's ticks are one
law update of about N / 12 rows. Over the window, every ``GatewayFleet.receive_frame`` is timed
and so is every ``tick_together`` inside it:
  tick_us_median, tick_us_p99   one frame's ticks divided by the vehicles they ticked
  frame_us_median               the frame's pose pass alone (gate, filter, vision schedule) for all
                                N bodies, on frames without a tick
  baseline_us_median            the MPC gain times the stacked state/reference vector of a batch
                                of the same size, one numpy matvec, timed in the same run
  ratio_tick_over_baseline      tick_us_median / baseline_us_median
Prints JSON Lines (DESIGN.md section 7). Run: python bench/core_tick.py [--fleet N ...] [--window S]
"""

from __future__ import annotations

import argparse
import functools
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

import gateway.fleet
from gateway.commands import SafetySettings
from gateway.config import shipped_vehicle
from gateway.control.controller import FleetController
from gateway.control.tuning import default_tuning
from gateway.core import GatewayCore, GatewaySettings
from gateway.fleet import TICK_PHASES, GatewayFleet
from gateway.frame_wire import WireFrame
from gateway.supervisor import State
from mhg_geometry.rotations import IntArray
from stack.bench_output import emitter, time_us
from stack.in_memory import StackInMemory
from vehicle_sim.link import LinkProfile
from vehicle_sim.model import preset
from vehicle_sim.sim import SimSettings, Simulation, VehicleSpec

_emit = emitter("core_tick")

COLUMNS = 10
SPACING_M = 2.0


def _fleet(count: int) -> StackInMemory:
    """``count`` iris in rows of COLUMNS, 2 m apart, one fence around all, flying many laps."""
    specs = [
        VehicleSpec(
            f"vehicle{i + 1}",
            preset("iris"),
            np.array([SPACING_M * (i // COLUMNS), SPACING_M * (i % COLUMNS), 0.0]),
            i + 1,
            14580 + i,
            ("127.0.0.1", 14540),
        )
        for i in range(count)
    ]
    reach = SPACING_M * max(COLUMNS, count // COLUMNS + 1) + 5.0
    fence = SafetySettings(
        geofence_min_ned_m=np.array([-5.0, -5.0, -3.0]), geofence_max_ned_m=np.array([reach, reach, 0.0])
    )
    base = GatewaySettings(
        shipped_vehicle("iris"),
        default_tuning(),
        link_latency_s=0.0,
        mission_laps=50,
        mission_step_test=False,
        safety=fence,
    )
    sim = Simulation(specs, SimSettings(uplink=LinkProfile(), seed=2), 0.0)
    return StackInMemory(sim, GatewayFleet([replace(base, target_sysid=i + 1) for i in range(count)], 0.0))


def _start_all(s: StackInMemory) -> None:
    """Start every vehicle (again, while a hidden body makes the core refuse) and let it climb."""
    s.run(2.0)
    waiting = set(range(len(s.fleet.cores)))
    deadline = s.t + 5.0
    while waiting and s.t < deadline:
        for i in sorted(waiting):
            s.command("start", vehicle=i)
        s.run(0.2)
        waiting = {i for i in waiting if s.fleet.cores[i].supervisor.state is State.CONNECTED}
    if waiting:
        raise RuntimeError(f"vehicles {sorted(waiting)} did not start")
    s.run(8.0)
    flying = [core.supervisor.state is State.TRACKING for core in s.fleet.cores]
    if not all(flying):
        raise RuntimeError(f"{flying.count(False)} of {len(flying)} vehicles are not tracking")


def measure(count: int, window_s: float) -> tuple[list[float], list[float]]:
    """Per-vehicle tick costs (one per frame with ticks) and tick-free frame costs, in µs."""
    s = _fleet(count)
    _start_all(s)
    ticks: list[float] = []
    frames: list[float] = []
    in_frame: list[tuple[int, int]] = []  # (ns, vehicles) of the tick_together calls of this frame
    tick_together = gateway.fleet.tick_together
    receive_frame = s.fleet.receive_frame

    def timed_ticks(cores: Sequence[GatewayCore], now: float, streamed: Callable[[int], None] | None = None) -> None:
        start = time.perf_counter_ns()
        tick_together(cores, now, streamed)
        in_frame.append((time.perf_counter_ns() - start, len(cores)))

    def timed_frame(
        frame: WireFrame,
        vehicles: IntArray,
        body_rows: IntArray,
        now: float,
        streamed: Callable[[int], None] | None = None,
    ) -> list[int]:
        in_frame.clear()
        start = time.perf_counter_ns()
        out = receive_frame(frame, vehicles, body_rows, now, streamed)
        total = time.perf_counter_ns() - start
        ticked = sum(n for _, n in in_frame)
        if ticked:
            ticks.append(sum(ns for ns, _ in in_frame) / 1e3 / ticked)
        else:
            frames.append(total / 1e3)
        return out

    gateway.fleet.tick_together = timed_ticks
    s.fleet.receive_frame = timed_frame  # type: ignore[method-assign]
    try:
        s.run(window_s)
    finally:
        gateway.fleet.tick_together = tick_together
    if not ticks or not frames:
        raise RuntimeError(f"{count} vehicles over {window_s} s: {len(ticks)} frames with ticks, {len(frames)} without")
    return ticks, frames


def main(argv: list[str] | None = None) -> int:
    """Run each fleet size and print its records."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--fleet", type=int, nargs="+", default=[12, 96], help="fleet sizes")
    parser.add_argument("--window", type=float, default=3.0, help="simulated seconds measured per size")
    args = parser.parse_args(argv)
    tuning = default_tuning()
    context = {"tuning": tuning.name, "mocap_hz": 200.0, "python": platform.python_version(), "numpy": np.__version__}
    rng = np.random.default_rng(0)
    gain = FleetController(shipped_vehicle("iris"), tuning, 1).design.law.gain
    for count in args.fleet:
        ticks, frames = measure(count, args.window)
        batch = -(-count // min(count, TICK_PHASES))
        z = rng.normal(size=(gain.shape[1], batch))
        base = time_us(functools.partial(np.matmul, gain, z), 2000, batch)
        case = f"n={count}"
        tick = float(np.median(ticks))
        _emit(case, "tick_us_median", tick, "us", batch=batch, ticks=len(ticks), **context)
        _emit(case, "tick_us_p99", float(np.percentile(ticks, 99)), "us", batch=batch, **context)
        _emit(case, "frame_us_median", float(np.median(frames)), "us", frames=len(frames), **context)
        _emit(case, "baseline_us_median", float(np.median(base)), "us", baseline="gain @ z matvec", **context)
        _emit(case, "ratio_tick_over_baseline", tick / float(np.median(base)), "ratio", **context)
    return 0


if __name__ == "__main__":
    sys.exit(main())
