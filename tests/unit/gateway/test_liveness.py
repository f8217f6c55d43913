"""A frozen gateway process, resumed, yields what it owns before anything acts on the time that passed."""

from __future__ import annotations

import asyncio

from gateway.config import load_gateway_config
from gateway.core import GatewayCore
from gateway.io.daemon import VehiclePort, _Flown, _Liveness
from stack.launch import ROOT

from .test_vehicle_port import _heartbeat, _Transport


class _SetClockLoop(asyncio.SelectorEventLoop):
    """An event loop whose clock the test sets (the timer callback is called by hand)."""

    now = 0.0

    def time(self) -> float:
        return self.now


def test_a_stall_is_handed_over_once_and_only_past_the_limit() -> None:
    calls: list[tuple[float, float]] = []
    liveness = _Liveness(10.0, 1.5, on_stall=lambda now, gap: calls.append((now, gap)))
    liveness.check(11.4)
    assert calls == []
    liveness.check(12.0)
    assert calls == [(12.0, 2.0)]
    liveness.check(12.1)  # the stall was handled at 12.0: nothing more
    assert calls == [(12.0, 2.0)]


def test_a_vehicle_timer_run_first_after_a_freeze_lets_the_stall_be_handled_before_the_vehicle_looks_silent() -> None:
    """asyncio may run a vehicle's overdue timer before the daemon's round: the vehicle, unheard
    for the whole freeze, must not be declared silent before the stall is handed over."""
    (vehicle,) = load_gateway_config(ROOT / "configs" / "gateway" / "demo.toml").vehicles
    loop = _SetClockLoop()
    try:
        core = GatewayCore(vehicle.settings, loop.time())
        port = VehiclePort(core, loop)
        port.vehicle_addr = ("127.0.0.1", 14580)
        flown = _Flown(vehicle, core, port, _Transport(), loop.time)  # type: ignore[arg-type]
        seen: list[tuple[float, bool]] = []
        flown.liveness = _Liveness(0.0, 1.5, on_stall=lambda now, gap: seen.append((gap, core.session.connected)))
        loop.now = 0.1
        port.datagram_received(_heartbeat(), ("127.0.0.1", 14580))
        flown.liveness.check(0.1)
        flown.liveness.round_s = 0.1
        assert core.session.connected
        loop.now = 6.1  # the process was stopped for six seconds
        flown._on_timer(loop)
        assert seen == [(6.0, True)], "the stall went to the daemon before the vehicle was judged silent"
        assert not core.session.connected  # and then the timer's own work ran
    finally:
        loop.close()
