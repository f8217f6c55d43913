"""The gateway daemon's UDP port learns the vehicle's address only from datagrams the core took;
vehicles sharing a port are told apart by system id."""

from __future__ import annotations

import asyncio
from pathlib import Path

from pymavlink.dialects.v20 import common as mav

from gateway.config import load_gateway_config
from gateway.core import GatewayCore
from gateway.io.daemon import SharedPort, VehiclePort, _Flown
from stack.launch import ROOT


def _heartbeat(sysid: int = 1) -> bytes:
    codec = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
    message = codec.heartbeat_encode(
        mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3 << 16, 3
    )
    return bytes(message.pack(codec))


def test_a_stray_datagram_before_the_vehicle_diverts_nothing() -> None:
    (vehicle,) = load_gateway_config(ROOT / "configs" / "gateway" / "demo.toml").vehicles
    loop = asyncio.new_event_loop()
    try:
        port = VehiclePort(GatewayCore(vehicle.settings, loop.time()), loop)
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


class _Transport:
    def __init__(self) -> None:
        self.sent: list[tuple[bytes, tuple[str, int]]] = []
        self.closed = False
        self.sent_closed: list[bytes] = []  # asyncio's would raise (inside a callback: only logged)

    def sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.closed:
            self.sent_closed.append(data)
        else:
            self.sent.append((data, addr))

    def is_closing(self) -> bool:
        return self.closed


def _flown(loop: asyncio.AbstractEventLoop) -> tuple[GatewayCore, VehiclePort, _Transport, _Flown]:
    """The demo vehicle as the daemon runs it, its vehicle's address known, its first step taken."""
    (vehicle,) = load_gateway_config(ROOT / "configs" / "gateway" / "demo.toml").vehicles
    core = GatewayCore(vehicle.settings, loop.time())
    port = VehiclePort(core, loop)
    port.vehicle_addr = ("127.0.0.1", 14580)
    transport = _Transport()
    flown = _Flown(vehicle, core, port, transport, loop.time)  # type: ignore[arg-type]
    port.on_input = lambda: flown.step(loop)
    flown.step(loop)
    return core, port, transport, flown


def test_each_vehicle_wakes_on_its_own_timer_and_sends_what_its_core_queued() -> None:
    """No scan of the fleet: a vehicle's core is run by its own loop timer at its next deadline
    (here the session's 1 Hz heartbeat), re-armed after every run and after every datagram."""
    loop = asyncio.new_event_loop()
    try:
        core, port, transport, flown = _flown(loop)
        assert flown.timer is not None and flown.timer_due_s <= core.get_timer()
        loop.run_until_complete(asyncio.sleep(2.2))
        heartbeats = [d for d, _ in transport.sent if d[7:10] == b"\x00\x00\x00"]
        assert len(heartbeats) == 3  # at 0, 1 and 2 s: every one sent by the timer, none missed
        assert flown.timer is not None and flown.timer.when() <= core.get_timer()
        port.datagram_received(_heartbeat(), ("127.0.0.1", 14580))
        assert core.session.connected
        flown.stop_timer()
        assert flown.timer is None
    finally:
        loop.close()


def test_after_the_daemon_stops_a_late_input_arms_no_timer_and_sends_nothing() -> None:
    """Poses Zenoh queued on the loop before its session closed still arrive while asyncio.run
    winds down, after the sockets closed: they must neither re-arm a vehicle's timer nor send."""
    loop = asyncio.new_event_loop()
    try:
        core, port, transport, flown = _flown(loop)
        loop.run_until_complete(asyncio.sleep(0.05))
        assert len(transport.sent) == 1 and flown.timer is not None  # the first heartbeat
        flown.stop_timer()
        core.command("start", None, loop.time())  # refused (nothing connected): a reply to flush
        flown.step(loop)  # before the sockets close, the daemon's last flush still runs
        assert flown.timer is None and not core.has_output()
        transport.closed = True
        port.datagram_received(_heartbeat(), ("127.0.0.1", 14580))  # has output: runs the vehicle
        loop.run_until_complete(asyncio.sleep(1.1))  # past the next heartbeat's deadline
        assert flown.timer is None
        core.handle_timer(loop.time())  # the heartbeat queued, as a late frame's tick queues its setpoint
        flown.send(loop.time())  # and sends it at once (GatewayFleet.receive_frame's ``streamed``)
        assert not transport.sent_closed and core.has_output()  # left queued, never sent
    finally:
        loop.close()


