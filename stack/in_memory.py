"""The whole stack in one process on a virtual clock: vehicle_sim's core, mocap's simulated source,
the gateway's fleet core, joined in memory (what the system test does over sockets, minus the
sockets). One vehicle or many: vehicle i of the simulation is the gateway's vehicle i, its body
named as its spec; every frame goes through the frame wire, the fan-out and the fleet's one pass,
as the daemon takes it by default."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gateway.core import GatewayCore, GatewaySettings, TickRecord
from gateway.fleet import GatewayFleet
from gateway.frame_fanout import FrameFanout
from gateway.frame_wire import FRAME_ENCODING
from mocap.frame_wire import encode_frame
from mocap.frames import WorldFrame
from mocap.sim_source import SimSourceParams, SimulatedMocap
from mocap.wire import TruthSample
from vehicle_sim.sim import OFFBOARD_LINK, Simulation

GATEWAY_ADDR = ("127.0.0.1", 14540)


@dataclass
class StackInMemory:
    """Step with ``run(seconds)``; truth is sampled each ms for error statistics. The single-vehicle
    accessors (``gateway``, ``command``, ``log``...) are vehicle 0's; ``fleet.cores[i]`` the others'."""

    sim: Simulation
    fleet: GatewayFleet
    mocap: SimulatedMocap | None = None
    """Default: the simulated source over the simulation's bodies, z-up, seed 3."""
    t: float = 0.0
    truth_logs: list[list[tuple[float, np.ndarray]]] = field(default_factory=list)
    logs: list[list[TickRecord]] = field(default_factory=list)
    """Every tick record of the run per vehicle (a run in memory is short: kept whole, unlike the daemon)."""
    mocap_blackout: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        self.names = [v.spec.name for v in self.sim.vehicles]
        if len(self.names) != len(self.fleet.cores):
            raise ValueError(f"{len(self.names)} simulated vehicles but {len(self.fleet.cores)} gateway cores")
        if self.mocap is None:
            self.mocap = SimulatedMocap(SimSourceParams(frame=WorldFrame.Z_UP), self.names, np.random.default_rng(3))
        self.truth_logs = [[] for _ in self.names]
        self.logs = [[] for _ in self.names]
        cores = self.fleet.cores
        self._fanout = FrameFanout(
            self.names,
            [core.ingest.counters for core in cores],
            lambda frame, vehicles, rows, _superseded: self.fleet.receive_frame(frame, vehicles, rows, self.t),
            cores[0].ingest.settings.default_frame_id,
        )

    @property
    def gateway(self) -> GatewayCore:
        """Vehicle 0's core."""
        return self.fleet.cores[0]

    @property
    def truth_log(self) -> list[tuple[float, np.ndarray]]:
        """Vehicle 0's true positions, one a ms."""
        return self.truth_logs[0]

    @property
    def log(self) -> list[TickRecord]:
        """Vehicle 0's tick records."""
        return self.logs[0]

    def command(self, name: str, args: dict[str, Any] | None = None, vehicle: int = 0) -> int:
        """An operator command to a vehicle's core now (its ticket); ValueError if refused outright."""
        return self.fleet.cores[vehicle].command(name, args, self.t)

    def replies(self, vehicle: int = 0) -> list[dict[str, str]]:
        """Every command reply the vehicle's core has given since the last call."""
        out = []
        while (reply := self.fleet.cores[vehicle].next_reply()) is not None:
            out.append(reply[1])
        return out

    def run(self, seconds: float) -> None:
        """Advance every process by ``seconds`` in 1 ms steps."""
        assert self.mocap is not None
        end = self.t + seconds
        cores = self.fleet.cores
        while self.t < end - 1e-9:
            self.t = round(self.t + 0.001, 6)
            self.sim.advance(self.t)
            for i, name in enumerate(self.names):
                truth = self.sim.truth(i)
                self.truth_logs[i].append((self.t, truth.position_ned_m))
                self.mocap.receive_truth(
                    name,
                    TruthSample(0, round(truth.sim_time_s * 1e9), truth.position_ned_m, truth.velocity_ned_m_s,
                                truth.q_wxyz, truth.rates_frd_rad_s, truth.thrust_n, truth.rotor_speed_rad_s,
                                truth.armed, truth.landed),
                    self.t,
                )  # fmt: skip
            blacked_out = self.mocap_blackout is not None and self.mocap_blackout[0] <= self.t < self.mocap_blackout[1]
            for frame in self.mocap.frames_to_send(self.t):
                if not blacked_out:
                    self._fanout.receive(encode_frame(frame), FRAME_ENCODING)
            for i, core in enumerate(cores):
                if self.t >= core.get_timer():
                    core.handle_timer(self.t)
                for data in core.datagrams_to_send(self.t):
                    self.sim.receive_datagram(i, OFFBOARD_LINK, data, GATEWAY_ADDR, self.t)
            for i, link, data, _ in self.sim.datagrams_to_send(self.t):
                if link == OFFBOARD_LINK:
                    cores[i].receive_datagram(data, self.t)
            for i, core in enumerate(cores):
                while (record := core.next_record()) is not None:
                    self.logs[i].append(record)

    def errors_by_phase(self, vehicle: int = 0) -> dict[str, np.ndarray]:
        """Per mission phase: |true position - reference| (m) at each control tick with a reference."""
        errors: dict[str, list[float]] = {}
        for r in self.logs[vehicle]:
            if r.reference_ned_m is not None:
                error = float(np.linalg.norm(self.truth_at(r.time_s, vehicle) - r.reference_ned_m))
                errors.setdefault(r.phase, []).append(error)
        return {phase: np.array(e) for phase, e in errors.items()}

    def truth_at(self, t: float, vehicle: int = 0) -> np.ndarray:
        """True position of a vehicle at the logged time nearest ``t``."""
        log = self.truth_logs[vehicle]
        index = min(len(log) - 1, max(0, round((t - log[0][0]) / 0.001)))
        return log[index][1]


def stack(settings: GatewaySettings | Sequence[GatewaySettings], sim: Simulation) -> StackInMemory:
    """A stack at t = 0: one vehicle's settings, or one per simulated vehicle."""
    fleet = [settings] if isinstance(settings, GatewaySettings) else list(settings)
    return StackInMemory(sim, GatewayFleet(fleet, 0.0))
