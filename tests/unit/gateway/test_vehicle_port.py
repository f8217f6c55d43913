"""The gateway daemon's UDP port learns the vehicle's address only from datagrams the core took."""

from __future__ import annotations

import asyncio

from pymavlink.dialects.v20 import common as mav

from gateway.config import load_gateway_config
from gateway.core import GatewayCore
from gateway.io.daemon import VehiclePort
from stack.launch import ROOT


def _heartbeat() -> bytes:
    codec = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    message = codec.heartbeat_encode(
        mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3 << 16, 3
    )
    return bytes(message.pack(codec))


def test_a_stray_datagram_before_the_vehicle_diverts_nothing() -> None:
    (vehicle,) = load_gateway_config(ROOT / "configs" / "gateway" / "demo.toml").vehicles
    loop = asyncio.new_event_loop()
    try:
        port = VehiclePort(GatewayCore(vehicle.settings, loop.time()), loop, asyncio.Event())
        port.datagram_received(b"stray bytes, first", ("127.0.0.1", 40000))
        other = mav.MAVLink(None, srcSystem=9, srcComponent=1)
        port.datagram_received(bytes(other.heartbeat_encode(2, 12, 0, 0, 3).pack(other)), ("127.0.0.1", 40001))
        assert port.vehicle_addr is None
        port.datagram_received(_heartbeat(), ("127.0.0.1", 14580))
        assert port.vehicle_addr == ("127.0.0.1", 14580)
        port.datagram_received(b"more stray bytes", ("127.0.0.1", 40000))
        assert port.vehicle_addr == ("127.0.0.1", 14580)
        port.datagram_received(_heartbeat(), ("127.0.0.1", 14999))  # the vehicle itself moved: follow it
        assert port.vehicle_addr == ("127.0.0.1", 14999)
    finally:
        loop.close()
