"""An in-memory MAVLink peer for driving the simulated vehicle on a virtual clock (a gateway stand-in)."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mav

from vehicle_sim.sim import OFFBOARD_LINK, Simulation

PEER_ADDR = ("127.0.0.1", 14540)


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
