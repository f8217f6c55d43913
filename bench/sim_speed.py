"""Benchmark the simulator core: simulated seconds per wall second at 1 kHz physics with the rate loop.

Prints JSON Lines (DESIGN.md section 7): ``realtime_factor`` for cases n=1 and n=10 (vehicles in one
process, armed in OFFBOARD and hovering on a 20 Hz rate-setpoint stream, telemetry at PX4's default
onboard rates), plus ``baseline_steps_per_s``: bare RK4 steps of the same state size per second,
measured in the same run, so the figure also reads as a ratio.
Run: python bench/sim_speed.py [--seconds S]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

import numpy as np
from pymavlink.dialects.v20 import common as mav

from stack.bench_output import emitter
from vehicle_sim.model import preset
from vehicle_sim.physics import Environment, FleetParams, FleetState, rk4_step
from vehicle_sim.sim import OFFBOARD_LINK, SimSettings, Simulation, VehicleSpec

_emit = emitter("sim_speed")


class _Sink:
    def write(self, data: bytes) -> None:
        del data


def _flying_sim(count: int) -> tuple[Simulation, list[mav.MAVLink]]:
    model = preset("iris")
    specs = [
        VehicleSpec(f"vehicle{i + 1}", model, np.array([0.0, 2.0 * i, 0.0]), i + 1, 14580 + i, ("127.0.0.1", 14540 + i))
        for i in range(count)
    ]
    sim = Simulation(specs, SimSettings(), 0.0)
    peers = [mav.MAVLink(_Sink(), srcSystem=245, srcComponent=190) for _ in range(count)]
    return sim, peers


def _drive(sim: Simulation, peers: list[mav.MAVLink], seconds: float, start: float) -> float:
    """Step the simulation in 5 ms ticks with 20 Hz setpoints; returns the simulated end time."""
    t = start
    hover = 0.72
    for _ in range(round(seconds / 0.005)):
        t = round(t + 0.005, 6)
        sim.advance(t)
        if round(t * 1000) % 50 == 0:
            for i, codec in enumerate(peers):
                msg = codec.set_attitude_target_encode(0, i + 1, 1, 128, [0.0] * 4, 0.0, 0.0, 0.0, hover)
                sim.receive_datagram(i, OFFBOARD_LINK, bytes(msg.pack(codec)), ("127.0.0.1", 14540 + i), t)
        sim.datagrams_to_send(t)
    return t


def _arm_all(sim: Simulation, peers: list[mav.MAVLink]) -> float:
    t = _drive(sim, peers, 0.3, 0.0)
    for i, codec in enumerate(peers):
        for command, params in ((176, (1, 6, 0)), (400, (1, 0, 0))):
            msg = codec.command_long_encode(i + 1, 1, command, 0, *params, 0, 0, 0, 0)
            sim.receive_datagram(i, OFFBOARD_LINK, bytes(msg.pack(codec)), ("127.0.0.1", 14540 + i), t)
        _drive(sim, peers, 0.01, t)
    return _drive(sim, peers, 0.5, t)


def main(argv: list[str] | None = None) -> int:
    """Measure both cases and print their records."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per case")
    args = parser.parse_args(argv)
    context = {"python": platform.python_version(), "numpy": np.__version__, "physics_hz": 1000, "vehicle": "iris"}
    for count in (1, 10):
        sim, peers = _flying_sim(count)
        t = _arm_all(sim, peers)
        wall = time.perf_counter()
        _drive(sim, peers, args.seconds, t)
        wall = time.perf_counter() - wall
        armed = sum(v.endpoint.armed for v in sim.vehicles)
        _emit(
            f"n={count}",
            "realtime_factor",
            args.seconds / wall,
            "x",
            vehicles_armed=armed,
            simulated_s=args.seconds,
            **context,
        )
        params = FleetParams.of([preset("iris")] * count)
        x = FleetState.at_rest(np.zeros((count, 3))).pack()
        env = Environment(np.zeros((count, 3)), np.zeros((count, 3)))
        cmd = np.full((count, 4), 700.0)
        steps = 2000
        wall = time.perf_counter()
        for _ in range(steps):
            x = rk4_step(x, cmd, params, env, 1e-3)
        _emit(
            f"n={count}",
            "baseline_steps_per_s",
            steps / (time.perf_counter() - wall),
            "1/s",
            baseline="bare RK4 step",
            **context,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
