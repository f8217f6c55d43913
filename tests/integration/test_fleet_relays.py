"""The fleet stack's latency relays (stack/fleet.py) on loopback: vehicles that share a port (PX4
SITL's instances 9 and up) reach the gateway from one address each, and each gets back only the
setpoints sent to its address, stamped on arrival."""

from __future__ import annotations

import socket
import time

from pymavlink.dialects.v20 import common as mav

from stack.fleet import relays
from stack.launch import free_udp_ports


def _frame(sysid: int, boot_ms: int = 0) -> bytes:
    codec = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if sysid == 200:  # the gateway: a setpoint
        message = codec.set_attitude_target_encode(boot_ms, 1, 1, 0, [1.0, 0, 0, 0], 0, 0, 0, 0.5)
    else:
        message = codec.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0, 3)
    return bytes(message.pack(codec))


def _socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    return s


def test_vehicles_sharing_a_port_reach_the_gateway_each_from_its_own_address() -> None:
    shared_port, gateway_port = free_udp_ports(2)
    gateway = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gateway.bind(("127.0.0.1", gateway_port))
    gateway.settimeout(2.0)
    vehicles = {sysid: _socket() for sysid in (10, 11)}
    try:
        with relays([(10, shared_port, gateway_port), (11, shared_port, gateway_port)]) as made:
            seen: dict[int, tuple[str, int]] = {}
            for sysid, vehicle in vehicles.items():
                vehicle.sendto(_frame(sysid), ("127.0.0.1", shared_port))
                data, addr = gateway.recvfrom(65536)
                assert data == _frame(sysid)
                seen[sysid] = addr
            assert seen[10] != seen[11]
            vehicles[10].sendto(_frame(99), ("127.0.0.1", shared_port))  # a system no relay knows: dropped
            for sysid, boot_ms in ((11, 1000), (10, 2000)):
                gateway.sendto(_frame(200, boot_ms), seen[sysid])
                assert vehicles[sysid].recv(65536) == _frame(200, boot_ms)
            time.sleep(0.2)
            gateway.settimeout(0.2)
            try:
                stray = gateway.recv(65536)
            except TimeoutError:
                stray = b""
            assert stray == b""
            assert [[ms for ms, _ in relay.arrivals] for relay in made] == [[2000], [1000]]
    finally:
        gateway.close()
        for vehicle in vehicles.values():
            vehicle.close()
