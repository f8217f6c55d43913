"""An in-memory MAVLink peer for driving the simulated vehicle on a virtual clock (a gateway stand-in)."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mav

from vehicle_sim.autopilot.px4 import Px4Endpoint
from vehicle_sim.sim import OFFBOARD_LINK, Simulation

PEER_ADDR = ("127.0.0.1", 14540)


def px4_of(sim: Simulation, vehicle: int = 0) -> Px4Endpoint:
    """Vehicle ``vehicle``'s endpoint, which the test expects to be PX4's."""
    endpoint = sim.vehicles[vehicle].endpoint
    assert isinstance(endpoint, Px4Endpoint), type(endpoint)
    return endpoint


class _Sink:
    def write(self, data: bytes) -> None:
        del data


class MavPeer:
    """Packs messages from sysid 245 / compid 190 (MAVSDK's ground-station identity) and parses replies."""

    def __init__(self, sim: Simulation, vehicle: int = 0, sysid: int = 245, compid: int = 190) -> None:
        self.sim = sim
        self.vehicle = vehicle
        self.codec = mav.MAVLink(_Sink(), srcSystem=sysid, srcComponent=compid)
        self.codec.robust_parsing = True
        self.received: list[Any] = []

    def send(self, message: Any, now: float) -> None:
        """Pack and hand one message to the vehicle's offboard port."""
        data = bytes(message.pack(self.codec))
        self.codec.seq = (self.codec.seq + 1) % 256
        self.sim.receive_datagram(self.vehicle, OFFBOARD_LINK, data, PEER_ADDR, now)

    def send_raw(self, data: bytes, now: float) -> None:
        """Hand raw bytes to the vehicle's offboard port."""
        self.sim.receive_datagram(self.vehicle, OFFBOARD_LINK, data, PEER_ADDR, now)

    def collect(self, now: float) -> None:
        """Parse whatever the vehicle sent on its offboard link."""
        for vehicle, link, data, _addr in self.sim.datagrams_to_send(now):
            if vehicle == self.vehicle and link == OFFBOARD_LINK:
                self.received += [m for m in self.codec.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]

    def of_type(self, kind: str) -> list[Any]:
        """Received messages of one type, oldest first."""
        return [m for m in self.received if m.get_type() == kind]

    def command(self, command: int, *params: float, now: float, target: int = 1) -> None:
        """COMMAND_LONG to the vehicle's autopilot with NaN for unused params, as MAVSDK sends them."""
        p = list(params) + [float("nan")] * (7 - len(params))
        self.send(self.codec.command_long_encode(target, 1, command, 0, *p), now)

    def rates(self, roll: float, pitch: float, yaw: float, thrust: float, now: float, mask: int = 128) -> None:
        """SET_ATTITUDE_TARGET with body rates and thrust (attitude ignored), like MAVSDK's set_attitude_rate."""
        self.send(self.codec.set_attitude_target_encode(0, 1, 1, mask, [0.0] * 4, roll, pitch, yaw, thrust), now)


class Harness:
    """A simulation and a peer on a virtual clock, stepped in 5 ms ticks."""

    def __init__(self, sim: Simulation, peer: MavPeer) -> None:
        self.sim = sim
        self.peer = peer
        self.t = sim.time_s
        self.thrust: float | None = None
        self.heartbeats = True

    def run(self, seconds: float) -> None:
        """Advance; stream rate setpoints at 20 Hz while ``thrust`` is set, GCS heartbeats at 1 Hz."""
        end = self.t + seconds
        while self.t < end - 1e-9:
            self.t = round(self.t + 0.005, 6)
            self.sim.advance(self.t)
            ms = round(self.t * 1000)
            if self.thrust is not None and ms % 50 == 0:
                self.peer.rates(0.0, 0.0, 0.0, self.thrust, self.t)
            if self.heartbeats and ms % 1000 == 0:
                self.peer.send(self.peer.codec.heartbeat_encode(6, 8, 0, 0, 0), self.t)
            self.peer.collect(self.t)

    def acks(self, command: int) -> list[int]:
        """Results of every COMMAND_ACK for ``command`` so far."""
        return [a.result for a in self.peer.of_type("COMMAND_ACK") if a.command == command]

    def last_heartbeat(self) -> Any:
        """The newest HEARTBEAT from the vehicle."""
        return self.peer.of_type("HEARTBEAT")[-1]