def test_only_a_datagram_that_left_something_to_send_runs_the_vehicle() -> None:
    """A datagram that queued nothing cannot bring a deadline earlier, so the port skips the
    flush and the timer's re-arming for it (most of a hovering fleet's telemetry)."""
    (vehicle,) = load_gateway_config(ROOT / "configs" / "gateway" / "demo.toml").vehicles
    loop = asyncio.new_event_loop()
    try:
        core = GatewayCore(vehicle.settings, loop.time())
        port = VehiclePort(core, loop)
        runs: list[float] = []
        port.on_input = lambda: runs.append(loop.time())
        port.datagram_received(_heartbeat(), ("127.0.0.1", 14580))  # connected: PX4's streams are asked for
        assert len(runs) == 1 and core.has_output()
        assert core.datagrams_to_send(loop.time())
        assert not core.has_output()
        port.datagram_received(_heartbeat(), ("127.0.0.1", 14580))  # heard again: nothing to answer
        assert len(runs) == 1
        assert core.session.last_heard_s >= runs[0]
    finally:
        loop.close()


def two_on_one_port(tmp_path: Path, loop: asyncio.AbstractEventLoop) -> tuple[VehiclePort, VehiclePort]:
    """Vehicles a (system id 1) and b (2) configured on one UDP port, each with its own core."""
    path = tmp_path / "gateway.toml"
    path.write_text('[[vehicles]]\nname = "a"\nlocal_port = 14549\n[[vehicles]]\nname = "b"\nlocal_port = 14549\n')
    a_config, b_config = load_gateway_config(path).vehicles
    return (
        VehiclePort(GatewayCore(a_config.settings, loop.time()), loop),
        VehiclePort(GatewayCore(b_config.settings, loop.time()), loop),
    )


def test_vehicles_on_one_port_each_get_their_own_frames_and_their_own_address(tmp_path: Path) -> None:
    loop = asyncio.new_event_loop()
    try:
        a, b = two_on_one_port(tmp_path, loop)
        shared = SharedPort([(1, a), (2, b)])
        shared.datagram_received(_heartbeat(2), ("127.0.0.1", 14590))
        assert (a.vehicle_addr, b.vehicle_addr) == (None, ("127.0.0.1", 14590))
        shared.datagram_received(_heartbeat(1), ("127.0.0.1", 14580))
        assert (a.vehicle_addr, b.vehicle_addr) == (("127.0.0.1", 14580), ("127.0.0.1", 14590))
        assert a.core.session.connected and b.core.session.connected
        # One datagram with frames of both and of a system flown nowhere here: each its own; the
        # stranger's frame and a datagram that is no frames are counted on the port's first vehicle.
        shared.datagram_received(_heartbeat(1) + _heartbeat(2) + _heartbeat(9), ("127.0.0.1", 14580))
        shared.datagram_received(b"not frames", ("127.0.0.1", 14580))
        assert a.core.session.counters["other_systems"] == 1 and a.core.session.counters["bad_datagrams"] == 1
        assert b.core.session.counters["other_systems"] == 0 and b.core.session.counters["bad_datagrams"] == 0
        # b's frame came from 14580 this time: b is followed there, as behind a MAVLink router,
        # which sends every vehicle's frames from one address and routes replies by target system.
        assert a.vehicle_addr == b.vehicle_addr == ("127.0.0.1", 14580)
    finally:
        loop.close()
