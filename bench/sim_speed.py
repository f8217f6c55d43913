"""Benchmark the simulator core: simulated seconds per wall second, physics and rate loop included.

Prints JSON Lines (DESIGN.md section 7): ``realtime_factor`` for n = 1, 10 and 100 vehicles in one
process, armed in OFFBOARD and hovering on a 20 Hz rate-setpoint stream, with telemetry either at
PX4's default onboard rates (``/px4-default``, ~340 frames/s per vehicle) or trimmed as the gateway
trims it (``/trimmed``: a MavlinkSession per vehicle switches off the streams it does not read,
then steps aside, so the window times the simulator alone); plus ``baseline_steps_per_s``: bare RK4
steps of the same state size per second, measured in the same run, so the figure also reads as a
ratio.
Run: python bench/sim_speed.py [--seconds S] [--counts N ...]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

import numpy as np
from pymavlink.dialects.v20 import common as mav

from gateway.mavlink_session import MavlinkSession
from stack.bench_output import emitter
from vehicle_sim.model import preset
from vehicle_sim.physics import Environment, FleetParams, FleetState, rk4_step
from vehicle_sim.sim import OFFBOARD_LINK, PHYSICS_HZ, SimSettings, Simulation, VehicleSpec

_emit = emitter("sim_speed")
COUNTS = (1, 10, 100)
TICK_S = 0.005


class _Sink:
    def write(self, data: bytes) -> None:
        del data


def _address(i: int) -> tuple[str, int]:
    return ("127.0.0.1", 14540 + i)


def _flying_sim(count: int) -> tuple[Simulation, list[mav.MAVLink]]:
    model = preset("iris")
    specs = [
        VehicleSpec(f"vehicle{i + 1}", model, np.array([0.0, 2.0 * i, 0.0]), i + 1, 14580 + i, _address(i))
        for i in range(count)
    ]
    sim = Simulation(specs, SimSettings(), 0.0)
    peers = [mav.MAVLink(_Sink(), srcSystem=245, srcComponent=190) for _ in range(count)]
    return sim, peers


def _drive(sim: Simulation, peers: list[mav.MAVLink], seconds: float, start: float) -> float:
    """Step the simulation in 5 ms ticks with 20 Hz setpoints; returns the simulated end time."""
    t = start
    hover = 0.72
    for _ in range(round(seconds / TICK_S)):
        t = round(t + TICK_S, 6)
        sim.advance(t)
        if round(t * 1000) % 50 == 0:
            for i, codec in enumerate(peers):
                msg = codec.set_attitude_target_encode(0, i + 1, 1, 128, [0.0] * 4, 0.0, 0.0, 0.0, hover)
                sim.receive_datagram(i, OFFBOARD_LINK, bytes(msg.pack(codec)), _address(i), t)
        sim.datagrams_to_send(t)
    return t


def _arm_all(sim: Simulation, peers: list[mav.MAVLink]) -> float:
    t = _drive(sim, peers, 0.3, 0.0)
    for i, codec in enumerate(peers):
        for command, params in ((176, (1, 6, 0)), (400, (1, 0, 0))):
            msg = codec.command_long_encode(i + 1, 1, command, 0, *params, 0, 0, 0, 0)
            sim.receive_datagram(i, OFFBOARD_LINK, bytes(msg.pack(codec)), _address(i), t)
        _drive(sim, peers, 0.01, t)
    return _drive(sim, peers, 0.5, t)


def _trim(sim: Simulation, start: float, seconds: float = 2.0) -> float:
    """Let a gateway session per vehicle trim its telemetry (armed, unpaced: trims go at once)."""
    sessions = [MavlinkSession(i + 1, start) for i in range(len(sim.vehicles))]
    t = start
    for _ in range(round(seconds / TICK_S)):
        t = round(t + TICK_S, 6)
        sim.advance(t)
        for i, session in enumerate(sessions):
            if t >= session.get_timer():
                session.handle_timer(t)
            for data in session.datagrams_to_send(t):
                sim.receive_datagram(i, OFFBOARD_LINK, data, _address(i), t)
        for vehicle, link, data, _ in sim.datagrams_to_send(t):
            if link == OFFBOARD_LINK:
                sessions[vehicle].receive_datagram(data, t)
    return t


def main(argv: list[str] | None = None) -> int:
    """Measure every case and print their records."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per case (a quarter at n=100)")
    parser.add_argument("--counts", type=int, nargs="+", default=list(COUNTS), help="fleet sizes to measure")
    args = parser.parse_args(argv)
    context = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "physics_hz": PHYSICS_HZ,
        "vehicle": "iris",
    }
    for count in args.counts:
        seconds = args.seconds if count < 100 else args.seconds / 4
        for telemetry in ("px4-default", "trimmed"):
            sim, peers = _flying_sim(count)
            t = _arm_all(sim, peers)
            if telemetry == "trimmed":
                t = _drive(sim, peers, 0.05, _trim(sim, t))
            sent = sim.counters["physics_steps"]
            frames = sum(v.downlink.counters["offered"] for v in sim.vehicles)
            wall = time.perf_counter()
            _drive(sim, peers, seconds, t)
            wall = time.perf_counter() - wall
            frames = sum(v.downlink.counters["offered"] for v in sim.vehicles) - frames
            _emit(
                f"n={count}/{telemetry}",
                "realtime_factor",
                seconds / wall,
                "x",
                vehicles_armed=sum(v.endpoint.armed for v in sim.vehicles),
                telemetry_frames_per_vehicle_s=round(frames / count / seconds, 1),
                physics_steps=sim.counters["physics_steps"] - sent,
                simulated_s=seconds,
                **context,
            )
        params = FleetParams.of([preset("iris")] * count)
        x = FleetState.at_rest(np.zeros((count, 3))).pack()
        env = Environment(np.zeros((count, 3)), np.zeros((count, 3)))
        cmd = np.full((count, 4), 700.0)
        steps = 2000
        wall = time.perf_counter()
        for _ in range(steps):
            x = rk4_step(x, cmd, params, env, 1.0 / PHYSICS_HZ)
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
