"""The whole stack in one process on a virtual clock: vehicle_sim's core, mocap's simulated source,
the gateway core, joined in memory (what the system test does over sockets, minus the sockets)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gateway.core import GatewayCore, GatewaySettings, TickRecord
from gateway.frame_wire import decode_native_frame
from mocap.frame_wire import encode_frame
from mocap.frames import WorldFrame
from mocap.sim_source import SimSourceParams, SimulatedMocap
from mocap.wire import TruthSample
from vehicle_sim.sim import OFFBOARD_LINK, Simulation

GATEWAY_ADDR = ("127.0.0.1", 14540)


@dataclass
class StackInMemory:
    """Step with ``run(seconds)``; truth is sampled each ms for error statistics."""

    sim: Simulation
    gateway: GatewayCore
    mocap: SimulatedMocap = field(
        default_factory=lambda: SimulatedMocap(
            SimSourceParams(frame=WorldFrame.Z_UP), ["vehicle1"], np.random.default_rng(3)
        )
    )
    t: float = 0.0
    truth_log: list[tuple[float, np.ndarray]] = field(default_factory=list)
    log: list[TickRecord] = field(default_factory=list)
    """Every tick record of the run (a run in memory is short: kept whole, unlike the daemon)."""
    mocap_blackout: tuple[float, float] | None = None

    def command(self, name: str, args: dict[str, Any] | None = None) -> int:
        """An operator command to the gateway now (its ticket); ValueError if refused outright."""
        return self.gateway.command(name, args, self.t)

    def replies(self) -> list[dict[str, str]]:
        """Every command reply the gateway has given since the last call."""
        out = []
        while (reply := self.gateway.next_reply()) is not None:
            out.append(reply[1])
        return out

    def run(self, seconds: float) -> None:
        end = self.t + seconds
        while self.t < end - 1e-9:
            self.t = round(self.t + 0.001, 6)
            self.sim.advance(self.t)
            truth = self.sim.truth(0)
            self.truth_log.append((self.t, truth.position_ned_m))
            self.mocap.receive_truth(
                "vehicle1",
                TruthSample(0, round(truth.sim_time_s * 1e9), truth.position_ned_m, truth.velocity_ned_m_s,
                            truth.q_wxyz, truth.rates_frd_rad_s, truth.thrust_n, truth.rotor_speed_rad_s,
                            truth.armed, truth.landed),
                self.t,
            )  # fmt: skip
            blacked_out = self.mocap_blackout is not None and self.mocap_blackout[0] <= self.t < self.mocap_blackout[1]
            for frame in self.mocap.frames_to_send(self.t):
                if not blacked_out:  # through the frame wire, as the daemon takes it by default
                    wire = decode_native_frame(encode_frame(frame))
                    self.gateway.receive_wire_pose(wire.pose(wire.index()["vehicle1"]), self.t)
            if self.t >= self.gateway.get_timer():
                self.gateway.handle_timer(self.t)
            for data in self.gateway.datagrams_to_send(self.t):
                self.sim.receive_datagram(0, OFFBOARD_LINK, data, GATEWAY_ADDR, self.t)
            for _, link, data, _ in self.sim.datagrams_to_send(self.t):
                if link == OFFBOARD_LINK:
                    self.gateway.receive_datagram(data, self.t)
            while (record := self.gateway.next_record()) is not None:
                self.log.append(record)

    def errors_by_phase(self) -> dict[str, np.ndarray]:
        """Per mission phase: |true position - reference| (m) at each control tick with a reference."""
        errors: dict[str, list[float]] = {}
        for r in self.log:
            if r.reference_ned_m is not None:
                error = float(np.linalg.norm(self.truth_at(r.time_s) - r.reference_ned_m))
                errors.setdefault(r.phase, []).append(error)
        return {phase: np.array(e) for phase, e in errors.items()}

    def truth_at(self, t: float) -> np.ndarray:
        """True position at the logged time nearest ``t``."""
        index = min(len(self.truth_log) - 1, max(0, round((t - self.truth_log[0][0]) / 0.001)))
        return self.truth_log[index][1]


def stack(settings: GatewaySettings, sim: Simulation) -> StackInMemory:
    """A stack at t = 0."""
    return StackInMemory(sim, GatewayCore(settings, 0.0))
