"""The impairment proxy on loopback sockets: both directions forwarded, the reply path learnt,
live control that changes what passes, and bad control datagrams answered, not fatal."""

from __future__ import annotations

import asyncio
import json
import socket

from netfault.impairment import Impairment
from netfault.proxy import Proxy


def _udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


async def _recv_all(s: socket.socket, wait_s: float = 0.3) -> list[bytes]:
    await asyncio.sleep(wait_s)
    out = []
    while True:
        try:
            out.append(s.recv(65536))
        except BlockingIOError:
            return out


def test_forwards_both_ways_and_obeys_live_control() -> None:
    async def scenario() -> None:
        vehicle, gateway, operator = _udp(), _udp(), _udp()
        proxy = Proxy(gateway.getsockname(), Impairment(), Impairment(delay_s=0.02))
        listen, control = await proxy.open(("127.0.0.1", 0), ("127.0.0.1", 0))

        def ask(request: bytes) -> None:
            operator.sendto(request, ("127.0.0.1", control))

        vehicle.sendto(b"telemetry", ("127.0.0.1", listen))
        assert await _recv_all(gateway) == [b"telemetry"]
        gateway.sendto(b"setpoint", ("127.0.0.1", proxy.gateway_side_port))
        assert await _recv_all(vehicle) == [b"setpoint"]

        ask(json.dumps({"set": {"uplink": {"loss": 1.0}}}).encode())
        replies = await _recv_all(operator)
        assert json.loads(replies[0])["ok"] is True
        gateway.sendto(b"lost", ("127.0.0.1", proxy.gateway_side_port))
        vehicle.sendto(b"still passes", ("127.0.0.1", listen))
        assert await _recv_all(vehicle) == [] and await _recv_all(gateway) == [b"still passes"]

        ask(json.dumps({"blackout_s": 0.5}).encode())
        await _recv_all(operator)
        vehicle.sendto(b"in the blackout", ("127.0.0.1", listen))
        assert await _recv_all(gateway) == []
        await asyncio.sleep(0.3)
        vehicle.sendto(b"after", ("127.0.0.1", listen))
        assert await _recv_all(gateway) == [b"after"]

        for bad in (b"{", b"[]", b'{"set": {"uplink": {"loss": 2}}}', b'{"reboot": 1}', b'{"blackout_s": -1}'):
            ask(bad)
            (reply,) = await _recv_all(operator)
            assert json.loads(reply)["ok"] is False and json.loads(reply)["error"]
        ask(b'{"stats": true}')
        counts = json.loads((await _recv_all(operator))[0])["counts"]
        assert counts["uplink"]["lost"] == 1 and counts["downlink"]["blackout"] == 1
        assert proxy.control_errors["ValueError"] == 5
        proxy.close()
        for s in (vehicle, gateway, operator):
            s.close()

    asyncio.run(scenario())
