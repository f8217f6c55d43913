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
from pymavlink.dialects.v20 import common as mav

from gateway.core import GatewayCore, GatewaySettings, TickRecord
from gateway.fleet import GatewayFleet
from gateway.frame_fanout import FrameFanout
from gateway.frame_wire import FRAME_ENCODING
from gateway.supervisor import State
from mocap.frame_wire import encode_frame
from mocap.frames import WorldFrame
from mocap.sim_source import SimSourceParams, SimulatedMocap
from mocap.wire import TruthSample
from vehicle_sim.sim import GCS_LINK, OFFBOARD_LINK, Simulation

GATEWAY_ADDR = ("127.0.0.1", 14540)
PX4_HOLD = (4, 3)  # custom main and sub mode: AUTO_LOITER


@dataclass(frozen=True, slots=True)
class HeldAfterEngaging:
    """How a vehicle held its point over the 10 s after an engagement (m)."""

    rms_3_10s_m: float
    """The RMS error over 3-10 s: what the offset-free parts left once they had learnt."""
    max_m: float
    """The largest error over 0-10 s: the sag before anything was learnt, as a rule."""
    overshoot_m: float
    """How far past the point the vehicle went after that largest error of the first 2 s, along
    its direction: an offset-free part that learnt too much throws it back over the point."""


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

    def take_off_and_hover(self) -> None:
        """Vehicle 0 from the ground: start its mission and run until it hovers (RuntimeError if
        it does not within 30 s of simulated time)."""
        self.run(2.0)
        self.command("start")
        while self.t < 30.0 and not (self.log and self.log[-1].phase == "hover"):
            self.run(0.25)
        if not (self.log and self.log[-1].phase == "hover"):
            raise RuntimeError(f"no hover by {self.t:.1f} s: {self.gateway.supervisor.transitions[-3:]}")

    def figure_eight_errors(self, laps: int, speed: float = 1.0) -> np.ndarray:
        """Take off, hover 1 s, fly ``laps`` figure-8s at ``speed`` by command: the tick errors
        over the laps (m; lead-in and lead-out excluded). RuntimeError if they were not flown."""
        self.take_off_and_hover()
        self.run(1.0)
        self.command("trajectory", {"name": "figure8", "laps": laps, "speed": speed})
        limit = self.t + 12.0 + laps * 20.0 / speed
        while self.t < limit and not (self.log and self.log[-1].phase == "lead_out"):
            self.run(0.5)
        errors = self.errors_by_phase().get("figure8", np.array([]))
        if self.gateway.supervisor.state is not State.TRACKING or errors.size == 0:
            raise RuntimeError(f"the figure-8 was not flown: {self.gateway.supervisor.transitions[-3:]}")
        return errors

    def engaged_at_hover(self, push_n: np.ndarray | None = None, push_at_engagement: bool = False) -> HeldAfterEngaging:
        """Take off, hold 3 s with ``push_n`` (N, NED) on the vehicle (a steady push: the gateway
        holds against it, tilted), then engage afresh as a take-over does when the autopilot does
        not say what it holds the vehicle with (from the believed hover thrust: PX4 in this
        gateway's rate OFFBOARD has no fresh attitude setpoint), and hold 10 s. With
        ``push_at_engagement`` the push starts at the engagement instead: a step the fresh
        observer must learn while the vehicle is already moving with it."""
        self.take_off_and_hover()
        self.command("hold")
        if push_n is not None and not push_at_engagement:
            self.sim.push(0, push_n)
        self.run(3.0)
        engaged = self.t
        self.gateway.engage(self.t)
        if push_n is not None and push_at_engagement:
            self.sim.push(0, push_n)
        return self._held_since(engaged)

    def taken_over_from_hold(self, push_n: np.ndarray | None = None) -> HeldAfterEngaging:
        """Take off, hold 3 s, push with ``push_n`` (N, NED) from then on, and hand the vehicle to
        its autopilot: a pilot switches it to PX4's HOLD (the gateway, seeing it leave OFFBOARD,
        stops), whose own position loop, knowing the true weight, holds it for 5 s. Then 'start'
        takes it over in the air, and the gateway holds it 10 s."""
        self.take_off_and_hover()
        self.command("hold")
        self.run(3.0)
        if push_n is not None:
            self.sim.push(0, push_n)
        self.pilot_selects_hold()
        self.run(5.0)
        if self.gateway.supervisor.state is not State.STOPPED:
            raise RuntimeError(f"the gateway did not stop for the pilot: {self.gateway.supervisor.transitions[-3:]}")
        self.command("start")
        self.run(0.1)
        transitions = self.gateway.supervisor.transitions
        engaged = next(t for t, _, state, _ in reversed(transitions) if state is State.ENGAGING)
        return self._held_since(engaged)

    def pilot_selects_hold(self, vehicle: int = 0) -> None:
        """A pilot's ground station switches the vehicle to PX4's HOLD (DO_SET_MODE on its GCS
        link; ValueError if its spec has none)."""
        spec = self.sim.vehicles[vehicle].spec
        if spec.gcs_remote is None:
            raise ValueError(f"vehicle {spec.name!r} has no GCS link for a pilot to switch its mode on")
        codec = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        sysid = spec.sysid
        message = codec.command_long_encode(sysid, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, *PX4_HOLD, 0, 0, 0, 0)
        self.sim.receive_datagram(vehicle, GCS_LINK, bytes(message.pack(codec)), spec.gcs_remote, self.t)

    def _held_since(self, engaged: float) -> HeldAfterEngaging:
        self.run(engaged + 10.0 - self.t)
        if self.gateway.supervisor.state is not State.HOLD:
            raise RuntimeError(f"not holding after the engagement: {self.gateway.supervisor.transitions[-3:]}")
        rows = [r for r in self.log if r.time_s >= engaged and r.reference_ned_m is not None]
        since = np.array([r.time_s - engaged for r in rows])
        vectors = np.array([self.truth_at(r.time_s) - r.reference_ned_m for r in rows])
        error = np.linalg.norm(vectors, axis=1)
        peak = int(np.argmax(np.where(since <= 2.0, error, -1.0)))
        direction = vectors[peak] / error[peak] if error[peak] > 0.0 else np.zeros(3)
        overshoot = max(0.0, float(np.max(-(vectors[peak:] @ direction))))
        return HeldAfterEngaging(float(np.sqrt(np.mean(error[since >= 3.0] ** 2))), float(error.max()), overshoot)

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
