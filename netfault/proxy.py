"""The impairment proxy's IO: two UDP sockets, one Direction each way, and a JSON control socket.

    vehicle --> [listen port] --downlink--> [own port] --> gateway
    vehicle <-- [listen port] <--uplink---- [own port] <-- gateway

The vehicle is pointed at the listen port (vehicle_sim's ``offboard_remote_port``); the proxy
forwards to the gateway's port from a socket of its own, so the gateway learns the proxy as the
vehicle's address, and sends the gateway's replies to whichever address last spoke on the listen
port. Control datagrams (JSON, one object each, answered to the sender):

  {"set": {"uplink": {...}, "downlink": {...}, "both": {...}}}   replace what a direction does
  {"blackout_s": 3.0}                                             drop everything, both ways, for 3 s
  {"stats": true}                                                 counts per direction

Every reply is {"ok": true, "counts": {...}} or {"ok": false, "error": "what was wrong"}; a bad
control datagram is answered and counted, never fatal. Only this module reads a clock (the loop's).
"""

from __future__ import annotations

import asyncio
import json
from collections import Counter
from typing import Any

from netfault.impairment import Direction, Impairment

Address = tuple[str, int]
CONTROL_MAX_BYTES = 4096


class _Endpoint(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Any) -> None:
        self._on_datagram = on_datagram

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self._on_datagram(data, addr)


class Proxy:
    """One impaired UDP flow between a vehicle and a gateway (see the module docstring)."""

    def __init__(self, gateway: Address, uplink: Impairment, downlink: Impairment, seed: int = 0) -> None:
        self.gateway = gateway
        self.directions = {"uplink": Direction(uplink, seed), "downlink": Direction(downlink, seed + 1)}
        self.control_errors: Counter[str] = Counter()
        self._vehicle: Address | None = None
        self._loop = asyncio.get_running_loop()
        self._listen: asyncio.DatagramTransport | None = None
        self._own: asyncio.DatagramTransport | None = None
        self._control: asyncio.DatagramTransport | None = None
        self._wakeups: dict[str, asyncio.TimerHandle] = {}

    async def open(self, listen: Address, control: Address) -> tuple[int, int]:
        """Bind the listen, own and control sockets; (listen port, control port) as bound."""
        self._listen, _ = await self._loop.create_datagram_endpoint(
            lambda: _Endpoint(self._from_vehicle), local_addr=listen
        )
        self._own, _ = await self._loop.create_datagram_endpoint(
            lambda: _Endpoint(self._from_gateway), local_addr=(listen[0], 0)
        )
        self._control, _ = await self._loop.create_datagram_endpoint(
            lambda: _Endpoint(self._on_control), local_addr=control
        )
        return self._listen.get_extra_info("sockname")[1], self._control.get_extra_info("sockname")[1]

    @property
    def gateway_side_port(self) -> int:
        """The port the proxy forwards to the gateway from (what the gateway learns as the vehicle's)."""
        if self._own is None:
            raise RuntimeError("the proxy is not open")
        return int(self._own.get_extra_info("sockname")[1])

    def close(self) -> None:
        """Close every socket and cancel every pending delivery."""
        for handle in self._wakeups.values():
            handle.cancel()
        for transport in (self._listen, self._own, self._control):
            if transport is not None:
                transport.close()

    # -- the flow -------------------------------------------------------------------------------

    def _from_vehicle(self, data: bytes, addr: Address) -> None:
        self._vehicle = addr
        self._offer("downlink", data)

    def _from_gateway(self, data: bytes, addr: Address) -> None:
        if addr != self.gateway:
            self.directions["uplink"].counts["foreign"] += 1
            return
        self._offer("uplink", data)

    def _offer(self, name: str, data: bytes) -> None:
        self.directions[name].offer(data, self._loop.time())
        self._deliver(name)

    def _deliver(self, name: str) -> None:
        direction = self.directions[name]
        now = self._loop.time()
        for data in direction.due(now):
            if name == "downlink" and self._own is not None:
                self._own.sendto(data, self.gateway)
            elif name == "uplink" and self._listen is not None and self._vehicle is not None:
                self._listen.sendto(data, self._vehicle)
            else:
                direction.counts["no_peer"] += 1
        old = self._wakeups.pop(name, None)
        if old is not None:
            old.cancel()
        due = direction.next_due()
        if due is not None:
            self._wakeups[name] = self._loop.call_at(due, self._deliver, name)

    # -- control --------------------------------------------------------------------------------

    def _on_control(self, data: bytes, addr: Address) -> None:
        try:
            reply = self.control(data)
        except ValueError as err:
            self.control_errors[type(err).__name__] += 1
            reply = {"ok": False, "error": str(err)}
        if self._control is not None:
            self._control.sendto(json.dumps(reply).encode(), addr)

    def control(self, data: bytes) -> dict[str, Any]:
        """Apply one control datagram; raises ValueError saying what was wrong with it."""
        if len(data) > CONTROL_MAX_BYTES:
            raise ValueError(f"control datagram of {len(data)} bytes; at most {CONTROL_MAX_BYTES}")
        try:
            request = json.loads(data)
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
            raise ValueError(f"control datagram is not JSON: {err}") from None
        if not isinstance(request, dict) or len(request) != 1:
            raise ValueError('a control datagram is one object with one key: "set", "blackout_s" or "stats"')
        ((verb, value),) = request.items()
        if verb == "set":
            self._set(value)
        elif verb == "blackout_s":
            if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 < value <= 60.0:
                raise ValueError(f"blackout_s must be a number of seconds in (0, 60], got {value!r}")
            for direction in self.directions.values():
                direction.blackout_until = self._loop.time() + float(value)
        elif verb != "stats":
            raise ValueError(f'unknown control verb {verb!r}; known: "set", "blackout_s", "stats"')
        return {"ok": True, "counts": {name: dict(d.counts) for name, d in self.directions.items()}}

    def _set(self, value: Any) -> None:
        if not isinstance(value, dict) or not value or set(value) - {"uplink", "downlink", "both"}:
            raise ValueError('"set" takes an object with "uplink", "downlink" and/or "both"')
        built = {name: Impairment.from_mapping(table) for name, table in value.items() if isinstance(table, dict)}
        if len(built) != len(value):
            raise ValueError('each of "uplink", "downlink", "both" takes an object of impairment keys')
        for name, direction in self.directions.items():
            if name in built or "both" in built:
                direction.impairment = built.get(name, built.get("both", direction.impairment))
